#!/usr/bin/env python3
"""Ingestion benchmark: frame extraction (rdc's PyAV path next to the ffmpeg executable on
the same video, in one run) and optimal sampling of 65k frames into 1000 clusters.

    python benchmarks/ingestion.py [--video FILE] [--width 1280 --height 720 --frames 300]
                                   [--repeats 3] [--no-install]

Prints one JSON object. Without `--video`, an H.264 test video (textured, moving)
is encoded first. When `ffmpeg` is not on the PATH, `apt-get install -y ffmpeg`
is tried (Debian's package) unless `--no-install`. Extraction runs alternate
between the two tools and the medians are compared, since the machines are noisy.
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rdc.media.extraction import extract_frames
from rdc.media.probe import probe_video
from rdc.media.sampling import optimal_sample, sampling_features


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
    """The seed's command: every frame, `-qscale:v 2`."""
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
        "seconds_median": round(statistics.median(times), 3),
        "seconds_all": [round(s, 3) for s in times],
        "target_seconds": 10.0,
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
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="rdc_bench_") as scratch:
        work = Path(scratch)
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
        result = {
            "machine": {
                "cpus": os.cpu_count(),
                "python": platform.python_version(),
                "pyav": av.__version__,
                "ffmpeg": version or None,
                "load_average_1min": round(os.getloadavg()[0], 2),
            },
            "extraction": {
                "video": {"width": info.width, "height": info.height, "frames": info.n_frames},
                "frames_written": written,
                "rdc_pyav_fps": round(ours_fps, 1),
                "ffmpeg_fps": round(theirs_fps, 1) if theirs_fps else None,
                "ratio_rdc_over_ffmpeg": round(ours_fps / theirs_fps, 3) if theirs_fps else None,
                "target_ratio": 0.9,
                "rdc_seconds_all": [round(s, 3) for s in ours],
                "ffmpeg_seconds_all": [round(s, 3) for s in theirs],
            },
            "sampling": sampling_benchmark(args.sampling_frames, args.sampling_clusters, 3),
        }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
