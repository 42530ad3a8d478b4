from __future__ import annotations

import json
import logging
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
import pycolmap
import pytest

from rdc.errors import RdcError
from rdc.formats.cloud import PointCloud
from rdc.formats.cloud_io import read_ply
from rdc.formats.colmap_model import write_model
from rdc.formats.vis import Visibility, read_vis
from rdc.layout import Layout
from rdc.options import DenseMethod, PipelineOptions, default_of
from rdc.sfm import densify
from rdc.sfm.colmap_backend import supports_patch_match
from rdc.sfm.densify import (
    MAX_IMAGE_SIZE,
    patch_match_options,
    sparse_cloud,
)
from rdc.sfm.step import run_densification
from rdc.steps import Context


def test_sparse_cloud_with_visibility_and_normals_towards_the_cameras(tmp_path: Path) -> None:
    rec = pycolmap.synthesize_dataset(
        pycolmap.SyntheticDatasetOptions(num_frames_per_rig=8, num_points3D=200)
    )
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    write_model(rec, layout.workspace.georef_full)
    options = PipelineOptions(dense_method=DenseMethod.SPARSE)
    outputs = run_densification(Context(options, layout))
    cloud = read_ply(outputs[0])
    visibility = read_vis(outputs[1], expected_points=len(cloud.xyz))
    assert len(cloud.xyz) == rec.num_points3D()
    registered = sorted(rec.reg_image_ids())
    expected, _ = sparse_cloud(rec)
    np.testing.assert_allclose(cloud.xyz, expected.xyz, atol=1e-5)
    for n, point in enumerate(rec.points3D.values()):
        seen = visibility.image_indices[visibility.offsets[n] : visibility.offsets[n + 1]]
        assert sorted(registered[i] for i in seen) == sorted(
            {e.image_id for e in point.track.elements}
        )
        centre = np.mean([rec.images[registered[i]].projection_center() for i in seen], axis=0)
        assert np.dot(cloud.normals[n], centre - point.xyz) > 0


COLMAP = shutil.which("colmap")

# A stand-in for a COLMAP 3.8 built with CUDA (none is installable here): it answers the
# probes, records every command line, and writes what each dense command would (the fused
# cloud: 3 points).
STAND_IN = """#!{python}
import json, sys
from pathlib import Path
args = sys.argv[1:]
with open({calls!r}, "a") as log:
    log.write(json.dumps(args) + "\\n")
if args[:1] == ["database_creator"]:
    print("COLMAP 3.8 -- Structure-from-Motion and Multi-View Stereo")
    sys.exit(0)
if args[:1] == ["help"] or args[1:] == ["-h"]:
    sys.exit(0)
options = dict(zip(args[1::2], args[2::2]))
if args[0] == "image_undistorter":
    model = Path(options["--input_path"])
    assert all((model / f).is_file() for f in ("cameras.bin", "images.bin", "points3D.bin"))
    for sub in ("images", "sparse", "stereo"):
        (Path(options["--output_path"]) / sub).mkdir(parents=True)
elif args[0] == "patch_match_stereo":
    (Path(options["--workspace_path"]) / "stereo" / "depth_maps").mkdir()
elif args[0] == "stereo_fusion":
    out = Path(options["--output_path"])
    out.write_text("ply\\nformat ascii 1.0\\nelement vertex 3\\nproperty float x\\n"
                   "property float y\\nproperty float z\\nend_header\\n0 0 0\\n1 0 0\\n0 1 0\\n")
    Path(str(out) + ".vis").write_bytes(bytes(8))
else:
    sys.exit(f"unexpected command {{args}}")
"""


def _layout_with_model(tmp_path: Path) -> Layout:
    rec = pycolmap.synthesize_dataset(
        pycolmap.SyntheticDatasetOptions(num_frames_per_rig=4, num_points3D=50)
    )
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    write_model(rec, layout.workspace.georef_full)
    return layout


def test_a_colmap_with_cuda_densifies_as_the_original(tmp_path: Path) -> None:
    calls = tmp_path / "calls.jsonl"
    colmap = tmp_path / "bin" / "colmap"
    colmap.parent.mkdir()
    colmap.write_text(STAND_IN.format(python=sys.executable, calls=str(calls)))
    colmap.chmod(0o755)
    assert supports_patch_match(colmap)
    layout = _layout_with_model(tmp_path)
    options = PipelineOptions(colmap=colmap, stereo_min_depth=2.0, stereo_max_depth=150.0)
    ply, vis = run_densification(Context(options, layout))
    assert ply == layout.workspace.georef_dense_ply and ply.is_file() and vis.is_file()
    assert len(read_ply(ply).xyz) == 3
    commands = [json.loads(line) for line in calls.read_text().splitlines()]
    dense = [c for c in commands if c[0] in ("image_undistorter", "patch_match_stereo",
                                              "stereo_fusion") and c[1:] != ["-h"]]  # fmt: skip
    assert [c[0] for c in dense] == ["image_undistorter", "patch_match_stereo", "stereo_fusion"]
    undistort, stereo, fusion = (dict(zip(c[1::2], c[2::2], strict=True)) for c in dense)
    assert undistort["--image_path"] == str(layout.workspace.colmap_img_root)
    assert undistort["--output_path"] == str(layout.workspace.dense)
    assert undistort["--max_image_size"] == "1000"
    assert stereo["--PatchMatchStereo.geom_consistency"] == "true"
    assert float(stereo["--PatchMatchStereo.depth_min"]) == 2.0
    assert float(stereo["--PatchMatchStereo.depth_max"]) == 150.0
    assert fusion["--input_type"] == "geometric"
    assert not list(ply.parent.glob(".*tmp*"))  # nothing half-written left


