"""The tiny synthetic scene agrees with its own truth (rdc.synthetic)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import av
import laspy
import numpy as np
import pandas as pd
import pyproj
import pytest
from PIL import Image
from synthetic_support import run_module

from rdc.frames import cam_from_world_from_ned_quat, camera_centre, rotation_angle_deg
from rdc.synthetic.render import RayCaster
from rdc.synthetic.truth import SceneTruth, load_truth, read_mesh_ply


@pytest.fixture(scope="module")
def truth(tiny_scene: Path) -> SceneTruth:
    return load_truth(tiny_scene / "truth")


def test_layout_of_the_generated_scene(tiny_scene: Path, truth: SceneTruth) -> None:
    inp = tiny_scene / "Input"
    assert sorted(p.name for p in (inp / "Lidar").iterdir()) == ["scan_01.las"]
    leaves = sorted({p.parent.relative_to(inp / "Pictures").as_posix()
                     for p in (inp / "Pictures").rglob("*.jpg")})  # fmt: skip
    assert leaves == ["survey/grid", "survey/orbit"] == sorted(truth.scene["pictures"])
    assert len(list((inp / "Pictures").rglob("*.jpg"))) == 25
    assert sorted(p.name for p in (inp / "Videos").iterdir()) == [
        "flight_01.mp4", "flight_01_metadata.csv", "flight_02.mp4", "flight_02_metadata.csv",
    ]  # fmt: skip
    assert truth.scene["system"] == "EPSG:2154"
    for stem in truth.video_stems:
        video = truth.video(stem)
        assert video.frames == list(range(1, 91))
        assert sorted(p.name for p in video.folder.glob("*.npy")) == [
            f"{stem}_{f:05d}.npy" for f in video.frames
        ]
        depth = video.depth(45)
        assert depth.dtype == np.float32 and depth.shape == (240, 320)
        assert np.isfinite(depth).mean() > 0.5
        assert np.all(depth[np.isfinite(depth)] > 0)


def test_rerendering_a_frame_reproduces_its_truth_depth(truth: SceneTruth) -> None:
    """Truth mesh + truth pose + truth camera (all from the files) give the truth depth."""
    caster = RayCaster(read_mesh_ply(truth.root / "mesh.ply"))
    for stem in truth.video_stems:
        video = truth.video(stem)
        rays = video.camera.pixel_rays()
        for k in (0, 44, 89):
            r, t = video.cam_from_world_r[k], video.cam_from_world_t[k]
            _, depth = caster.cast(camera_centre(r, t), rays @ r)
            depth = depth.reshape(video.camera.height, video.camera.width)
            expected = video.depth(video.frames[k])
            assert np.mean(np.isfinite(depth) == np.isfinite(expected)) > 0.999
            both = np.isfinite(depth) & np.isfinite(expected)
            rel = np.abs(depth[both] - expected[both]) / expected[both]
            assert np.mean(rel < 1e-4) > 0.999


def _depth_at(depth: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth at sub-pixel positions: bilinear in inverse depth (exact on planes).

    Also the 2 x 2 neighbourhood's minimum and its slope (tan of the incidence angle
    of the camera ray on the surface, from the depth gradient). Outside: nan.
    """
    h, w = depth.shape
    x, y = uv[:, 0] - 0.5, uv[:, 1] - 0.5  # pixel centres at (i + 0.5, j + 0.5)
    c, r = np.floor(x).astype(int), np.floor(y).astype(int)
    ok = (c >= 0) & (c < w - 1) & (r >= 0) & (r < h - 1)
    value, lowest, slope = np.full((3, len(uv)), np.nan)
    c, r, fx, fy = c[ok], r[ok], (x - np.floor(x))[ok], (y - np.floor(y))[ok]
    d = np.stack([depth[r, c], depth[r, c + 1], depth[r + 1, c], depth[r + 1, c + 1]], axis=1)
    weights = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=1)
    with np.errstate(invalid="ignore"):
        value[ok] = 1.0 / (weights / d).sum(axis=1)
        lowest[ok] = d.min(axis=1)
        slope[ok] = np.hypot(d[:, 1] - d[:, 0], d[:, 2] - d[:, 0]) / d.min(axis=1)
    return value, lowest, slope


