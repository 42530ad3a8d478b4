"""A small ISO-BMFF (MP4, QuickTime) reader: the box tree, each track's sample table, and
the untimed metadata items of `moov/udta` and `moov/meta`.

PyAV does not expose timed-metadata tracks (such as Parrot's `mett` track) reliably, so
rdc reads the boxes itself. A box is a 32-bit big-endian size (1: a 64-bit size follows
the type; 0: up to the end of its parent), a four-character type, then its payload; a
*full box* starts its payload with a version byte and 24 bits of flags.

What is read, per track (`moov/trak`):

- `tkhd`: the track id; `tref`: the ids each reference type points to (`cdsc`: the
  track a metadata track describes);
- `mdia/mdhd`: the media timescale; `mdia/hdlr`: the handler (`vide`, `soun`, `meta`...);
- `minf/stbl/stsd`: the first sample entry's type and, for `mett` (text timed metadata)
  entries, their content encoding and MIME format (two NUL-terminated strings after the
  8-byte sample entry header);
- `stts` (decode durations), `ctts` (composition offsets), `stsz` or `stz2` (sizes),
  `stsc` (samples per chunk) and `stco` or `co64` (chunk offsets): every sample's file
  offset, size and time;
- `edts/elst`: the first edit's media time and the empty edits before it, which place
  the media timeline on the movie's.

Untimed items: `moov/udta` QuickTime text atoms (`©mak`, `©mod`, `©too`, `©xyz`,
`©cmt`...: 16-bit length, 16-bit language, text; or iTunes-style `data` boxes), and
`moov/meta` (or `moov/udta/meta`) with `keys` and `ilst` (`mdta` keys such as
`com.parrot.picture.fov`).

Errors (`Mp4Error`, an `RdcError`) name the file and the byte offset of the bad box.
"""

from __future__ import annotations

import mmap
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from rdc.errors import RdcError

#: Boxes whose payload is a sequence of boxes.
CONTAINERS = frozenset(
    {"moov", "trak", "mdia", "minf", "stbl", "edts", "udta", "dinf", "tref", "mvex", "ilst"}
)

_MP4_FIX = "check that the file plays (e.g. `ffprobe FILE`); copy it again from the drone's card"

I64 = npt.NDArray[np.int64]


class Mp4Error(RdcError):
    """A file that is not a readable ISO-BMFF file, or a box that does not parse."""


@dataclass(frozen=True)
class Box:
    """One box: its type, where it starts in the file, its header and total size."""

    type: str
    start: int
    header: int
    size: int

    @property
    def payload(self) -> int:
        """Offset of the payload."""
        return self.start + self.header

    @property
    def end(self) -> int:
        return self.start + self.size


def _fourcc(raw: bytes) -> str:
    return raw.decode("latin-1")


def iter_boxes(data: bytes | mmap.mmap, start: int, end: int, path: Path) -> Iterator[Box]:
    """The boxes of `data[start:end]`, in order. Raises `Mp4Error` on a size that does not
    fit its parent."""
    pos = start
    while pos + 8 <= end:
        size, kind = struct.unpack_from(">I4s", data, pos)
        header = 8
        if size == 1:
            if pos + 16 > end:
                raise Mp4Error(f"box at byte {pos}: cut 64-bit size", path=path, fix=_MP4_FIX)
            (size,) = struct.unpack_from(">Q", data, pos + 8)
            header = 16
        elif size == 0:
            size = end - pos
        if size < header or pos + size > end:
            raise Mp4Error(
                f"box {_fourcc(kind)!r} at byte {pos}: size {size} does not fit "
                f"(its parent ends at byte {end})",
                path=path,
                fix=_MP4_FIX,
            )
        yield Box(_fourcc(kind), pos, header, size)
        pos += size


