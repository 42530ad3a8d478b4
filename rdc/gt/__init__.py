"""Occlusion geometry and ground-truth depth (the original's steps 13, 15; pipeline steps 9, 10).

What ETH3D's `NormalEstimator`, the original's `CreateVisFile`, COLMAP's
`delaunay_mesher` and ETH3D's `SplatCreator` and `GroundTruthCreator` did, as
library code that runs on a CPU (the meshes' and the `.vis` files' formats are in
`rdc.formats`):

- `camera`: exact COLMAP projection of points and per-pixel rays, every model;
- `distance`: exact point-to-mesh distances;
- `occlusion_mesh`: Poisson occlusion mesh, trimmed where the lidar gives no support;
- `splats`: ETH3D's splats for lidar points the mesh misses;
- `raycast`, `spatial_index`, `ground_truth`: the ground-truth depth maps;
- `occluders`: step 9's work, the occlusion mesh and splats of a workspace, one function a
  substep (`transfer_visibility`: the original's `CreateVisFile`); `depth`: step 10's,
  every video's ground truth; `new_pictures`: that of `picture_localization.py`'s new
  pictures;
- `step`: the steps' adapters, 8 (`run_lidar_registration`, `rdc.lidar.registration` and
  its inspection), 9 (`run_occlusion_mesh`), 10 (`run_ground_truth`) and
  `picture_localization.py`'s 3 and 4 (`run_new_pictures_occlusion_mesh`,
  `run_new_pictures_ground_truth`).
"""
