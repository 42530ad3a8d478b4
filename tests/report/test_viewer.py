"""The frame viewer of the report (`rdc.report.viewer`): its files on the small run of
`report_run` with a dataset folder, occlusion maps and a truth written by hand (each layer
with a known answer), its caps, and the page in headless Chromium, stepped with the keys."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from chromium_page import chromium_executable, open_page
from report_run import (
    FRAMES,
    HEIGHT,
    IN_MODEL,
    INTERPOLATED_FRAME,
    WIDTH,
    SmallRun,
    frame_path,
    write_small_run,
)

from rdc.formats.depth_maps import write_depth_gz
from rdc.report import viewer, write_report
from rdc.report.context import ReportContext
from rdc.report.scores import DEMO_TRUTH
from rdc.report.video_data import find_videos, frame_states
from rdc.synthetic.truth import write_poses

DOWNSCALE = 4
W, H = WIDTH // DOWNSCALE, HEIGHT // DOWNSCALE
"""The dataset's frames: 16 x 12."""
WITH_DEPTH = [k for k in range(1, IN_MODEL + 1) if k != INTERPOLATED_FRAME]
TRUTH_FACTOR = 1.2
"""The truth of the dataset's last column is its depth divided by this: a 20 % error."""
PAGE = "videos/64x48_v.html"


def _depth(k: int) -> np.ndarray:
    """Frame k's dataset depth: its first k rows, 4 m plus 0.1 m a column; `inf` below."""
    depth = np.full((H, W), np.inf, np.float32)
    depth[:k] = 4.0 + 0.1 * np.arange(W, dtype=np.float32)
    return depth


def _truth(k: int) -> np.ndarray:
    """Frame k's true depth at the camera's size: the dataset's depth where it has one, but
    the sky (`inf`) in the dataset's first row and 20 % nearer in its last column."""
    true = np.full((H, W), 4.0, np.float32) + 0.1 * np.arange(W, dtype=np.float32)
    true[0] = np.inf
    true[:, -1] /= TRUTH_FACTOR
    return np.kron(true, np.ones((DOWNSCALE, DOWNSCALE), np.float32))


def _pose_columns(k: int) -> list[str]:
    if k > IN_MODEL:
        return ["nan"] * 12
    pose = np.eye(3, 4)
    pose[0, 3] = 0.5 * (k - 1)
    return [repr(float(v)) for v in pose.reshape(-1)]


