"""ACANet and the RN18-U baseline (ACANET.md), written from the specification.

Both sit on an encoder cut into five stages (l0..l4, `chocaff.acanet.encoders`): the thesis's
torchvision ResNet-18, or timm's EfficientNet-Lite0 with ImageNet weights from its wheel. ACANet
decodes three branches from the same encoder features: object and arm branches
predict the visible object and the hand+forearm; the affordance branch re-weights
its 1/4-resolution features by those two masks before finishing, which is what
lets it reason about hand occlusion. RN18-U is the plain single-branch UNet.
The decoder widths are the thesis's whatever the encoder; only the skip inputs follow
the encoder's stage channels (ResNet-18: 64, 64, 128, 256, 512, giving ACANET.md's 768, 384, 192, 128).

Every forward returns a dict of full-resolution logits: "affordance" (N,4,H,W)
and, for ACANet, "object" and "arm" (N,1,H,W). H and W must be multiples of 32
(five stride-2 stages) so that skips line up.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from chocaff.acanet.encoders import ENCODER_NAMES, ResNet18Encoder, build_encoder, imagenet_weights_file  # noqa: F401 (re-exported)
from chocaff.core.classes import NUM_CLASSES


MODEL_NAMES: tuple[str, ...] = ("acanet", "rn18u")
STRIDE = 32


def cbr(i: int, o: int) -> nn.Sequential:
    """3x3 conv (padding 1, with bias) + BatchNorm + ReLU: the decoder's only block."""
    return nn.Sequential(nn.Conv2d(i, o, 3, padding=1), nn.BatchNorm2d(o), nn.ReLU(inplace=True))


def _up(x: torch.Tensor) -> torch.Tensor:
    return F.interpolate(x, scale_factor=2, mode="nearest")


class QuarterDecoder(nn.Module):
    """From [up(l4), l3] (768 ch with ResNet-18, 1/16) to 128 channels at 1/4: the start of every branch."""

    def __init__(self, ch: "tuple[int, ...]" = ResNet18Encoder.channels) -> None:
        super().__init__()
        self.a = nn.Sequential(cbr(ch[4] + ch[3], 256), cbr(256, 256))
        self.b = nn.Sequential(cbr(256 + ch[2], 128), cbr(128, 128))

    def forward(self, x: torch.Tensor, l2: torch.Tensor) -> torch.Tensor:
        x = _up(self.a(x))
        return _up(self.b(torch.cat([x, l2], 1)))


class UNetTail(nn.Module):
    """1/4 -> full resolution with the l1 and l0 skips, ending in a 3x3 conv to `out` logits."""

    def __init__(self, out: int, ch: "tuple[int, ...]" = ResNet18Encoder.channels) -> None:
        super().__init__()
        self.a = nn.Sequential(cbr(128 + ch[1], 64), cbr(64, 64))
        self.b = nn.Sequential(cbr(64 + ch[0], 32), cbr(32, 32))
        self.c = nn.Sequential(cbr(32, 16), cbr(16, 16))
        self.head = nn.Conv2d(16, out, 3, padding=1)

    def forward(self, x: torch.Tensor, l1: torch.Tensor, l0: torch.Tensor) -> torch.Tensor:
        x = _up(self.a(torch.cat([x, l1], 1)))
        x = _up(self.b(torch.cat([x, l0], 1)))
        return self.head(self.c(x))


class AffordanceTail(nn.Module):
    """ACANet's affordance tail: l1 skip only (no l0 skip), 4 logits at full resolution."""

    def __init__(self, out: int = NUM_CLASSES, ch: "tuple[int, ...]" = ResNet18Encoder.channels) -> None:
        super().__init__()
        self.a = nn.Sequential(cbr(128 + ch[1], 128), cbr(128, 64), cbr(64, 64))
        self.b = nn.Sequential(cbr(64, 32), cbr(32, 32))
        self.c = nn.Sequential(cbr(32, 16), cbr(16, 16))
        self.head = nn.Conv2d(16, out, 3, padding=1)

    def forward(self, x: torch.Tensor, l1: torch.Tensor) -> torch.Tensor:
        x = _up(self.a(torch.cat([x, l1], 1)))
        x = _up(self.b(x))
        return self.head(self.c(x))


def _check_input(x: torch.Tensor) -> None:
    if x.ndim != 4 or x.shape[1] != 3:
        raise ValueError(f"expected an (N,3,H,W) batch, got {tuple(x.shape)}")
    if x.shape[2] % STRIDE or x.shape[3] % STRIDE:
        raise ValueError(f"input height and width must be multiples of {STRIDE}, got {x.shape[2]}x{x.shape[3]}")


