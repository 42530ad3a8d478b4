"""Add a timed-metadata track (and untimed `moov/meta` items) to an existing MP4.

The synthetic scenes write Parrot-like videos this way: the video is encoded by PyAV as
always, then `add_metadata_track` rewrites the file's boxes: the samples go into a new
`mdat` appended after the existing media data, and `moov` gets a new `trak`

```
trak/tkhd                      the next track id, duration
    /tref/cdsc                 the track it describes (the video track)
    /edts/elst                 an empty edit up to the first sample's time, when it is > 0
    /mdia/mdhd                 the video's media timescale
         /hdlr                 'meta'
         /minf/nmhd, dinf/dref/url
              /stbl/stsd/mett  content encoding "", MIME format (e.g. Parrot's); or a bare
                               entry of another type (GoPro's `gpmd`)
                   /stts, stsc (one chunk), stsz, stco or co64
```

plus, with `items`, a QuickTime `moov/meta` box (`hdlr` 'mdta', `keys`, `ilst` of UTF-8
`data` values). Every other box is copied as it is; the chunk offsets of the existing
tracks are shifted where their media data moved (when `moov` came before `mdat`). The
result stays a valid MP4 that PyAV and ffprobe decode as before. `rdc.media.telemetry.mp4`
reads it back.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from rdc.errors import RdcError
from rdc.media.telemetry.mp4 import CONTAINERS, Box, iter_boxes, read_movie

_UND = (0x15 << 10) | (0x0E << 5) | 0x04  # ISO 639-2 "und", 5 bits a letter
_IDENTITY = struct.pack(">9i", 0x10000, 0, 0, 0, 0x10000, 0, 0, 0, 0x40000000)


def box(kind: str, payload: bytes) -> bytes:
    """A box of type `kind` (4 characters, latin-1) around `payload`."""
    size = 8 + len(payload)
    if size >= 1 << 32:
        return struct.pack(">I4sQ", 1, kind.encode("latin-1"), size + 8) + payload
    return struct.pack(">I4s", size, kind.encode("latin-1")) + payload


def full_box(kind: str, version: int, flags: int, payload: bytes) -> bytes:
    return box(kind, struct.pack(">I", (version << 24) | flags) + payload)


def _stts(durations: np.ndarray) -> bytes:
    runs: list[tuple[int, int]] = []
    for d in durations.tolist():
        if runs and runs[-1][1] == d:
            runs[-1] = (runs[-1][0] + 1, d)
        else:
            runs.append((1, d))
    return full_box(
        "stts", 0, 0, struct.pack(">I", len(runs)) + b"".join(struct.pack(">II", *r) for r in runs)
    )


def _metadata_trak(
    track_id: int,
    reference_id: int,
    timescale: int,
    movie_timescale: int,
    ticks: np.ndarray,
    sizes: list[int],
    data_offset: int,
    mime: str,
    encoding: str,
    name: str,
    sample_entry: str = "mett",
) -> bytes:
    n = len(sizes)
    durations = np.diff(ticks) if n > 1 else np.zeros(0, np.int64)
    last = int(np.median(durations)) if len(durations) else timescale // 30 or 1
    durations = np.concatenate([durations, [max(last, 1)]]).astype(np.int64)
    media_duration = int(durations.sum())
    start = int(ticks[0]) if n else 0
    movie_start = round(start * movie_timescale / timescale)
    movie_duration = round(media_duration * movie_timescale / timescale) + movie_start
    tkhd = full_box(
        "tkhd",
        0,
        0x1,
        struct.pack(">IIIII", 0, 0, track_id, 0, movie_duration)
        + bytes(8)
        + struct.pack(">hhhH", 0, 0, 0, 0)
        + _IDENTITY
        + struct.pack(">II", 0, 0),
    )
    tref = box("tref", box("cdsc", struct.pack(">I", reference_id)))
    edts = b""
    if movie_start > 0:
        edits = struct.pack(">IiHH", movie_start, -1, 1, 0) + struct.pack(
            ">IiHH", movie_duration - movie_start, 0, 1, 0
        )
        edts = box("edts", full_box("elst", 0, 0, struct.pack(">I", 2) + edits))
    mdhd = full_box("mdhd", 0, 0, struct.pack(">IIIIHH", 0, 0, timescale, media_duration, _UND, 0))
    hdlr = full_box("hdlr", 0, 0, b"\0\0\0\0meta" + bytes(12) + name.encode() + b"\0")
    dinf = box("dinf", full_box("dref", 0, 0, struct.pack(">I", 1) + full_box("url ", 0, 1, b"")))
    header = bytes(6) + struct.pack(">H", 1)  # reserved, data reference index 1
    if sample_entry == "mett":
        entry = box("mett", header + encoding.encode() + b"\0" + mime.encode() + b"\0")
    else:
        entry = box(sample_entry, header)
    stsd = full_box("stsd", 0, 0, struct.pack(">I", 1) + entry)
    stsc = full_box("stsc", 0, 0, struct.pack(">IIII", 1, 1, n, 1))
    if n and len(set(sizes)) == 1:
        stsz = full_box("stsz", 0, 0, struct.pack(">II", sizes[0], n))
    else:
        stsz = full_box("stsz", 0, 0, struct.pack(">II", 0, n) + struct.pack(f">{n}I", *sizes))
    if data_offset < 1 << 32:
        stco = full_box("stco", 0, 0, struct.pack(">II", 1, data_offset))
    else:
        stco = full_box("co64", 0, 0, struct.pack(">IQ", 1, data_offset))
    stbl = box("stbl", stsd + _stts(durations) + stsc + stsz + stco)
    minf = box("minf", full_box("nmhd", 0, 0, b"") + dinf + stbl)
    mdia = box("mdia", mdhd + hdlr + minf)
    return box("trak", tkhd + tref + edts + mdia)


def _meta_box(items: Mapping[str, str]) -> bytes:
    hdlr = full_box("hdlr", 0, 0, b"\0\0\0\0mdta" + bytes(12) + b"\0")
    keys = struct.pack(">I", len(items)) + b"".join(
        struct.pack(">I4s", 8 + len(k.encode()), b"mdta") + k.encode() for k in items
    )
    ilst = b""
    for index, value in enumerate(items.values(), start=1):
        data = box("data", struct.pack(">II", 1, 0) + value.encode())
        ilst += struct.pack(">I", 8 + len(data)) + struct.pack(">I", index) + data
    return box("meta", hdlr + full_box("keys", 0, 0, keys) + box("ilst", ilst))


class _Rewriter:
    """Copies `moov` with its chunk offsets shifted, `mvhd`'s next track id replaced."""

    def __init__(self, data: bytes, path: Path, shifts: list[tuple[int, int, int]], next_id: int):
        self.data, self.path, self.shifts, self.next_id = data, path, shifts, next_id

    def shift(self, offsets: np.ndarray) -> np.ndarray:
        out = offsets.copy()
        for start, end, delta in self.shifts:
            inside = (offsets >= start) & (offsets < end)
            out[inside] += delta
        return out

    def copy(self, b: Box, extra: bytes = b"") -> bytes:
        payload = self.data[b.payload : b.end]
        if b.type in CONTAINERS or b.type == "moov":
            children = iter_boxes(self.data, b.payload, b.end, self.path)
            return box(b.type, b"".join(self.copy(c) for c in children) + extra)
        if b.type == "mvhd":
            return box(b.type, payload[:-4] + struct.pack(">I", self.next_id))
        if b.type in ("stco", "co64"):
            (count,) = struct.unpack_from(">I", payload, 4)
            dtype = ">u4" if b.type == "stco" else ">u8"
            offsets = np.frombuffer(payload, dtype=dtype, count=count, offset=8).astype(np.int64)
            shifted = self.shift(offsets)
            if b.type == "stco" and shifted.size and shifted.max() >= 1 << 32:
                raise RdcError("chunk offsets beyond 4 GiB in an stco box", path=self.path)
            return box(b.type, payload[:8] + shifted.astype(dtype).tobytes())
        return box(b.type, payload)