@dataclass
class Track:
    """One `trak`: its ids, handler, sample entry and samples (in decode order)."""

    track_id: int
    handler: str
    timescale: int
    sample_entry: str
    references: dict[str, list[int]] = field(default_factory=dict)
    content_encoding: str = ""
    mime_format: str = ""
    offsets: I64 = field(default_factory=lambda: np.zeros(0, np.int64))
    sizes: I64 = field(default_factory=lambda: np.zeros(0, np.int64))
    decode_ticks: I64 = field(default_factory=lambda: np.zeros(0, np.int64))
    composition_ticks: I64 = field(default_factory=lambda: np.zeros(0, np.int64))
    duration_ticks: I64 = field(default_factory=lambda: np.zeros(0, np.int64))
    """Every sample's decode duration (`stts`), media timescale."""
    edit_media_ticks: int = 0
    """Media time where the first non-empty edit starts (`elst`), media timescale."""
    edit_empty_s: float = 0.0
    """Total duration of the empty edits before it, seconds."""

    @property
    def n_samples(self) -> int:
        return int(self.sizes.shape[0])

    def presentation_s(self) -> npt.NDArray[np.float64]:
        """Every sample's presentation time on the movie timeline, seconds (decode order)."""
        ticks = self.decode_ticks + self.composition_ticks - self.edit_media_ticks
        return ticks.astype(np.float64) / self.timescale + self.edit_empty_s


@dataclass
class Movie:
    """An MP4 file's tracks and untimed metadata items."""

    path: Path
    timescale: int
    tracks: list[Track]
    items: dict[str, str]
    """Untimed metadata: `udta` atoms by type (`©mak`...) and `meta` items by key."""
    next_track_id: int = 0

    def track(self, track_id: int) -> Track | None:
        return next((t for t in self.tracks if t.track_id == track_id), None)


class _Reader:
    def __init__(self, data: bytes | mmap.mmap, path: Path):
        self.data = data
        self.path = path

    def error(self, box: Box, what: str) -> Mp4Error:
        return Mp4Error(
            f"box {box.type!r} at byte {box.start}: {what}", path=self.path, fix=_MP4_FIX
        )

    def children(self, box: Box) -> list[Box]:
        return list(iter_boxes(self.data, box.payload, box.end, self.path))

    def child(self, box: Box, kind: str) -> Box | None:
        return next((b for b in self.children(box) if b.type == kind), None)

    def find(self, box: Box, *kinds: str) -> Box | None:
        current: Box | None = box
        for kind in kinds:
            if current is None:
                return None
            current = self.child(current, kind)
        return current

    def payload(self, box: Box) -> bytes:
        return bytes(self.data[box.payload : box.end])

    def unpack(self, box: Box, fmt: str, offset: int = 0) -> tuple[int, ...]:
        try:
            return struct.unpack_from(fmt, self.data, box.payload + offset)
        except struct.error as error:
            raise self.error(box, "cut") from error

    def table(self, box: Box, offset: int, count: int, dtype: str) -> np.ndarray:
        """`count` big-endian records of `dtype` from the payload at `offset`."""
        item = np.dtype(dtype).itemsize
        first = box.payload + offset
        if count < 0 or first + count * item > box.end:
            raise self.error(box, f"{count} entries do not fit the box")
        return np.frombuffer(self.data, dtype=dtype, count=count, offset=first)


def _cstring(raw: bytes, start: int) -> tuple[str, int]:
    """The NUL-terminated string at `start` and the offset after its NUL."""
    stop = raw.find(b"\0", start)
    if stop < 0:
        stop = len(raw)
    return raw[start:stop].decode("utf-8", errors="replace"), stop + 1