def _init_decoder(modules: "list[nn.Module]", heads: "list[nn.Conv2d]") -> None:
    """ACANET.md: decoder convs Kaiming-uniform (fan_in, relu), BN 1/0, final convs Xavier; zero biases."""
    head_ids = {id(h) for h in heads}
    for root in modules:
        for m in root.modules():
            if isinstance(m, nn.Conv2d) and id(m) not in head_ids:
                nn.init.kaiming_uniform_(m.weight, mode="fan_in", nonlinearity="relu")
                if m.bias is not None:  # a bias-free conv (before a BN) has none to zero
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
    for h in heads:
        nn.init.xavier_uniform_(h.weight)
        if h.bias is not None:
            nn.init.zeros_(h.bias)


class ACANet(nn.Module):
    """Affordance segmentation with auxiliary object and arm branches fused at 1/4 resolution."""

    def __init__(self, pretrained: bool = False, num_classes: int = NUM_CLASSES, encoder: str = "resnet18") -> None:
        super().__init__()
        self.encoder = build_encoder(encoder, pretrained)
        ch = self.encoder.channels
        self.aff_start, self.obj_start, self.arm_start = QuarterDecoder(ch), QuarterDecoder(ch), QuarterDecoder(ch)
        self.obj_tail, self.arm_tail = UNetTail(1, ch), UNetTail(1, ch)
        self.p1 = nn.Conv2d(128, 128, 1)  # weights the affordance features by the arm mask
        self.p2 = nn.Conv2d(128, 128, 1)  # ... and by the object mask
        self.aff_tail = AffordanceTail(num_classes, ch)
        decoder = [self.aff_start, self.obj_start, self.arm_start, self.obj_tail, self.arm_tail,
                   self.p1, self.p2, self.aff_tail]
        _init_decoder(decoder, [self.obj_tail.head, self.arm_tail.head, self.aff_tail.head])

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        _check_input(x)
        l0, l1, l2, l3, l4 = self.encoder(x)
        start = torch.cat([_up(l4), l3], 1)
        obj = self.obj_tail(self.obj_start(start, l2), l1, l0)
        arm = self.arm_tail(self.arm_start(start, l2), l1, l0)
        f = self.aff_start(start, l2)
        quarter = f.shape[-2:]  # input / 4, since the input is a multiple of 32
        mo = F.interpolate(torch.sigmoid(obj), size=quarter, mode="bilinear", align_corners=True)
        mh = F.interpolate(torch.sigmoid(arm), size=quarter, mode="bilinear", align_corners=True)
        f = f + self.p1(f) * mh + self.p2(f) * mo
        return {"affordance": self.aff_tail(f, l1), "object": obj, "arm": arm}


class RN18U(nn.Module):
    """The single-branch baseline: the same encoder and one UNet decoder for the 4 classes."""

    def __init__(self, pretrained: bool = False, num_classes: int = NUM_CLASSES, encoder: str = "resnet18") -> None:
        super().__init__()
        self.encoder = build_encoder(encoder, pretrained)
        self.start = QuarterDecoder(self.encoder.channels)
        self.tail = UNetTail(num_classes, self.encoder.channels)
        _init_decoder([self.start, self.tail], [self.tail.head])

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        _check_input(x)
        l0, l1, l2, l3, l4 = self.encoder(x)
        f = self.start(torch.cat([_up(l4), l3], 1), l2)
        return {"affordance": self.tail(f, l1, l0)}


def build_model(name: str, *, pretrained: bool = False, encoder: str = "resnet18") -> "ACANet | RN18U":
    if name == "acanet":
        return ACANet(pretrained, encoder=encoder)
    if name == "rn18u":
        return RN18U(pretrained, encoder=encoder)
    raise ValueError(f"unknown model {name!r} (expected one of {', '.join(MODEL_NAMES)})")


def count_parameters(model: nn.Module, *, fold_batchnorm: bool = False) -> int:
    """Number of parameters; with fold_batchnorm, as in the deployed graph where each BN is merged into its conv.

    Folding removes a BN's scale and shift and gives a bias-free preceding conv
    a bias. The thesis figures (ACANet 20.82 M, RN18-U 14.32 M) are folded counts
    (they come from an exported ONNX graph); the PyTorch counts are 20.83 M and 14.33 M.
    """
    total = sum(p.numel() for p in model.parameters())
    if not fold_batchnorm:
        return total
    previous: nn.Module | None = None
    for m in model.modules():
        if isinstance(m, nn.BatchNorm2d):
            total -= 2 * m.num_features
            if isinstance(previous, nn.Conv2d) and previous.bias is None:
                total += m.num_features
        if isinstance(m, (nn.Conv2d, nn.BatchNorm2d)):
            previous = m
    return total