def test_lidar_points_land_on_the_truth_depth(tiny_scene: Path, truth: SceneTruth) -> None:
    """Projected with the true pose and camera, lidar points sit on the true depth."""
    las = laspy.read(str(tiny_scene / "Input" / "Lidar" / "scan_01.las"))
    world = np.column_stack([las.x, las.y, las.z]) - truth.centroid
    outlier = np.zeros(len(world), dtype=bool)
    outlier[np.load(truth.root / truth.scene["lidar"][0]["outliers"])] = True
    residuals, counts = [], np.zeros(4, dtype=int)
    for stem in truth.video_stems:
        video = truth.video(stem)
        focal = video.camera.params[0]
        for k in (10, 60):
            r, t = video.cam_from_world_r[k], video.cam_from_world_t[k]
            pc = world @ r.T + t
            front = np.flatnonzero(pc[:, 2] > 0.5)
            depth = video.depth(video.frames[k]).astype(np.float64)
            value, lowest, slope = _depth_at(depth, video.camera.project(pc[front]))
            z, is_out, seen = pc[front, 2], outlier[front], np.isfinite(value)
            res = z - value
            facing = seen & (slope * focal < 1.0)  # incidence under 45 degrees
            residuals.append(res[facing & ~is_out & (np.abs(res) < 0.3)])
            ahead = seen & (z < lowest - 0.2)
            counts += [(ahead & ~is_out).sum(), (seen & ~is_out).sum(),
                       (ahead & is_out).sum(), (seen & is_out).sum()]  # fmt: skip
    res = np.concatenate(residuals)
    sigma = truth.scene["noise"]["lidar_range_sigma_m"]
    assert len(res) > 10_000
    assert abs(np.median(res)) < 0.2 * sigma  # no bias
    assert np.median(np.abs(res)) < sigma
    assert np.std(res) < 2 * sigma
    # Regular points are never in front of the surface the camera sees (but for thin
    # structures narrower than a pixel); simulated outliers often are.
    regular_ahead, regular, outliers_ahead, outliers = counts
    assert regular_ahead / regular < 0.003
    assert outliers > 0 and outliers_ahead / outliers > 0.05


def test_metadata_csv_gives_the_true_pose_within_the_noise(
    tiny_scene: Path, truth: SceneTruth
) -> None:
    noise = truth.scene["noise"]
    for stem in truth.video_stems:
        video = truth.video(stem)
        csv_path = tiny_scene / "Input" / str(video.info["metadata"])
        table = pd.read_csv(csv_path)
        assert len(table) == len(video.frames)
        assert list(table["frame"]) == video.frames
        assert np.allclose(table["time"], (np.array(video.frames) - 1) / 30 * 1e6, atol=1)
        assert set(table["location_valid"]) == {1}
        assert set(table["camera_model"]) == {"PINHOLE"}
        params = table["camera_params"][0].strip("()").split(",")
        assert np.allclose([float(p) for p in params], video.camera.params)
        q = table[["frame_quat_w", "frame_quat_x", "frame_quat_y", "frame_quat_z"]].to_numpy()
        rotations = cam_from_world_from_ned_quat(q)  # NED2cam @ R(q)^T @ world2NED
        centres = table[["x", "y", "z"]].to_numpy() - truth.centroid
        errors_deg = rotation_angle_deg(video.cam_from_world_r, rotations)
        assert np.median(errors_deg) < 2.0 * noise["orientation_sigma_deg"]
        assert errors_deg.max() < 5.0 * noise["orientation_sigma_deg"]
        true_centres = camera_centre(video.cam_from_world_r, video.cam_from_world_t)
        errors_m = np.linalg.norm(centres - true_centres, axis=1)
        assert np.median(errors_m) < 3.0 * noise["gps_sigma_m"]
        assert errors_m.max() < 8.0 * noise["gps_sigma_m"]
        assert errors_m.max() > 0.05  # there is noise


def test_video_decodes_to_as_many_frames_as_metadata_rows(tiny_scene: Path) -> None:
    for mp4 in sorted((tiny_scene / "Input" / "Videos").glob("*.mp4")):
        with av.open(str(mp4)) as container:
            stream = container.streams.video[0]
            assert stream.codec_context.name == "h264"
            assert stream.average_rate == 30
            assert stream.codec_context.pix_fmt == "yuv420p"
            n = sum(1 for _ in container.decode(video=0))
        rows = pd.read_csv(mp4.with_name(f"{mp4.stem}_metadata.csv"))
        assert n == len(rows) == 90


def _exif_degrees(dms: tuple[float, float, float], ref: str, negative: str) -> float:
    value = float(dms[0]) + float(dms[1]) / 60 + float(dms[2]) / 3600
    return -value if ref == negative else value


