"""Generate a synthetic scene: `DIR/Input` (lidar, pictures, videos) and `DIR/truth`."""

from __future__ import annotations

import datetime
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from rdc.errors import RdcError
from rdc.frames import translation_from_centre
from rdc.fsutil import atomic_path
from rdc.synthetic import truth as truth_files
from rdc.synthetic.cameras import SyntheticCamera, picture_camera, video_camera
from rdc.synthetic.capture import Capture, FrameExposure, VideoCapture
from rdc.synthetic.lidar import LidarScan, ScanPlan, las_centroid, simulate_scan, write_las
from rdc.synthetic.pictures import exif_bytes, system_to_wgs84
from rdc.synthetic.presets import Preset, VideoSpec, get_preset
from rdc.synthetic.scene import SCENE_ORIGIN_SYSTEM, Scene, build_scene
from rdc.synthetic.seeding import rng_for
from rdc.synthetic.telemetry import (
    EXACT_SRT_FOCAL,
    MIXED_CYCLE,
    SrtFocal,
    frame_times_s,
    srt_one_hz,
    srt_per_frame,
    write_gopro_track,
    write_parrot_track,
)
from rdc.synthetic.texture import TextureBank
from rdc.synthetic.trajectories import picture_poses, video_path
from rdc.synthetic.videos import (
    SceneVideoWriter,
    count_decoded_frames,
    metadata_rows,
    write_metadata,
)
from rdc.synthetic.workers import RenderJob, WorkerPool

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]

FORMAT = "rdc-synthetic/1"
SYSTEM = "EPSG:2154"
PICTURE_TIME = datetime.datetime(2024, 5, 14, 10, 0, 0)
BATCH_FRAMES = 24
TELEMETRY = ("csv", "parrot", "gopro", "srt", "mixed")
"""The values of `--telemetry`: how the videos' telemetry is written (`rdc.synthetic.telemetry`)."""


@dataclass
class _Frames:
    """Where the world frame sits: world = scene + `world_from_scene`; system = scene + origin."""

    origin_system: F64
    centroid: F64

    @property
    def world_from_scene(self) -> F64:
        return self.origin_system - self.centroid


def generate(
    out_dir: Path | str,
    preset: Preset | str,
    seed: int = 0,
    *,
    workers: int | None = None,
    overwrite: bool = False,
    telemetry: str = "csv",
    srt_focal: SrtFocal = EXACT_SRT_FOCAL,
    capture: Capture | None = None,
) -> Path:
    """Write the scene of `preset` and `seed` into `out_dir` (`Input/` and `truth/`).

    Deterministic for a given preset and seed. When `out_dir` already holds that
    very scene it is left as it is (unless `overwrite`); a different scene or any
    other content is only replaced with `overwrite`. The folder appears complete
    or not at all. `telemetry` (`TELEMETRY`) says how the videos' noisy GPS and
    attitude are written: `csv` (`<stem>_metadata.csv`), `parrot` (a Parrot metadata
    track in each MP4), `gopro` (a GoPro GPMF track of GPS5 samples in each MP4,
    positions only), `srt` (a DJI per-frame SRT sidecar, positions only) or `mixed`
    (the videos take Parrot, DJI 1 Hz SRT with gimbal angles, DJI per-frame SRT and CSV
    in turn). `srt_focal` says how a per-frame SRT writes its `focal_len`: by which 35 mm
    convention and how far off, as real drones write it (`SrtFocal`). `capture` says how
    the videos are captured (`rdc.synthetic.capture.Capture`: rolling shutter, motion
    blur, exposure drift, telemetry clock offset, altitude bias); the ideal one by default,
    whose output is the same, bit for bit, as without one.
    """
    out = Path(out_dir)
    p = get_preset(preset) if isinstance(preset, str) else preset
    capture = capture or Capture.ideal()
    if telemetry not in TELEMETRY:
        raise RdcError(f"unknown telemetry {telemetry!r}", fix=f"use one of {', '.join(TELEMETRY)}")
    biased = _check_capture(p, capture)
    if _already_there(out, p, seed, overwrite, telemetry, srt_focal, capture):
        logger.info("%s already holds the %s scene of seed %d; nothing to do", out, p.name, seed)
        return out
    started = time.perf_counter()
    scene = build_scene(p, seed)
    textures = TextureBank(p.texture_size, p.site_m + 40.0, seed)
    logger.info("scene and textures built in %.1f s", time.perf_counter() - started)
    pool = WorkerPool(scene.mesh, textures, workers, scene.shadow_region())
    with atomic_path(out) as tmp, pool:
        (tmp / "Input").mkdir(parents=True)
        (tmp / "truth").mkdir()
        lidar_info, frames = _write_lidar(tmp, p, seed, scene, pool)
        pictures_info = _write_pictures(tmp, p, seed, scene, pool, frames)
        videos_info = {}
        kinds = _telemetry_kinds(p, telemetry)
        for spec in p.videos:
            videos_info[spec.stem] = _write_video(
                tmp,
                p,
                seed,
                spec,
                scene,
                pool,
                frames,
                kinds.get(spec.stem, "csv"),
                srt_focal,
                capture,
                capture.altitude_bias_m if spec.stem == biased else 0.0,
            )
        truth_files.write_mesh_ply(
            tmp / "truth" / truth_files.MESH_PLY,
            scene.mesh.triangles + frames.world_from_scene,
            scene.mesh.material,
        )
        summary: dict[str, Any] = {
            "format": FORMAT,
            "preset": p.name,
            "seed": seed,
            "telemetry": telemetry,
            "srt_focal": srt_focal.to_json(),
            "system": SYSTEM,
            "site_m": p.site_m,
            "centroid": [float(v) for v in frames.centroid],
            "world_from_scene_translation": [float(v) for v in frames.world_from_scene],
            "videos": videos_info,
            "pictures": pictures_info,
            "pictures_poses": truth_files.PICTURES_TXT,
            "lidar": lidar_info,
            "mesh": truth_files.MESH_PLY,
            "noise": {
                "gps_sigma_m": p.gps_noise_m,
                "orientation_sigma_deg": p.orientation_noise_deg,
                "lidar_range_sigma_m": p.range_noise_m,
                "lidar_outlier_rate": p.outlier_rate,
            },
        }
        if not capture.is_ideal:  # the ideal capture's scene.json is as without one
            summary["capture"] = capture.to_json()
        (tmp / "truth" / truth_files.SCENE_JSON).write_text(json.dumps(summary, indent=2) + "\n")
    logger.info(
        "%s scene (seed %d) written to %s in %.1f s",
        p.name,
        seed,
        out,
        time.perf_counter() - started,
    )
    return out


