"""Sequence matching along a route: a robot localises query frame after query frame against a
map (the database traversal, frames in route order 0..N-1) from each query's (N,) row of
similarities to every map frame, and scores every map frame by how well the recent queries
agree with a drive along the route that ends there.

Each method is one file here that registers its class (``@register("name")``); every module of
this folder is imported below, so adding a method is adding its file. All methods share one
``SequenceSettings`` (each reads the fields it uses) and the ``Matcher`` interface: ``step``
one similarity row in, (N,) scores out (higher is better, a ranking over map frames as
Recall@K needs), ``match`` the same over a whole (Q, N) query traversal. numpy only.
"""

from __future__ import annotations

import importlib
import math
import pkgutil
from abc import ABC, abstractmethod
from dataclasses import dataclass, fields

import numpy as np

# cosine similarities of float32 descriptors are exact to ~1e-7 only: a window that spreads less
# than this is flat, and dividing by its spread would blow rounding up into contrast
FLAT = 1e-6


def _check_int(name: str, value, least: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
        raise ValueError(f"{name} {value!r} must be an integer >= {least}")


@dataclass(frozen=True)
class SequenceSettings:
    """The settings of every matcher; a method ignores the fields it does not use.

    The defaults of length and velocities are SeqSLAM's (10 frames, 0.8..1.2 in steps of 0.1).
    """

    length: int = 10  # L, query frames in the windowed method's sequence (the filter keeps a belief instead)
    v_min: float = 0.8  # slowest drive, map frames per query frame; 0 allows stops
    v_max: float = 1.2  # fastest drive, map frames per query frame
    velocities: int = 5  # drives sampled evenly in [v_min, v_max] by the windowed method
    reverse: bool = False  # also drive the route backwards at the same speeds
    contrast: bool = True  # normalise each similarity row by its mean and spread (SeqSLAM's enhancement)
    contrast_window: int = 0  # map frames of a local window; 0 (or >= N): the whole row, a z-score
    # what contrast makes of a whole row: "z" its z-scores; "rank" each map frame's rank in it as
    # a standard normal quantile, the same N values whatever the row's spread. Cosines of weak
    # features crowd near 1 with a long tail of low ones, which squeezes the top z-scores to ~1
    scores: str = "z"
    # filter: likelihood exp(s / temperature); contrast-normalised rows are z-scores, on which
    # 0.05 made every frame's likelihood outweigh the belief (synthetic 1000-frame maps: R@1
    # 0.01 against single-frame 0.05; 0.77 at temperature 1), and 5 did best on the validation world
    temperature: float = 5.0
    relocalise: float = 0.01  # filter: belief mass spread uniformly every step, to recover when lost
    # filter: the temperature of the frame just taken's agreement with the belief, which scales
    # each step's scores (not the belief) by exp(-(max s' - s'_top) / agreement); 0: the plain
    # posterior. The posterior says how sure the belief is, not whether this frame shows its place
    agreement: float = 0.0

    def __post_init__(self):
        _check_int("length", self.length, 1)
        _check_int("velocities", self.velocities, 1)
        # a window of one frame has no spread to normalise by; 0 is the whole row
        if self.contrast_window != 0:
            _check_int("contrast_window", self.contrast_window, 2)
        if not self.v_min >= 0:
            raise ValueError(f"v_min {self.v_min} must be >= 0")
        if not 0 < self.v_max < math.inf:
            raise ValueError(f"v_max {self.v_max} must be > 0 and finite")
        if self.v_min > self.v_max:
            raise ValueError(f"v_min {self.v_min} > v_max {self.v_max}")
        if not 0 < self.temperature < math.inf:
            raise ValueError(f"temperature {self.temperature} must be > 0 and finite")
        if not 0 <= self.relocalise < 1:
            raise ValueError(f"relocalise {self.relocalise} must lie in [0, 1)")
        if not 0 <= self.agreement < math.inf:
            raise ValueError(f"agreement {self.agreement} must be >= 0 and finite")
        if self.scores not in SCORES:
            raise ValueError(f"scores {self.scores!r} is no score; valid: {', '.join(SCORES)}")
        if self.scores == "rank" and self.contrast_window != 0:
            raise ValueError(f"scores 'rank' ranks the whole row; contrast_window {self.contrast_window} must be 0")

    def sampled_velocities(self) -> np.ndarray:
        """(V,) the distinct signed velocities of the windowed method: ``velocities`` evenly
        spaced in [v_min, v_max] (one is their midpoint, the centre of the prior), and their
        negatives when ``reverse``."""
        if self.velocities == 1:
            forward = np.array([(self.v_min + self.v_max) / 2])
        else:
            forward = np.linspace(self.v_min, self.v_max, self.velocities)
        return np.unique(np.concatenate([forward, -forward])) if self.reverse else forward


SCORES = ("z", "rank")

# Acklam's rational approximation of the standard normal quantile (relative error < 1.2e-9)
_A = (-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02, 1.383577518672690e02, -3.066479806614716e01, 2.506628277459239e00)
_B = (-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02, 6.680131188771972e01, -1.328068155288572e01, 1.0)
_C = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00, -2.549732539343734e00, 4.374664141464968e00, 2.938163982698783e00)
_D = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00, 3.754408661907416e00, 1.0)
_TAIL = 0.02425


