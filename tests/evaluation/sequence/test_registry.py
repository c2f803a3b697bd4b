"""The sequence package: its registry, the shared settings and contrast, the common interface."""

import numpy as np
import pytest

from adapt.evaluation.sequence import MATCHERS, Matcher, SequenceSettings, build_matcher, local_contrast, register
from tests.evaluation.sequence.conftest import naive_contrast


def test_the_methods_are_registered():
    assert set(MATCHERS) == {"windowed", "filter"}
    assert all(issubclass(cls, Matcher) for cls in MATCHERS.values())


def test_unknown_name_lists_the_valid_ones():
    with pytest.raises(ValueError, match="name 'windowd' is no matcher; valid: filter, windowed"):
        build_matcher("windowd", 10)


def test_unknown_setting_lists_the_valid_ones():
    with pytest.raises(ValueError, match="'lenght' is no setting; valid: agreement, contrast, contrast_window, length"):
        build_matcher("windowed", 10, lenght=3)


def test_build_passes_the_settings_on():
    m = build_matcher("filter", 7, length=3, temperature=0.2)
    assert m.map_size == 7 and m.settings == SequenceSettings(length=3, temperature=0.2)


def test_registering_a_name_twice_fails():
    with pytest.raises(ValueError, match="registered twice"):
        register("windowed")(type("Other", (), {}))
    assert MATCHERS["windowed"].__name__ == "WindowedMatcher"


@pytest.mark.parametrize(
    "settings, message",
    [
        ({"length": 0}, "length 0 must be an integer >= 1"),
        ({"length": 2.5}, "length 2.5 must be an integer >= 1"),
        ({"v_min": 1.5, "v_max": 1.2}, "v_min 1.5 > v_max 1.2"),
        ({"v_min": -0.1}, "v_min -0.1 must be >= 0"),
        ({"v_min": float("nan")}, "v_min nan must be >= 0"),
        ({"v_min": 0, "v_max": 0}, "v_max 0 must be > 0"),
        ({"v_max": float("inf")}, "v_max inf must be > 0 and finite"),
        ({"velocities": 0}, "velocities 0 must be an integer >= 1"),
        ({"contrast_window": 1}, "contrast_window 1 must be an integer >= 2"),
        ({"temperature": 0}, "temperature 0 must be > 0"),
        ({"temperature": -1.0}, "temperature -1.0 must be > 0"),
        ({"relocalise": 1.0}, r"relocalise 1.0 must lie in \[0, 1\)"),
        ({"relocalise": -0.01}, r"relocalise -0.01 must lie in \[0, 1\)"),
        ({"agreement": -1.0}, r"agreement -1.0 must be >= 0 and finite"),
        ({"agreement": float("inf")}, r"agreement inf must be >= 0 and finite"),
        ({"scores": "zscore"}, "scores 'zscore' is no score; valid: z, rank"),
        ({"scores": "rank", "contrast_window": 10}, "scores 'rank' ranks the whole row; contrast_window 10 must be 0"),
    ],
)
def test_bad_settings_fail_naming_the_field(settings, message):
    with pytest.raises(ValueError, match=message):
        SequenceSettings(**settings)


def test_sampled_velocities():
    assert SequenceSettings().sampled_velocities() == pytest.approx([0.8, 0.9, 1.0, 1.1, 1.2])
    assert SequenceSettings(v_min=1, v_max=2, velocities=1).sampled_velocities().tolist() == [1.5]
    # a stop is one velocity, also when driving both ways
    assert SequenceSettings(v_min=0, v_max=1, velocities=3, reverse=True).sampled_velocities().tolist() == [-1, -0.5, 0, 0.5, 1]


@pytest.mark.parametrize("window", [2, 3, 4, 10, 17, 50])
def test_contrast_matches_naive(window):
    row = np.random.default_rng(window).uniform(-1, 1, 17)
    np.testing.assert_allclose(local_contrast(row, window), naive_contrast(row, window), rtol=0, atol=1e-9)


def test_contrast_of_a_window_as_long_as_the_map_is_the_row_standardised():
    row = np.random.default_rng(1).uniform(-1, 1, 12)
    np.testing.assert_allclose(local_contrast(row, 12), (row - row.mean()) / row.std(), atol=1e-12)


def test_contrast_is_zero_on_flat_windows():
    # a one-hot path row: away from the peak the windows are flat, near it they are not
    row = np.zeros(30)
    row[15] = 0.9
    out = local_contrast(row, 5)
    np.testing.assert_array_equal(out[:13], 0)
    np.testing.assert_array_equal(out[18:], 0)
    assert out[15] > 0 and out.argmax() == 15
    np.testing.assert_allclose(out, naive_contrast(row, 5), atol=1e-9)


@pytest.fixture(params=sorted(MATCHERS))
def matcher(request):
    return build_matcher(request.param, 20, length=4, v_min=0.5, v_max=1.5, velocities=3, reverse=True)


def test_streaming_equals_offline(matcher):
    similarities = np.random.default_rng(3).uniform(-1, 1, (15, 20))
    offline = matcher.match(similarities)
    assert offline.shape == (15, 20)
    matcher.reset()
    streamed = np.stack([matcher.step(row) for row in similarities])
    np.testing.assert_allclose(offline, streamed, rtol=0, atol=1e-9)
    # match forgets what came before it
    matcher.step(similarities[0])
    np.testing.assert_allclose(matcher.match(similarities), offline, rtol=0, atol=1e-9)


def test_changing_the_returned_scores_leaves_the_stream_alone(matcher):
    rows = np.random.default_rng(4).uniform(-1, 1, (3, 20))
    first = matcher.step(rows[0])
    first[:] = 100.0
    second = matcher.step(rows[1])
    matcher.reset()
    matcher.step(rows[0])
    np.testing.assert_array_equal(matcher.step(rows[1]), second)


def test_an_empty_traversal_has_no_scores(matcher):
    assert matcher.match(np.zeros((0, 20))).shape == (0, 20)


def test_bad_rows_fail_in_one_line(matcher):
    with pytest.raises(ValueError, match=r"similarity has shape \(19,\); expected \(20,\)"):
        matcher.step(np.zeros(19))
    with pytest.raises(ValueError, match=r"similarity has shape \(1, 20\); expected \(20,\)"):
        matcher.step(np.zeros((1, 20)))
    row = np.zeros(20)
    row[7] = np.nan
    with pytest.raises(ValueError, match="similarity is not finite at map frame 7 \\(nan\\)"):
        matcher.step(row)
    with pytest.raises(ValueError, match=r"similarities has shape \(5, 21\); expected \(Q, 20\)"):
        matcher.match(np.zeros((5, 21)))
    with pytest.raises(ValueError, match=r"similarities has shape \(20,\); expected \(Q, 20\)"):
        matcher.match(np.zeros(20))
    bad = np.zeros((3, 20))
    bad[1, 2] = np.inf
    with pytest.raises(ValueError, match="not finite at map frame 2"):
        matcher.match(bad)


@pytest.mark.parametrize("name", sorted(MATCHERS))
@pytest.mark.parametrize("size", [0, -3, 2.0])
def test_bad_map_size_fails(name, size):
    with pytest.raises(ValueError, match=f"map_size {size} must be an integer >= 1"):
        build_matcher(name, size)