def _check_capture(preset: Preset, capture: Capture) -> str | None:
    """The stem of the video whose altitude `capture` biases (None without telemetry);
    `RdcError` when the capture does not fit the preset."""
    step = 1.0 / preset.fps
    for name in ("readout_s", "exposure_s"):
        if getattr(capture, name) > step:
            raise RdcError(
                f"a {name.removesuffix('_s')} of {getattr(capture, name)} s is longer than "
                f"a frame at {preset.fps} fps",
                fix=f"give at most {step:.4f} s",
            )
    with_metadata = [spec.stem for spec in preset.videos if spec.metadata]
    if capture.altitude_bias_video is None:
        return with_metadata[0] if with_metadata else None
    if capture.altitude_bias_video not in with_metadata:
        raise RdcError(
            f"no video {capture.altitude_bias_video!r} with telemetry in the {preset.name} preset",
            fix=f"choose one of {', '.join(with_metadata) or '(none)'}",
        )
    return capture.altitude_bias_video


def _telemetry_kinds(preset: Preset, telemetry: str) -> dict[str, str]:
    """Each video's telemetry kind (`rdc.synthetic.telemetry.KINDS`), by stem."""
    with_metadata = [spec.stem for spec in preset.videos if spec.metadata]
    if telemetry == "mixed":
        return {stem: MIXED_CYCLE[k % len(MIXED_CYCLE)] for k, stem in enumerate(with_metadata)}
    return dict.fromkeys(with_metadata, telemetry)