def _sample_table(r: _Reader, stbl: Box, track: Track) -> None:
    boxes = {b.type: b for b in r.children(stbl)}
    stsd = boxes.get("stsd")
    if stsd is not None:
        (count,) = r.unpack(stsd, ">I", 4)
        sample_entries = list(iter_boxes(r.data, stsd.payload + 8, stsd.end, r.path))
        if count and sample_entries:
            entry = sample_entries[0]
            track.sample_entry = entry.type
            if entry.type in ("mett", "metx"):
                raw = r.payload(entry)
                encoding, after = _cstring(raw, 8)
                mime, _ = _cstring(raw, after)
                track.content_encoding, track.mime_format = encoding, mime
    sizes = _sizes(r, boxes)
    n = len(sizes)
    stts = boxes.get("stts")
    if stts is None:
        raise r.error(stbl, "no stts box")
    (entries,) = r.unpack(stts, ">I", 4)
    runs = r.table(stts, 8, entries, ">u4,>u4")
    durations = np.repeat(runs["f1"].astype(np.int64), runs["f0"].astype(np.int64))
    if len(durations) < n:
        raise r.error(stts, f"times for {len(durations)} samples, {n} samples in stsz")
    decode = np.concatenate([[0], np.cumsum(durations[: n - 1])]) if n else durations[:0]
    composition = np.zeros(n, np.int64)
    ctts = boxes.get("ctts")
    if ctts is not None:
        version = r.unpack(ctts, ">B")[0]
        (entries,) = r.unpack(ctts, ">I", 4)
        runs = r.table(ctts, 8, entries, ">u4,>i4" if version else ">u4,>u4")
        offsets = np.repeat(runs["f1"].astype(np.int64), runs["f0"].astype(np.int64))
        composition[: min(n, len(offsets))] = offsets[:n]
    track.sizes = sizes
    track.decode_ticks = decode.astype(np.int64)
    track.duration_ticks = durations[:n].astype(np.int64)
    track.composition_ticks = composition
    track.offsets = _offsets(r, stbl, boxes, sizes)


