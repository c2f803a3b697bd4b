"""Per-iteration hyper-parameter schedules, precomputed as numpy arrays (index by global step)."""

from __future__ import annotations

import numpy as np


def linear_warmup(start: float, end: float, steps: int) -> np.ndarray:
    """``steps`` evenly spaced values from ``start`` to ``end``, both included (DINO's warm-up)."""
    if steps < 0:
        raise ValueError(f"warm-up steps must be >= 0, got {steps}")
    return np.linspace(start, end, steps)


def cosine_schedule(
    base: float,
    final: float,
    epochs: int,
    iters_per_epoch: int,
    warmup_epochs: int = 0,
    start_warmup: float = 0.0,
) -> np.ndarray:
    """DINO's ``cosine_scheduler`` value for value: a linear warm-up from ``start_warmup`` to
    ``base`` over ``warmup_epochs``, then ``final + (base - final) (1 + cos(pi t / T)) / 2``
    for t = 0..T-1; one value per iteration, ``epochs * iters_per_epoch`` in all.

    As in DINO the cosine stops one step short of ``final`` (by (base - final)(1 - cos(pi/T))/2),
    so copying DINO's hyper-parameters reproduces its values exactly.
    """
    if epochs < 1 or iters_per_epoch < 1:
        raise ValueError(f"need epochs >= 1 and iters_per_epoch >= 1, got {epochs} and {iters_per_epoch}")
    if not 0 <= warmup_epochs < epochs:
        raise ValueError(f"warmup_epochs must lie in 0..{epochs - 1}, got {warmup_epochs}")
    warm = linear_warmup(start_warmup, base, warmup_epochs * iters_per_epoch)
    t = np.arange((epochs - warmup_epochs) * iters_per_epoch)
    cos = final + 0.5 * (base - final) * (1 + np.cos(np.pi * t / len(t)))
    return np.concatenate([warm, cos])


def teacher_temp_schedule(
    warmup_temp: float,
    temp: float,
    warmup_epochs: int,
    epochs: int,
    iters_per_epoch: int = 1,
) -> np.ndarray:
    """DINO's teacher temperature: linear from ``warmup_temp`` to ``temp`` over
    ``warmup_epochs`` (both ends included), then constant; one value per iteration, constant
    within an epoch as in DINO (``iters_per_epoch=1`` gives the per-epoch array)."""
    if not 0 <= warmup_epochs <= epochs:
        raise ValueError(f"teacher-temperature warm-up must lie in 0..{epochs} epochs, got {warmup_epochs}")
    per_epoch = np.concatenate([np.linspace(warmup_temp, temp, warmup_epochs), np.full(epochs - warmup_epochs, temp)])
    return np.repeat(per_epoch, iters_per_epoch)
