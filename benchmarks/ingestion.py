#!/usr/bin/env python3
"""Ingestion benchmark: frame extraction (rdc's PyAV path next to the ffmpeg executable on
the same video, in one run), optimal sampling of 65k frames into 1000 clusters, and the
telemetry of a 30-minute 30 fps flight (54k Parrot records, 54k DJI SRT cues).

    python benchmarks/ingestion.py [--video FILE] [--width 1280 --height 720 --frames 300]
                                   [--repeats 3] [--no-install]
                                   [--parts extraction sampling telemetry]
                                   [--telemetry_records 54000]

Prints one JSON object. Without `--video`, an H.264 test video (textured, moving)
is encoded first. When `ffmpeg` is not on the PATH, `apt-get install -y ffmpeg`
is tried (Debian's package) unless `--no-install`. Extraction runs alternate
between the two tools and the medians are compared, since the machines are noisy.

Telemetry: an MP4 holding a Parrot metadata track of `--telemetry_records` v3 records
(one per frame of a 30 fps flight, written by `rdc.synthetic.telemetry`; the video track
itself is short, the frames' times are those of the whole flight), and the DJI per-frame
SRT of the same flight; each is read (`rdc.media.telemetry.sources`: the MP4's boxes and records,
or the SRT's cues) and placed on the flight's frames as step 3 does (positions in
EPSG:2154, orientations, intrinsics). Target: under 2 s each.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
from _common import median

from rdc.media.extraction import extract_frames
from rdc.media.probe import VideoInfo, probe_video
from rdc.media.sampling import optimal_sample, sampling_features
from rdc.media.telemetry.sources import read_parrot_track, read_srt_telemetry, telemetry_metadata


def make_video(path: Path, width: int, height: int, frames: int, fps: int = 30) -> Path:
    """A textured, moving H.264 test video (yuv420p, CRF 18)."""
    rng = np.random.default_rng(0)
    tile = (rng.random((height // 8 + 2, width // 8 + 2)) * 255).astype(np.uint8)
    texture = np.kron(tile, np.ones((8, 8), np.uint8))
    yy, xx = np.mgrid[0:height, 0:width]
    with av.open(str(path), mode="w", format="mp4") as container:
        stream = container.add_stream("libx264", rate=Fraction(fps, 1))
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        stream.options = {"crf": "18", "preset": "veryfast"}
        for i in range(frames):
            image = np.empty((height, width, 3), np.uint8)
            image[..., 0] = np.roll(texture, 3 * i, axis=1)[:height, :width]
            image[..., 1] = (xx + 5 * i) % 256
            image[..., 2] = (yy + 2 * i) % 256
            frame = av.VideoFrame.from_ndarray(image, format="rgb24")
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode(None):
            container.mux(packet)
    return path


def find_ffmpeg(install: bool) -> tuple[str | None, str]:
    """The ffmpeg executable and its version line; installs Debian's package if asked."""
    exe = shutil.which("ffmpeg")
    if exe is None and install:
        subprocess.run(
            ["apt-get", "install", "-y", "ffmpeg"],
            check=False,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        exe = shutil.which("ffmpeg")
    if exe is None:
        return None, ""
    version = subprocess.run([exe, "-version"], capture_output=True, text=True).stdout
    return exe, version.splitlines()[0] if version else ""


def ffmpeg_extract(exe: str, video: Path, folder: Path) -> None:
    """The original's command: every frame, `-qscale:v 2`."""
    subprocess.run(
        [exe, "-nostdin", "-loglevel", "error", "-i", str(video), "-fps_mode", "passthrough",
         "-qscale:v", "2", str(folder / f"{video.stem}_%05d.jpg")],
        check=True,
    )  # fmt: skip


def timed(function, folder: Path) -> float:  # type: ignore[no-untyped-def]
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    started = time.perf_counter()
    function(folder)
    return time.perf_counter() - started


def sampling_benchmark(n_frames: int, n_clusters: int, repeats: int) -> dict[str, object]:
    """Weighted K-means of `n_frames` 6-D frame points (a long looping flight) into clusters."""
    rng = np.random.default_rng(0)
    t = np.linspace(0, 60, n_frames)
    xyz = np.stack([100 * np.cos(t / 5), 80 * np.sin(t / 7), 20 + 5 * np.sin(t)], axis=1)
    xyz += rng.normal(0, 0.5, xyz.shape)
    q = rng.normal(size=(n_frames, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    weights = rng.choice([3840 * 2160 / 30, 1280 * 720 / 120], n_frames)
    features = sampling_features(xyz, q, 1.0)
    times, kept = [], 0
    for _ in range(repeats):
        started = time.perf_counter()
        kept = len(optimal_sample(features, n_clusters, weights))
        times.append(time.perf_counter() - started)
    return {
        "frames": n_frames,
        "clusters": n_clusters,
        "kept_frames": kept,
        "seconds_median": median(times, 3),
        "seconds_all": [round(s, 3) for s in times],
        "target_seconds": 10.0,
    }


def _flight(n: int, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """A looping flight over the synthetic site: system positions, body -> NED quaternions."""
    from scipy.spatial.transform import Rotation

    t = np.arange(n) / fps
    xyz = np.stack(
        [650_120 + 100 * np.cos(t / 50), 6_860_340 + 80 * np.sin(t / 70), 60 + 5 * np.sin(t)],
        axis=1,
    )
    angles = np.stack([np.degrees(t / 50) % 360, -30 + 10 * np.sin(t / 9), 2 * np.sin(t)], 1)
    q = Rotation.from_euler("ZYX", angles, degrees=True).as_quat(canonical=True, scalar_first=True)
    return xyz, q


def telemetry_benchmark(work: Path, records: int, repeats: int) -> dict[str, object]:
    """Read a Parrot track of `records` v3 records and the DJI per-frame SRT of the same
    flight, each placed on the flight's frames (module docstring)."""
    from rdc.synthetic.cameras import SyntheticCamera
    from rdc.synthetic.telemetry import srt_per_frame, write_parrot_track

    fps = 30.0
    xyz, q = _flight(records, fps)
    camera = SyntheticCamera("PINHOLE", 1920, 1080, (1400.0, 1400.0, 960.0, 540.0))
    video = make_video(work / "parrot.mp4", 64, 48, 2)
    times = np.arange(records) / fps
    started = time.perf_counter()
    write_parrot_track(video, camera, xyz, q, xyz, times)
    written_parrot = time.perf_counter() - started
    srt = work / "flight.SRT"
    srt.write_text(srt_per_frame(camera, xyz, times, 60.0))
    info = VideoInfo(
        video, camera.width, camera.height, fps, np.round(times * 1e6).astype(np.int64), "h264"
    )
    out: dict[str, object] = {"records": records, "frames": records, "fps": fps}
    for name, read in (
        ("parrot", lambda: read_parrot_track(video)),
        ("srt", lambda: read_srt_telemetry(srt)),
    ):
        reads, places, cpus = [], [], []
        positions = 0
        for _ in range(repeats):
            started, cpu = time.perf_counter(), time.process_time()
            telemetry = read()
            middle = time.perf_counter()
            assert telemetry is not None
            table, _ = telemetry_metadata(telemetry, info, "epsg:2154", "OPENCV")
            reads.append(middle - started)
            places.append(time.perf_counter() - middle)
            cpus.append(time.process_time() - cpu)
            positions = int(table["location_valid"].sum())
        total = [a + b for a, b in zip(reads, places, strict=True)]
        size = video.stat().st_size if name == "parrot" else srt.stat().st_size
        out[name] = {
            "file_mb": round(size / 1e6, 1),
            "frames_with_position": positions,
            "read_seconds_median": median(reads, 3),
            "place_seconds_median": median(places, 3),
            "seconds_median": median(total, 3),
            "seconds_all": [round(s, 3) for s in total],
            "cpu_seconds_median": median(cpus, 3),
        }
    out["writing_the_parrot_track_seconds"] = round(written_parrot, 2)
    out["target_seconds"] = 2.0
    return out


def extraction_benchmark(work: Path, args: argparse.Namespace) -> tuple[str, dict[str, object]]:
    """rdc's extraction and ffmpeg's on the same video, alternately; ffmpeg's version."""
    video = args.video or make_video(work / "bench.mp4", args.width, args.height, args.frames)
    info = probe_video(video)
    exe, version = find_ffmpeg(not args.no_install)
    ours, theirs = [], []
    for _ in range(args.repeats):
        ours.append(timed(lambda f: extract_frames(video, f), work / "pyav"))
        if exe is not None:
            theirs.append(timed(lambda f: ffmpeg_extract(exe, video, f), work / "ffmpeg"))
    written = len(list((work / "pyav").glob("*.jpg")))
    ours_fps = info.n_frames / statistics.median(ours)
    theirs_fps = info.n_frames / statistics.median(theirs) if theirs else None
    return version, {
        "video": {"width": info.width, "height": info.height, "frames": info.n_frames},
        "frames_written": written,
        "rdc_pyav_fps": round(ours_fps, 1),
        "ffmpeg_fps": round(theirs_fps, 1) if theirs_fps else None,
        "ratio_rdc_over_ffmpeg": round(ours_fps / theirs_fps, 3) if theirs_fps else None,
        "target_ratio": 0.9,
        "rdc_seconds_all": [round(s, 3) for s in ours],
        "ffmpeg_seconds_all": [round(s, 3) for s in theirs],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--video", type=Path, default=None, help="video to extract (default: encode one)"
    )
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3, help="runs of each tool (alternating)")
    parser.add_argument("--no-install", action="store_true", help="never apt-get install ffmpeg")
    parser.add_argument("--sampling_frames", type=int, default=65_000)
    parser.add_argument("--sampling_clusters", type=int, default=1000)
    parser.add_argument(
        "--parts",
        nargs="+",
        choices=("extraction", "sampling", "telemetry"),
        default=["extraction", "sampling", "telemetry"],
        help="what to measure",
    )
    parser.add_argument(
        "--telemetry_records", type=int, default=54_000, help="30 fps frames of the flight"
    )
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="rdc_bench_") as scratch:
        work = Path(scratch)
        result: dict[str, object] = {}
        version = ""
        if "extraction" in args.parts:
            version, result["extraction"] = extraction_benchmark(work, args)
        result = {
            "machine": {
                "cpus": os.cpu_count(),
                "python": platform.python_version(),
                "pyav": av.__version__,
                "ffmpeg": version or None,
                "load_average_1min": round(os.getloadavg()[0], 2),
            },
            **result,
        }
        if "sampling" in args.parts:
            result["sampling"] = sampling_benchmark(args.sampling_frames, args.sampling_clusters, 3)
        if "telemetry" in args.parts:
            result["telemetry"] = telemetry_benchmark(work, args.telemetry_records, 3)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
