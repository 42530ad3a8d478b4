"""Step 11: the KITTI-like dataset users take away, its visualization, evaluation list and split.

- `rdc.dataset.convert`: raw ground truth of one video (or picture folder) -> dataset folder
  (`convert_dataset.py`), with the 4-panel visualization (`rdc.dataset.visualization`);
  `rdc.dataset.video_frames` converts each of its frames (image, depth, visualization).
- `rdc.dataset.evaluation_list`: `test_files.txt`, `train_folders.txt`, `fpv.txt`
  (`construct_evaluation_metadata.py`).
- `rdc.dataset.split`: SfmLearner-style training folders (`split_dataset.py`).
- `rdc.dataset.conversion`: step 11's work, all of the above for every video (and
  `picture_localization.py`'s step 5, for the new pictures' folders).
- `rdc.dataset.step`: the steps' adapters, `run_conversion` and `run_new_pictures_conversion`.

Formats: `docs/formats.md`, "Converted dataset".
"""
