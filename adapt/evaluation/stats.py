"""The uncertainty of a Recall@1 difference between two models evaluated on the same queries.

Two sources vary between repetitions of a study, and both belong in the null:

- training seeds: each seed of a trained model is one draw of its training randomness
  (initial head, batch order, crops), so its per-seed R@1 spreads; an off-the-shelf model
  evaluated once has no such spread;
- queries: the test frames are one sample of the route's places, and consecutive frames
  of a route show overlapping views, so their outcomes are correlated: 117 frames carry
  fewer than 117 independent answers.

``paired_effect`` estimates ΔR@1 = R@1(A) - R@1(B), both averaged over their seeds and over
the queries, with a variance that adds three components (a two-level random-effects model,
seed and place):

1. the seed effects of A and of B: the variance of each side's per-seed R@1 over its seeds,
   less the share that the per-query noise between seeds explains (it is counted in 2);
2. the per-query noise between seeds, which is white along the route: the mean over
   queries of each side's variance between its seeds, divided by its seed count;
3. the place part of the per-query difference (what stays of it once 2 is removed), whose
   correlation along the route is that of per-query correctness. That correlation is read
   from all runs of both sides pooled, after removing their seed noise: the correlation
   length K is the first lag at which the autocorrelation drops below the white-noise band
   2 / sqrt(Q); the place variance is inflated by 1 + 2 * (the sum of the positive
   autocorrelations over 2K lags), the flat-top long-run variance of a block of 2K
   queries; Q divided by that inflation is the effective number of independent queries.
   It is at least 1 / (effective queries): two sides that agree on every sampled query
   still leave a difference on about one effective query in that many undetected, so
   identical outcomes give an interval of about ±2 / (effective queries), not of zero width.

The interval and p-values use Student's t with Welch-Satterthwaite degrees of freedom over
the three components (seed counts - 1, effective queries - 1, Q - 1). On 2000 simulated null
studies with the seed spreads (0.02-0.06) and route correlation (lag-1 autocorrelation about
0.5) of this project's runs, its two-sided test at 0.05 rejected 3.0 % of them, where a
sign-flip test over seed-averaged queries rejected 31 % (tests/evaluation/test_stats.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

POWER = 0.8


@dataclass(frozen=True)
class Effect:
    """ΔR@1 of A against B, its standard error and the t reference that goes with it."""

    delta: float
    se: float
    df: float
    r1_a: float
    r1_b: float
    seeds_a: int
    seeds_b: int
    queries: int
    block: int  # queries in the correlation window (2K)
    effective_queries: float  # Q over the place part's variance inflation

    def _t(self, value: float) -> float:
        return (self.delta - value) / self.se if self.se > 0 else np.sign(self.delta - value) * np.inf

    def p_above(self, value: float = 0.0) -> float:
        """One-sided p of H0: Δ <= value (small when A beats B by more than ``value``)."""
        if self.se == 0:
            return 0.0 if self.delta > value else 1.0
        return float(stats.t.sf(self._t(value), self.df))

    def p_below(self, value: float = 0.0) -> float:
        """One-sided p of H0: Δ >= value (small when A falls short of B + ``value``)."""
        if self.se == 0:
            return 0.0 if self.delta < value else 1.0
        return float(stats.t.cdf(self._t(value), self.df))

    def p_two_sided(self, value: float = 0.0) -> float:
        return min(1.0, 2 * min(self.p_above(value), self.p_below(value)))

    def ci(self, level: float = 0.95) -> tuple[float, float]:
        half = float(stats.t.ppf(0.5 + level / 2, self.df)) * self.se if self.se > 0 else 0.0
        return self.delta - half, self.delta + half

    def mde(self, alpha: float = 0.025, power: float = POWER) -> float:
        """The smallest |Δ| a one-sided test at ``alpha`` detects with ``power``, at this
        standard error: (t_{1-alpha} + t_{power}) * se."""
        return float((stats.t.ppf(1 - alpha, self.df) + stats.t.ppf(power, self.df)) * self.se)


def _autocovariance(x: np.ndarray, max_lag: int) -> np.ndarray:
    x = x - x.mean()
    n = len(x)
    return np.array([float(x[: n - k] @ x[k:]) / n for k in range(max_lag + 1)])


def route_correlation(pooled: np.ndarray, seed_noise: float) -> tuple[int, float]:
    """(window, inflation): the correlation window (2K queries) of per-query correctness
    along the route and the variance inflation of a mean over it (module docstring, 3).
    ``pooled`` is the per-query correctness averaged over every run; ``seed_noise`` the part
    of its variance that is noise between seeds."""
    q = len(pooled)
    if q < 4:
        return 1, 1.0
    gamma = _autocovariance(pooled, q // 3)
    place = gamma[0] - seed_noise
    if place <= 0:
        return 1, 1.0
    rho = gamma[1:] / place
    band = 2 / np.sqrt(q)
    k = next((lag for lag, r in enumerate(rho, 1) if r < band), len(rho))
    window = min(len(rho), 2 * k)
    return window, float(max(1.0, 1 + 2 * np.clip(rho[:window], 0, None).sum()))


def paired_effect(a: np.ndarray, b: np.ndarray) -> Effect:
    """ΔR@1 of A against B from their per-query outcomes: ``a`` is (seeds of A, Q) and ``b``
    (seeds of B, Q), 0/1 correctness at rank 1 (or fractions), on the same Q queries in route
    order."""
    a, b = np.atleast_2d(np.asarray(a, np.float64)), np.atleast_2d(np.asarray(b, np.float64))
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1] or a.shape[1] < 2 or not len(a) or not len(b):
        raise ValueError(f"need (seeds, queries) outcomes on the same >= 2 queries, got {a.shape} and {b.shape}")
    q = a.shape[1]
    diff = a.mean(0) - b.mean(0)
    noise = [float(m.var(0, ddof=1).mean()) if len(m) > 1 else 0.0 for m in (a, b)]
    white = noise[0] / len(a) + noise[1] / len(b)
    pooled_noise = (noise[0] * len(a) + noise[1] * len(b)) / (len(a) + len(b)) ** 2
    window, inflation = route_correlation(np.concatenate([a, b]).mean(0), pooled_noise)
    effective = q / inflation
    # no discordant query in the sample does not show that none exist: the place variance is at
    # least that of one discordant query among the effective ones (a plus-one floor in the
    # spirit of the rule of three), so an interval never has zero width
    place = max(1.0 / effective, float(diff.var(ddof=1)) - white)
    parts = [(white / q, q - 1.0), (place * inflation / q, max(1.0, effective - 1))]
    for m, e in zip((a, b), noise):
        if len(m) > 1:
            seed_var = max(0.0, float(m.mean(1).var(ddof=1)) - e / q)
            parts.append((seed_var / len(m), len(m) - 1.0))
    var = sum(v for v, _ in parts)
    df = var**2 / sum(v**2 / d for v, d in parts if v > 0) if var > 0 else float(q - 1)
    return Effect(float(diff.mean()), float(np.sqrt(var)), float(df), float(a.mean()), float(b.mean()), len(a), len(b), q, window, float(effective))


def holm(p: list[float]) -> list[float]:
    """Holm's step-down adjusted p-values (family-wise error at any level), in input order."""
    order = np.argsort(p, kind="stable")
    adjusted = np.empty(len(p))
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(p) - rank) * p[i]))
        adjusted[i] = running
    return adjusted.tolist()


def chance_recall(positives: list[int], database: int, k: int) -> np.ndarray:
    """Per query, the probability that K frames drawn at random from a database of
    ``database`` frames hold at least one of its ``positives[q]`` true matches:
    1 - C(N - P, K) / C(N, K)."""
    n = int(database)
    out = np.empty(len(positives))
    for i, p in enumerate(positives):
        # the product form of C(N - P, K) / C(N, K) avoids huge binomials
        out[i] = 1.0 - float(np.prod([max(0, n - p - j) / (n - j) for j in range(min(k, n))]))
    return out


def chance_band(hit: np.ndarray, z: float = 1.96) -> tuple[float, float]:
    """(mean, upper end) of Recall@K under random retrieval: the mean of the per-query hit
    probabilities ``hit`` and the upper end of its two-sided 95 % range over the queries."""
    hit = np.asarray(hit, np.float64)
    mean = float(hit.mean())
    return mean, mean + z * float(np.sqrt((hit * (1 - hit)).sum())) / len(hit)