def _already_there(
    out: Path,
    preset: Preset,
    seed: int,
    overwrite: bool,
    telemetry: str = "csv",
    srt_focal: SrtFocal = EXACT_SRT_FOCAL,
    capture: Capture | None = None,
) -> bool:
    capture = capture or Capture.ideal()
    scene_json = out / "truth" / truth_files.SCENE_JSON
    if scene_json.is_file():
        try:
            info = json.loads(scene_json.read_text())
        except json.JSONDecodeError:
            info = {}
        there = info.get("capture")
        there_capture = _capture_of(there) if isinstance(there, dict) else Capture.ideal()
        same = (
            info.get("format"),
            info.get("preset"),
            info.get("seed"),
            info.get("telemetry", "csv"),
            info.get("srt_focal", EXACT_SRT_FOCAL.to_json()),
            there_capture,
        ) == (FORMAT, preset.name, seed, telemetry, srt_focal.to_json(), capture)
        if same and not overwrite:
            return True
        if not overwrite:
            raise RdcError(
                f"holds another synthetic scene ({info.get('preset')}, seed {info.get('seed')}, "
                f"telemetry {info.get('telemetry', 'csv')}, "
                f"SRT focal length {info.get('srt_focal', EXACT_SRT_FOCAL.to_json())}, "
                f"{'capture ' + str(there) if there else 'ideal capture'})",
                path=out,
                fix="pass --overwrite to replace it, or choose another --out",
            )
        return False
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise RdcError(
            "the output folder exists and is not a synthetic scene",
            path=out,
            fix="choose an empty or new --out folder (or --overwrite to replace it)",
        )
    return False


def _capture_of(data: dict[str, Any]) -> Capture | None:
    """The `Capture` of scene.json's `capture` (None: unreadable)."""
    try:
        return Capture.from_json(data)
    except (TypeError, ValueError):
        return None


def _scan_plans(preset: Preset) -> list[ScanPlan]:
    h = preset.site_m / 2
    plans = [
        ScanPlan(
            "scan_01",
            "x",
            (-h, h, -h, h),
            preset.lidar_altitude_m,
            preset.lidar_points,
            preset.range_noise_m,
            preset.outlier_rate,
        ),
    ]
    if preset.second_scan_points > 0:
        tile = (-0.4 * h, h, -h, 0.6 * h)
        plans.append(
            ScanPlan(
                "scan_02",
                "y",
                tile,
                preset.lidar_altitude_m + 10.0,
                preset.second_scan_points,
                preset.range_noise_m,
                preset.outlier_rate,
            )
        )
    return plans


def _rigid(rotation: F64, translation: F64) -> F64:
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = translation
    return m


def _write_lidar(
    root: Path, preset: Preset, seed: int, scene: Scene, pool: WorkerPool
) -> tuple[list[dict[str, Any]], _Frames]:
    """Write every scan; the first one's centroid defines the world frame."""
    started = time.perf_counter()
    lidar_dir = root / "Input" / "Lidar"
    lidar_dir.mkdir(parents=True)
    (root / "truth" / "lidar").mkdir()
    origin = np.array(SCENE_ORIGIN_SYSTEM, dtype=np.float64)
    frames: _Frames | None = None
    info = []
    for k, plan in enumerate(_scan_plans(preset)):
        rng = rng_for(seed, "lidar", k)
        scan = simulate_scan(plan, scene.mesh, pool, rng)
        written_from_true = np.eye(4)
        if frames is None:
            xyz_system = scan.xyz + origin
        else:
            world = scan.xyz + frames.world_from_scene
            written_from_true = _scan_offset(rng, world.mean(axis=0))
            world = world @ written_from_true[:3, :3].T + written_from_true[:3, 3]
            xyz_system = world + frames.centroid
        path = lidar_dir / f"{plan.name}.las"
        write_las(path, scan, xyz_system)
        if frames is None:
            frames = _Frames(origin_system=origin, centroid=las_centroid(path))
        outliers_rel = f"lidar/{plan.name}_outliers.npy"
        np.save(root / "truth" / outliers_rel, scan.outliers)
        info.append(_scan_info(plan, scan, written_from_true, outliers_rel))
    assert frames is not None
    logger.info("lidar written in %.1f s", time.perf_counter() - started)
    return info, frames


