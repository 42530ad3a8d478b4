"""Per video, a page to step through its dataset's frames: rdc's place for the ETH3D
DatasetInspector the original opened to look at each frame's ground truth over its image.

`report/videos/<WxH>_<stem>.html`, linked from the video's part of the report, shows a
frame's image (step 11's `.jpg`) and over it, switchable and with an opacity, the
ground-truth depth (its `.npy`, rainbow), the occlusion depth (step 10's raw map shrunk
like the dataset's, bone) and, when the run has a truth (a demo's or the report's
`--truth`), the per-pixel |relative error| against it; beside it the colour scale, the
share of pixels with a depth and the frame's `metadata.csv` row with its pose. A slider,
buttons and the keys step through the frames.

Each frame's layers are small files written beside the page (`<WxH>_<stem>/`: the image as
JPEG, the layers as PNG, transparent where there is no value), at most `MAX_WIDTH_PX`
wide and for at most `MAX_FRAMES` frames a video (evenly spread, first and last kept);
the page's script is inline and reads nothing else (no network, opened from disk).
"""

from __future__ import annotations

import json
import logging
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from rdc.dataset.io import depth_file, read_final_model
from rdc.dataset.video_frames import block_min_depth
from rdc.dataset.visualization import colorize_depth
from rdc.errors import RdcError
from rdc.formats.depth_maps import read_depth_map
from rdc.report.context import ReportContext
from rdc.report.density import depth_share, sampled
from rdc.report.html import STYLE, Markup, esc, join, tag
from rdc.report.panels import MIN_WIDTH_PX
from rdc.report.plots import safe_name
from rdc.report.scores import truth_folder
from rdc.report.video_data import INTERPOLATED, STATE_NAMES, FrameStates, VideoPaths, read_rows

logger = logging.getLogger(__name__)

FOLDER = "videos"
"""The viewers' folder in the report's."""
MAX_FRAMES = 100
"""Frames a viewer shows per video at most, evenly spread (each a few files to write)."""
MAX_WIDTH_PX = 480
"""Widest layer written, pixels: a wider dataset frame is shrunk by a whole factor."""
JPEG_QUALITY = 85
PNG_COMPRESSION = 3
"""zlib level of the layers' PNG files: fast to write, a little larger than 9's."""
OUTLIER = 0.05
"""|Relative error| above which a pixel is an outlier (`rdc.synthetic.evaluate`'s)."""
ERROR_TOP = 2 * OUTLIER
"""|Relative error| at the top of the error's colour scale (and above it)."""
LAYERS: dict[str, tuple[str, int]] = {
    "depth": ("ground-truth depth (m)", cv2.COLORMAP_RAINBOW),
    "occlusion": ("occlusion depth (m)", cv2.COLORMAP_BONE),
    "error": ("|relative error| against the truth", cv2.COLORMAP_TURBO),
}
"""Each layer: its name on the page and its OpenCV colour map (the visualization's for the
depth and the occlusion)."""
BLANK = "data:image/gif;base64,R0lGODlhAQABAIAAAAAAAP///yH5BAEAAAAALAAAAAABAAEAAAIBRAA7"
"""A transparent pixel: the overlay of a frame without the chosen layer."""

F32 = NDArray[np.float32]


@dataclass(frozen=True)
class Viewer:
    """A viewer written in the report folder."""

    page: str
    """Its path relative to the report folder."""
    frames: int
    """Frames it shows."""
    of: int
    """Frames of the dataset with an image."""
    layers: tuple[str, ...]
    """The layers some frame has (of `LAYERS`)."""


@dataclass(frozen=True)
class _Frame:
    """What one frame's files are made from."""

    index: int
    """Its row in `FrameStates`."""
    image: Path
    depth: Path | None
    occlusion: Path | None
    camera_size: tuple[int, int] | None
    truth: Path | None
    truth_size: tuple[int, int] | None