def add_metadata_track(
    path: Path | str,
    samples: Sequence[bytes],
    times_s: Sequence[float] | np.ndarray,
    mime: str,
    *,
    encoding: str = "",
    items: Mapping[str, str] | None = None,
    handler_name: str = "Timed metadata",
    sample_entry: str = "mett",
) -> None:
    """Rewrite the MP4 at `path` (in place, through a temporary sibling) with a `mett` track
    of `samples` at presentation times `times_s` (movie timeline, seconds, increasing)
    describing its first video track, and `items` as `moov/meta` keys. Another
    `sample_entry` (`gpmd`) writes a bare sample entry of that type (`mime` unused).

    Raises `RdcError` when the file has no video track or the times do not increase."""
    path = Path(path)
    if len(samples) != len(times_s):
        raise ValueError(f"{len(samples)} samples but {len(times_s)} times")
    movie = read_movie(path)
    video = next((t for t in movie.tracks if t.handler == "vide"), None)
    if video is None:
        raise RdcError("no video track to describe", path=path)
    times = np.asarray(times_s, dtype=np.float64)
    if np.any(np.diff(times) <= 0) or (len(times) and times[0] < 0):
        raise RdcError("metadata sample times must increase from 0 or later", path=path)
    data = path.read_bytes()
    top = list(iter_boxes(data, 0, len(data), path))
    kept = [b for b in top if b.type != "moov"]
    moov = next(b for b in top if b.type == "moov")
    shifts: list[tuple[int, int, int]] = []
    position = 0
    for b in kept:
        shifts.append((b.start, b.end, position - b.start))
        position += b.size
    payload = b"".join(samples)
    mdat = box("mdat", payload)
    data_offset = position + (len(mdat) - len(payload))
    track_id = max(movie.next_track_id, max(t.track_id for t in movie.tracks) + 1)
    ticks = np.round(times * video.timescale).astype(np.int64)
    trak = _metadata_trak(
        track_id,
        video.track_id,
        video.timescale,
        movie.timescale,
        ticks,
        [len(s) for s in samples],
        data_offset,
        mime,
        encoding,
        handler_name,
        sample_entry,
    )
    extra = trak + (_meta_box(items) if items else b"")
    new_moov = _Rewriter(data, path, shifts, track_id + 1).copy(moov, extra)
    tmp = path.with_name(f".{path.name}.rdc-tmp")
    with open(tmp, "wb") as f:
        for b in kept:
            f.write(data[b.start : b.end])
        f.write(mdat)
        f.write(new_moov)
    os.replace(tmp, path)
