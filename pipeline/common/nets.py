"""The torch networks both estimators build on: torchvision-layout ResNets (18/34/50) and the deconvolution head.

Estimator B (:mod:`pipeline.fisheye.model`) and estimator A's part detector
(:mod:`pipeline.selfocc.front_end.part_detector`) use them; state-dict keys are the attribute names, so saved
checkpoints load unchanged.
"""

from __future__ import annotations

import torch
from torch import nn

#: Backbone depths that can be built.
BACKBONES = (18, 34, 50)


# --------------------------------------------------------------------------- ResNet backbone


def _conv3x3(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False)


class BasicBlock(nn.Module):
    """ResNet-18/34 block: two 3x3 convolutions and a shortcut."""

    expansion = 1

    def __init__(self, cin: int, planes: int, stride: int = 1, downsample: nn.Module | None = None) -> None:
        super().__init__()
        self.conv1 = _conv3x3(cin, planes, stride)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = _conv3x3(planes, planes)
        self.bn2 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, cin, h, w) -> (B, planes, h / stride, w / stride)."""
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class Bottleneck(nn.Module):
    """ResNet-50 block: 1x1 -> 3x3 (stride here, as in torchvision's v1.5) -> 1x1 (x4 channels)."""

    expansion = 4

    def __init__(self, cin: int, planes: int, stride: int = 1, downsample: nn.Module | None = None) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = _conv3x3(planes, planes, stride)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, planes * 4, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(planes * 4)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, cin, h, w) -> (B, 4 planes, h / stride, w / stride)."""
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + identity)


_RESNET_SPECS: dict[int, tuple[type[BasicBlock] | type[Bottleneck], tuple[int, int, int, int]]] = {
    18: (BasicBlock, (2, 2, 2, 2)),
    34: (BasicBlock, (3, 4, 6, 3)),
    50: (Bottleneck, (3, 4, 6, 3)),
}


class ResNet(nn.Module):
    """Standard ResNet-18/34/50 feature extractor (no classifier): (B, 3, H, W) -> (B, C, H/s, W/s).

    ``stages`` (1..4, default 4) stops after ``layer<stages>``: the output stride s is
    2 ** (stages + 1) (32 for the full network, 16 with ``stages=3``) and ``out_channels`` is
    64 * 2 ** (stages - 1) * expansion. Layers after the last stage are not built (no such keys
    in the state dict). Randomly initialised (He init, BN weight 1 / bias 0); no pretrained
    weights are bundled.
    """

    def __init__(self, depth: int, stages: int = 4) -> None:
        super().__init__()
        if depth not in _RESNET_SPECS:
            raise ValueError(f"ResNet depth {depth} not supported; choose one of {BACKBONES}")
        if stages not in (1, 2, 3, 4):
            raise ValueError(f"ResNet stages={stages!r} must be 1, 2, 3 or 4")
        block, layers = _RESNET_SPECS[depth]
        self.stages = stages
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        self._cin = 64
        for i in range(stages):
            planes = 64 * 2**i
            setattr(self, f"layer{i + 1}", self._make_layer(block, planes, layers[i], 1 if i == 0 else 2))
        self.out_channels = 64 * 2 ** (stages - 1) * block.expansion
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def _make_layer(self, block: type[BasicBlock] | type[Bottleneck], planes: int, n: int,
                    stride: int) -> nn.Sequential:
        downsample = None
        if stride != 1 or self._cin != planes * block.expansion:
            downsample = nn.Sequential(nn.Conv2d(self._cin, planes * block.expansion, 1, stride=stride, bias=False),
                                       nn.BatchNorm2d(planes * block.expansion))
        blocks = [block(self._cin, planes, stride, downsample)]
        self._cin = planes * block.expansion
        blocks += [block(self._cin, planes) for _ in range(1, n)]
        return nn.Sequential(*blocks)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) normalised image -> (B, out_channels, H/s, W/s) (s = 32 for 4 stages)."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        for i in range(self.stages):
            x = getattr(self, f"layer{i + 1}")(x)
        return x


def deconv_head(cin: int, layers: int, channels: int, num_joints: int) -> tuple[nn.Sequential, nn.Conv2d]:
    """Simple-Baselines heatmap head: ``layers`` x (4x4 stride-2 ConvTranspose2d, BN, ReLU) + 1x1 conv.

    Each deconvolution doubles the resolution; the returned ``(deconv, head)`` map (B, cin, h, w)
    features to (B, num_joints, h 2**layers, w 2**layers) heatmaps. Deconvolution and head weights
    start as N(0, 0.001^2), BN weight 1 / bias 0, head bias 0.
    """
    mods: list[nn.Module] = []
    for _ in range(layers):
        mods += [nn.ConvTranspose2d(cin, channels, 4, stride=2, padding=1, bias=False),
                 nn.BatchNorm2d(channels), nn.ReLU(inplace=True)]
        cin = channels
    deconv = nn.Sequential(*mods)
    head = nn.Conv2d(cin, num_joints, 1)
    for m in deconv.modules():
        if isinstance(m, nn.ConvTranspose2d):
            nn.init.normal_(m.weight, std=0.001)
        elif isinstance(m, nn.BatchNorm2d):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)
    nn.init.normal_(head.weight, std=0.001)
    nn.init.zeros_(head.bias)
    return deconv, head


__all__ = [
    "BACKBONES", "ResNet", "deconv_head"
]
