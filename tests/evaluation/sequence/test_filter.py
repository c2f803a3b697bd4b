"""The Bayes filter matcher against a naive loop, and on hand-made drives."""

import math
from statistics import NormalDist

import numpy as np
import pytest

from adapt.evaluation.sequence import SequenceSettings
from adapt.evaluation.sequence.filter import FilterMatcher
from tests.evaluation.sequence.conftest import MAP, drive, naive_contrast, wrong_frames


def naive_filter(similarities, s: SequenceSettings):
    """Explicit loops over t, j and the shifts: predict, drop what left the map, relocalise, update."""
    q, n = similarities.shape
    shifts = set(range(math.floor(s.v_min), math.ceil(s.v_max) + 1))
    if s.reverse:
        shifts |= {-x for x in shifts}
    belief, out = None, []
    for t in range(q):
        if not s.contrast:
            row = similarities[t]
        elif s.scores == "rank":  # below it, plus half of the others equal to it, as a normal quantile
            row = [NormalDist().inv_cdf(((similarities[t] < v).sum() + ((similarities[t] == v).sum() - 1) / 2 + 0.5) / n) for v in similarities[t]]
        else:
            row = naive_contrast(similarities[t], s.contrast_window)
        if belief is None:
            prior = [1 / n] * n
        else:
            moved = [0.0] * n
            for j in range(n):
                for x in shifts:
                    if 0 <= j - x < n:
                        moved[j] += belief[j - x] / len(shifts)
            total = sum(moved)
            prior = [(1 - s.relocalise) * (m / total if total > 0 else 1 / n) + s.relocalise / n for m in moved]
        top = max(row)
        posterior = [prior[j] * math.exp((row[j] - top) / s.temperature) for j in range(n)]
        belief = [p / sum(posterior) for p in posterior]
        if s.agreement > 0:
            best = max(range(n), key=lambda j: belief[j])
            out.append([b * math.exp((row[best] - top) / s.agreement) for b in belief])
        else:
            out.append(belief)
    return np.array(out)


@pytest.mark.parametrize(
    "settings",
    [
        {},
        {"contrast": False},
        {"temperature": 1.0, "v_min": 0, "v_max": 1.5, "reverse": True},
        {"contrast": False, "relocalise": 0.0, "temperature": 0.2},
        {"v_min": 1.5, "v_max": 3, "relocalise": 0.3, "contrast_window": 5},
        {"agreement": 0.3},
        {"agreement": 2.0, "contrast": False, "reverse": True},
        {"scores": "rank", "agreement": 0.3},
    ],
)
def test_matches_naive(settings):
    similarities = np.random.default_rng(len(settings)).uniform(-1, 1, (14, 25))
    s = SequenceSettings(**settings)
    np.testing.assert_allclose(FilterMatcher(s, 25).match(similarities), naive_filter(similarities, s), rtol=0, atol=1e-9)


def test_a_map_shorter_than_a_step_matches_naive():
    similarities = np.random.default_rng(2).uniform(-1, 1, (8, 3))
    s = SequenceSettings(v_min=2, v_max=4, reverse=True, contrast=False, temperature=0.3)
    np.testing.assert_allclose(FilterMatcher(s, 3).match(similarities), naive_filter(similarities, s), rtol=0, atol=1e-9)