def normal_quantile(p: np.ndarray) -> np.ndarray:
    """The standard normal quantile of every p in (0, 1), numpy only (a robot's runtime has no
    scipy)."""
    p = np.asarray(p, dtype=float)
    out = np.empty_like(p)
    low, high = p < _TAIL, p > 1 - _TAIL
    mid = ~(low | high)
    q = p[mid] - 0.5
    r = q * q
    out[mid] = np.polyval(_A, r) * q / np.polyval(_B, r)
    for side, sign, tail in ((low, 1.0, p[low]), (high, -1.0, 1 - p[high])):
        t = np.sqrt(-2 * np.log(tail))
        out[side] = sign * np.polyval(_C, t) / np.polyval(_D, t)
    return out


def rank_scores(row: np.ndarray) -> np.ndarray:
    """(N,) each map frame's rank in ``row`` (0 the lowest; ties share their mean rank, so
    equal similarities stay equal) as the normal quantile of (rank + 0.5) / N: monotone, so
    the row's ranking stays."""
    n = row.size
    order = np.argsort(row, kind="stable")
    values = row[order]
    starts = np.r_[0, np.flatnonzero(np.diff(values)) + 1]
    ends = np.r_[starts[1:], n]
    ranks = np.empty(n)
    ranks[order] = np.repeat((starts + ends - 1) / 2, ends - starts)
    return normal_quantile((ranks + 0.5) / n)


def local_contrast(row: np.ndarray, window: int) -> np.ndarray:
    """(N,) ``row`` minus the mean of each map frame's local window, divided by that window's
    (population) standard deviation; 0 where the window is flat (spread <= ``FLAT``). A
    ``window`` of 0 is the whole row: one z-score per row, monotone, so the row's ranking stays.

    The window of map frame j is the ``min(window, N)`` consecutive frames centred on j
    (starting at j - window // 2), slid inward at the map ends so that it always holds as
    many frames: a truncated window would give the end frames a noisier spread. Running sums
    make it O(N) for any window.
    """
    n = row.size
    w = n if window == 0 else min(window, n)
    # centred, so that the running sums stay small and E[x^2] - E[x]^2 does not cancel
    x = row - row.mean()
    sums = np.concatenate(([0.0], np.cumsum(x)))
    squares = np.concatenate(([0.0], np.cumsum(x * x)))
    mean = (sums[w:] - sums[:-w]) / w  # (n - w + 1,) by window start
    spread = np.sqrt(np.maximum((squares[w:] - squares[:-w]) / w - mean * mean, 0.0))
    start = np.clip(np.arange(n) - w // 2, 0, n - w)
    mean, spread = mean[start], spread[start]
    return np.divide(x - mean, spread, out=np.zeros(n), where=spread > FLAT)


class Matcher(ABC):
    """The interface of every method: a stream of (N,) similarity rows in, (N,) scores out."""

    def __init__(self, settings: SequenceSettings, map_size: int):
        _check_int("map_size", map_size, 1)
        self.settings = settings
        self.map_size = int(map_size)

    @abstractmethod
    def reset(self) -> None:
        """Forget the stream: the next ``step`` is the first query of a traversal."""

    @abstractmethod
    def step(self, similarity: np.ndarray) -> np.ndarray:
        """(N,) similarities of the next query to every map frame in, (N,) scores out."""

    def match(self, similarities: np.ndarray) -> np.ndarray:
        """(Q, N) scores of a whole query traversal, (Q, N) similarities in temporal order.

        The same as ``reset()`` and then ``step`` row by row; the matcher is left after the
        last row, so that ``step`` can go on with the traversal.
        """
        similarities = np.asarray(similarities, dtype=float)
        if similarities.ndim != 2 or similarities.shape[1] != self.map_size:
            raise ValueError(f"similarities has shape {similarities.shape}; expected (Q, {self.map_size})")
        self.reset()
        return np.stack([self.step(row) for row in similarities]) if len(similarities) else np.zeros((0, self.map_size))

    def _prepare(self, similarity: np.ndarray) -> np.ndarray:
        """The checked (N,) float64 row, contrast-normalised when the settings ask for it."""
        row = np.asarray(similarity, dtype=float)
        if row.shape != (self.map_size,):
            raise ValueError(f"similarity has shape {row.shape}; expected ({self.map_size},)")
        bad = ~np.isfinite(row)
        if bad.any():
            raise ValueError(f"similarity is not finite at map frame {int(bad.argmax())} ({row[bad.argmax()]})")
        if not self.settings.contrast:
            return row
        return rank_scores(row) if self.settings.scores == "rank" else local_contrast(row, self.settings.contrast_window)


MATCHERS: dict[str, type[Matcher]] = {}


def register(name: str):
    """Class decorator: ``MATCHERS[name] = cls``."""

    def add(cls):
        if name in MATCHERS:
            raise ValueError(f"matcher '{name}' is registered twice ({MATCHERS[name].__qualname__}, {cls.__qualname__})")
        MATCHERS[name] = cls
        return cls

    return add


def build_matcher(name: str, map_size: int, **settings) -> Matcher:
    """The matcher registered as ``name`` over a map of ``map_size`` frames, with the
    ``SequenceSettings`` fields given as keywords (the defaults for the others)."""
    if name not in MATCHERS:
        raise ValueError(f"name {name!r} is no matcher; valid: {', '.join(sorted(MATCHERS))}")
    valid = {f.name for f in fields(SequenceSettings)}
    unknown = sorted(set(settings) - valid)
    if unknown:
        raise ValueError(f"settings {unknown[0]!r} is no setting; valid: {', '.join(sorted(valid))}")
    return MATCHERS[name](SequenceSettings(**settings), map_size)


for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")

__all__ = ["FLAT", "MATCHERS", "SCORES", "Matcher", "SequenceSettings", "build_matcher", "local_contrast", "normal_quantile", "rank_scores", "register"]
