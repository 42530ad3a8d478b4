"""The original's 4-panel visualization of a converted frame, and its encoding as an mp4.

```
+---+---+
| A | B |    A: the image          B: depth, OpenCV's rainbow colormap
+---+---+
| C | D |    C: (A + B) / 2        D: occlusion depth, the bone colormap
+---+---+
```

Each panel has the dataset's (downscaled) resolution, so a frame is 2W x 2H (even,
as H.264 in yuv420p needs). Depth is normalised by the frame's largest finite depth;
pixels without depth are black. Interpolated frames get a 5-pixel orange border.
Arrays are BGR `uint8`, as OpenCV writes them.
"""

from __future__ import annotations

import logging
from fractions import Fraction
from pathlib import Path
from types import TracebackType

import cv2
import numpy as np
from numpy.typing import NDArray

logger = logging.getLogger(__name__)

ORANGE_BGR = (0, 128, 255)
"""RGB (255, 128, 0), the original's border colour for interpolated frames."""
BORDER_PX = 5

UInt8Image = NDArray[np.uint8]


def colorize_depth(
    depth_m: NDArray[np.float32], colormap: int, max_depth_m: float | None = None
) -> UInt8Image:
    """`depth_m` (H x W, `inf` = none) coloured with the OpenCV `colormap`, BGR, black where none.

    Depth is divided by `max_depth_m` (default: the largest finite depth), so 0 m is the
    colormap's start (red for `cv2.COLORMAP_RAINBOW`, black for `cv2.COLORMAP_BONE`).
    """
    finite = np.isfinite(depth_m)
    if max_depth_m is None:
        max_depth_m = float(depth_m[finite].max()) if finite.any() else 1.0
    max_depth_m = max(max_depth_m, 1e-6)
    normalised = np.where(finite, np.clip(depth_m / max_depth_m, 0.0, 1.0), 0.0)
    levels = np.round(normalised * 255).astype(np.uint8)
    colored = np.asarray(cv2.applyColorMap(levels, colormap), dtype=np.uint8)
    colored[~finite] = 0
    return colored


def four_panels(
    image: UInt8Image,
    depth_m: NDArray[np.float32] | None,
    occlusion_m: NDArray[np.float32] | None,
    *,
    interpolated: bool,
    max_depth_m: float | None = None,
    max_occlusion_m: float | None = None,
) -> UInt8Image:
    """The 2H x 2W visualization of one frame (see the module docstring).

    `image` is H x W x 3 BGR; `depth_m` and `occlusion_m` are H x W (metres, `inf` where
    none) or None (black panels).
    """
    h, w = image.shape[:2]
    out = np.zeros((2 * h, 2 * w, 3), dtype=np.uint8)
    out[:h, :w] = image
    if depth_m is not None:
        out[:h, w:] = colorize_depth(depth_m, cv2.COLORMAP_RAINBOW, max_depth_m)
    out[h:, :w] = out[:h, :w] // 2 + out[:h, w:] // 2
    if occlusion_m is not None:
        out[h:, w:] = colorize_depth(occlusion_m, cv2.COLORMAP_BONE, max_occlusion_m)
    if interpolated:
        b = BORDER_PX
        out[:b] = out[-b:] = ORANGE_BGR
        out[:, :b] = out[:, -b:] = ORANGE_BGR
    return out


class VideoWriter:
    """H.264 mp4 writer (PyAV, yuv420p) for BGR frames of one size.

    Use as a context manager; frames of another size than the first are resized to it.
    The container format is given explicitly, so `path` may have any suffix (e.g. a
    temporary name from `rdc.fsutil.atomic_path`).
    """

    def __init__(self, path: Path, fps: float, crf: int = 20) -> None:
        import av

        self.path = Path(path)
        self.fps = fps
        self.crf = crf
        self._container = av.open(str(self.path), mode="w", format="mp4")
        self._stream: object | None = None
        self._size: tuple[int, int] | None = None
        self.frames_written = 0

    def write(self, frame_bgr: UInt8Image) -> None:
        import av

        h, w = frame_bgr.shape[:2]
        if self._stream is None:
            if h % 2 or w % 2:
                raise ValueError(f"{frame_bgr.shape=} but H.264 in yuv420p needs an even size")
            rate = Fraction(self.fps).limit_denominator(1001)
            stream = self._container.add_stream("libx264", rate=rate)
            stream.width, stream.height = w, h
            stream.pix_fmt = "yuv420p"
            stream.options = {"crf": str(self.crf)}
            self._stream = stream
            self._size = (w, h)
        elif (w, h) != self._size:
            frame_bgr = np.asarray(
                cv2.resize(frame_bgr, self._size, interpolation=cv2.INTER_AREA), dtype=np.uint8
            )
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame_bgr), format="bgr24")
        for packet in self._stream.encode(frame):  # type: ignore[attr-defined]
            self._container.mux(packet)
        self.frames_written += 1

    def close(self) -> None:
        if self._stream is not None:
            for packet in self._stream.encode():  # type: ignore[attr-defined]
                self._container.mux(packet)
        self._container.close()

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
