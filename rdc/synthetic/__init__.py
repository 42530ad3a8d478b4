"""Synthetic scenes with known truth: the test bed, the demo and the benchmark.

`python -m rdc.cli.synthetic --preset {tiny,small,medium} --seed N --out DIR [--preview PNG_DIR]`
writes a complete input folder and its truth (`generate`):

```
DIR/Input/
  Lidar/scan_01.las            LAS 1.4, point format 7 (RGB), EPSG:2154, scale 0.001
  Lidar/scan_02.las            small, medium: a second overlapping scan, slightly mis-posed
  Pictures/survey/grid/*.jpg   nearly nadir grid flight, OPENCV camera, EXIF GPS
  Pictures/survey/orbit/*.jpg  oblique orbit, another OPENCV camera, EXIF GPS
  Videos/<stem>.mp4            H.264, 30 fps, PINHOLE camera
  Videos/<stem>_metadata.csv   docs/formats.md columns (noisy GPS and attitude)
  Videos/generic_01.mp4        small, medium: no metadata (intrinsics unknown)
  Videos/no_groundtruth/mapping_01.mp4 (+ metadata)   small, medium
DIR/truth/
  scene.json                   system, centroid, cameras, files and noise levels (below)
  <stem>/<stem>_<frame:05d>.npy  float32 z-depth, metres, inf on sky, full resolution
                               (not for the no_groundtruth video)
  <stem>/cam_from_world.txt    `frame qw qx qy qz tx ty tz`, world frame
  <stem>/capture.txt           a real capture only: `frame time_s gain_r gain_g gain_b samples`
  pictures.txt                 `<path under Input/Pictures> qw qx qy qz tx ty tz`, world frame
  mesh.ply                     the scene's triangles, world frame (float32), face `material`
  lidar/<scan>_outliers.npy    int64 indices (LAS point order) of the simulated outliers
```

The world frame is EPSG:2154 minus `scene.json["centroid"]`, the float64 mean of
the first LAS file's points as read back (`rdc.lidar`'s centroid). `scene.json`
holds, besides `system` and `centroid`:

- `videos[stem]`: `path` and `metadata` (relative to `Input`), `camera_model`,
  `camera_params`, `width`, `height`, `fps`, `frames`, `depth` (truth depth
  written), `no_groundtruth`, `style`; with a real capture, `capture` (`readout_s`,
  `exposure_s`, the video's `telemetry_offset_s` and `altitude_bias_m`);
- `pictures[folder]`: the leaf folder's camera (`camera_model`, `camera_params`,
  `width`, `height`) and `images`;
- `lidar[k]`: `path`, `points`, `outliers` (file) and `outlier_count`,
  `range_noise_m`, and `written_from_true_world` / `true_from_written_world`:
  4x4 rigid transforms (world frame) between where the scan's points truly are
  and where its file puts them; identity for the first scan, a few centimetres
  and a fraction of a degree for the second. A multi-scan alignment that
  registers scan 2 onto scan 1 should recover `true_from_written_world`;
- `noise`: the sigmas of GPS (metres), attitude (degrees), lidar range (metres)
  and the lidar outlier rate;
- `capture`: a real capture's settings (`rdc.synthetic.capture.Capture`), absent for the
  ideal one;
- `preset`, `seed`, `site_m`, `world_from_scene_translation` (internal frame).

`python -m rdc.cli.synthetic_evaluate --truth DIR/truth --dataset CONVERTED` scores a
converted dataset (`evaluate`); `write_dataset_from_truth` writes the dataset a
perfect pipeline would give (optionally downscaled), for tests.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pathlib import Path

    from rdc.synthetic.capture import Capture
    from rdc.synthetic.presets import Preset
    from rdc.synthetic.telemetry import SrtFocal

__all__ = ["evaluate", "generate", "write_dataset_from_truth"]


def generate(
    out_dir: Path | str,
    preset: Preset | str,
    seed: int = 0,
    *,
    workers: int | None = None,
    overwrite: bool = False,
    telemetry: str = "csv",
    srt_focal: SrtFocal | None = None,
    capture: Capture | None = None,
) -> Path:
    """See `rdc.synthetic.generate.generate`."""
    from rdc.synthetic.generate import generate as _generate
    from rdc.synthetic.telemetry import SrtFocal

    return _generate(
        out_dir,
        preset,
        seed,
        workers=workers,
        overwrite=overwrite,
        telemetry=telemetry,
        srt_focal=srt_focal or SrtFocal(),
        capture=capture,
    )


def evaluate(truth_dir: Path | str, dataset_dir: Path | str) -> dict[str, Any]:
    """See `rdc.synthetic.evaluate.evaluate`."""
    from rdc.synthetic.evaluate import evaluate as _evaluate

    return _evaluate(truth_dir, dataset_dir)


def write_dataset_from_truth(
    truth_dir: Path | str,
    out_dir: Path | str,
    *,
    downscale: int = 1,
    videos: list[str] | None = None,
    input_dir: Path | str | None = None,
) -> Path:
    """See `rdc.synthetic.dataset_from_truth.write_dataset_from_truth`."""
    from rdc.synthetic.dataset_from_truth import write_dataset_from_truth as _write

    return _write(truth_dir, out_dir, downscale=downscale, videos=videos, input_dir=input_dir)
