"""Benchmark of the geometric verification's RANSAC (issue 18): the least number of trials.

Step 6's pairs of frames of one video of a finished demo (`--demo DIR`, made by
`main_pipeline.py --demo` or `benchmarks/e2e.py`) are matched again from its chunk
database, one setting after the other in this process, each on a fresh copy with no match:
RANSAC with at least `--trials` models a pair (pycolmap 4's default: 100) and with the
least rdc asks for (`rdc.sfm.pycolmap_backend.MIN_RANSAC_TRIALS`, the original's COLMAP: 0),
the rest as `PycolmapBackend.match`. Reported per setting: the CPU seconds of matching and
verification, the pairs verified and their inlier matches; and the matching alone
(`skip_geometric_verification`), so that the verification's own share shows. Prints one
JSON object.

Usage: `python benchmarks/verification.py --demo DIR [--video 640x360/flight_01]`.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sqlite3
import tempfile
import time
from pathlib import Path
from typing import Any

import _common  # noqa: F401  (rdc importable from a checkout)
import pycolmap

from rdc.sfm.backend import MatchingOptions
from rdc.sfm.pycolmap_backend import MIN_RANSAC_TRIALS, verification_options

PYCOLMAP_MIN_TRIALS = pycolmap.TwoViewGeometryOptions().ransac.min_num_trials


def frame_pairs(database: Path, video: str) -> list[tuple[str, str]]:
    """The matched pairs of `database` whose two images are frames of `video`."""
    folder = f"Videos/{video}/"
    with sqlite3.connect(database) as db:
        names = dict(db.execute("SELECT image_id, name FROM images"))
        ids = [
            pycolmap.pair_id_to_image_pair(p) for (p,) in db.execute("SELECT pair_id FROM matches")
        ]
    pairs = [(names[a], names[b]) for a, b in ids]
    return [(a, b) for a, b in pairs if a.startswith(folder) and b.startswith(folder)]


def match_once(
    source: Path, pairs: list[tuple[str, str]], work: Path, min_trials: int, *, verify: bool
) -> dict[str, Any]:
    database = work / "pairs.db"
    shutil.copy(source, database)
    with sqlite3.connect(database) as db:
        db.execute("DELETE FROM matches")
        db.execute("DELETE FROM two_view_geometries")
    pairs_file = work / "pairs.txt"
    pairs_file.write_text("".join(f"{a} {b}\n" for a, b in pairs))
    matching = pycolmap.FeatureMatchingOptions()
    matching.skip_geometric_verification = not verify
    verification = verification_options(MatchingOptions())
    verification.ransac.min_num_trials = min_trials
    imported = pycolmap.ImportedPairingOptions()
    imported.match_list_path = str(pairs_file)
    wall, cpu = time.perf_counter(), time.process_time()
    pycolmap.match_image_pairs(
        database,
        matching_options=matching,
        pairing_options=imported,
        verification_options=verification,
    )
    result: dict[str, Any] = {
        "wall_s": round(time.perf_counter() - wall, 2),
        "cpu_s": round(time.process_time() - cpu, 2),
    }
    with sqlite3.connect(database) as db:
        verified, inliers = db.execute(
            "SELECT count(*), coalesce(sum(rows), 0) FROM two_view_geometries WHERE rows > 0"
        ).fetchone()
    if verify:
        result.update(pairs_verified=verified, inlier_matches=inliers)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demo", type=Path, required=True, help="a finished demo folder")
    parser.add_argument("--video", default="640x360/flight_01", help="its video, as a folder")
    parser.add_argument(
        "--trials",
        type=int,
        default=PYCOLMAP_MIN_TRIALS,
        help="the least trials to compare with (default: pycolmap's)",
    )
    args = parser.parse_args(argv)
    source = args.demo / "workspace" / "Video_reconstructions" / args.video / "chunk_0.db"
    if not source.is_file():
        parser.error(f"{source} does not exist: give a demo folder whose step 6 is done")
    pairs = frame_pairs(source, args.video)
    if not pairs:
        parser.error(f"{source} has no matched pair of frames of {args.video}")
    with tempfile.TemporaryDirectory(prefix="rdc_verification_") as tmp:
        work = Path(tmp)
        report = {
            "database": str(source),
            "pairs": len(pairs),
            "matching_only": match_once(source, pairs, work, MIN_RANSAC_TRIALS, verify=False),
            f"min_trials_{args.trials}": match_once(source, pairs, work, args.trials, verify=True),
            f"min_trials_{MIN_RANSAC_TRIALS}": match_once(
                source, pairs, work, MIN_RANSAC_TRIALS, verify=True
            ),
        }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