@pytest.mark.skipif(
    COLMAP is None, reason="missing colmap: no colmap on the PATH (apt-get install colmap)"
)
def test_a_colmap_without_cuda_leaves_the_cpu_stereo_then_the_sparse_cloud(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The CPU multi-view stereo runs in its place; where it fuses no point (here made to),
    the sparse cloud is written."""
    assert COLMAP is not None
    if supports_patch_match(COLMAP):
        pytest.skip("this colmap has CUDA")
    layout = _layout_with_model(tmp_path)
    ran = []

    def no_point(*args: object) -> tuple[PointCloud, Visibility]:
        ran.append(args)
        return PointCloud(np.zeros((0, 3), np.float32)), Visibility(np.zeros(1), np.zeros(0))

    monkeypatch.setattr(densify, "dense_cloud", no_point)
    with caplog.at_level(logging.WARNING):
        ply, _ = run_densification(Context(PipelineOptions(colmap=Path(COLMAP)), layout))
    assert len(ran) == 1
    assert "cannot run patch_match_stereo" in caplog.text
    assert "CPU multi-view stereo fused no point" in caplog.text
    assert "no CUDA, so no patch-match stereo" in caplog.text
    assert len(read_ply(ply).xyz) == 50


def test_patch_match_options_are_the_originals() -> None:
    stereo = patch_match_options(2.0, 150.0)
    assert stereo.geom_consistency is True
    assert (stereo.depth_min, stereo.depth_max) == (2.0, 150.0)
    assert stereo.max_image_size == MAX_IMAGE_SIZE == 1000
    defaults = patch_match_options(default_of("stereo_min_depth"), default_of("stereo_max_depth"))
    assert (defaults.depth_min, defaults.depth_max) == pytest.approx((0.1, 100.0))


def _layout_with_images(tmp_path: Path) -> tuple[Layout, pycolmap.Reconstruction]:
    """A model whose images exist (textured noise, 1200x900: more than `MAX_IMAGE_SIZE`)."""
    options = pycolmap.SyntheticDatasetOptions(
        num_frames_per_rig=3, num_points3D=50, camera_width=1200, camera_height=900
    )
    rec = pycolmap.synthesize_dataset(options)
    layout = Layout.from_folders(tmp_path / "in", tmp_path / "ws", tmp_path / "r", tmp_path / "c")
    write_model(rec, layout.workspace.georef_full)
    rng = np.random.default_rng(0)
    for image in rec.images.values():
        path = layout.workspace.colmap_img_root / image.name
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), rng.integers(0, 255, (900, 1200, 3), dtype=np.uint8))
    return layout, rec


def test_a_cuda_pycolmap_undistorts_then_a_failing_patch_match_stops_step_7(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The branch of a CUDA build of pycolmap (`has_cuda` is what chooses it), run on this
    CPU build: the real undistortion, then the real patch-match stereo, which needs CUDA."""
    layout, rec = _layout_with_images(tmp_path)
    monkeypatch.setattr(pycolmap, "has_cuda", True)
    with pytest.raises(RdcError, match=r"step 7 \(densification\): patch-match stereo") as caught:
        run_densification(Context(PipelineOptions(), layout))
    assert "requires CUDA" in str(caught.value)
    assert caught.value.fix is not None and "CPU build of pycolmap" in caught.value.fix
    dense = layout.workspace.dense
    undistorted = sorted((dense / "images").rglob("*.*"))
    assert len(undistorted) == rec.num_reg_images()
    for path in undistorted:
        height, width = cv2.imread(str(path)).shape[:2]
        assert max(width, height) == MAX_IMAGE_SIZE
    model = pycolmap.Reconstruction(dense / "sparse")
    assert {camera.model_name for camera in model.cameras.values()} == {"PINHOLE"}
    ply = layout.workspace.georef_dense_ply
    assert not ply.exists() and not Path(f"{ply}.vis").exists()
    assert not list(ply.parent.glob(f".{ply.name}*"))  # no temporary left