def _sizes(r: _Reader, boxes: dict[str, Box]) -> I64:
    stsz = boxes.get("stsz")
    if stsz is not None:
        common, count = r.unpack(stsz, ">II", 4)
        if common:
            return np.full(count, common, np.int64)
        return r.table(stsz, 12, count, ">u4").astype(np.int64)
    stz2 = boxes.get("stz2")
    if stz2 is None:
        return np.zeros(0, np.int64)
    field_size = r.unpack(stz2, ">B", 7)[0]
    (count,) = r.unpack(stz2, ">I", 8)
    if field_size == 16:
        return r.table(stz2, 12, count, ">u2").astype(np.int64)
    if field_size == 8:
        return r.table(stz2, 12, count, "u1").astype(np.int64)
    if field_size == 4:
        packed = r.table(stz2, 12, (count + 1) // 2, "u1")
        nibbles = np.stack([packed >> 4, packed & 0x0F], axis=1).reshape(-1)
        return nibbles[:count].astype(np.int64)
    raise r.error(stz2, f"field size {field_size} (4, 8 or 16 expected)")


def _offsets(r: _Reader, stbl: Box, boxes: dict[str, Box], sizes: I64) -> I64:
    n = len(sizes)
    if n == 0:
        return np.zeros(0, np.int64)
    chunks_box = boxes.get("stco") or boxes.get("co64")
    stsc = boxes.get("stsc")
    if chunks_box is None or stsc is None:
        raise r.error(stbl, "no chunk offsets (stco/co64) or no stsc box")
    (count,) = r.unpack(chunks_box, ">I", 4)
    dtype = ">u4" if chunks_box.type == "stco" else ">u8"
    chunk_offsets = r.table(chunks_box, 8, count, dtype).astype(np.int64)
    (entries,) = r.unpack(stsc, ">I", 4)
    runs = r.table(stsc, 8, entries, ">u4,>u4,>u4")
    first = runs["f0"].astype(np.int64) - 1
    per_chunk = runs["f1"].astype(np.int64)
    if entries == 0 or first[0] != 0 or np.any(np.diff(first) <= 0):
        raise r.error(stsc, "first chunks must start at 1 and increase")
    spans = np.diff(np.concatenate([first, [count]]))
    if np.any(spans < 0):
        raise r.error(stsc, "more chunks named than stco/co64 lists")
    samples_per_chunk = np.repeat(per_chunk, spans)
    if samples_per_chunk.sum() < n:
        raise r.error(stsc, f"chunks hold {samples_per_chunk.sum()} samples, stsz lists {n}")
    chunk_of_sample = np.repeat(np.arange(count), samples_per_chunk)[:n]
    ends = np.cumsum(sizes)
    starts = ends - sizes
    first_sample = np.concatenate([[0], np.cumsum(samples_per_chunk)[:-1]])
    within = starts - starts[np.minimum(first_sample[chunk_of_sample], n - 1)]
    return chunk_offsets[chunk_of_sample] + within


def _edits(r: _Reader, trak: Box, movie_timescale: int, track: Track) -> None:
    elst = r.find(trak, "edts", "elst")
    if elst is None:
        return
    version = r.unpack(elst, ">B")[0]
    (count,) = r.unpack(elst, ">I", 4)
    dtype = ">u8,>i8,>i2,>i2" if version == 1 else ">u4,>i4,>i2,>i2"
    edits = r.table(elst, 8, count, dtype)
    empty = 0
    for duration, media_time, _, _ in edits:
        if int(media_time) == -1:
            empty += int(duration)
            continue
        track.edit_media_ticks = int(media_time)
        break
    track.edit_empty_s = empty / movie_timescale if movie_timescale else 0.0


def _track(r: _Reader, trak: Box, movie_timescale: int) -> Track:
    tkhd = r.child(trak, "tkhd")
    mdhd = r.find(trak, "mdia", "mdhd")
    hdlr = r.find(trak, "mdia", "hdlr")
    if tkhd is None or mdhd is None or hdlr is None:
        raise r.error(trak, "a track without tkhd, mdhd or hdlr")
    version = r.unpack(tkhd, ">B")[0]
    (track_id,) = r.unpack(tkhd, ">I", 20 if version == 1 else 12)
    version = r.unpack(mdhd, ">B")[0]
    (timescale,) = r.unpack(mdhd, ">I", 20 if version == 1 else 12)
    if timescale == 0:
        raise r.error(mdhd, "timescale 0")
    handler = _fourcc(bytes(r.data[hdlr.payload + 8 : hdlr.payload + 12]))
    track = Track(track_id, handler, timescale, "")
    tref = r.child(trak, "tref")
    if tref is not None:
        for ref in r.children(tref):
            ids = r.table(ref, 0, (ref.size - ref.header) // 4, ">u4")
            track.references[ref.type] = [int(i) for i in ids]
    stbl = r.find(trak, "mdia", "minf", "stbl")
    if stbl is not None:
        _sample_table(r, stbl, track)
    _edits(r, trak, movie_timescale, track)
    return track


def _text_atom(raw: bytes) -> str:
    """A `udta` text atom: QuickTime's (16-bit length, 16-bit language, text) or an
    iTunes-style `data` box."""
    if len(raw) >= 16 and raw[4:8] == b"data":
        return raw[16:].decode("utf-8", errors="replace").rstrip("\0")
    if len(raw) >= 4:
        (length,) = struct.unpack_from(">H", raw, 0)
        if 4 + length <= len(raw):
            return raw[4 : 4 + length].decode("utf-8", errors="replace").rstrip("\0")
    return raw.decode("utf-8", errors="replace").rstrip("\0")


def _data_value(raw: bytes) -> str | None:
    """The value of an `ilst` item's `data` box (type indicator, locale, value) as text."""
    if len(raw) < 8:
        return None
    (kind,) = struct.unpack_from(">I", raw, 0)
    value = raw[8:]
    kind &= 0xFFFFFF
    if kind == 23 and len(value) == 4:
        return repr(struct.unpack(">f", value)[0])
    if kind == 24 and len(value) == 8:
        return repr(struct.unpack(">d", value)[0])
    if kind in (21, 22) and len(value) in (1, 2, 4, 8):
        fmt = {1: "b", 2: "h", 4: "i", 8: "q"}[len(value)]
        fmt = fmt if kind == 21 else fmt.upper()
        return str(struct.unpack(">" + fmt, value)[0])
    return value.decode("utf-8", errors="replace").rstrip("\0")


def _meta_items(r: _Reader, meta: Box) -> dict[str, str]:
    """`keys` + `ilst` of a `meta` box (ISO full box, or QuickTime's without version)."""
    start = meta.payload
    if bytes(r.data[start + 4 : start + 8]) not in (b"hdlr", b"keys", b"ilst"):
        start += 4  # the ISO full box's version and flags
    boxes = list(iter_boxes(r.data, start, meta.end, r.path))
    keys: list[str] = []
    for box in boxes:
        if box.type == "keys":
            (count,) = r.unpack(box, ">I", 4)
            pos = box.payload + 8
            for _ in range(count):
                if pos + 8 > box.end:
                    break
                (size,) = struct.unpack_from(">I", r.data, pos)
                if size < 8 or pos + size > box.end:
                    break
                keys.append(bytes(r.data[pos + 8 : pos + size]).decode("utf-8", "replace"))
                pos += size
    items: dict[str, str] = {}
    for box in boxes:
        if box.type != "ilst":
            continue
        for item in r.children(box):
            name = item.type
            raw_type = bytes(r.data[item.start + 4 : item.start + 8])
            index = struct.unpack(">I", raw_type)[0]
            if keys and 1 <= index <= len(keys):
                name = keys[index - 1]
            data = next((b for b in r.children(item) if b.type == "data"), None)
            if data is not None:
                value = _data_value(r.payload(data))
                if value is not None:
                    items[name] = value
    return items


def _untimed_items(r: _Reader, moov: Box) -> dict[str, str]:
    items: dict[str, str] = {}
    udta = r.child(moov, "udta")
    if udta is not None:
        for box in r.children(udta):
            if box.type == "meta":
                items.update(_meta_items(r, box))
            elif box.type.startswith("©"):
                items[box.type] = _text_atom(r.payload(box))
    meta = r.child(moov, "meta")
    if meta is not None:
        items.update(_meta_items(r, meta))  # 'meta' items win over 'udta' ones
    return items


def read_movie(path: Path | str) -> Movie:
    """The tracks and untimed metadata of the MP4 at `path` (sample data is not read).

    Raises `Mp4Error` naming the file when it is not an ISO-BMFF file with a `moov` box,
    or a box of it does not parse."""
    path = Path(path)
    try:
        with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
            return _read_movie(data, path)
    except ValueError as error:  # mmap of an empty file
        raise Mp4Error(f"not an MP4 file: {error}", path=path, fix=_MP4_FIX) from error
    except OSError as error:
        raise Mp4Error(f"cannot read the file: {error}", path=path, fix=_MP4_FIX) from error


def _read_movie(data: mmap.mmap, path: Path) -> Movie:
    r = _Reader(data, path)
    top = list(iter_boxes(data, 0, len(data), path))
    moov = next((b for b in top if b.type == "moov"), None)
    if moov is None:
        kinds = ", ".join(b.type for b in top[:6]) or "none"
        raise Mp4Error(f"no 'moov' box (top-level boxes: {kinds})", path=path, fix=_MP4_FIX)
    mvhd = r.child(moov, "mvhd")
    timescale, next_id = 1000, 0
    if mvhd is not None:
        version = r.unpack(mvhd, ">B")[0]
        (timescale,) = r.unpack(mvhd, ">I", 20 if version == 1 else 12)
        next_id_at = (mvhd.size - mvhd.header) - 4
        (next_id,) = r.unpack(mvhd, ">I", next_id_at)
    tracks = [_track(r, box, timescale) for box in r.children(moov) if box.type == "trak"]
    for track in tracks:
        if track.n_samples and int((track.offsets + track.sizes).max()) > len(data):
            raise Mp4Error(
                f"track {track.track_id} ({track.handler}): samples beyond the end of the file "
                f"({len(data)} bytes): the file is truncated",
                path=path,
                fix=_MP4_FIX,
            )
    return Movie(path, timescale, tracks, _untimed_items(r, moov), next_id)


def read_samples(path: Path | str, track: Track) -> list[bytes]:
    """The bytes of every sample of `track`, in decode order."""
    path = Path(path)
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
        spans = zip(track.offsets.tolist(), track.sizes.tolist(), strict=True)
        return [data[o : o + s] for o, s in spans]
