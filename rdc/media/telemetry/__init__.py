"""Drone telemetry: the files drones write, read into one table of records per video
(docs/telemetry.md).

- `sources`: what step 3 calls (`read_telemetry`): the source of each video, tried in
  the order of `--metadata_source auto`; the common table (`Telemetry`) every source is
  read into; its records placed on the video's frames (`frames_from_telemetry`); the
  intrinsics (a calibration beside the video, the fields of view, a 35 mm focal length).
- `parrot`: Parrot (Anafi, Bebop 2, Disco) metadata records (v1, v2, v3, protobuf) and
  the session metadata, from the bytes of a Parrot MP4's timed-metadata track;
- `gpmf`: GoPro's GPMF payloads (a GoPro MP4's `gpmd` track): a camera's `GPS5`/`GPS9`,
  a Karma drone's `GLPI`/`GPRI` positions and `ATTD` attitude, on the video's timeline;
- `mp4`: the MP4 (ISO-BMFF) boxes: tracks, sample tables, untimed items (the Parrot
  and GoPro tracks' samples are found with it);
- `dji_srt`: DJI SRT sidecars, in their four forms, decided cue by cue (1 Hz HOME/GPS
  lines, the Matrice's latitude-first GPS lines, 1 Hz one line, per frame `[key: value]`
  fields), with cues without a fix or without any position kept;
- `pdraw`: the CSV of PDrAW's `vmeta-extract` (`--nw`), and positions integrated from
  the speed where GPS is lost.

Our own `<stem>_metadata.csv` is read by `rdc.media.metadata`; the command line that
writes a source's records as a CSV is `rdc.cli.telemetry`. The synthetic scenes' writers
of such files (an MP4 metadata track, Parrot records, GPMF payloads) are in `rdc.synthetic`.
"""