def test_the_posterior_starts_uniform_and_sums_to_one():
    similarities = np.random.default_rng(3).uniform(-1, 1, (10, 30))
    s = SequenceSettings(contrast=False, temperature=0.5)
    scores = FilterMatcher(s, 30).match(similarities)
    first = np.exp(similarities[0] / 0.5)
    np.testing.assert_allclose(scores[0], first / first.sum(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(scores.sum(axis=1), 1, rtol=0, atol=1e-12)
    assert (scores >= 0).all()


def test_length_and_velocities_do_not_apply():
    similarities = np.random.default_rng(4).uniform(-1, 1, (10, 30))
    one = FilterMatcher(SequenceSettings(length=1, velocities=1), 30).match(similarities)
    np.testing.assert_array_equal(one, FilterMatcher(SequenceSettings(length=20, velocities=9), 30).match(similarities))


def test_a_belief_that_drove_off_the_map_starts_over_uniform():
    # so sharp a likelihood that all belief sits on the last frame, which every shift leaves
    m = FilterMatcher(SequenceSettings(v_min=1, v_max=1, contrast=False, temperature=1e-3), 5)
    row = np.array([0.0, 0.0, 0.0, 0.0, 1.0])
    first = m.step(row)
    assert first[4] == 1.0
    np.testing.assert_array_equal(m.step(row), first)


# the default temperature is for the z-scores of contrast; raw cosine similarities need a sharper one
# the raw-cosine drive and the z-score one these hand-made rows (a look-alike in every row) were
# made for; the default temperature 5 was chosen on real routes, where true matches are broader
TRACKING = [{"contrast": False, "temperature": 0.05}, {"contrast_window": 10, "temperature": 1.0}]


def tracked(path, **settings):
    return FilterMatcher(SequenceSettings(**settings), MAP).match(drive(path))


@pytest.mark.parametrize("likelihood", TRACKING)
def test_a_constant_speed_drive_is_tracked_where_single_frames_fail(likelihood):
    path = [5 + t for t in range(40)]
    assert wrong_frames(drive(path), path) == list(range(40))
    assert set(wrong_frames(tracked(path, **likelihood), path)) <= {0}


@pytest.mark.parametrize("likelihood", TRACKING)
def test_a_stop_and_a_speed_change_are_tracked(likelihood):
    stop = list(range(5, 15)) + [15] * 8 + list(range(16, 30))
    assert set(wrong_frames(tracked(stop, v_min=0, v_max=1.5, **likelihood), stop)) <= {0}
    faster = list(range(15)) + [15 + math.floor(1.5 * k + 0.5) for k in range(25)]
    assert set(wrong_frames(tracked(faster, v_min=1, v_max=1.5, **likelihood), faster)) <= {0}


@pytest.mark.parametrize("likelihood", TRACKING)
def test_a_reverse_drive_is_tracked_with_reverse(likelihood):
    path = [55 - t for t in range(40)]
    assert set(wrong_frames(tracked(path, reverse=True, **likelihood), path)) <= {0}


@pytest.mark.parametrize("likelihood", TRACKING)
def test_map_ends(likelihood):
    assert set(wrong_frames(tracked(list(range(30)), **likelihood), list(range(30)))) <= {0}
    # entering the map at its first frame after 6 queries off the route takes a few frames
    entering = [None] * 6 + list(range(30))
    assert set(wrong_frames(tracked(entering, **likelihood), entering)) <= set(range(6, 10))
    leaving = list(range(40, MAP)) + [None] * 6
    assert set(wrong_frames(tracked(leaving, **likelihood), leaving)) <= {0}
    backwards = [MAP - 1 - t for t in range(30)]
    assert set(wrong_frames(tracked(backwards, reverse=True, **likelihood), backwards)) <= {0}


@pytest.mark.parametrize("likelihood", TRACKING)
def test_off_route_queries_are_recovered_from_within_a_few_frames(likelihood):
    path = list(range(15)) + [None] * 6 + list(range(25, 50))
    assert set(wrong_frames(tracked(path, **likelihood), path)) <= {0, 21, 22, 23}


def test_recovering_far_from_the_belief_needs_relocalise():
    # back on the route at t = 21 twenty-five map frames on, where no drive from the belief reaches
    path = list(range(15)) + [None] * 6 + list(range(40, 59))
    raw = {"contrast": False, "temperature": 0.05}
    assert set(wrong_frames(tracked(path, **raw), path)) <= {0, 21, 22, 23}
    assert set(range(21, 27)) <= set(wrong_frames(tracked(path, **raw, relocalise=0.0), path))


def test_agreement_scales_each_row_and_keeps_the_posteriors_ranking():
    similarities = np.random.default_rng(7).uniform(-1, 1, (12, 40))
    plain = FilterMatcher(SequenceSettings(), 40).match(similarities)
    scaled = FilterMatcher(SequenceSettings(agreement=0.5), 40).match(similarities)
    factor = scaled / plain
    # one factor per row, at most 1 (1 where the frame's own best is the belief's top)
    np.testing.assert_allclose(factor, factor[:, :1].repeat(40, axis=1), rtol=1e-9)
    assert (factor <= 1 + 1e-12).all() and (factor > 0).all()
    np.testing.assert_array_equal(np.argsort(-scaled, axis=1, kind="stable"), np.argsort(-plain, axis=1, kind="stable"))


def test_a_frame_off_the_route_lowers_the_score_but_not_the_belief():
    """A frame of another route favours no map frame: the belief stays where it was, about as
    sure, and only the agreement factor says that this frame does not show that place."""
    path = list(range(5, 25))
    stream = drive([*path, None], MAP)
    plain = FilterMatcher(SequenceSettings(), MAP).match(stream)
    scaled = FilterMatcher(SequenceSettings(agreement=0.3), MAP).match(stream)
    factor = scaled.max(axis=1) / plain.max(axis=1)
    assert abs(int(plain[-1].argmax()) - path[-1]) <= 2 and plain[-1].max() > 0.5 * plain[-2].max()
    assert factor[-1] < 0.01 * factor[-2]
