"""The files the stages hand each other: their readers, writers and plain data containers.

Below every stage package (docs/architecture.md): a module here imports only the ground
(`rdc.errors`, `rdc.fsutil`, ...) and other modules of `rdc.formats`, never a stage, so that
any stage may read what another wrote without importing it. An algorithm stays in its stage.

- `cloud`: `PointCloud`, points and their optional attributes.
- `cloud_io`: LAS/LAZ (laspy) and PLY (plyfile) clouds read, PLY written (atomically).
- `vis`: COLMAP's binary `.vis` files (the images that see each point of a cloud).
- `mesh`: `TriangleMesh` and its PLY files (the occlusion mesh, the splats).
- `meshlab`: MeshLab projects (`.mlp`: read, write, create, add, transform, remove), the
  4x4 transform files, and a project's clouds placed in its frame (`load_project_cloud`).
- `centroid`: the centroid file (`<cloud>_centroid.txt`, `gps_centroid.txt`) and the float32
  precision it buys.
- `crs`: `--system` and the CRS a lidar file declares, checked against it.
- `colmap_model`: COLMAP models (pycolmap `Reconstruction`s) read and written, and the
  models made from another's images (`poses_only_model`, `copy_image`).
- `lists`: image lists (one name a line) and georeference lists (`georef.txt`).
- `registration_matrix`: `matrix_thorough.txt`, the similarity step 8 found, and its scale.
- `database`: the COLMAP database's rows (`scan_thorough.db`), reserved by the media for
  every picture and frame, read and trimmed by the sfm.
- `depth_maps`: the depth map files (ETH3D's: float32, gzip or raw), written by the gt,
  read by the dataset and the report.
- `euroc`: the EuRoC MAV dataset's sensor files (`sensor.yaml`, `data.csv`), read by the
  media's `euroc` (`convert_euroc.py`), written by `rdc.synthetic.euroc`.
"""
