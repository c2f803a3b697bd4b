"""The windowed (SeqSLAM) matcher against a naive loop, and on hand-made drives."""

import math

import numpy as np
import pytest

from adapt.evaluation.recall import recall_at_k
from adapt.evaluation.sequence import SequenceSettings, build_matcher, local_contrast
from adapt.evaluation.sequence.windowed import WindowedMatcher
from tests.evaluation.sequence.conftest import MAP, drive, naive_contrast, wrong_frames


def naive_windowed(similarities, s: SequenceSettings):
    """Explicit loops over t, j, v and k of the mean along each drive (a term off the map
    counts as 0), best drive per map frame."""
    q, n = similarities.shape
    rows = [naive_contrast(r, s.contrast_window) if s.contrast else r for r in similarities]
    forward = list(np.linspace(s.v_min, s.v_max, s.velocities)) if s.velocities > 1 else [(s.v_min + s.v_max) / 2]
    velocities = forward + [-v for v in forward] if s.reverse else forward
    scores = np.zeros((q, n))
    for t in range(q):
        for j in range(n):
            best = -math.inf
            for v in velocities:
                total, count = 0.0, min(s.length, t + 1)
                for k in range(count):
                    i = j - int(math.copysign(math.floor(abs(v) * k + 0.5), v))
                    if 0 <= i < n:
                        total += rows[t - k][i]
                best = max(best, total / count)
            scores[t, j] = best
    return scores


@pytest.mark.parametrize(
    "settings",
    [
        {},
        {"contrast": False},
        {"length": 4, "v_min": 0, "v_max": 1.5, "velocities": 4, "reverse": True},
        {"length": 3, "v_min": 0.5, "v_max": 2.5, "velocities": 1, "contrast_window": 4},
        # drives longer than the map: most terms fall off its ends
        {"length": 6, "v_min": 2, "v_max": 7, "velocities": 3, "reverse": True, "contrast_window": 50},
    ],
)
def test_matches_naive(settings):
    similarities = np.random.default_rng(len(settings)).uniform(-1, 1, (14, 25))
    s = SequenceSettings(**settings)
    np.testing.assert_allclose(WindowedMatcher(s, 25).match(similarities), naive_windowed(similarities, s), rtol=0, atol=1e-9)


def test_start_of_the_stream_uses_the_frames_it_has():
    similarities = np.random.default_rng(1).uniform(-1, 1, (6, 30))
    long = WindowedMatcher(SequenceSettings(length=10), 30).match(similarities)
    np.testing.assert_allclose(long[0], local_contrast(similarities[0], 0), rtol=0, atol=1e-12)
    # before L frames are seen it is the matcher of the frames seen so far
    for t in range(6):
        short = WindowedMatcher(SequenceSettings(length=t + 1), 30).match(similarities[: t + 1])
        np.testing.assert_allclose(long[t], short[t], rtol=0, atol=1e-12)


def test_length_one_without_contrast_is_single_frame_recall_exactly():
    similarities = np.random.default_rng(5).uniform(-1, 1, (25, 40)).astype(np.float32)
    scores = build_matcher("windowed", 40, length=1, contrast=False, reverse=True).match(similarities)
    np.testing.assert_array_equal(scores, similarities)
    positives = [np.array([q, q + 1]) for q in range(25)]
    single, sequence = (recall_at_k(np.argsort(-s, axis=1, kind="stable")[:, :5], positives, (1, 5)) for s in (similarities, scores))
    assert sequence.recalls == single.recalls
    np.testing.assert_array_equal(sequence.correct, single.correct)


def windowed(path, **settings):
    return WindowedMatcher(SequenceSettings(length=5, **settings), MAP).match(drive(path))


def test_a_constant_speed_drive_is_found_where_single_frames_fail():
    path = [5 + t for t in range(40)]
    assert wrong_frames(drive(path), path) == list(range(40))
    assert wrong_frames(windowed(path), path) == [0]  # the first query is one frame


def test_a_stop_is_tracked_when_v_min_is_zero():
    # drives at 1 frame per query, stands at map frame 15 from t = 10 to 17, drives on
    path = list(range(5, 15)) + [15] * 8 + list(range(16, 30))
    # the speed changes at t = 11 and t = 18; for L - 1 queries after each the window is no straight drive
    changes = {*range(11, 15), *range(18, 22)}
    assert set(wrong_frames(windowed(path, v_min=0, v_max=1.5, velocities=4), path)) <= {0} | changes
    # without a standstill among the drives the stop is lost once the window holds only it
    assert set(wrong_frames(windowed(path), path)) & {14, 15, 16, 17}


def test_a_speed_change_is_followed():
    path = list(range(15)) + [15 + math.floor(1.5 * k + 0.5) for k in range(25)]
    assert set(wrong_frames(windowed(path, v_min=1, v_max=1.5, velocities=3), path)) <= {0, *range(16, 20)}


def test_a_reverse_drive_needs_reverse():
    path = [55 - t for t in range(40)]
    assert set(wrong_frames(windowed(path, reverse=True), path)) <= {0}
    assert len(wrong_frames(windowed(path), path)) > 30


def test_map_ends():
    # from map frame 0 at the start of the stream, and entering it there after 6 queries off
    # the route: at the entry only the query itself lies on the map, and the drive's terms off
    # the map count as 0, so the match is right again within a few frames (before L)
    assert set(wrong_frames(windowed(list(range(30))), list(range(30)))) <= {0}
    entering = [None] * 6 + list(range(30))
    assert set(wrong_frames(windowed(entering), entering)) <= set(range(6, 6 + 5))
    # running off the map's last frame, forwards and (with reverse) backwards from it
    leaving = list(range(40, MAP)) + [None] * 6
    assert set(wrong_frames(windowed(leaving), leaving)) <= {0}
    backwards = [MAP - 1 - t for t in range(30)]
    assert set(wrong_frames(windowed(backwards, reverse=True), backwards)) <= {0}


def test_off_route_queries_are_forgotten_within_l_frames():
    # 6 queries off the route (rows of noise), back on it 10 map frames further on at t = 21
    path = list(range(15)) + [None] * 6 + list(range(25, 50))
    assert set(wrong_frames(windowed(path), path)) <= {0, *range(21, 21 + 5 - 1)}


def test_drive_is_the_trajectory_behind_a_score():
    # two map frames per query frame, among drives of 1, 1.5 and 2: the drive behind the true
    # frame's score is the path itself, newest first
    path = [5 + 2 * t for t in range(12)]
    matcher = WindowedMatcher(SequenceSettings(length=5, v_min=1.0, v_max=2.0, velocities=3), MAP)
    for t, row in enumerate(drive(path)):
        matcher.step(row)
        np.testing.assert_array_equal(matcher.drive(path[t]), path[t::-1][:5])


def test_drive_sums_to_the_score_and_needs_a_step():
    similarities = np.random.default_rng(3).uniform(-1, 1, (9, 20))
    matcher = WindowedMatcher(SequenceSettings(length=4, v_min=0, v_max=2, velocities=5, reverse=True, contrast=False), 20)
    with pytest.raises(ValueError, match="no query has been matched"):
        matcher.drive(0)
    for t, row in enumerate(similarities):
        scores = matcher.step(row)
        for j in (0, 7, 19):
            frames = matcher.drive(j)
            # terms off the map add 0, as in the score
            inside = [similarities[t - k, i] for k, i in enumerate(frames) if 0 <= i < 20]
            assert len(frames) == min(4, t + 1) and frames[0] == j
            assert sum(inside) / len(frames) == pytest.approx(scores[j], abs=1e-12)
