"""The network sky detector: an ENet-style segmentation network (torch, optional).

ENet (Paszke et al., 2016) is a small encoder-decoder for real-time semantic
segmentation: an initial block (a strided 3x3 convolution beside a max-pool),
bottleneck blocks (1x1 projection, a regular, dilated or asymmetric 5x1/1x5
convolution, 1x1 expansion, spatial dropout, residual), two down-sampling
stages keeping their max-pool indices for the two up-sampling stages, and a
transposed convolution back to full size. Its classes are Cityscapes' 19
training classes, `CITYSCAPES_CLASSES`, 'sky' among them.

A checkpoint is a `torch.save`d dict: `{"state_dict": ..., "num_classes": 19,
"sky_class": 10, "width": 1.0, "input_width": 512}` (`save_checkpoint`); a dict
with only `state_dict`, or a bare state dict, is read too, the class count
taken from the last layer (with 20 classes, the original's list with 'unlabeled'
first, sky is 11). `train_sky_network` fits one on images with known sky, for
tests and fine-tuning. Images go in as RGB in [0, 1], resized to `input_width`
pixels wide (a multiple of 8 high), and the class map is resized back.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from rdc.errors import RdcError

try:
    import torch
    import torch.nn.functional as F
    from torch import nn
except ImportError as _error:  # torch is optional: `pip install torch`
    raise RdcError(
        "the network sky detector needs torch, which is not installed",
        fix="pip install torch (the CPU wheel is enough), or use --method classical",
    ) from _error

logger = logging.getLogger(__name__)

CITYSCAPES_CLASSES = (
    "road", "sidewalk", "building", "wall", "fence", "pole", "traffic_light",
    "traffic_sign", "vegetation", "terrain", "sky", "person", "rider", "car",
    "truck", "bus", "train", "motorcycle", "bicycle",
)  # fmt: skip
SKY_CLASS = CITYSCAPES_CLASSES.index("sky")
CHECKPOINT_FORMAT = "rdc-enet-1"


class _InitialBlock(nn.Module):
    def __init__(self, out_channels: int):
        super().__init__()
        self.conv = nn.Conv2d(3, out_channels - 3, 3, stride=2, padding=1, bias=False)
        self.pool = nn.MaxPool2d(3, stride=2, padding=1)
        self.norm = nn.BatchNorm2d(out_channels)
        self.act = nn.PReLU(out_channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.norm(torch.cat([self.conv(x), self.pool(x)], dim=1)))


class _Bottleneck(nn.Module):
    """Regular, dilated or asymmetric bottleneck with a residual connection."""

    def __init__(
        self, channels: int, *, dilation: int = 1, asymmetric: bool = False, dropout: float = 0.1
    ):
        super().__init__()
        inner = max(channels // 4, 1)
        if asymmetric:
            middle: nn.Module = nn.Sequential(
                nn.Conv2d(inner, inner, (5, 1), padding=(2, 0), bias=False),
                nn.Conv2d(inner, inner, (1, 5), padding=(0, 2), bias=False),
            )
        else:
            middle = nn.Conv2d(inner, inner, 3, padding=dilation, dilation=dilation, bias=False)
        self.branch = nn.Sequential(
            nn.Conv2d(channels, inner, 1, bias=False),
            nn.BatchNorm2d(inner),
            nn.PReLU(inner),
            middle,
            nn.BatchNorm2d(inner),
            nn.PReLU(inner),
            nn.Conv2d(inner, channels, 1, bias=False),
            nn.BatchNorm2d(channels),
            nn.Dropout2d(dropout),
        )
        self.act = nn.PReLU(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(x + self.branch(x))


class _Down(nn.Module):
    """Down-sampling bottleneck: max-pool (indices kept) and zero-padded channels on the
    main path, a strided 2x2 projection on the branch."""

    def __init__(self, in_channels: int, out_channels: int, dropout: float):
        super().__init__()
        inner = max(in_channels // 4, 1)
        self.pool = nn.MaxPool2d(2, stride=2, return_indices=True)
        self.branch = nn.Sequential(
            nn.Conv2d(in_channels, inner, 2, stride=2, bias=False),
            nn.BatchNorm2d(inner),
            nn.PReLU(inner),
            nn.Conv2d(inner, inner, 3, padding=1, bias=False),
            nn.BatchNorm2d(inner),
            nn.PReLU(inner),
            nn.Conv2d(inner, out_channels, 1, bias=False),
            nn.BatchNorm2d(out_channels),
            nn.Dropout2d(dropout),
        )
        self.extra = out_channels - in_channels
        self.act = nn.PReLU(out_channels)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        main, indices = self.pool(x)
        if self.extra > 0:
            main = F.pad(main, (0, 0, 0, 0, 0, self.extra))
        return self.act(main + self.branch(x)), indices


class _Up(nn.Module):
    """Up-sampling bottleneck: 1x1 convolution and max-unpool on the main path, a
    transposed convolution on the branch."""

    def __init__(self, in_channels: int, out_channels: int, dropout: float):
        super().__init__()
        inner = max(in_channels // 4, 1)
        self.main = nn.Sequential(
            nn.Conv2d(in_channels, out_channels, 1, bias=False), nn.BatchNorm2d(out_channels)
        )
        self.unpool = nn.MaxUnpool2d(2)
        self.branch = nn.Sequential(
            nn.Conv2d(in_channels, inner, 1, bias=False),
            nn.BatchNorm2d(inner),
            nn.PReLU(inner),
            nn.ConvTranspose2d(inner, inner, 2, stride=2, bias=False),
            nn.BatchNorm2d(inner),
            nn.PReLU(inner),
            nn.Conv2d(inner, out_channels, 1, bias=False),
            nn.BatchNorm2d(out_channels),
            nn.Dropout2d(dropout),
        )
        self.act = nn.PReLU(out_channels)

    def forward(self, x: torch.Tensor, indices: torch.Tensor) -> torch.Tensor:
        main = self.unpool(self.main(x), indices)
        return self.act(main + self.branch(x))


class ENet(nn.Module):
    """ENet for `num_classes` classes; `width` scales the channels (1.0: 16, 64, 128)."""

    def __init__(self, num_classes: int = len(CITYSCAPES_CLASSES), width: float = 1.0):
        super().__init__()
        c1, c2, c3 = (max(4, round(c * width)) for c in (16, 64, 128))
        self.initial = _InitialBlock(c1)
        self.down1 = _Down(c1, c2, 0.01)
        self.stage1 = nn.Sequential(*[_Bottleneck(c2, dropout=0.01) for _ in range(4)])
        self.down2 = _Down(c2, c3, 0.1)
        pattern = [
            {"dilation": 1},
            {"dilation": 2},
            {"asymmetric": True},
            {"dilation": 4},
            {"dilation": 1},
            {"dilation": 8},
            {"asymmetric": True},
            {"dilation": 16},
        ]
        self.stage2 = nn.Sequential(*[_Bottleneck(c3, **p) for p in pattern])  # type: ignore[arg-type]
        self.stage3 = nn.Sequential(*[_Bottleneck(c3, **p) for p in pattern])  # type: ignore[arg-type]
        self.up1 = _Up(c3, c2, 0.1)
        self.stage4 = nn.Sequential(_Bottleneck(c2), _Bottleneck(c2))
        self.up2 = _Up(c2, c1, 0.1)
        self.stage5 = _Bottleneck(c1)
        self.classifier = nn.ConvTranspose2d(
            c1, num_classes, 3, stride=2, padding=1, output_padding=1
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """`(B, 3, H, W)` RGB in [0, 1] (H, W multiples of 8) to `(B, classes, H, W)` logits."""
        x = self.initial(x)
        x, indices1 = self.down1(x)
        x = self.stage1(x)
        x, indices2 = self.down2(x)
        x = self.stage3(self.stage2(x))
        x = self.stage4(self.up1(x, indices2))
        x = self.stage5(self.up2(x, indices1))
        logits: torch.Tensor = self.classifier(x)
        return logits


def _input_size(height: int, width: int, input_width: int) -> tuple[int, int]:
    """(H, W) of the network input: `input_width` wide (multiple of 8), same aspect."""
    w = max(8, round(input_width / 8) * 8)
    h = max(8, round(height * w / width / 8) * 8)
    return h, w


def to_input(images_rgb: npt.NDArray[np.uint8], input_width: int) -> torch.Tensor:
    """`(B, H, W, 3)` uint8 RGB to the `(B, 3, h, w)` float input (area-resized)."""
    tensor = torch.from_numpy(np.ascontiguousarray(images_rgb)).permute(0, 3, 1, 2).float() / 255
    size = _input_size(images_rgb.shape[1], images_rgb.shape[2], input_width)
    return F.interpolate(tensor, size=size, mode="area")


@dataclass
class SkyNetwork:
    """A loaded network and how to use it."""

    model: ENet
    sky_class: int = SKY_CLASS
    input_width: int = 512

    @classmethod
    def load(cls, path: Path | str) -> SkyNetwork:
        """Read a checkpoint (module docstring). Raises `RdcError` when it is not one."""
        path = Path(path)
        if not path.is_file():
            raise RdcError(
                "no such checkpoint", path=path, fix="give --model_path a checkpoint file"
            )
        try:
            data: Any = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as error:  # torch raises pickle, zip and runtime errors
            raise RdcError(
                f"not a torch checkpoint: {type(error).__name__}: {error}",
                path=path,
                fix="give a file written by torch.save (see rdc.media.sky_network)",
            ) from error
        state = data.get("state_dict", data) if isinstance(data, dict) else None
        if not isinstance(state, dict) or "classifier.weight" not in state:
            raise RdcError(
                "this checkpoint is not an rdc ENet state dict (no classifier.weight)",
                path=path,
                fix="save the state_dict of rdc.media.sky_network.ENet (save_checkpoint)",
            )
        num_classes = int(state["classifier.weight"].shape[1])
        default_sky = 11 if num_classes == 20 else SKY_CLASS
        meta = data if "state_dict" in data else {}
        width = float(meta.get("width", state["initial.norm.weight"].shape[0] / 16))
        model = ENet(num_classes, width)
        try:
            model.load_state_dict(state)
        except RuntimeError as error:
            raise RdcError(
                f"the checkpoint does not fit the network: {str(error).splitlines()[0]}",
                path=path,
                fix="save the state_dict of rdc.media.sky_network.ENet (save_checkpoint)",
            ) from error
        model.eval()
        return cls(
            model, int(meta.get("sky_class", default_sky)), int(meta.get("input_width", 512))
        )

    @torch.no_grad()
    def detect(self, images_rgb: npt.NDArray[np.uint8]) -> npt.NDArray[np.bool_]:
        """`(B, H, W)` True on the sky of `(B, H, W, 3)` uint8 RGB images."""
        batch = to_input(images_rgb, self.input_width)
        classes = self.model(batch).argmax(dim=1, keepdim=True).float()
        size = images_rgb.shape[1:3]
        full = F.interpolate(classes, size=size, mode="nearest")[:, 0]
        return np.asarray(full.numpy() == self.sky_class)


def save_checkpoint(network: SkyNetwork, path: Path) -> Path:
    """Write `network` as a checkpoint `SkyNetwork.load` reads."""
    num_classes = int(network.model.classifier.weight.shape[1])
    width = network.model.initial.norm.weight.shape[0] / 16
    torch.save(
        {
            "format": CHECKPOINT_FORMAT,
            "state_dict": network.model.state_dict(),
            "num_classes": num_classes,
            "sky_class": network.sky_class,
            "width": float(width),
            "input_width": network.input_width,
        },
        path,
    )
    return path


def train_sky_network(
    images_rgb: Sequence[npt.NDArray[np.uint8]],
    sky: Sequence[npt.NDArray[np.bool_]],
    *,
    steps: int = 50,
    batch_size: int = 4,
    width: float = 0.5,
    input_width: int = 128,
    learning_rate: float = 5e-3,
    other_class: int = CITYSCAPES_CLASSES.index("building"),
    seed: int = 0,
) -> SkyNetwork:
    """Fit an ENet on images whose sky is known (everything else as `other_class`).

    For tests and fine-tuning, not for training from scratch on real data.
    """
    torch.manual_seed(seed)
    generator = np.random.default_rng(seed)
    model = ENet(len(CITYSCAPES_CLASSES), width)
    optimiser = torch.optim.Adam(model.parameters(), lr=learning_rate)
    stack = np.stack(images_rgb)
    inputs = to_input(stack, input_width)
    labels = np.where(np.stack(sky), SKY_CLASS, other_class).astype(np.float32)
    target = F.interpolate(
        torch.from_numpy(labels)[:, None], size=inputs.shape[-2:], mode="nearest"
    )[:, 0].long()
    model.train()
    for step in range(steps):
        pick = generator.choice(len(inputs), size=min(batch_size, len(inputs)), replace=False)
        loss = F.cross_entropy(model(inputs[pick]), target[pick])
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        if step % 10 == 0 or step == steps - 1:
            logger.debug("sky network step %d: loss %.4f", step, float(loss.detach()))
    model.eval()
    return SkyNetwork(model, SKY_CLASS, input_width)