def add_dataset(run: SmallRun) -> Path:
    """Step 11's folder of video `v` (an image per frame, a `.npy` per localized frame but
    the interpolated one, `metadata.csv`), step 10's occlusion maps (the frames of the
    final model: 3 m, none in the left half) and a truth beside; returns the truth."""
    dataset = run.layout.converted.video_dataset("64x48", "v")
    dataset.mkdir(parents=True)
    poses = [f"pose{r}{c}" for r in range(3) for c in range(4)]
    lines = [",".join(["image_path", "frame", "time", "registered", "interpolated", *poses])]
    for k in range(1, FRAMES + 1):
        image = np.full((H, W, 3), 20 * k, np.uint8)
        image[:, : k + 2] = 255  # each frame different
        cv2.imwrite(str(dataset / f"v_{k:05d}.jpg"), image)
        if k in WITH_DEPTH:
            np.save(dataset / f"v_{k:05d}.npy", _depth(k))
        flags = [str(k <= IN_MODEL), str(k == INTERPOLATED_FRAME)]
        lines.append(",".join([frame_path("v", k), str(k), str((k - 1) * 33333), *flags]))
        lines[-1] += "," + ",".join(_pose_columns(k))
    (dataset / "metadata.csv").write_text("\n".join(lines) + "\n")
    occlusion = np.full((HEIGHT, WIDTH), 3.0, np.float32)
    occlusion[:, : WIDTH // 2] = np.inf
    for k in range(1, IN_MODEL + 1):
        write_depth_gz(run.layout.raw.video_occlusion_depth("v") / f"v_{k:05d}.jpg.gz", occlusion)
    truth = run.root / "truth"
    (truth / "v").mkdir(parents=True)
    camera = {"camera_model": "PINHOLE", "width": WIDTH, "height": HEIGHT,
              "camera_params": [50.0, 50.0, 32.0, 24.0], "depth": True}  # fmt: skip
    (truth / "scene.json").write_text(json.dumps({"videos": {"v": camera}}))
    names = [str(k) for k in range(1, FRAMES + 1)]
    write_poses(truth / "v" / "cam_from_world.txt", names, np.tile(np.eye(3), (FRAMES, 1, 1)),
                np.zeros((FRAMES, 3)))  # fmt: skip
    for k in range(1, FRAMES + 1):
        np.save(truth / "v" / f"v_{k:05d}.npy", _truth(k))
    return truth


@dataclass(frozen=True)
class Written:
    run: SmallRun
    report: Path
    frames: list[dict[str, Any]]


def page_frames(page: Path) -> list[dict[str, Any]]:
    """The frames' data the page's script reads."""
    found = re.search(r'id="frames-data">(.*?)</script>', page.read_text(), re.S)
    assert found is not None
    frames: list[dict[str, Any]] = json.loads(found.group(1))
    return frames


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> Written:
    """The report, with its viewer, of the small run with a dataset and a truth."""
    run = write_small_run(tmp_path_factory.mktemp("viewer"))
    truth = add_dataset(run)
    index = write_report(run.layout, log=run.log, truth=truth)
    return Written(run, index.parent, page_frames(index.parent / PAGE))


def test_the_viewer_is_linked_and_shows_every_frame_with_an_image(written: Written) -> None:
    index = (written.report / "index.html").read_text()
    assert f'href="{PAGE}"' in index and "Step through the frames" in index
    assert "could not be written" not in index
    assert [f["frame"] for f in written.frames] == list(range(1, FRAMES + 1))
    states = {f["frame"]: f["state"] for f in written.frames}
    assert states[INTERPOLATED_FRAME] == "interpolated" and states[FRAMES] == "not registered"
    for f in written.frames:
        image = cv2.imread(str(written.report / "videos" / f["image"]))
        assert image is not None and image.shape == (H, W, 3)
        assert ("depth" in f) == (f["frame"] in WITH_DEPTH)
        assert ("occlusion" in f) == (f["frame"] <= IN_MODEL)
        assert ("error" in f) == (f["frame"] in WITH_DEPTH)
    page = (written.report / PAGE).read_text()
    assert "http://" not in page and "https://" not in page and "<script src" not in page
    assert '<a href="../index.html#video-64x48_v">' in page


def test_the_layers_hold_the_frames_depth_occlusion_and_error(written: Written) -> None:
    by_frame = {f["frame"]: f for f in written.frames}
    k = 5
    f = by_frame[k]
    assert f["share"] == pytest.approx(k / H)
    assert f["depth_range"] == pytest.approx([4.0, 4.0 + 0.1 * (W - 1)])
    depth = cv2.imread(str(written.report / "videos" / f["depth"]), cv2.IMREAD_UNCHANGED)
    assert depth.shape == (H, W, 4)
    assert (depth[:k, :, 3] == 255).all() and (depth[k:, :, 3] == 0).all()
    rainbow = cv2.applyColorMap(np.array([[0, 255]], np.uint8), cv2.COLORMAP_RAINBOW)[0]
    assert (depth[0, 0, :3] == rainbow[0]).all() and (depth[0, -1, :3] == rainbow[1]).all()
    # the occlusion map shrunk as the dataset's depth: none in the left half, 3 m elsewhere
    assert f["occlusion_range"] == pytest.approx([3.0, 3.0])
    occlusion = cv2.imread(str(written.report / "videos" / f["occlusion"]), cv2.IMREAD_UNCHANGED)
    assert (occlusion[:, : W // 2, 3] == 0).all() and (occlusion[:, W // 2 :, 3] == 255).all()
    # the error: the sky row and the last column at the scale's top, the rest 0
    expected_outliers = (W + (k - 1)) / (W * k)
    assert f["outliers"] == pytest.approx(expected_outliers)
    assert f["error_median"] == pytest.approx(0.0)
    assert f["error_range"] == [0.0, viewer.ERROR_TOP]
    error = cv2.imread(str(written.report / "videos" / f["error"]), cv2.IMREAD_UNCHANGED)
    turbo = cv2.applyColorMap(np.array([[0, 255]], np.uint8), cv2.COLORMAP_TURBO)[0]
    assert (error[k:, :, 3] == 0).all() and (error[:k, :, 3] == 255).all()
    assert (error[0, :, :3] == turbo[1]).all() and (error[1:k, -1, :3] == turbo[1]).all()
    assert (error[1:k, :-1, :3] == turbo[0]).all()
    assert viewer.relative_error(np.float32([[2.0]]), np.float32([[2.5]]))[0, 0] == 0.2


def test_the_metadata_row_and_the_pose(written: Written) -> None:
    rows = {f["frame"]: dict(f["rows"]) for f in written.frames}
    assert rows[4]["time"] == str(3 * 33333)
    assert rows[4]["position (m, first localized camera's axes)"] == "1.500, 0.000, 0.000"
    assert rows[4]["rotation from that camera"] == "0.00 degrees"
    assert rows[4]["pixels with ground truth"] == f"{100 * 4 / H:.1f} %"
    assert rows[FRAMES]["pose"] == "none (not localized)"
    assert "not trusted" in rows[INTERPOLATED_FRAME]["depth"]


def _viewer_of(run: SmallRun, out: Path) -> viewer.Viewer | None:
    out.mkdir()
    ctx = ReportContext(run.layout, out)
    video = next(v for v in find_videos(ctx) if v.key == "64x48/v")
    states = frame_states(video)
    assert states is not None
    return viewer.write_viewer(ctx, video, states)


def test_the_caps_and_no_error_without_a_truth(
    written: Written, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(viewer, "MAX_FRAMES", 4)
    monkeypatch.setattr(viewer, "MAX_WIDTH_PX", W // 2)
    made = _viewer_of(written.run, tmp_path / "out")
    assert made is not None and (made.frames, made.of) == (4, FRAMES)
    assert made.layers == ("depth", "occlusion")  # no truth given, not a demo
    frames = page_frames(tmp_path / "out" / made.page)
    assert [f["frame"] for f in frames] == [1, 4, 7, 10]  # evenly spread, both ends kept
    for f in frames:
        image = cv2.imread(str(tmp_path / "out" / "videos" / f["image"]))
        assert image.shape == (H // 2, W // 2, 3)
    depth = cv2.imread(str(tmp_path / "out" / "videos" / frames[1]["depth"]), cv2.IMREAD_UNCHANGED)
    assert depth.shape == (H // 2, W // 2, 4)
    page = (tmp_path / "out" / made.page).read_text()
    assert "4 of its 10 frames" in page and 'value="error" disabled' in page


def test_a_frame_that_cannot_be_read_is_left_out(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    run = write_small_run(tmp_path / "run")
    add_dataset(run)
    (run.layout.converted.video_dataset("64x48", "v") / "v_00005.jpg").write_bytes(b"no jpeg")
    made = _viewer_of(run, tmp_path / "out")
    assert made is not None and made.frames == FRAMES - 1
    assert "v_00005.jpg left out of the viewer" in caplog.text


def test_a_demos_truth_is_found_where_the_demo_puts_it(tmp_path: Path) -> None:
    from rdc.demo import DemoFolders

    assert DemoFolders(tmp_path).truth == tmp_path / DEMO_TRUTH


PROBE = """
(async () => {
  const image = document.getElementById("frame-image");
  const overlay = document.getElementById("overlay");
  const decoded = (i) => i.decode().then(() => true, () => false);
  const shown = await Promise.all([image, overlay].map(decoded));
  return JSON.stringify({
    image: image.getAttribute("src"), overlay: overlay.getAttribute("src"), shown,
    position: document.getElementById("position").textContent,
    scale: document.getElementById("scale").hidden ? null
      : document.getElementById("scale-bar").getAttribute("src"),
    note: document.getElementById("no-layer").textContent,
  });
})()
"""


@pytest.mark.skipif(chromium_executable() is None, reason="missing chromium (apt-get install)")
def test_the_viewer_in_chromium_steps_with_the_keys(written: Written) -> None:
    check = open_page(written.report / PAGE, keys=["ArrowRight", "e", "End"], probe=PROBE)
    assert check.problems == []
    assert check.title == "rdc viewer: 64x48/v"
    first, stepped, error, last = (json.loads(p) for p in check.probes)
    assert first["image"].endswith("/00001.jpg") and first["overlay"].endswith("00001_depth.png")
    assert first["position"] == f"frame 1 (1 of {FRAMES})" and first["scale"] == "scale_depth.png"
    assert stepped["image"].endswith("/00002.jpg")
    assert stepped["overlay"].endswith("00002_depth.png")
    assert error["image"] == stepped["image"] and error["overlay"].endswith("00002_error.png")
    assert error["scale"] == "scale_error.png"
    assert last["image"].endswith(f"/{FRAMES:05d}.jpg") and last["overlay"].startswith("data:")
    assert last["scale"] is None and "no |relative error|" in last["note"]
    assert all(all(p["shown"]) for p in (first, stepped, error, last))
    # what the window shows changed with the frame
    before, after = (
        cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        for png in (check.screenshot_png, check.key_screenshots[0])
    )
    assert before.shape == after.shape and np.abs(before.astype(int) - after).sum() > 0
