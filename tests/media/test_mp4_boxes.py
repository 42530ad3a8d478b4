"""The ISO-BMFF reader and the metadata-track writer, on PyAV videos written in `tmp_path`."""

from __future__ import annotations

import struct
from pathlib import Path

import av
import numpy as np
import pytest

from rdc.media.probe import probe_video
from rdc.media.telemetry.mp4 import Mp4Error, read_movie, read_samples
from rdc.synthetic.mp4_writer import add_metadata_track, box, full_box
from tests.media.helpers import write_video

MIME = "application/octet-stream;type=com.example.test"


def _decoded_frames(path: Path) -> list[np.ndarray]:
    with av.open(str(path)) as container:
        return [f.to_ndarray(format="gray") for f in container.decode(video=0)]


@pytest.mark.parametrize("faststart", [False, True])
def test_a_metadata_track_is_added_and_read_back(tmp_path: Path, faststart: bool) -> None:
    video = write_video(tmp_path / "v.mp4", n_frames=12, fps=10, faststart=faststart)
    before = _decoded_frames(video)
    times = np.sort(read_movie(video).tracks[0].presentation_s())
    samples = [f"sample {i}".encode() * (1 + i % 3) for i in range(12)]
    add_metadata_track(video, samples, times, MIME, items={"com.example.key": "a value"})

    movie = read_movie(video)
    assert [t.handler for t in movie.tracks] == ["vide", "meta"]
    meta = movie.tracks[1]
    assert (meta.sample_entry, meta.mime_format, meta.content_encoding) == ("mett", MIME, "")
    assert meta.references == {"cdsc": [movie.tracks[0].track_id]}
    assert read_samples(video, meta) == samples
    np.testing.assert_allclose(meta.presentation_s(), times, atol=1e-6)
    assert movie.items["com.example.key"] == "a value"
    assert movie.next_track_id == meta.track_id + 1
    # The video decodes as before, and PyAV sees the data stream beside it.
    after = _decoded_frames(video)
    assert len(after) == len(before)
    assert all(np.array_equal(a, b) for a, b in zip(after, before, strict=True))
    with av.open(str(video)) as container:
        assert [s.type for s in container.streams] == ["video", "data"]
    assert probe_video(video).n_frames == 12


def test_samples_sizes_chunks_and_times_of_a_video_track(tmp_path: Path) -> None:
    video = write_video(tmp_path / "v.mp4", n_frames=20, fps=10)
    track = read_movie(video).tracks[0]
    assert track.n_samples == 20 and track.handler == "vide" and track.sample_entry == "avc1"
    with av.open(str(video)) as container:
        sizes = [p.size for p in container.demux(video=0) if p.size]
    assert track.sizes.tolist() == sizes
    times = np.sort(track.presentation_s())
    np.testing.assert_allclose(times - times[0], np.arange(20) / 10, atol=1e-6)


def test_a_metadata_track_starting_late_gets_an_empty_edit(tmp_path: Path) -> None:
    video = write_video(tmp_path / "v.mp4", n_frames=10, fps=10)
    add_metadata_track(video, [b"a", b"b"], [0.5, 0.6], MIME)
    meta = read_movie(video).tracks[1]
    np.testing.assert_allclose(meta.presentation_s(), [0.5, 0.6], atol=1e-4)


def _movie_bytes(stbl_children: bytes) -> bytes:
    """A hand-made MP4 of one `meta` track whose sample table is `stbl_children`."""
    tkhd = full_box("tkhd", 0, 1, struct.pack(">IIIII", 0, 0, 7, 0, 0) + bytes(60))
    mdhd = full_box("mdhd", 0, 0, struct.pack(">IIIIHH", 0, 0, 1000, 0, 0, 0))
    hdlr = full_box("hdlr", 0, 0, b"\0\0\0\0meta" + bytes(13))
    entry = box("mett", bytes(6) + b"\0\x01" + b"\0" + MIME.encode() + b"\0")
    stsd = full_box("stsd", 0, 0, struct.pack(">I", 1) + entry)
    stbl = box("stbl", stsd + stbl_children)
    trak = box("trak", tkhd + box("mdia", mdhd + hdlr + box("minf", stbl)))
    mvhd = full_box("mvhd", 0, 0, struct.pack(">IIII", 0, 0, 1000, 0) + bytes(76) + b"\0\0\0\x08")
    return box("ftyp", b"isom\0\0\0\0") + box("moov", mvhd + trak)


def test_stz2_co64_and_several_chunks(tmp_path: Path) -> None:
    payload = b"AAABBBBBCC"  # samples of 3, 5 and 2 bytes: two in chunk 1, one in chunk 2
    stts = full_box("stts", 0, 0, struct.pack(">III", 1, 3, 100))
    stz2 = full_box("stz2", 0, 0, struct.pack(">BBBBI", 0, 0, 0, 8, 3) + bytes([3, 5, 2]))
    stsc = full_box("stsc", 0, 0, struct.pack(">IIIIIII", 2, 1, 2, 1, 2, 1, 1))
    head = _movie_bytes(stts + stz2 + stsc + full_box("co64", 0, 0, struct.pack(">IQQ", 2, 0, 0)))
    mdat_at = len(head) + 8
    co64 = full_box("co64", 0, 0, struct.pack(">IQQ", 2, mdat_at, mdat_at + 8))
    data = _movie_bytes(stts + stz2 + stsc + co64) + box("mdat", payload)
    path = tmp_path / "hand.mp4"
    path.write_bytes(data)
    track = read_movie(path).tracks[0]
    assert track.track_id == 7 and track.mime_format == MIME
    assert read_samples(path, track) == [b"AAA", b"BBBBB", b"CC"]
    np.testing.assert_allclose(track.presentation_s(), [0.0, 0.1, 0.2])


def test_errors_name_the_file_and_the_box(tmp_path: Path) -> None:
    text = tmp_path / "notes.mp4"
    text.write_text("not a video at all, just words")
    with pytest.raises(Mp4Error, match=r"notes\.mp4"):
        read_movie(text)
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    with pytest.raises(Mp4Error, match=r"empty\.mp4"):
        read_movie(empty)
    video = write_video(tmp_path / "v.mp4", n_frames=10)
    data = video.read_bytes()
    cut = tmp_path / "cut.mp4"
    moov = data.find(b"moov") - 4
    cut.write_bytes(data[: moov + 200] if moov > 0 else data[:200])
    with pytest.raises(Mp4Error, match=r"cut\.mp4: .*(box|moov)"):
        read_movie(cut)
    no_moov = tmp_path / "no_moov.mp4"
    no_moov.write_bytes(box("ftyp", b"isom\0\0\0\0") + box("free", b""))
    with pytest.raises(Mp4Error, match="no 'moov' box"):
        read_movie(no_moov)
