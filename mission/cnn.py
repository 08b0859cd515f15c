"""The thesis's locust CNN (thesis §5.5.3, Figure 5.19) in torch.

Layers, as the thesis lists them: a 128×128 RGB input; Conv2D 3→16, 3×3, padding 1; ReLU;
2×2 max-pool; Conv2D 16→32, 3×3, padding 1; ReLU; 2×2 max-pool; flatten (32×32×32);
dense 128 with ReLU; dense 2 (softmax is applied by the caller, cross-entropy in training).

Max-pooling commutes with ReLU (both are monotone), so the forward pass pools first and
rectifies the four-times smaller map: the same function, a quarter of the ReLU traffic.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

#: Side of the square RGB input (pixels), thesis §5.5.2.
INPUT_PX = 128
#: The class indices of the two outputs.
CLASS_NAMES = ("no_locust", "locust")


class CnnError(ValueError):
    """Bad input to the locust classifier: an image, a weights file, a tile batch."""


class WeightsError(CnnError):
    """Missing, corrupt or mismatched weights."""


class ImageError(CnnError):
    """A file that is not a readable image, or an image of an unusable shape."""


class ThesisCNN(nn.Module):
    """Two 3×3 conv layers (16, 32 filters), ReLU, 2×2 max-pool, dense 128, 2 outputs."""

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 16, kernel_size=3, padding=1)
        self.conv2 = nn.Conv2d(16, 32, kernel_size=3, padding=1)
        self.fc1 = nn.Linear(32 * (INPUT_PX // 4) ** 2, 128)
        self.fc2 = nn.Linear(128, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (N, 2) of a normalised batch (N, 3, 128, 128)."""
        x = torch.relu(torch.max_pool2d(self.conv1(x), 2))
        x = torch.relu(torch.max_pool2d(self.conv2(x), 2))
        x = torch.relu(self.fc1(torch.flatten(x, 1)))
        return self.fc2(x)


class LocustFCN(nn.Module):
    """A stronger, fully convolutional alternative, compared with the thesis CNN.

    The thesis network's first two layers, batch-normalised (as ResNet-Locust-BN, Ye et al.
    2020, normalises before each conv's activation), a third 3×3 conv layer of 32 filters,
    then a 1×1 conv to a locust-score map and a global max over it: "is there a locust
    anywhere in the tile" is a max over places, which the dense layer of the thesis must
    learn separately for every position. About 4 % of the thesis CNN's parameters.
    """

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 16, kernel_size=3, padding=1)
        self.bn1 = nn.BatchNorm2d(16)
        self.conv2 = nn.Conv2d(16, 32, kernel_size=3, padding=1)
        self.bn2 = nn.BatchNorm2d(32)
        self.conv3 = nn.Conv2d(32, 32, kernel_size=3, padding=1)
        self.bn3 = nn.BatchNorm2d(32)
        self.score = nn.Conv2d(32, 1, kernel_size=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (N, 2): ``[0, s]`` with ``s`` the tile's highest locust score."""
        x = torch.relu(torch.max_pool2d(self.bn1(self.conv1(x)), 2))
        x = torch.relu(torch.max_pool2d(self.bn2(self.conv2(x)), 2))
        x = torch.relu(self.bn3(self.conv3(x)))
        s = torch.amax(self.score(x), dim=(2, 3))
        return torch.cat([torch.zeros_like(s), s], dim=1)

    def fused(self) -> LocustFCN:
        """A copy with each batch norm folded into its conv (inference only; same outputs)."""
        from torch.nn.utils.fusion import fuse_conv_bn_eval

        out = LocustFCN().eval()
        out.load_state_dict(self.state_dict())
        for conv, bn in (("conv1", "bn1"), ("conv2", "bn2"), ("conv3", "bn3")):
            setattr(out, conv, fuse_conv_bn_eval(getattr(out, conv), getattr(out, bn)))
            setattr(out, bn, nn.Identity())
        return out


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
}
ARCHITECTURES: dict[str, Architecture] = {
    "thesis_cnn": Architecture(
        "thesis_cnn",
        "thesis §5.5.3: conv3x3(16)-relu-maxpool2-conv3x3(32)-relu-maxpool2-fc128-relu-fc2",
    ),
    "locust_fcn": Architecture(
        "locust_fcn",
        "conv3x3(16)-bn-relu-maxpool2-conv3x3(32)-bn-relu-maxpool2-conv3x3(32)-bn-relu-"
        "conv1x1(1)-globalmax",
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
    """Multiply-adds of one forward pass, per layer and in total (convolutions and dense)."""
    counts: dict[str, int] = {}
    side = input_px
    for name, module in model.named_children():
        if isinstance(module, nn.Conv2d):
            kh, kw = module.kernel_size
            counts[name] = side * side * module.out_channels * module.in_channels * kh * kw
            if name in ("conv1", "conv2"):
                side //= 2  # the first two convs of both networks are followed by a 2×2 pool
        elif isinstance(module, nn.Linear):
            counts[name] = module.in_features * module.out_features
    counts["total"] = sum(counts.values())
    return counts


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
