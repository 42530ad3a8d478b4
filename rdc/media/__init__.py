"""Pictures, videos and sky masks: steps 2 and 3 of the pipeline.

- `pictures`: copy `Input/Pictures` into `COLMAP_img_root/Individual_pictures`,
  develop RAW files, read EXIF GPS and focal length (`exif`, `gps`).
- `centroid`: the world frame's centroid (lidar's, else the first GPS position).
- `probe`: what a video is (size, rate, timestamps); `telemetry` (a package): where each
  of its frames was, from the first source found: `metadata` (`<stem>_metadata.csv`), a
  Parrot MP4's metadata track, a DJI SRT sidecar, PDrAW's vmeta-extract, or nothing for a
  generic video; `cameras`: COLMAP camera models.
- `sampling`: the spatially optimal subset of frames for the thorough scan, the
  low-fps frames and the localization chunks (their list files: `rdc.formats.lists`).
- `add_frames`: the COLMAP database rows (`rdc.formats.database`) reserved for every frame
  (`add_video_to_db.py`); `model`: the inspection model of the metadata poses.
- `extraction`: frames to `<stem>_<frame:05d>.jpg` with PyAV (or ffmpeg);
  `frames_with_gps`: those frames with the telemetry's GPS in their EXIF
  (`extract_video_with_gps.py`; `exif` writes a JPEG's GPS, `edit_exif.py`).
- `euroc`: EuRoC MAV sequences as the pipeline's input (`convert_euroc.py`).
- `sky`: sky masks (classical detector; `sky_network`: the torch network).
- `videos`: `videos_to_colmap`, the whole of step 3; `pictures.prepare_pictures`, step 2;
  `new_pictures`, `picture_localization.py`'s step 1 (its adapter, which extracts the
  features too, is `rdc.sfm.step.run_new_pictures`); `step`: the adapters `run_pictures`
  (2) and `run_videos` (3).
"""
