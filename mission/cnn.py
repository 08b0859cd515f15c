"""The thesis's locust CNN (thesis §5.5.3, Figure 5.19) in torch.

Layers, as the thesis lists them: a 128×128 RGB input; Conv2D 3→16, 3×3, padding 1; ReLU;
2×2 max-pool; Conv2D 16→32, 3×3, padding 1; ReLU; 2×2 max-pool; flatten (32×32×32);
dense 128 with ReLU; dense 2 (softmax is applied by the caller, cross-entropy in training).

Max-pooling commutes with ReLU (both are monotone), so the forward pass pools first and
rectifies the four-times smaller map: the same function, a quarter of the ReLU traffic.
On channels-last maps the 2×2 pool is two element-wise maxima over contiguous halves
(``max_pool2``), 2.4× cheaper on this CPU than ``torch.max_pool2d``, which also computes
indices; without autograd the convolutions run on ``FEATURE_CHUNK`` tiles at a time (conv1's
output for 4 tiles is 4 MB, about the two cores' L2) and the dense layer on the whole
batch, so that its 16 MB weight matrix is read once per batch (measured: tools/bench_detect.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from mission.errors import WeightsError

#: Side of the square RGB input (pixels), thesis §5.5.2.
INPUT_PX = 128
#: The class indices of the two outputs.
CLASS_NAMES = ("no_locust", "locust")
#: Tiles per convolution pass at inference (no autograd); the dense layer takes the batch.
FEATURE_CHUNK = 4


def max_pool2(x: torch.Tensor) -> torch.Tensor:
    """2×2 max-pool, stride 2, of a map (N, C, H, W) with even H and W (= ``max_pool2d``).

    A channels-last map is pooled as two maxima of contiguous halves (rows, then column
    pairs), which keeps the layout; other layouts and odd sizes go to ``torch.max_pool2d``.
    """
    n, c, h, w = x.shape
    if h % 2 or w % 2 or not x.is_contiguous(memory_format=torch.channels_last):
        return torch.max_pool2d(x, 2)
    v = x.permute(0, 2, 3, 1).reshape(n, h // 2, 2, w // 2, 2 * c)
    rows = torch.maximum(v[:, :, 0], v[:, :, 1]).view(n, h // 2, w // 2, 2, c)
    return torch.maximum(rows[:, :, :, 0], rows[:, :, :, 1]).permute(0, 3, 1, 2)


def square_symmetry(x: torch.Tensor, op: int) -> torch.Tensor:
    """A batch (N, C, H, W) under symmetry ``op`` (0–7) of the square: ``op % 4`` quarter
    turns, then a mirror if ``op >= 4`` (training's augmentation, test-time averaging)."""
    y = torch.rot90(x, op % 4, dims=(2, 3))
    return torch.flip(y, dims=(3,)) if op >= 4 else y


def chunked(features: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor) -> torch.Tensor:
    """``features(x)``, by ``FEATURE_CHUNK`` tiles when no gradient is recorded."""
    if torch.is_grad_enabled() or len(x) <= FEATURE_CHUNK:
        return features(x)
    return torch.cat([features(x[i : i + FEATURE_CHUNK]) for i in range(0, len(x), FEATURE_CHUNK)])


class ThesisCNN(nn.Module):
    """Two 3×3 conv layers (16, 32 filters), ReLU, 2×2 max-pool, dense 128, 2 outputs."""

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 16, kernel_size=3, padding=1)
        self.conv2 = nn.Conv2d(16, 32, kernel_size=3, padding=1)
        self.fc1 = nn.Linear(32 * (INPUT_PX // 4) ** 2, 128)
        self.fc2 = nn.Linear(128, 2)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """The flattened (N, 32·32·32) output of the two conv blocks, in NCHW order."""
        x = torch.relu(max_pool2(self.conv1(x)))
        x = torch.relu(max_pool2(self.conv2(x)))
        return torch.flatten(x, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (N, 2) of a normalised batch (N, 3, 128, 128)."""
        x = torch.relu(self.fc1(chunked(self.features, x)))
        return self.fc2(x)


class LocustFCN(nn.Module):
    """A stronger, fully convolutional alternative, compared with the thesis CNN.

    Three 3×3 conv layers (24, 32, 32 filters; the first two each followed by a 2×2
    max-pool), batch-normalised (as ResNet-Locust-BN, Ye et al. 2020), then a 1×1 conv to a
    locust-score map pooled by log-sum-exp: "is there a locust anywhere in the tile" is a
    (smooth) max over places, which the dense layer of the thesis must learn separately for
    every position. LSE pooling (Pinheiro and Collobert, CVPR 2015) passes gradient to every
    place, not only the arg-max as a hard max does. The batch norms follow the pools: the
    same normalisation on maps four times smaller (batch norm on the full-resolution map
    took 41 % of the earlier version's training step, torch.profiler on 2 cores). The first
    layer is wider than the thesis's (24 filters): camouflaged solitarious adults differ
    from twigs only in 1–2 px details (not yet enough for it to find them: trained on insect
    maps it finds 55 % of solitarious hopper tiles, no adult tile; docs/detection.md).
    ``pool`` is the tile-level head, apart so that training can also score the map per
    cell (``mission.training.insect_map_loss``). About 0.4 % of the thesis CNN's parameters.
    """

    #: Sharpness ``r`` of the log-sum-exp pooling, ``log(mean(exp(r·s))) / r``.
    LSE_SHARPNESS = 4.0

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 24, kernel_size=3, padding=1)
        self.bn1 = nn.BatchNorm2d(24)
        self.conv2 = nn.Conv2d(24, 32, kernel_size=3, padding=1)
        self.bn2 = nn.BatchNorm2d(32)
        self.conv3 = nn.Conv2d(32, 32, kernel_size=3, padding=1)
        self.bn3 = nn.BatchNorm2d(32)
        self.score = nn.Conv2d(32, 1, kernel_size=1)

    def score_map(self, x: torch.Tensor) -> torch.Tensor:
        """Locust scores (N, 1, H/4, W/4) of a normalised batch: where the insects are."""
        x = torch.relu(self.bn1(max_pool2(self.conv1(x))))
        x = torch.relu(self.bn2(max_pool2(self.conv2(x))))
        x = torch.relu(self.bn3(self.conv3(x)))
        return self.score(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (N, 2): ``[0, s]`` with ``s`` the LSE pool of the tile's score map."""
        return self.pool(chunked(self.score_map, x))

    @classmethod
    def pool(cls, score_map: torch.Tensor) -> torch.Tensor:
        """Tile logits (N, 2) of score maps (N, 1, h, w): ``[0, LSE pool]``."""
        r = cls.LSE_SHARPNESS
        s = score_map.flatten(1)
        s = (torch.logsumexp(r * s, dim=1, keepdim=True) - math.log(s.shape[1])) / r
        return torch.cat([torch.zeros_like(s), s], dim=1)

    def fused(self) -> LocustFCN:
        """A copy with conv3's batch norm folded into it (inference only; same outputs).

        ``bn1`` and ``bn2`` follow a max-pool, which an affine map with a negative scale
        does not commute with, so they stay (on the pooled, four times smaller maps).
        """
        from torch.nn.utils.fusion import fuse_conv_bn_eval

        out = type(self)().eval()
        out.load_state_dict(self.state_dict())
        out.conv3 = fuse_conv_bn_eval(out.conv3, out.bn3)
        out.bn3 = nn.Identity()  # type: ignore[assignment]
        return out


class LocustFCNStem(LocustFCN):
    """``LocustFCN`` with a full-resolution stem: ``conv0`` (3×3, 16 filters, ReLU, no pool,
    no batch norm) before ``conv1``, which becomes 16→24. Two 3×3 layers see each pixel
    before the first pool (a 5×5 field), for the 1–2 px details that tell a solitarious
    adult from a twig (docs/detection.md); about twice the FCN's multiply-adds per tile.
    """

    def __init__(self) -> None:
        super().__init__()
        self.conv0 = nn.Conv2d(3, 16, kernel_size=3, padding=1)
        self.conv1 = nn.Conv2d(16, 24, kernel_size=3, padding=1)

    def score_map(self, x: torch.Tensor) -> torch.Tensor:
        """Locust scores (N, 1, H/4, W/4): the stem, then ``LocustFCN``'s layers."""
        return super().score_map(torch.relu(self.conv0(x)))


class LocustFCNCount(LocustFCNStem):
    """``LocustFCNStem`` whose tile score is the mean of its ``TOP_CELLS`` highest cells, not
    a smooth maximum: a tile is positive when it holds three or more counting insects (the
    label rule, docs/world.md), and a lone twig that looks like an adult lifts one cell.
    """

    TOP_CELLS = 4

    @classmethod
    def pool(cls, score_map: torch.Tensor) -> torch.Tensor:
        """Tile logits (N, 2): ``[0, mean of the top cells]``."""
        top = torch.topk(score_map.flatten(1), cls.TOP_CELLS, dim=1).values.mean(1, keepdim=True)
        return torch.cat([torch.zeros_like(top), top], dim=1)


@dataclass(frozen=True)
class Architecture:
    """A named network the weights files may hold."""

    name: str
    description: str

    def build(self) -> nn.Module:
        return ARCHITECTURE_CLASSES[self.name]()


ARCHITECTURE_CLASSES: dict[str, type[nn.Module]] = {
    "thesis_cnn": ThesisCNN,
    "locust_fcn": LocustFCN,
    "locust_fcn_stem": LocustFCNStem,
    "locust_fcn_count": LocustFCNCount,
}
ARCHITECTURES: dict[str, Architecture] = {
    "thesis_cnn": Architecture(
        "thesis_cnn",
        "thesis §5.5.3: conv3x3(16)-relu-maxpool2-conv3x3(32)-relu-maxpool2-fc128-relu-fc2",
    ),
    "locust_fcn": Architecture(
        "locust_fcn",
        "conv3x3(24)-maxpool2-bn-relu-conv3x3(32)-maxpool2-bn-relu-conv3x3(32)-bn-relu-"
        "conv1x1(1)-lsepool(r=4)",
    ),
    "locust_fcn_stem": Architecture(
        "locust_fcn_stem",
        "conv3x3(16)-relu-conv3x3(24)-maxpool2-bn-relu-conv3x3(32)-maxpool2-bn-relu-"
        "conv3x3(32)-bn-relu-conv1x1(1)-lsepool(r=4)",
    ),
    "locust_fcn_count": Architecture(
        "locust_fcn_count",
        "conv3x3(16)-relu-conv3x3(24)-maxpool2-bn-relu-conv3x3(32)-maxpool2-bn-relu-"
        "conv3x3(32)-bn-relu-conv1x1(1)-top4meanpool",
    ),
}


def build_model(architecture: str = "thesis_cnn") -> nn.Module:
    """A freshly initialised network of the named architecture (seed torch first)."""
    try:
        return ARCHITECTURES[architecture].build()
    except KeyError:
        known = ", ".join(sorted(ARCHITECTURES))
        raise WeightsError(f"unknown architecture {architecture!r}; known: {known}") from None


def multiply_adds_per_tile(model: nn.Module, input_px: int = INPUT_PX) -> dict[str, int]:
    """Multiply-adds of one forward pass, per layer in the order they run and in total
    (convolutions at the size of the map each one writes, and dense layers)."""
    counts: dict[str, int] = {}

    def count(name: str) -> Callable[[nn.Module, Any, torch.Tensor], None]:
        def hook(module: nn.Module, _: Any, out: torch.Tensor) -> None:
            if isinstance(module, nn.Conv2d):
                kh, kw = module.kernel_size
                per_out = module.in_channels * kh * kw // module.groups
                counts[name] = out.shape[2] * out.shape[3] * module.out_channels * per_out
            else:
                assert isinstance(module, nn.Linear)
                counts[name] = module.in_features * module.out_features

        return hook

    hooks = [
        module.register_forward_hook(count(name))
        for name, module in model.named_modules()
        if isinstance(module, nn.Conv2d | nn.Linear)
    ]
    training = model.training
    try:
        with torch.no_grad():
            model.eval()(torch.zeros(1, 3, input_px, input_px))
    finally:
        model.train(training)
        for hook in hooks:
            hook.remove()
    counts["total"] = sum(counts.values())
    return counts
