"""Occlusion geometry and ground-truth depth (the original's steps 13, 15; pipeline steps 9, 10).

What ETH3D's `NormalEstimator`, the original's `CreateVisFile`, COLMAP's
`delaunay_mesher` and ETH3D's `SplatCreator` and `GroundTruthCreator` did, as
library code that runs on a CPU:

- `camera`: exact COLMAP projection of points and per-pixel rays, every model;
- `mesh_io`: triangle meshes and their PLY files;
- `vis`: COLMAP's binary `.vis` visibility files and visibility transfer;
- `distance`: exact point-to-mesh distances;
- `occlusion_mesh`: Poisson occlusion mesh, trimmed where the lidar gives no support;
- `splats`: ETH3D's splats for lidar points the mesh misses;
- `raycast`, `spatial_index`, `ground_truth`: the ground-truth depth maps;
- `step`: the pipeline's steps 9 (`run_occlusion_mesh`) and 10 (`run_ground_truth`).
"""
