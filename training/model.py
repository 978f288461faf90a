"""The landmark detector: a small single-stage, anchor-free CNN, written in plain torch.

Read top to bottom: the config, the blocks, the backbone, the neck, the head, the model.

Design, for boxes precise to the pixel (a 2 % error in box height is a 2 % error in range):

* Three output maps at strides 8, 16 and 32: stride 8 keeps small and distant landmarks; a fourth at
  stride 4 (``strides=(4, 8, 16, 32)``, the FPN's top-down path carried one level further) is an option
  for landmarks a few pixels tall, at about four times the anchor points.
* Anchor-free: every cell of every map is an anchor *point*; it predicts its distances to the four
  box edges, each as a distribution over ``reg_max`` bins (distribution focal loss, DFL). The
  expected value of the distribution gives sub-pixel edges, and each edge is learned on its own,
  so an occluded bottom edge does not drag the top edge with it.
* A decoupled head: separate convolutions for box and class, which do not fight over features.
* Output in one raw tensor ``(B, N, 4 * reg_max + C)``; its layout and decoding are documented in
  :mod:`workbench.core.detection.decode` (numpy, with the strides and the default ``reg_max``) and
  mirrored by :func:`decode_raw_torch` here.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import torch
import torch.nn.functional as F
from torch import nn

from workbench.core.detection.decode import REG_MAX, STRIDES

# --------------------------------------------------------------------------------------------
# Config
# --------------------------------------------------------------------------------------------

HEAD_STRIDES = (STRIDES, (4, *STRIDES))  # the output maps a model may have: 8-32, or 4-32


@dataclass(frozen=True)
class DetectorConfig:
    """Everything that defines the architecture (stored in every checkpoint).

    ``widths`` are the channels of the stem (stride 4) and of the stages at strides 4, 8, 16 and
    32; ``depths`` the number of 3x3 convolutions of the stage at stride 4 and the number of
    residual bottlenecks in the stages at strides 8, 16 and 32; ``strides`` the output maps, one of
    :data:`HEAD_STRIDES`.
    """

    num_classes: int = 10
    widths: tuple[int, int, int, int, int] = (24, 32, 64, 96, 192)
    depths: tuple[int, int, int, int] = (1, 1, 1, 1)
    neck_depth: int = 1
    head_width: int = 48
    reg_max: int = REG_MAX
    strides: tuple[int, ...] = STRIDES

    def __post_init__(self) -> None:
        if self.num_classes < 1:
            raise ValueError(f"num_classes must be at least 1. Got {self.num_classes} instead.")
        if len(self.widths) != 5 or len(self.depths) != 4:
            raise ValueError(
                f"widths must have 5 and depths 4 entries. Got {self.widths}, {self.depths} instead."
            )
        if self.reg_max < 2:
            raise ValueError(f"reg_max must be at least 2. Got {self.reg_max} instead.")
        if tuple(self.strides) not in HEAD_STRIDES:
            raise ValueError(f"strides must be one of {', '.join(map(str, HEAD_STRIDES))}. "
                             f"Got {self.strides} instead.")

    @property
    def num_outputs(self) -> int:
        """Channels per anchor row of the raw output: ``4 * reg_max + num_classes``."""
        return 4 * self.reg_max + self.num_classes

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> DetectorConfig:
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown model config keys {unknown}; valid keys: {sorted(names)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


# Named sizes. "s" is the default: 1.35 M parameters, 0.43 GMAC per 320x320 image (its training speed on
# a CPU: benchmarks/RESULTS.md). "n" is a tiny one for tests
# and quick runs, "m" a larger one for a GPU.
MODEL_SIZES: dict[str, dict] = {
    "n": dict(widths=(16, 16, 32, 48, 96), depths=(1, 1, 1, 1), head_width=32),
    "s": dict(widths=(24, 32, 64, 96, 192), depths=(1, 1, 1, 1), head_width=48),
    "m": dict(widths=(32, 48, 96, 160, 256), depths=(1, 2, 2, 1), head_width=64),
}


# --------------------------------------------------------------------------------------------
# Blocks
# --------------------------------------------------------------------------------------------


class ConvBNAct(nn.Module):
    """Conv -> BatchNorm -> SiLU; ``stride=2`` halves the map."""

    def __init__(
        self, c_in: int, c_out: int, k: int = 3, stride: int = 1, padding: int | None = None
    ) -> None:
        super().__init__()
        self.conv = nn.Conv2d(
            c_in, c_out, k, stride, padding=k // 2 if padding is None else padding, bias=False
        )
        self.bn = nn.BatchNorm2d(c_out, eps=1e-3, momentum=0.03)
        # not in place: autograd would clone every activation to keep the input SiLU's gradient
        # needs (profiled: a tenth of a training step spent copying)
        self.act = nn.SiLU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(self.conv(x)))  # (B, c_in, H, W) -> (B, c_out, H/s, W/s)


class Bottleneck(nn.Module):
    """Two 3x3 convolutions with a residual connection."""

    def __init__(self, c: int) -> None:
        super().__init__()
        self.cv1 = ConvBNAct(c, c, 3)
        self.cv2 = ConvBNAct(c, c, 3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.cv2(self.cv1(x))  # (B, c, H, W)


class DWConv(nn.Module):
    """Depthwise-separable convolution: a 3x3 per-channel conv then a 1x1 mix (a tenth of the work)."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.dw = ConvBNAct(c_in, c_in, 3)
        self.dw.conv = nn.Conv2d(c_in, c_in, 3, 1, padding=1, groups=c_in, bias=False)
        self.pw = ConvBNAct(c_in, c_out, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.pw(self.dw(x))  # (B, c_in, H, W) -> (B, c_out, H, W)


class CSPBlock(nn.Module):
    """Cross-stage partial block (as YOLOv8's C2f): split, chain bottlenecks, concatenate every step.

    The concatenation keeps the shallow, well-localised features next to the deep ones.
    """

    def __init__(self, c_in: int, c_out: int, n: int = 1) -> None:
        super().__init__()
        self.h = c_out // 2
        self.cv1 = ConvBNAct(c_in, 2 * self.h, 1)
        self.blocks = nn.ModuleList(Bottleneck(self.h) for _ in range(n))
        self.cv2 = ConvBNAct((2 + n) * self.h, c_out, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        parts = list(self.cv1(x).chunk(2, dim=1))  # 2 x (B, h, H, W)
        for block in self.blocks:
            parts.append(block(parts[-1]))
        return self.cv2(torch.cat(parts, dim=1))  # (B, (2 + n) * h, H, W) -> (B, c_out, H, W)


class SPPF(nn.Module):
    """Spatial pyramid pooling (fast): three chained 5x5 max-pools widen the receptive field cheaply."""

    def __init__(self, c: int) -> None:
        super().__init__()
        self.cv1 = ConvBNAct(c, c // 2, 1)
        self.pool = nn.MaxPool2d(5, stride=1, padding=2)
        self.cv2 = ConvBNAct(c // 2 * 4, c, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = [self.cv1(x)]
        for _ in range(3):
            y.append(self.pool(y[-1]))
        return self.cv2(torch.cat(y, dim=1))  # (B, c, H, W)


# --------------------------------------------------------------------------------------------
# Backbone, neck, head
# --------------------------------------------------------------------------------------------


class Backbone(nn.Module):
    """Image -> feature maps at strides 4, 8, 16 and 32."""

    def __init__(self, cfg: DetectorConfig) -> None:
        super().__init__()
        w, d = cfg.widths, cfg.depths
        # A 4x4 "patchify" stem (as ConvNeXt's) straight to stride 4: full-resolution maps are the
        # costliest part of a small CNN on a CPU (memory-bound), and a patch conv loses no pixel.
        self.stem = ConvBNAct(3, w[0], 4, 4, padding=0)  # stride 4
        self.stage4 = nn.Sequential(*(ConvBNAct(w[0] if i == 0 else w[1], w[1], 3) for i in range(d[0])))
        self.stage8 = nn.Sequential(ConvBNAct(w[1], w[2], 3, 2), CSPBlock(w[2], w[2], d[1]))
        self.stage16 = nn.Sequential(ConvBNAct(w[2], w[3], 3, 2), CSPBlock(w[3], w[3], d[2]))
        self.stage32 = nn.Sequential(ConvBNAct(w[3], w[4], 3, 2), CSPBlock(w[4], w[4], d[3]), SPPF(w[4]))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        p2 = self.stage4(self.stem(x))  # (B, w0, S/4, S/4) -> (B, w1, S/4, S/4)
        p3 = self.stage8(p2)  # (B, w2, S/8, S/8)
        p4 = self.stage16(p3)  # (B, w3, S/16, S/16)
        p5 = self.stage32(p4)  # (B, w4, S/32, S/32)
        return p2, p3, p4, p5


class Neck(nn.Module):
    """Path aggregation (FPN top-down, then bottom-up): every output map sees coarse and fine features.
    With a stride-4 map the top-down path goes one level further (``td2``), as YOLOv8-p2's does."""

    def __init__(self, cfg: DetectorConfig) -> None:
        super().__init__()
        _, c2, c3, c4, c5 = cfg.widths
        n = cfg.neck_depth
        self.td2 = CSPBlock(c3 + c2, c2, n) if 4 in cfg.strides else None
        self.td4 = CSPBlock(c5 + c4, c4, n)
        self.td3 = CSPBlock(c4 + c3, c3, n)
        self.down3 = ConvBNAct(c3, c3, 3, 2)
        self.bu4 = CSPBlock(c3 + c4, c4, n)
        self.down4 = ConvBNAct(c4, c4, 3, 2)
        self.bu5 = CSPBlock(c4 + c5, c5, n)

    def forward(self, p2: torch.Tensor, p3: torch.Tensor, p4: torch.Tensor, p5: torch.Tensor
                ) -> tuple[torch.Tensor, ...]:
        t4 = self.td4(
            torch.cat([F.interpolate(p5, scale_factor=2.0, mode="nearest"), p4], 1)
        )  # (B, c4, S/16)
        n3 = self.td3(torch.cat([F.interpolate(t4, scale_factor=2.0, mode="nearest"), p3], 1))  # (B, c3, S/8)
        n4 = self.bu4(torch.cat([self.down3(n3), t4], 1))  # (B, c4, S/16)
        n5 = self.bu5(torch.cat([self.down4(n4), p5], 1))  # (B, c5, S/32)
        if self.td2 is None:
            return n3, n4, n5
        n2 = self.td2(torch.cat([F.interpolate(n3, scale_factor=2.0, mode="nearest"), p2], 1))  # (B, c2, S/4)
        return n2, n3, n4, n5


class Head(nn.Module):
    """Decoupled head, one per map: a box branch (4 x reg_max logits) and a class branch (C logits).

    Depthwise-separable convolutions (as PicoDet and NanoDet): at stride 8 the head sees the most
    cells, and dense 3x3 convolutions there cost more than the whole backbone.
    """

    def __init__(self, cfg: DetectorConfig) -> None:
        super().__init__()
        self.reg_max, self.nc = cfg.reg_max, cfg.num_classes
        hw = cfg.head_width
        chans = cfg.widths[1:] if 4 in cfg.strides else cfg.widths[2:]  # the maps' channels
        self.strides = tuple(cfg.strides)
        self.box = nn.ModuleList(
            nn.Sequential(DWConv(c, hw), DWConv(hw, hw), nn.Conv2d(hw, 4 * cfg.reg_max, 1)) for c in chans
        )
        self.cls = nn.ModuleList(
            nn.Sequential(DWConv(c, hw), DWConv(hw, hw), nn.Conv2d(hw, cfg.num_classes, 1)) for c in chans
        )
        self._init_biases()

    def _init_biases(self) -> None:
        # Start with a low class prior (about 5 objects per 640x640 image, as YOLOv8 does) so the
        # first steps are not swamped by the background, and with flat edge distributions.
        for branch, s in zip(self.cls, self.strides):
            nn.init.constant_(branch[-1].bias, math.log(5 / self.nc / (640 / s) ** 2))
        for branch in self.box:
            nn.init.constant_(branch[-1].bias, 1.0)

    def forward(self, feats: tuple[torch.Tensor, ...]) -> torch.Tensor:
        out = []
        for x, box, cls in zip(feats, self.box, self.cls):
            y = torch.cat([box(x), cls(x)], 1)  # (B, 4 * reg_max + C, h, w)
            out.append(y.flatten(2))  # (B, 4 * reg_max + C, h * w), row-major over (y, x)
        return torch.cat(out, 2).transpose(1, 2)  # (B, N, 4 * reg_max + C)


# --------------------------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------------------------


class Detector(nn.Module):
    """Backbone + neck + head. ``forward`` takes images ``(B, 3, S, S)`` in ``[0, 1]`` (RGB, letterboxed,
    ``S`` a multiple of 32) and returns the raw output ``(B, N, 4 * reg_max + C)``, in training and eval mode.
    """

    def __init__(self, cfg: DetectorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.backbone = Backbone(cfg)
        self.neck = Neck(cfg)
        self.head = Head(cfg)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.neck(*self.backbone(x)))  # (B, N, 4 * reg_max + C)

    def decode(self, raw: torch.Tensor, size: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Raw output -> boxes ``(B, N, 4)`` in letterbox pixels and class scores ``(B, N, C)``."""
        return decode_raw_torch(raw, size, self.cfg.reg_max, self.cfg.strides)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


def build_model(cfg: DetectorConfig) -> Detector:
    """A freshly initialised detector (seed torch beforehand for a reproducible start)."""
    return Detector(cfg)


def config_for(
    size: str, num_classes: int, reg_max: int = REG_MAX, strides: tuple[int, ...] = STRIDES
) -> DetectorConfig:
    """The :class:`DetectorConfig` of a named size (``"n"``, ``"s"``, ``"m"``)."""
    if size not in MODEL_SIZES:
        raise ValueError(f"model must be one of {', '.join(map(repr, MODEL_SIZES))}. Got {size!r} instead.")
    sizes = MODEL_SIZES[size]
    return DetectorConfig(num_classes=num_classes, reg_max=reg_max, strides=tuple(strides), **sizes)


# --------------------------------------------------------------------------------------------
# Anchors and decoding (torch twin of workbench.core.detection.decode.decode_raw)
# --------------------------------------------------------------------------------------------


def make_anchors_torch(
    size: int, strides: tuple[int, ...] = STRIDES, device: torch.device | str = "cpu", dtype=torch.float32
) -> tuple[torch.Tensor, torch.Tensor]:
    """Anchor points ``(N, 2)`` in letterbox pixels and their strides ``(N, 1)``, in raw-output order."""
    points, stride_col = [], []
    for s in strides:
        n = size // s
        c = (torch.arange(n, device=device, dtype=dtype) + 0.5) * s
        ys, xs = torch.meshgrid(c, c, indexing="ij")
        points.append(torch.stack([xs.reshape(-1), ys.reshape(-1)], 1))
        stride_col.append(torch.full((n * n, 1), float(s), device=device, dtype=dtype))
    return torch.cat(points), torch.cat(stride_col)


def dfl_expectation(logits: torch.Tensor, reg_max: int) -> torch.Tensor:
    """Edge logits ``(B, N, 4 * reg_max)`` -> expected distances ``(B, N, 4)`` in strides."""
    b, n, _ = logits.shape
    proj = torch.arange(reg_max, device=logits.device, dtype=logits.dtype)
    return logits.view(b, n, 4, reg_max).softmax(-1) @ proj  # (B, N, 4)


def decode_raw_torch(
    raw: torch.Tensor, size: int, reg_max: int, strides: tuple[int, ...] = STRIDES
) -> tuple[torch.Tensor, torch.Tensor]:
    """Raw output ``(B, N, 4 * reg_max + C)`` -> boxes ``(B, N, 4)`` letterbox xyxy, scores ``(B, N, C)``."""
    points, stride = make_anchors_torch(size, strides, raw.device, raw.dtype)
    dist = dfl_expectation(raw[..., : 4 * reg_max], reg_max) * stride  # (B, N, 4) ltrb in pixels
    boxes = torch.cat([points - dist[..., :2], points + dist[..., 2:]], -1)  # (B, N, 4)
    return boxes, raw[..., 4 * reg_max :].sigmoid()
