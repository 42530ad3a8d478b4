"""Sky masks: the classical detector, the mask files, the network path (torch optional)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from rdc.cli import EXIT_USER_ERROR
from rdc.cli import generate_sky_masks as cli
from rdc.errors import RdcError
from rdc.media.sky import (
    _grow,
    detect_sky_classical,
    generate_sky_masks,
    mask_from_sky,
    mask_path_for,
)


def sky_image(width: int = 160, height: int = 120, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """An RGB picture: a smooth blue sky over a textured skyline, and its true sky."""
    rng = np.random.default_rng(seed)
    columns = np.arange(width)
    skyline = (0.45 * height + 0.12 * height * np.sin(columns / width * 7 + seed)).astype(int)
    for start in rng.integers(0, width - 20, 3):  # buildings
        skyline[start : start + 18] -= int(0.15 * height)
    rows = np.arange(height)[:, None]
    sky = rows < skyline[None, :]
    t = (1 - rows / height) ** 0.6
    horizon, zenith = np.array([0.82, 0.87, 0.93]), np.array([0.32, 0.5, 0.82])
    image = np.broadcast_to(horizon + (zenith - horizon) * t[..., None], (height, width, 3)).copy()
    texture = rng.random((height // 2 + 1, width // 2 + 1, 3))
    texture = cv2.resize(texture, (width, height), interpolation=cv2.INTER_NEAREST)
    ground = 0.25 + 0.5 * texture * np.array([0.9, 0.8, 0.6])
    image[~sky] = ground[~sky]
    return (np.clip(image, 0, 1) * 255).astype(np.uint8), sky


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.logical_and(a, b).sum() / max(np.logical_or(a, b).sum(), 1))


def test_classical_detector_finds_the_sky() -> None:
    scores = [iou(detect_sky_classical(img), truth) for img, truth in map(sky_image, [160] * 3)]
    assert min(scores) > 0.95


def _grow_whole_image(
    sky: np.ndarray, rgb: np.ndarray, allowed: np.ndarray, steps: int, tolerance: float
) -> np.ndarray:
    """The growth along the horizon computed over the whole image at each step."""
    kernel = np.ones((3, 3), np.uint8)
    for _ in range(steps):
        ring = cv2.dilate(sky.astype(np.uint8), kernel).astype(bool) & ~sky & allowed
        weight = cv2.blur(sky.astype(np.float32), (3, 3))
        total = cv2.blur(rgb * sky[..., None].astype(np.float32), (3, 3))
        close = ring & (
            np.linalg.norm(rgb - total / np.maximum(weight, 1e-6)[..., None], axis=-1) <= tolerance
        )
        if not close.any():
            break
        sky = sky | close
    return sky


@pytest.mark.parametrize("seed", range(4))
def test_the_growth_in_the_rings_box_is_the_growth_over_the_whole_image(seed: int) -> None:
    """On noisy colours, where a neighbour more or less changes which pixels join."""
    rng = np.random.default_rng(seed)
    height, width = 90, 120
    rgb = (0.5 + 0.2 * rng.random((height, width, 3))).astype(np.float32)
    rows = np.arange(height)[:, None]
    skyline = 30 + 10 * np.sin(np.arange(width) / 9 + seed)
    start = (rows < skyline[None, :]) & (rng.random((height, width)) < 0.9)
    start[:, : 3 * (seed % 2)] = False  # a sky that does not reach the left border
    allowed = rng.random((height, width)) < 0.95
    for steps, tolerance in ((12, 0.12), (4, 0.2)):
        grown = _grow(start, rgb, allowed, steps, tolerance)
        assert np.array_equal(grown, _grow_whole_image(start, rgb, allowed, steps, tolerance))
        assert grown.sum() > start.sum() + 100


def test_no_sky_when_looking_down() -> None:
    image, sky = sky_image()
    ground = image[~sky].reshape(-1, 3)[: 60 * 80].reshape(60, 80, 3)
    assert not detect_sky_classical(ground).any()


def test_mask_is_black_on_the_sky_and_eroded() -> None:
    sky = np.zeros((10, 10), bool)
    sky[:3] = True
    mask = mask_from_sky(sky)
    assert mask.dtype == np.uint8 and set(np.unique(mask)) == {0, 255}
    assert (mask[:4] == 0).all() and (mask[4:] == 255).all()


def test_mask_files_mirror_the_image_root(tmp_path: Path) -> None:
    root = tmp_path / "COLMAP_img_root"
    image, truth = sky_image()
    (root / "a/b").mkdir(parents=True)
    cv2.imwrite(str(root / "a/b/x.jpg"), image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    masks = generate_sky_masks([root / "a/b/x.jpg"], root, tmp_path / "Masks")
    assert masks == [tmp_path / "Masks/a/b/x.jpg.png"]
    written = cv2.imread(str(masks[0]), cv2.IMREAD_UNCHANGED)
    assert written.shape == truth.shape
    assert iou(written == 0, truth) > 0.9
    with pytest.raises(RdcError, match=r"not under --colmap_img_root"):
        mask_path_for(tmp_path / "elsewhere.jpg", root, tmp_path / "Masks")


def test_script(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "root"
    (root / "v").mkdir(parents=True)
    for i in range(3):
        cv2.imwrite(str(root / f"v/{i}.jpg"), sky_image(seed=i)[0][..., ::-1])
    args = ["--img_dir", str(root / "v"), "--colmap_img_root", str(root), "--mask_root",
            str(tmp_path / "m")]  # fmt: skip
    assert cli.main(args) == 0
    assert sorted(p.name for p in (tmp_path / "m/v").iterdir()) == [
        "0.jpg.png",
        "1.jpg.png",
        "2.jpg.png",
    ]
    assert cli.main([*args, "--method", "network"]) == EXIT_USER_ERROR
    assert "--model_path" in capsys.readouterr().err


def test_network_trained_a_few_steps_masks_the_sky(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch", reason="missing torch: pip install torch==2.13.0")
    from rdc.media.sky_network import SkyNetwork, save_checkpoint, train_sky_network

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small tensors: threads only contend
    try:
        pairs = [sky_image(128, 96, seed) for seed in range(6)]
        network = train_sky_network([p[0] for p in pairs], [p[1] for p in pairs], steps=40)
    finally:
        torch.set_num_threads(threads)
    checkpoint = save_checkpoint(network, tmp_path / "enet.pt")
    loaded = SkyNetwork.load(checkpoint)
    test_image, truth = sky_image(128, 96, seed=11)
    score = iou(loaded.detect(test_image[None])[0], truth)
    print(f"network sky IoU after 40 steps: {score:.3f}")
    assert score > 0.7, score
    root = tmp_path / "root"
    root.mkdir()
    cv2.imwrite(str(root / "t.jpg"), test_image[..., ::-1])
    args = ["--img_dir", str(root), "--colmap_img_root", str(root), "--mask_root",
            str(tmp_path / "m"), "--method", "network",
            "--model_path", str(checkpoint)]  # fmt: skip
    assert cli.main(args) == 0
    assert (tmp_path / "m/t.jpg.png").is_file()
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(RdcError, match=r"junk\.pt: not a torch checkpoint"):
        SkyNetwork.load(tmp_path / "junk.pt")
