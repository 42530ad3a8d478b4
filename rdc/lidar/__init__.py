"""Lidar preparation: LAS/LAZ/PLY input, centring, cleaning, normals, MeshLab projects, ICP.

Modules, by what they do (the clouds' files and their type are in `rdc.formats`):

- `las2ply`: clouds -> centred float32 PLY files sharing one centroid (step 1).
- `filtering`: statistical outlier removal, voxel subsampling, a fixed sample of rows.
- `normals`: PCA normals by radius or k neighbours, oriented.
- `icp`: robust multi-scale point-to-plane ICP, rigid or Sim3.
- `align_scans`: ICP alignment of the scans of a project (ETH3D ICPScanAligner's role).
- `eth3d`: ETH3D's build folder (`--eth3d`): its programs found and run, ICPScanAligner.
- `project_cloud`: a project merged into one PLY, with normals (NormalEstimator's role).
- `neighbours`: chunked k-nearest-neighbour queries on a Morton-sorted cKDTree.
- `prepare`: step 1 of the pipeline in one call; `registration`: step 8.
- `dxf_mesh`: a CAD model's DXF wireframe (and faces) as a centred triangle mesh
  (`dxf_to_ply.py`).
- `step`: the adapters of step 1 and the no-lidar step 8 for the step runner (step 8's is
  `rdc.gt.step`'s, for its inspection images).
- `from_reconstruction`: step 8 of `main_pipeline_no_lidar.py`, the reconstruction's cloud
  cleaned (SOR) in place of the lidar, with an identity registration.
"""
