"""The paired interval of ΔR@1 against naive computations, and a test of the test: its
false-positive rate on simulated null studies like this project's."""

import itertools
import math

import numpy as np
import pytest
from scipy import stats as sst

from adapt.evaluation.stats import chance_band, chance_recall, holm, paired_effect, route_correlation


def naive_effect(a, b):
    """The module docstring's recipe, written out with loops."""
    sa, q = a.shape
    sb = b.shape[0]
    diff = [sum(a[s, i] for s in range(sa)) / sa - sum(b[s, i] for s in range(sb)) / sb for i in range(q)]
    mean_diff = sum(diff) / q

    def between_seeds(m):
        s = m.shape[0]
        if s < 2:
            return 0.0
        return sum(sum((m[j, i] - m[:, i].mean()) ** 2 for j in range(s)) / (s - 1) for i in range(q)) / q

    na, nb = between_seeds(a), between_seeds(b)
    white = na / sa + nb / sb
    pooled = [(a[:, i].sum() + b[:, i].sum()) / (sa + sb) for i in range(q)]
    pm = sum(pooled) / q
    gamma = [sum((pooled[i] - pm) * (pooled[i + k] - pm) for i in range(q - k)) / q for k in range(q // 3 + 1)]
    place0 = gamma[0] - (na * sa + nb * sb) / (sa + sb) ** 2
    rho = [g / place0 for g in gamma[1:]]
    k = next(lag for lag, r in enumerate(rho + [-1.0], 1) if r < 2 / math.sqrt(q))
    window = min(len(rho), 2 * k)
    inflation = max(1.0, 1 + 2 * sum(max(r, 0.0) for r in rho[:window]))
    # never below one discordant query among the q / inflation effective ones
    place = max(inflation / q, sum((d - mean_diff) ** 2 for d in diff) / (q - 1) - white)
    var = white / q + place * inflation / q
    for m, n in ((a, na), (b, nb)):
        s = m.shape[0]
        if s > 1:
            runs = [m[j].mean() for j in range(s)]
            var += max(0.0, sum((r - sum(runs) / s) ** 2 for r in runs) / (s - 1) - n / q) / s
    return mean_diff, math.sqrt(var), window


def route_outcomes(rng, queries=117, seeds=5, seed_spread=0.1, place=0.3, noise=0.4, base=0.5, rho=0.8, offset=0.0):
    """Per-query correctness of two models on one route: a place difficulty shared by both
    and a place effect of each model's own, both AR(1) along the route, a seed effect per
    run and per-(seed, query) noise, thresholded. ``offset`` shifts B's latent score: 0 is
    the null (A and B exchangeable)."""

    def ar1():
        x = np.empty(queries)
        x[0] = rng.normal()
        for i in range(1, queries):
            x[i] = rho * x[i - 1] + math.sqrt(1 - rho**2) * rng.normal()
        return x

    difficulty = ar1()
    threshold = sst.norm.ppf(1 - base) * math.sqrt(1 + place**2 + noise**2 + seed_spread**2)
    out = []
    for shift in (0.0, offset):
        latent = difficulty + place * ar1() + shift
        runs = latent[None] + rng.normal(0, seed_spread, (seeds, 1)) + rng.normal(0, noise, (seeds, queries))
        out.append((runs > threshold).astype(float))
    return out


def test_the_effect_is_the_naive_recipe():
    rng = np.random.default_rng(3)
    for seeds_a, seeds_b in ((5, 5), (5, 1), (3, 7)):
        a, b = route_outcomes(rng, queries=60)
        a, b = a[:seeds_a], np.vstack([b] * 2)[:seeds_b]
        got = paired_effect(a, b)
        delta, se, window = naive_effect(a, b)
        assert got.delta == pytest.approx(delta) and got.se == pytest.approx(se) and got.block == window
        assert (got.seeds_a, got.seeds_b, got.queries) == (seeds_a, seeds_b, 60)
        assert got.r1_a == pytest.approx(a.mean()) and got.r1_b == pytest.approx(b.mean())


def test_interval_p_values_and_detectable_effect_agree():
    rng = np.random.default_rng(4)
    e = paired_effect(*route_outcomes(rng, offset=0.3))
    lo, hi = e.ci(0.95)
    t = sst.t.ppf(0.975, e.df)
    assert (lo, hi) == pytest.approx((e.delta - t * e.se, e.delta + t * e.se))
    # a one-sided p at 0.025 falls exactly where the 95 % interval ends
    assert e.p_above(lo) == pytest.approx(0.025) and e.p_below(hi) == pytest.approx(0.025)
    assert e.p_two_sided() == pytest.approx(2 * min(e.p_above(0), e.p_below(0)))
    assert e.mde() == pytest.approx((sst.t.ppf(0.975, e.df) + sst.t.ppf(0.8, e.df)) * e.se)
    # a true effect as large as the MDE is found about 80 % of the time (normal approximation)
    assert 0.7 < sst.t.sf(sst.t.ppf(0.975, e.df) - e.mde() / e.se, e.df) < 0.9


def test_agreement_on_every_sampled_query_is_not_certainty():
    # two models that agree on all 8 queries might still differ on about one query in 8
    a = np.array([[1, 0, 1, 1, 0, 0, 1, 0]], float)
    e = paired_effect(a, a.copy())
    assert e.delta == 0.0 and e.se == pytest.approx(1 / e.effective_queries) and e.se > 0
    lo, hi = e.ci()
    assert lo < -0.1 and hi > 0.1 and e.p_two_sided() == 1.0
    # so no margin below that floor can be excluded, whatever the agreement
    assert e.p_below(0.014) > 0.4
    with pytest.raises(ValueError, match="same >= 2 queries"):
        paired_effect(a, a[:, :5])


def test_correlation_window_grows_with_route_correlation():
    rng = np.random.default_rng(5)
    white = rng.integers(0, 2, 600).astype(float)
    smooth = np.repeat(rng.integers(0, 2, 60), 10).astype(float)
    assert route_correlation(white, 0.0)[1] < 1.3
    window, inflation = route_correlation(smooth, 0.0)
    # runs of 10 equal outcomes: correlated over about 10 lags, ~ 10 times the variance of a mean
    assert 10 <= window <= 24 and 6 < inflation < 14


def test_chance_recall_is_the_combinatorial_probability():
    for n, p, k in ((117, 7, 1), (117, 7, 5), (117, 7, 10), (10, 3, 4), (5, 5, 2), (4, 0, 3), (3, 1, 5)):
        want = 1 - math.comb(n - p, min(k, n)) / math.comb(n, min(k, n))
        assert chance_recall([p], n, k)[0] == pytest.approx(want)
    # the figures: 117 frames, 7 positives
    assert [round(chance_recall([7], 117, k)[0], 2) for k in (1, 5, 10)] == [0.06, 0.27, 0.47]


def test_chance_band_covers_random_retrieval():
    rng = np.random.default_rng(6)
    hit = chance_recall([7] * 117, 117, 1)
    mean, upper = chance_band(hit)
    draws = (rng.random((20_000, 117)) < hit).mean(1)
    assert mean == pytest.approx(7 / 117) and 0.97 < (draws <= upper).mean() < 0.99


def test_holm_against_its_definition():
    p = [0.01, 0.04, 0.03, 0.005, 0.2]
    order = sorted(range(len(p)), key=lambda i: p[i])
    want = [0.0] * len(p)
    for rank, i in enumerate(order):
        want[i] = min(1.0, max((len(p) - r) * p[order[r]] for r in range(rank + 1)))
    assert holm(p) == pytest.approx(want)
    assert holm([]) == [] and holm([0.3]) == [0.3]


def sign_flip_p(a, b, rounds=400, rng=None):
    """The test this module replaced: seed-averaged per-query differences, signs flipped."""
    d = a.mean(0) - b.mean(0)
    flips = rng.choice((-1.0, 1.0), size=(rounds, len(d)))
    return ((np.abs(flips @ d) / len(d) >= abs(d.mean()) - 1e-12).sum() + 1) / (rounds + 1)


def test_false_positive_rate_of_null_studies_like_ours():
    # 2000 studies of two equal models: 117 test queries whose correctness is correlated
    # along the route as in this project's runs (lag-1 autocorrelation about 0.48), 5 seeds
    # a side, per-seed R@1 spreads from 0.02 to 0.06 as in the committed trained cells, at
    # a day-like and a hard condition
    rng = np.random.default_rng(2026)
    p, spreads, lag1, flips = [], [], [], []
    for study, (seed_spread, base) in zip(range(2000), itertools.cycle(itertools.product((0.03, 0.08, 0.15), (0.5, 0.25)))):
        a, b = route_outcomes(rng, seed_spread=seed_spread, base=base)
        p.append(paired_effect(a, b).p_two_sided())
        spreads.append(a.mean(1).std(ddof=1))
        x = a[0] - a[0].mean()
        lag1.append((x[:-1] @ x[1:]) / (x @ x))
        if study < 300:
            flips.append(sign_flip_p(a, b, rng=rng))
    assert 0.015 < np.median(spreads) < 0.06 and 0.35 < np.mean(lag1) < 0.6
    assert np.mean(np.array(p) < 0.05) <= 0.06
    # the seed-averaged sign flip rejects these equal models far more often
    assert np.mean(np.array(flips) < 0.05) > 0.08


def test_power_against_a_real_difference():
    rng = np.random.default_rng(7)
    found = [paired_effect(*route_outcomes(rng, offset=-0.6)).p_above(0) < 0.025 for _ in range(200)]
    assert np.mean(found) > 0.7
