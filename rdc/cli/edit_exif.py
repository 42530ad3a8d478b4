"""`edit_exif.py`: a JPEG's GPS position written into its EXIF, or printed.

With `--latitude --longitude [--altitude]`, the position is written to `--output`, or
into the picture itself with `--in_place` (one of them is needed: the input is never
written unless asked), atomically and without re-encoding the image: every other EXIF tag,
the maker notes and the thumbnail are kept byte for byte (`rdc.media.exif.set_gps`).
Without coordinates, the picture's GPS position is printed (exit status 1 when it has
none).

The original's module functions, `set_gps_location(file_name, lat, lng, altitude)` (in
place) and `get_gps_location(file_name)`, are here too, and importable from the root
`edit_exif.py` as before.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from rdc.cli import entry_point
from rdc.cli._common import add_verbosity, parser
from rdc.logs import setup_logging
from rdc.media.exif import read_gps, write_gps
from rdc.option_rules import ExistingFile, Number, Rule, output_file

RULES: dict[str, Rule] = {
    "image": ExistingFile(),
    "latitude": Number(minimum=-90.0, maximum=90.0),
    "longitude": Number(minimum=-180.0, maximum=180.0),
    "altitude": Number(),
    "output": output_file(),
}
"""What the options' values may be (`rdc.option_rules`), checked when parsed."""


def build_parser() -> argparse.ArgumentParser:
    p = parser(
        "Write a GPS position into a JPEG's EXIF (keeping every other tag, the image data "
        "untouched), or print the position it holds.",
        RULES,
    )
    p.add_argument("--image", type=Path, required=True, metavar="FILE", help="the JPEG picture")
    p.add_argument(
        "--latitude",
        type=float,
        default=None,
        metavar="DEG",
        help="WGS84 latitude, degrees, negative south",
    )
    p.add_argument(
        "--longitude",
        type=float,
        default=None,
        metavar="DEG",
        help="WGS84 longitude, degrees, negative west",
    )
    p.add_argument(
        "--altitude",
        type=float,
        default=None,
        metavar="M",
        help="altitude, metres, negative below sea level; without it the picture's altitude "
        "tags are removed",
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--output", type=Path, default=None, metavar="FILE", help="the picture written"
    )
    where.add_argument(
        "--in_place", action="store_true", help="write the position into --image itself"
    )
    add_verbosity(p)
    return p


def _position(latitude: float, longitude: float, altitude: float | None) -> str:
    where = f"latitude {latitude:.8f}, longitude {longitude:.8f}"
    return where + ("" if altitude is None else f", altitude {altitude:.4f} m")


@entry_point
def main(argv: Sequence[str] | None = None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    setup_logging(args.verbose, args.log)
    given = [args.latitude is not None, args.longitude is not None]
    if not any(given) and args.altitude is None:
        if args.output is not None or args.in_place:
            p.error("--output and --in_place need --latitude and --longitude")
        found = read_gps(args.image)
        if found is None:
            print(f"{args.image}: no GPS position")
            return 1
        print(f"{args.image}: {_position(*found)}")
        return 0
    if not all(given):
        p.error("give both --latitude and --longitude (and --altitude if known)")
    if args.output is None and not args.in_place:
        p.error("give --output FILE, or --in_place to write into --image itself")
    written = write_gps(
        args.image, args.latitude, args.longitude, args.altitude, output=args.output
    )
    print(f"{written}: {_position(args.latitude, args.longitude, args.altitude)}")
    return 0


def set_gps_location(file_name: Path | str, lat: float, lng: float, altitude: float) -> None:
    """The original's `edit_exif.set_gps_location`: `file_name`'s GPS position set, in
    place (`rdc.media.exif.write_gps`)."""
    write_gps(file_name, float(lat), float(lng), float(altitude))


def get_gps_location(file_name: Path | str) -> tuple[float, float, float | None] | None:
    """The original's `edit_exif.get_gps_location`: `(lat, lng, altitude)` of the picture,
    None without a GPS position (the altitude None when it has none)."""
    return read_gps(file_name)