def _scan_offset(rng: np.random.Generator, pivot_world: F64) -> F64:
    """A small rigid error (world frame): a few cm and a fraction of a degree about `pivot`."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    rotation = Rotation.from_rotvec(axis * np.radians(rng.uniform(0.1, 0.3))).as_matrix()
    shift = rng.normal(size=3)
    shift *= rng.uniform(0.03, 0.08) / np.linalg.norm(shift)
    return _rigid(rotation, pivot_world - rotation @ pivot_world + shift)


def _scan_info(
    plan: ScanPlan, scan: LidarScan, written_from_true: F64, outliers_rel: str
) -> dict[str, Any]:
    return {
        "path": f"Lidar/{plan.name}.las",
        "points": len(scan.xyz),
        "outliers": outliers_rel,
        "outlier_count": len(scan.outliers),
        "range_noise_m": plan.range_noise_m,
        "altitude_m": plan.altitude_m,
        "written_from_true_world": written_from_true.tolist(),
        "true_from_written_world": np.linalg.inv(written_from_true).tolist(),
    }


def _write_pictures(
    root: Path, preset: Preset, seed: int, scene: Scene, pool: WorkerPool, frames: _Frames
) -> dict[str, Any]:
    started = time.perf_counter()
    rng = rng_for(seed, "pictures")
    poses = picture_poses(preset, scene, rng)
    cameras = [picture_camera(preset.picture_size, preset.picture_hfov_deg, v) for v in (0, 1)]
    centres_system = np.array([pose.centre for pose in poses]) + frames.origin_system
    noisy = centres_system + rng.normal(0.0, preset.gps_noise_m, size=centres_system.shape)
    lon_lat_alt = system_to_wgs84(noisy)
    pictures_dir = root / "Input" / "Pictures"
    jobs = []
    info: dict[str, Any] = {}
    for k, pose in enumerate(poses):
        camera = cameras[pose.camera_variant]
        path = pictures_dir / pose.relative_path
        folder = str(Path(pose.relative_path).parent)
        if folder not in info:
            path.parent.mkdir(parents=True, exist_ok=True)
            info[folder] = {**camera.to_json(), "images": 0}
        info[folder]["images"] += 1
        lon, lat, alt = lon_lat_alt[k]
        exif = exif_bytes(camera, lon, lat, alt, PICTURE_TIME + datetime.timedelta(seconds=3 * k))
        jobs.append(
            RenderJob(
                camera,
                pose.cam_from_world,
                pose.centre,
                jpeg_path=str(path),
                jpeg_quality=preset.jpeg_quality,
                exif=exif,
                return_rgb=False,
            )
        )
    for _ in tqdm(pool.frames(jobs), total=len(jobs), desc="pictures", unit="img", disable=None):
        pass
    rotations = np.array([pose.cam_from_world for pose in poses])
    centres_world = np.array([pose.centre for pose in poses]) + frames.world_from_scene
    truth_files.write_poses(
        root / "truth" / truth_files.PICTURES_TXT,
        [pose.relative_path for pose in poses],
        rotations,
        translation_from_centre(rotations, centres_world),
    )
    logger.info("%d pictures written in %.1f s", len(poses), time.perf_counter() - started)
    return info


def _write_video(
    root: Path,
    preset: Preset,
    seed: int,
    spec: VideoSpec,
    scene: Scene,
    pool: WorkerPool,
    frames: _Frames,
    telemetry: str = "csv",
    srt_focal: SrtFocal = EXACT_SRT_FOCAL,
    capture: Capture | None = None,
    altitude_bias_m: float = 0.0,
) -> dict[str, Any]:
    started = time.perf_counter()
    capture = capture or Capture.ideal()
    rng = rng_for(seed, "video", spec.stem)
    camera: SyntheticCamera = video_camera(
        preset.video_size, preset.video_hfov_deg, spec.focal_scale
    )

    def cast(origins: F64, directions: F64) -> NDArray[np.float32]:
        return pool.cast(origins, directions)

    flight = video_path(spec, preset, scene, rng, cast)
    assert flight.path is not None
    n = len(flight.centres)
    times_s = flight.path.frame_times()
    drawn = (
        None
        if capture.is_ideal
        else VideoCapture.draw(capture, rng_for(seed, "capture", spec.stem))
    )
    relative = (
        f"Videos/no_groundtruth/{spec.stem}.mp4"
        if spec.no_groundtruth
        else (f"Videos/{spec.stem}.mp4")
    )
    video_file = root / "Input" / relative
    video_file.parent.mkdir(parents=True, exist_ok=True)
    truth_dir = root / "truth" / spec.stem
    truth_dir.mkdir()
    with_depth = not spec.no_groundtruth
    gains = np.ones((n, 3)) if drawn is None else drawn.gains(capture, times_s)
    jobs = [
        RenderJob(
            camera,
            flight.cam_from_world[i],
            flight.centres[i],
            depth_path=str(truth_dir / f"{truth_files.frame_stem(spec.stem, i + 1)}.npy")
            if with_depth
            else None,
            exposure=None
            if capture.renders_ideal
            else FrameExposure(
                flight.path,
                float(times_s[i]),
                capture.readout_s,
                capture.exposure_s,
                (float(gains[i, 0]), float(gains[i, 1]), float(gains[i, 2])),
            ),
        )
        for i in range(n)
    ]
    samples: list[int] = []
    writer = SceneVideoWriter(video_file, camera.width, camera.height, preset.fps, preset.crf)
    try:
        with tqdm(total=n, desc=spec.stem, unit="frame", disable=None) as progress:
            for start in range(0, n, BATCH_FRAMES):
                batch = jobs[start : start + BATCH_FRAMES]
                if capture.renders_ideal:
                    for rgb in pool.frames(batch):
                        assert rgb is not None
                        writer.write(rgb)
                        samples.append(1)
                        progress.update()
                else:
                    for rgb, k in pool.exposed(batch):
                        writer.write(rgb)
                        samples.append(k)
                        progress.update()
    finally:
        writer.close()
    decoded = count_decoded_frames(video_file)
    if decoded != n:
        raise RuntimeError(f"{video_file}: {n} frames encoded but {decoded} decoded")
    centres_world = flight.centres + frames.world_from_scene
    truth_files.write_poses(
        truth_dir / truth_files.POSES_TXT,
        [str(i + 1) for i in range(n)],
        flight.cam_from_world,
        translation_from_centre(flight.cam_from_world, centres_world),
    )
    offset_s = 0.0 if drawn is None else drawn.telemetry_offset_s
    metadata = None
    if spec.metadata:
        # The telemetry of frame i, stamped t_i, holds the drone's state at t_i + offset.
        seen_r, seen_centres = flight.cam_from_world, flight.centres
        if offset_s != 0.0:
            seen_r, seen_centres = flight.path.at(times_s + offset_s)
        true_system = seen_centres + frames.world_from_scene + frames.centroid
        measured = true_system
        if altitude_bias_m != 0.0:
            measured = true_system + np.array([0.0, 0.0, altitude_bias_m])
        rows = metadata_rows(
            camera,
            seen_r,
            measured,
            preset.fps,
            preset.gps_noise_m,
            preset.orientation_noise_deg,
            rng_for(seed, "metadata", spec.stem),
        )
        metadata = _write_telemetry(
            root / "Input",
            relative,
            telemetry,
            rows,
            camera,
            true_system,
            srt_focal,
        )
    info: dict[str, Any] = {
        "path": relative,
        "metadata": metadata,
        "telemetry": telemetry if spec.metadata else None,
        "no_groundtruth": spec.no_groundtruth,
        "depth": with_depth,
        "style": str(spec.style),
        "fps": preset.fps,
        "frames": n,
        **camera.to_json(),
    }
    if drawn is not None:
        truth_files.write_capture_frames(
            truth_dir / truth_files.CAPTURE_TXT, times_s, gains, samples
        )
        info["capture"] = {
            "readout_s": capture.readout_s,
            "exposure_s": capture.exposure_s,
            "telemetry_offset_s": offset_s if spec.metadata else None,
            "altitude_bias_m": altitude_bias_m,
            "frames": truth_files.CAPTURE_TXT,
        }
    logger.info(
        "video %s: %d frames in %.1f s%s",
        spec.stem,
        n,
        time.perf_counter() - started,
        "" if capture.renders_ideal else f" (motion blur: {np.mean(samples):.1f} samples a frame)",
    )
    return info


def _write_telemetry(
    input_dir: Path,
    relative: str,
    kind: str,
    rows: list[dict[str, Any]],
    camera: SyntheticCamera,
    true_centres_system: F64,
    srt_focal: SrtFocal = EXACT_SRT_FOCAL,
) -> str | None:
    """Write a video's telemetry of `kind` (`rdc.synthetic.telemetry`); the file beside the
    video, relative to `input_dir` (None for a Parrot or GoPro track, inside the video)."""
    stem = relative.removesuffix(".mp4")
    if kind == "csv":
        write_metadata(input_dir / f"{stem}_metadata.csv", rows)
        return f"{stem}_metadata.csv"
    xyz = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows])
    quats = np.array([[float(r[f"frame_quat_{c}"]) for c in "wxyz"] for r in rows])
    video = input_dir / relative
    if kind == "parrot":
        write_parrot_track(video, camera, xyz, quats, true_centres_system)
        return None
    if kind == "gopro":
        write_gopro_track(video, xyz)
        return None
    times = frame_times_s(video)
    times = times - times[0]
    if kind == "srt":
        text = srt_per_frame(camera, xyz, times, float(true_centres_system[0, 2]), srt_focal)
    else:
        fps = 1.0 / float(np.median(np.diff(times))) if len(times) > 1 else 30.0
        text = srt_one_hz(xyz, quats, times, xyz[0], fps)
    (input_dir / f"{stem}.SRT").write_text(text, encoding="utf-8")
    return f"{stem}.SRT"