def test_exif_gps_is_the_true_centre_within_the_noise(tiny_scene: Path, truth: SceneTruth) -> None:
    names, r, t = truth.pictures()
    to_system = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:2154", always_xy=True)
    errors = []
    for name, rotation, translation in zip(names, r, t, strict=True):
        with Image.open(tiny_scene / "Input" / "Pictures" / name) as image:
            exif = image.getexif()
            gps = exif.get_ifd(0x8825)
            assert exif[0x010F] and exif[0x0110]  # make, model
            assert float(exif.get_ifd(0x8769)[0x920A]) > 0  # focal length
        lat = _exif_degrees(gps[2], gps[1], "S")
        lon = _exif_degrees(gps[4], gps[3], "W")
        x, y = to_system.transform(lon, lat)
        measured = np.array([x, y, float(gps[6])])  # EXIF altitude is the system z
        errors.append(measured - (camera_centre(rotation, translation) + truth.centroid))
    err = np.abs(np.array(errors))
    sigma = truth.scene["noise"]["gps_sigma_m"]
    assert err.max() < 5 * sigma
    assert 0.3 * sigma < np.sqrt((err**2).mean()) < 2 * sigma


def test_las_is_1_4_in_epsg_2154(tiny_scene: Path, truth: SceneTruth) -> None:
    las = laspy.read(str(tiny_scene / "Input" / "Lidar" / "scan_01.las"))
    assert str(las.header.version) == "1.4"
    assert las.header.point_format.id in (6, 7)
    crs = las.header.parse_crs()
    assert crs is not None and crs.to_epsg() == 2154
    assert np.allclose(las.header.scales, 0.001)
    x, y, z = np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)
    assert 649_000 < x.mean() < 651_000
    assert 6_859_000 < y.mean() < 6_861_000
    assert 15 < z.mean() < 60
    info = truth.scene["lidar"][0]
    assert len(las.points) == info["points"]
    assert 150_000 < info["points"] < 260_000
    assert 0.001 <= info["outlier_count"] / info["points"] <= 0.005
    centroid = np.array([x.mean(), y.mean(), z.mean()])
    assert np.allclose(centroid, truth.centroid, rtol=0, atol=1e-6)


def test_cli_leaves_an_existing_scene_alone_and_refuses_other_folders(
    tiny_scene: Path, tmp_path: Path
) -> None:
    before = (tiny_scene / "truth" / "scene.json").stat().st_mtime_ns
    status, _, stderr = run_module("rdc.cli.synthetic", "--preset", "tiny", "--out", tiny_scene)
    assert status == 0, stderr
    assert (tiny_scene / "truth" / "scene.json").stat().st_mtime_ns == before
    other = tmp_path / "not_a_scene"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    status, _, stderr = run_module("rdc.cli.synthetic", "--preset", "tiny", "--out", other)
    assert status == 2 and "error:" in stderr
    assert (other / "keep.txt").read_text() == "mine"
    status, _, stderr = run_module("rdc.cli.synthetic", "--preset", "huge", "--out", other)
    assert status == 2


def test_preview_writes_pngs(tiny_scene: Path, tmp_path: Path) -> None:
    from rdc.synthetic.preview import write_preview

    out = write_preview(tiny_scene, tmp_path / "preview")
    names = {p.name for p in out.glob("*.png")}
    assert {"lidar_top_view.png", "flight_01_00001.png", "flight_02_00090.png"} <= names


def _digests(root: Path) -> dict[str, str]:
    patterns = ("*.npy", "*.las", "*.csv", "*.txt", "*.json", "*.jpg", "*.ply", "*.mp4")
    files = sorted({p for pattern in patterns for p in root.rglob(pattern)})
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in files}  # fmt: skip


@pytest.mark.slow
def test_generation_is_deterministic(tiny_scene: Path, tmp_path: Path) -> None:
    """A second run of the same preset and seed gives the same bytes; with --preview."""
    out = tmp_path / "again"
    status, _, stderr = run_module(
        "rdc.cli.synthetic",
        "--preset",
        "tiny",
        "--seed",
        0,
        "--out",
        out,
        "--preview",
        tmp_path / "preview",
        "--workers",
        1,
    )
    assert status == 0, stderr
    assert (tmp_path / "preview" / "lidar_top_view.png").is_file()
    first, second = _digests(tiny_scene), _digests(out)
    assert first.keys() == second.keys()
    differ = [name for name in first if first[name] != second[name]]
    assert differ == []
    assert json.loads((out / "truth" / "scene.json").read_text())["seed"] == 0