def _truth_video(ctx: ReportContext, stem: str) -> Any:
    """The truth of video `stem` (`rdc.synthetic.truth.VideoTruth`), or None."""
    if "viewer_truth" not in ctx.cache:
        scene = None
        folder = truth_folder(ctx)
        if folder is not None:
            from rdc.synthetic.truth import load_truth

            try:
                scene = load_truth(folder)
            except Exception as error:  # a damaged truth: no error layer, the rest shown
                logger.warning("report: no error layer, the truth %s: %s", folder, error)
        ctx.cache["viewer_truth"] = scene
    scene = ctx.cache["viewer_truth"]
    if scene is None or stem not in scene.video_stems:
        return None
    video = scene.video(stem)
    return video if video.has_depth else None


def _frames(ctx: ReportContext, video: VideoPaths, states: FrameStates) -> tuple[list[_Frame], int]:
    """The frames to show (`MAX_FRAMES` at most) and how many have an image."""
    with_image = [
        i for i, p in enumerate(states.image_paths) if p and video.dataset_frame(p).is_file()
    ]
    cameras = {}
    if video.models.final_model.is_dir():
        cameras = {
            name: (image.camera.width, image.camera.height)
            for name, image in read_final_model(video.models.final_model).items()
        }
    occlusion_folder = ctx.layout.raw.video_occlusion_depth(video.stem)
    truth = _truth_video(ctx, video.stem)
    frames = []
    for k in sampled(len(with_image), MAX_FRAMES):
        index = with_image[k]
        image_path = states.image_paths[index]
        npy = video.dataset_frame(image_path, ".npy")
        occlusion = depth_file(occlusion_folder, image_path) if image_path in cameras else None
        truth_npy = truth.depth_path(int(states.frames[index])) if truth is not None else None
        frames.append(
            _Frame(
                index,
                video.dataset_frame(image_path),
                npy if npy.is_file() else None,
                occlusion,
                cameras.get(image_path),
                truth_npy if truth_npy is not None and truth_npy.is_file() else None,
                (truth.camera.width, truth.camera.height) if truth is not None else None,
            )
        )
    return frames, len(with_image)


def _shrink(values: F32, factor: int, shape: tuple[int, int]) -> F32:
    """A map of the dataset's frame at the shown size: every `factor`-th pixel."""
    return np.ascontiguousarray(values[::factor, ::factor][: shape[0], : shape[1]])


def _to_frame(full: F32, size: tuple[int, int], shape: tuple[int, int]) -> F32 | None:
    """A full-resolution map (a camera's `size`) shrunk to the dataset's frame `shape` as the
    dataset's depth is (block minimum); None when the sizes do not match by a whole factor."""
    factor = size[0] // shape[1]
    if factor < 1 or size[1] // factor != shape[0]:
        return None
    return block_min_depth(full, factor)


def _range(values: F32) -> list[float] | None:
    finite = values[np.isfinite(values)]
    return [float(finite.min()), float(finite.max())] if finite.size else None


def _coloured(values: F32, colormap: int, low: float, high: float) -> NDArray[np.uint8]:
    """`values` from `low` to `high` in the colour map, BGRA, transparent where not finite."""
    bgr = colorize_depth((values - low).astype(np.float32), colormap, max(high - low, 1e-6))
    alpha = np.where(np.isfinite(values), 255, 0).astype(np.uint8)
    return np.dstack([bgr, alpha])


def _write(path: Path, image: NDArray[np.uint8]) -> None:
    options = (
        [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]
        if path.suffix == ".jpg"
        else [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION]
    )
    if not cv2.imwrite(str(path), image, options):
        raise OSError(f"could not write {path}")


def relative_error(depth: F32, truth: F32) -> F32:
    """|depth - truth| / truth where `depth` has a value; `inf` where the truth has none (the
    sky: always an outlier), NaN where `depth` has none."""
    has = np.isfinite(depth) & (depth > 0)
    true = np.isfinite(truth) & (truth > 0)
    error = np.full(depth.shape, np.nan, dtype=np.float32)
    both = has & true
    error[both] = np.abs(depth[both] - truth[both]) / truth[both]
    error[has & ~true] = np.inf
    return error


