"""The CycleGAN networks (Zhu et al. 2017), sized for 64 x 48 images on a CPU.

Generator (the paper's ResNet generator, widths scaled by ``ngf``)::

    c7s1-ngf, d(2 ngf), d(4 ngf), R(4 ngf) x blocks, u(2 ngf), u(ngf), c7s1-3, tanh

``c7s1-k`` is a 7x7 stride-1 convolution with reflection padding, instance norm and ReLU; ``dk`` a
3x3 stride-2 convolution, instance norm, ReLU; ``Rk`` a residual block of two reflection-padded 3x3
convolutions; ``uk`` a 3x3 stride-1/2 transposed convolution, instance norm, ReLU. Images are
``[B, 3, H, W]`` in [-1, 1]; H and W must be multiples of 4 (the two downsamplings).

Discriminator (a PatchGAN)::

    C(ndf) stride 2, C(2 ndf) stride 2, ..., C(ndf 2^(layers-1)) stride 1, 1-channel conv

with 4x4 kernels, LeakyReLU 0.2 and instance norm on every layer but the first. The paper's
70 x 70 PatchGAN is ``disc_layers=4`` (three stride-2 layers); at 64 x 48 rac uses
``disc_layers=3`` (two stride-2 layers, a 34 x 34 receptive field), whose output is a 14 x 10
grid of patch decisions instead of the 6 x 4 of the 70 x 70 one.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

import torch
from torch import nn

__all__ = ["CycleGANSpec", "PatchDiscriminator", "ResnetGenerator"]


@dataclass(frozen=True)
class CycleGANSpec:
    """The shape of a CycleGAN: what a checkpoint needs to rebuild its networks.

    Attributes:
        image_size: (W, H) of the images, each a multiple of 4.
        ngf: generator width (channels of its first layer).
        ndf: discriminator width (channels of its first layer).
        blocks: residual blocks of the generator.
        disc_layers: convolution layers of the discriminator before its 1-channel output (>= 2;
            all but the last have stride 2).
    """

    image_size: tuple[int, int] = (64, 48)
    ngf: int = 16
    ndf: int = 16
    blocks: int = 3
    disc_layers: int = 3

    def __post_init__(self) -> None:
        width, height = self.image_size
        if width % 4 or height % 4 or width < 4 or height < 4:
            raise ValueError(f"CycleGAN images must have W and H multiples of 4 (two stride-2 layers), got {width}x{height}")
        for name in ("ngf", "ndf", "blocks"):
            if getattr(self, name) < 1:
                raise ValueError(f"CycleGAN {name} must be >= 1, got {getattr(self, name)}")
        if self.disc_layers < 2:
            raise ValueError(f"CycleGAN disc_layers must be >= 2, got {self.disc_layers}")

    def to_dict(self) -> dict[str, Any]:
        spec = asdict(self)
        spec["image_size"] = list(self.image_size)
        return spec

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CycleGANSpec:
        """Inverse of :meth:`to_dict`; unknown or missing fields are a TypeError, bad values a ValueError."""
        if not isinstance(data, dict):
            raise TypeError(f"a CycleGAN spec is a dict, got {type(data).__name__}")
        unknown = set(data) - {f.name for f in fields(cls)}
        if unknown:
            raise TypeError(f"unknown CycleGAN spec field(s) {', '.join(sorted(unknown))}")
        values = dict(data)
        if "image_size" in values:
            values["image_size"] = tuple(int(v) for v in values["image_size"])
        return cls(**values)


def _norm(channels: int) -> nn.InstanceNorm2d:
    # Affine-free instance norm as in the paper; no running statistics, so eval() changes nothing.
    return nn.InstanceNorm2d(channels)


class _ResidualBlock(nn.Module):
    def __init__(self, channels: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.ReflectionPad2d(1), nn.Conv2d(channels, channels, 3), _norm(channels), nn.ReLU(inplace=True),
            nn.ReflectionPad2d(1), nn.Conv2d(channels, channels, 3), _norm(channels),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


class ResnetGenerator(nn.Module):
    """Image-to-image generator: ``[B, 3, H, W]`` in [-1, 1] -> ``[B, 3, H, W]`` in [-1, 1]."""

    def __init__(self, spec: CycleGANSpec) -> None:
        super().__init__()
        k = spec.ngf
        layers: list[nn.Module] = [nn.ReflectionPad2d(3), nn.Conv2d(3, k, 7), _norm(k), nn.ReLU(inplace=True)]
        for scale in (1, 2):
            layers += [nn.Conv2d(k * scale, k * scale * 2, 3, stride=2, padding=1), _norm(k * scale * 2), nn.ReLU(inplace=True)]
        layers += [_ResidualBlock(4 * k) for _ in range(spec.blocks)]
        for scale in (4, 2):
            layers += [
                nn.ConvTranspose2d(k * scale, k * scale // 2, 3, stride=2, padding=1, output_padding=1),
                _norm(k * scale // 2),
                nn.ReLU(inplace=True),
            ]
        layers += [nn.ReflectionPad2d(3), nn.Conv2d(k, 3, 7), nn.Tanh()]
        self.net = nn.Sequential(*layers)
        _init_weights(self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class PatchDiscriminator(nn.Module):
    """``[B, 3, H, W]`` in [-1, 1] -> ``[B, 1, H', W']`` real/fake scores of overlapping patches (no sigmoid: LSGAN)."""

    def __init__(self, spec: CycleGANSpec) -> None:
        super().__init__()
        channels = spec.ndf
        layers: list[nn.Module] = [nn.Conv2d(3, channels, 4, stride=2, padding=1), nn.LeakyReLU(0.2, inplace=True)]
        for layer in range(1, spec.disc_layers):
            stride = 2 if layer < spec.disc_layers - 1 else 1  # the last layer keeps the patch grid
            layers += [nn.Conv2d(channels, channels * 2, 4, stride=stride, padding=1), _norm(channels * 2), nn.LeakyReLU(0.2, inplace=True)]
            channels *= 2
        layers.append(nn.Conv2d(channels, 1, 4, stride=1, padding=1))
        self.net = nn.Sequential(*layers)
        _init_weights(self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def _init_weights(module: nn.Module) -> None:
    """Gaussian N(0, 0.02) weights and zero biases, the paper's initialisation."""
    for layer in module.modules():
        if isinstance(layer, (nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.normal_(layer.weight, 0.0, 0.02)
            if layer.bias is not None:
                nn.init.zeros_(layer.bias)
