"""Low-light augmentation of the retrieval branch (night-like frames from day ones)."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class LowLight:
    """Night-like photometric change for the retrieval branch: ``gain * x ** gamma + noise``
    on [0, 1] pixels, applied with probability ``prob``."""

    prob: float = 0.5
    gamma: tuple[float, float] = (1.5, 3.0)
    gain: tuple[float, float] = (0.2, 0.6)
    noise: float = 0.03

    def __call__(self, x: torch.Tensor, g: torch.Generator) -> torch.Tensor:
        if torch.rand((), generator=g) >= self.prob:
            return x
        gamma = self.gamma[0] + (self.gamma[1] - self.gamma[0]) * torch.rand((), generator=g)
        gain = self.gain[0] + (self.gain[1] - self.gain[0]) * torch.rand((), generator=g)
        x = gain * x.clamp(0, 1) ** gamma + self.noise * torch.randn(x.shape, generator=g)
        return x.clamp(0, 1)
