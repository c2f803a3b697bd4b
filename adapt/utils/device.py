"""Device and mixed-precision choices shared by evaluation and training."""

from __future__ import annotations

import contextlib

import torch

from adapt.errors import ConfigError


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device '{name}' requested but CUDA is not available")
    try:
        return torch.device(name)
    except RuntimeError:
        raise ConfigError(f"unknown device '{name}'") from None


def autocast(device: torch.device, precision: str):
    """bf16 autocast by default: on CPUs with AMX it runs ViT-S about 3x faster than fp32,
    and on CUDA it needs no grad scaler. fp16 is for older GPUs."""
    if precision == "fp32":
        return contextlib.nullcontext()
    dtype = torch.float16 if precision == "fp16" else torch.bfloat16
    if precision == "fp16" and device.type != "cuda":
        raise ConfigError("precision fp16 is for CUDA; use bf16 or fp32 on CPU")
    return torch.autocast(device_type=device.type, dtype=dtype)