def _frame_files(
    frame: _Frame, states: FrameStates, rows: dict[str, dict[str, str]], out: Path, prefix: str
) -> dict[str, Any]:
    """Write one frame's files in `out / prefix`; its entry in the page's data."""
    read = cv2.imread(str(frame.image), cv2.IMREAD_COLOR)
    if read is None:
        raise OSError(f"cannot read {frame.image}")
    image = np.asarray(read, dtype=np.uint8)
    height, width = image.shape[:2]
    factor = -(-width // MAX_WIDTH_PX)
    shape = (height // factor, width // factor)
    if factor > 1:
        cropped = image[: shape[0] * factor, : shape[1] * factor]
        image = np.asarray(cv2.resize(cropped, shape[::-1], interpolation=cv2.INTER_AREA))
    number = int(states.frames[frame.index])
    image_path = states.image_paths[frame.index]
    name = f"{prefix}/{number:05d}"
    _write(out / f"{name}.jpg", image)
    entry: dict[str, Any] = {
        "frame": number,
        "state": STATE_NAMES[states.states[frame.index]],
        "image": f"{name}.jpg",
        "width": int(shape[1]),
    }
    maps: dict[str, F32] = {}
    if frame.depth is not None:
        depth = np.load(frame.depth).astype(np.float32)
        if depth.shape == (height, width):
            maps["depth"] = depth
            entry["share"] = depth_share(depth)
    if frame.occlusion is not None and frame.camera_size is not None:
        full = read_depth_map(frame.occlusion, *frame.camera_size)
        occlusion = _to_frame(full, frame.camera_size, (height, width))
        if occlusion is not None:
            maps["occlusion"] = occlusion
    if "depth" in maps and frame.truth is not None and frame.truth_size is not None:
        true_full = np.load(frame.truth).astype(np.float32)
        truth = _to_frame(true_full, frame.truth_size, (height, width))
        if truth is not None:
            error = relative_error(maps["depth"], truth)
            judged = error[~np.isnan(error)]
            if judged.size:
                compared = judged[np.isfinite(judged)]
                entry["error_median"] = float(np.median(compared)) if compared.size else None
                entry["outliers"] = float((judged > OUTLIER).mean())
            maps["error"] = np.where(np.isinf(error), np.float32(ERROR_TOP), error)
    for layer, values in maps.items():
        shown = _shrink(values, factor, shape)
        if layer == "error":
            low_high: list[float] | None = [0.0, ERROR_TOP]
            shown = np.where(np.isnan(shown), np.float32(np.inf), shown)
        else:
            low_high = _range(shown)
        if low_high is None:
            continue
        colour = _coloured(shown, LAYERS[layer][1], *low_high)
        _write(out / f"{name}_{layer}.png", colour)
        entry[layer] = f"{name}_{layer}.png"
        entry[f"{layer}_range"] = low_high
    entry["rows"] = _metadata(rows.get(image_path), image_path, entry)
    return entry


def _guarded(
    frame: _Frame, states: FrameStates, rows: dict[str, dict[str, str]], out: Path, prefix: str
) -> dict[str, Any] | None:
    """`_frame_files`, or None (logged) for a frame whose files cannot be read."""
    try:
        return _frame_files(frame, states, rows, out, prefix)
    except (OSError, ValueError, RdcError) as error:
        logger.warning("report: frame %s left out of the viewer: %s", frame.image, error)
        return None


def _metadata(row: dict[str, str] | None, image_path: str, entry: dict[str, Any]) -> list[Any]:
    """The frame's lines of the page's table: its `metadata.csv` row (the pose as a position
    and a rotation), and what its layers hold."""
    lines: list[list[str]] = [["state", entry["state"]]]
    if entry["state"] == STATE_NAMES[INTERPOLATED]:
        lines.append(["depth", "none: an interpolated pose's depth is not trusted"])
    if "share" in entry:
        lines.append(["pixels with ground truth", f"{100 * entry['share']:.1f} %"])
    for layer in ("depth", "occlusion"):
        if f"{layer}_range" in entry:
            low, high = entry[f"{layer}_range"]
            lines.append([f"{layer} range", f"{low:.2f} to {high:.2f} m"])
    if entry.get("error_median") is not None:
        lines.append(["median |relative error|", f"{100 * entry['error_median']:.2f} %"])
    if "outliers" in entry:
        outliers = f"{100 * entry['outliers']:.2f} %"
        lines.append([f"outliers (> {100 * OUTLIER:.0f} % off)", outliers])
    if row is None:
        return [*lines, ["image_path", image_path]]
    pose = [row.get(f"pose{r}{c}", "") for r in range(3) for c in range(4)]
    for key, value in row.items():
        if not key.startswith("pose"):
            lines.append([key, value])
    try:
        matrix = np.array([float(v) for v in pose]).reshape(3, 4)
    except ValueError:
        matrix = np.full((3, 4), np.nan)
    if np.isfinite(matrix).all():
        from rdc.frames import rotation_angle_deg

        position = ", ".join(f"{v:.3f}" for v in matrix[:, 3])
        angle = float(rotation_angle_deg(np.eye(3), matrix[:, :3]))
        lines.append(["position (m, first localized camera's axes)", position])
        lines.append(["rotation from that camera", f"{angle:.2f} degrees"])
        lines.append(["pose [R | t]", " / ".join(" ".join(f"{v:.4f}" for v in r) for r in matrix)])
    else:
        lines.append(["pose", "none (not localized)"])
    return lines


def write_viewer(ctx: ReportContext, video: VideoPaths, states: FrameStates) -> Viewer | None:
    """Write the viewer of `video` in `ctx.out / FOLDER`; None without a dataset frame."""
    if not video.dataset.is_dir():
        return None
    frames, with_image = _frames(ctx, video, states)
    if not frames:
        return None
    folder = ctx.out / FOLDER
    prefix = safe_name(f"{video.resolution}_{video.stem}")
    (folder / prefix).mkdir(parents=True, exist_ok=True)
    rows = {r.get("image_path", ""): r for r in read_rows(video.dataset / "metadata.csv")}
    workers = max(1, min(4, os.cpu_count() or 1))
    with ThreadPoolExecutor(workers) as pool:  # OpenCV, NumPy and zlib let go of the GIL
        made = list(pool.map(lambda f: _guarded(f, states, rows, folder, prefix), frames))
    entries = [entry for entry in made if entry is not None]
    if not entries:
        raise OSError(f"none of the {len(frames)} frames of {video.dataset} could be shown")
    if len(entries) < len(made):
        logger.warning(
            "report: %d of the %d frames of %s left out of its viewer (see the warnings above)",
            len(made) - len(entries),
            len(made),
            video.key,
        )
    layers = tuple(layer for layer in LAYERS if any(layer in e for e in entries))
    for layer in layers:
        strip = np.tile(np.arange(256, dtype=np.uint8), (16, 1))
        bar = np.asarray(cv2.applyColorMap(strip, LAYERS[layer][1]), dtype=np.uint8)
        _write(folder / f"scale_{layer}.png", bar)
    page = f"{FOLDER}/{prefix}.html"
    back = f"../index.html#video-{safe_name(video.key)}"
    html = _page(video.key, entries, with_image, layers, back)
    (ctx.out / page).write_text(html, encoding="utf-8")
    return Viewer(page, len(entries), with_image, layers)


VIEWER_STYLE = """
.controls { display: flex; flex-wrap: wrap; align-items: center; gap: 0.4em 1em;
  margin: 0.8em 0; } .controls input[type=range]#slider { width: 28em; }
.viewer { display: flex; flex-wrap: wrap; gap: 1.5em; align-items: flex-start; }
.stage { position: relative; line-height: 0; border: 5px solid transparent; }
.stage.interpolated { border-color: rgb(255, 128, 0); }
.stage img { border: 0; max-width: none; image-rendering: pixelated; }
.stage img#overlay { position: absolute; left: 0; top: 0; width: 100%; height: 100%; }
.scale img { width: 256px; height: 16px; display: block; }
.scale .ends { display: flex; justify-content: space-between; width: 256px; }
.side { flex: 1 1 24em; min-width: 18em; max-width: 46em; }
#frame-info td { overflow-wrap: anywhere; } #frame-info td:first-child { color: #57606a; }
"""

SCRIPT = """
"use strict";
const frames = JSON.parse(document.getElementById("frames-data").textContent);
const $ = (id) => document.getElementById(id);
const slider = $("slider"), image = $("frame-image"), overlay = $("overlay");
const names = JSON.parse($("layer-names").textContent);
const BLANK = overlay.getAttribute("src");
let index = 0;
function layer() {
  const chosen = document.querySelector("input[name=layer]:checked");
  return chosen ? chosen.value : "none";
}
function row(table, key, value) {
  const tr = table.insertRow();
  tr.insertCell().textContent = key;
  tr.insertCell().textContent = value;
}
function show(next) {
  index = Math.max(0, Math.min(frames.length - 1, next));
  const f = frames[index], chosen = layer();
  slider.value = index;
  image.src = f.image;
  image.alt = "frame " + f.frame;
  $("stage").classList.toggle("interpolated", f.state === "interpolated");
  overlay.src = chosen !== "none" && f[chosen] ? f[chosen] : BLANK;
  overlay.style.opacity = Number($("opacity").value) / 100;
  $("position").textContent = "frame " + f.frame + " (" + (index + 1) + " of " +
    frames.length + ")";
  const scale = $("scale");
  if (chosen !== "none" && f[chosen]) {
    const range = f[chosen + "_range"], error = chosen === "error";
    const label = (v) => error ? (100 * v).toFixed(0) + " %" : v.toFixed(1) + " m";
    scale.hidden = false;
    $("scale-bar").src = "scale_" + chosen + ".png";
    $("scale-name").textContent = names[chosen];
    $("scale-low").textContent = label(range[0]);
    $("scale-high").textContent = (error ? "\\u2265 " : "") + label(range[1]);
    $("no-layer").textContent = "";
  } else {
    scale.hidden = true;
    $("no-layer").textContent = chosen === "none" ? "" : "This frame has no " + names[chosen] + ".";
  }
  const table = $("frame-info");
  table.replaceChildren();
  for (const [key, value] of f.rows) row(table, key, value);
}
slider.addEventListener("input", () => show(Number(slider.value)));
$("previous").addEventListener("click", () => show(index - 1));
$("next").addEventListener("click", () => show(index + 1));
$("opacity").addEventListener("input", () => show(index));
for (const radio of document.querySelectorAll("input[name=layer]")) {
  radio.addEventListener("change", () => show(index));
}
const keys = {d: "depth", o: "occlusion", e: "error", n: "none"};
document.addEventListener("keydown", (event) => {
  if (event.altKey || event.ctrlKey || event.metaKey) return;
  const onSlider = event.target === slider;
  if ((event.key === "ArrowRight" || event.key === "PageDown") && !onSlider) show(index + 1);
  else if ((event.key === "ArrowLeft" || event.key === "PageUp") && !onSlider) show(index - 1);
  else if (event.key === "Home" && !onSlider) show(0);
  else if (event.key === "End" && !onSlider) show(frames.length - 1);
  else if (keys[event.key]) {
    const radio = document.querySelector("input[name=layer][value=" + keys[event.key] + "]");
    if (radio && !radio.disabled) { radio.checked = true; show(index); }
  } else return;
  event.preventDefault();
});
show(0);
"""


def _json(value: object) -> Markup:
    """`value` as JSON text safe inside a `<script>` element."""
    return Markup(json.dumps(value, separators=(",", ":")).replace("</", "<\\/"))


def _page(
    key: str, entries: list[dict[str, Any]], of: int, layers: tuple[str, ...], back: str
) -> str:
    first = entries[0]
    width = max(first["width"], -(-MIN_WIDTH_PX // first["width"]) * first["width"])
    default = "depth" if "depth" in layers else "none"
    radios = [
        tag(
            "label",
            Markup(
                f'<input type="radio" name="layer" value="{esc(value)}"'
                + (" checked" if value == default else "")
                + ("" if value == "none" or value in layers else " disabled")
                + f"> {esc(text)}"
            ),
        )
        for value, text in [("none", "image only"), *((k, v[0]) for k, v in LAYERS.items())]
    ]
    shown = (
        f"all {len(entries)} frames with an image"
        if len(entries) == of
        else f"{len(entries)} of its {of} frames with an image, evenly spread (at most "
        f"{MAX_FRAMES} a video)"
    )
    intro = tag(
        "p",
        f"The dataset's frames of {key}: {shown}. Over each image, the layer chosen: the "
        "ground-truth depth (rainbow, red near), the occlusion depth (dark near, light far), "
        "each coloured from its smallest to its largest value in the frame, or the "
        f"|relative error| against the truth (0 to {100 * ERROR_TOP:.0f} %, pixels on the "
        "truth's sky at the top); transparent where the layer has no value. An orange border "
        "marks an interpolated pose. Keys: left and right arrows (or the slider) step, Home "
        "and End go to the ends, d, o, e and n choose the layer.",
        class_="caption",
    )
    controls = tag(
        "div",
        join(
            [
                Markup('<button id="previous" type="button">&#9664; previous</button>'),
                Markup(
                    f'<input id="slider" type="range" min="0" max="{len(entries) - 1}" '
                    'value="0" aria-label="frame">'
                ),
                Markup('<button id="next" type="button">next &#9654;</button>'),
                tag("span", "", id="position", class_="nowrap"),
            ]
        ),
        class_="controls",
    )
    layer_controls = tag(
        "div",
        join(
            [
                *radios,
                Markup(
                    '<label>opacity <input id="opacity" type="range" min="0" max="100" '
                    'value="70"></label>'
                ),
            ]
        ),
        class_="controls",
    )
    stage = tag(
        "div",
        Markup(
            f'<img id="frame-image" src="{esc(first["image"])}" alt="frame {first["frame"]}" '
            f'width="{width}">'
            f'<img id="overlay" src="{BLANK}" alt="">'
        ),
        id="stage",
        class_="stage",
    )
    scale = tag(
        "div",
        Markup(
            '<img id="scale-bar" src="'
            + esc(f"scale_{layers[0]}.png" if layers else BLANK)
            + '" alt="colour scale">'
            + '<div class="ends"><span id="scale-low"></span><span id="scale-high"></span></div>'
            + '<p id="scale-name" class="caption"></p>'
        ),
        id="scale",
        class_="scale",
    )
    side = tag(
        "div",
        Markup(
            scale
            + tag("p", "", id="no-layer", class_="missing")
            + Markup('<table id="frame-info"></table>')
        ),
        class_="side",
    )
    names = {k: v[0] for k, v in LAYERS.items()}
    body = join(
        [
            tag("nav", tag("a", "back to the report", href=back)),
            tag("h1", f"{key}: every frame"),
            intro,
            controls,
            layer_controls,
            tag("div", Markup(stage + side), class_="viewer"),
            Markup(f'<script type="application/json" id="frames-data">{_json(entries)}</script>'),
            Markup(f'<script type="application/json" id="layer-names">{_json(names)}</script>'),
            Markup(f"<script>{SCRIPT}</script>"),
        ],
        "\n",
    )
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        '<link rel="icon" href="data:,">\n'
        f"<title>{esc(f'rdc viewer: {key}')}</title>\n<style>{STYLE}{VIEWER_STYLE}</style>\n"
        f"</head>\n<body>\n{body}\n</body>\n</html>\n"
    )
