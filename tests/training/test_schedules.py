import math

import numpy as np
import pytest

from adapt.training.schedules import cosine_schedule, linear_warmup, teacher_temp_schedule


def test_cosine_schedule_matches_dino_formula():
    base, final, epochs, iters, warm = 0.5, 0.01, 5, 3, 2
    got = cosine_schedule(base, final, epochs, iters, warmup_epochs=warm, start_warmup=0.1)
    assert got.shape == (15,)
    n_warm = warm * iters
    expected = [0.1 + (base - 0.1) * i / (n_warm - 1) for i in range(n_warm)]
    rest = epochs * iters - n_warm
    expected += [final + 0.5 * (base - final) * (1 + math.cos(math.pi * i / rest)) for i in range(rest)]
    np.testing.assert_allclose(got, expected)


def test_ema_momentum_schedule_rises_from_0996_towards_1():
    m = cosine_schedule(0.996, 1.0, 20, 10)
    assert m[0] == 0.996 and np.all(np.diff(m) > 0) and 0.99999 < m[-1] < 1.0


def test_teacher_temperature_schedule_values():
    np.testing.assert_allclose(teacher_temp_schedule(0.04, 0.07, 3, 5), [0.04, 0.055, 0.07, 0.07, 0.07])
    per_iter = teacher_temp_schedule(0.04, 0.07, 3, 5, iters_per_epoch=2)
    np.testing.assert_allclose(per_iter, [0.04, 0.04, 0.055, 0.055, 0.07, 0.07, 0.07, 0.07, 0.07, 0.07])
    np.testing.assert_allclose(teacher_temp_schedule(0.04, 0.04, 0, 2), [0.04, 0.04])


def test_linear_warmup_and_bad_arguments():
    np.testing.assert_allclose(linear_warmup(0.0, 1.0, 5), [0, 0.25, 0.5, 0.75, 1.0])
    with pytest.raises(ValueError):
        cosine_schedule(1.0, 0.0, 2, 3, warmup_epochs=2)
    with pytest.raises(ValueError):
        teacher_temp_schedule(0.04, 0.07, 6, 5)
