"""Sample frames shown side by side (`depth_evaluation --output_samples N`, the original's).

For N evaluation frames drawn at random (a fixed seed: the same frames on every run),
`<output_dir>/samples/` receives the frame's image (`<stem>.jpg`), its ground truth
(`<stem>_GT.png`) and each algorithm's estimate (`<stem>_<algorithm>.png`), colored alike:
near red to far violet up to the ground truth's farthest pixel (or `--max_depth`, if
nearer), black where there is no depth (`inf`, `nan`).
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path, PurePosixPath

import numpy as np
from numpy.typing import NDArray

from evaluation_toolkit.dataset import gt_path
from evaluation_toolkit.plots import safe_name

SEED = 1
"""The draw of the sample frames (the original's)."""


def colorize(depth: NDArray[np.floating], max_depth: float) -> NDArray[np.uint8]:
    """H x W x 3 RGB of `depth`: matplotlib's `rainbow` reversed (near red, far violet) from
    0 to `max_depth` (farther saturates), black where the depth is not finite."""
    from matplotlib import colormaps

    depth = np.asarray(depth, dtype=np.float64)
    finite = np.isfinite(depth)
    shares = np.clip(np.where(finite, depth, 0.0) / max(max_depth, 1e-9), 0.0, 1.0)
    rgb = colormaps["rainbow_r"](shares, bytes=True)[..., :3]
    rgb[~finite] = 0
    return np.ascontiguousarray(rgb)


def write_samples(
    dataset_root: Path,
    estimates: dict[str, Path],
    test_files: Sequence[str],
    count: int,
    max_depth: float,
    output_dir: Path,
) -> list[Path]:
    """Write `count` sample frames (module docstring) into `output_dir/samples`; the files."""
    from PIL import Image

    if count <= 0 or not test_files:
        return []
    rng = np.random.default_rng(SEED)
    chosen = sorted(rng.choice(len(test_files), min(count, len(test_files)), replace=False))
    folder = output_dir / "samples"
    folder.mkdir(parents=True, exist_ok=True)
    loaded = {name: np.load(path) for name, path in estimates.items()}
    written: list[Path] = []
    for index in chosen:
        file = test_files[int(index)]
        stem = PurePosixPath(file).stem
        image = Path(dataset_root) / file
        if image.is_file():
            written.append(folder / f"{stem}{image.suffix}")
            shutil.copyfile(image, written[-1])
        gt = np.load(gt_path(dataset_root, file))
        finite = gt[np.isfinite(gt)]
        top = min(float(finite.max()), max_depth) if finite.size else max_depth
        maps = {"GT": gt, **{name: npz[file] for name, npz in loaded.items()}}
        for name, depth in maps.items():
            written.append(folder / f"{stem}_{safe_name(name)}.png")
            Image.fromarray(colorize(depth, top)).save(written[-1])
    return written
