import numpy as np
import pytest

from adapt.training.schedules import cosine_schedule, linear_warmup, teacher_temp_schedule

# the values of DINO's utils.cosine_scheduler (facebookresearch/dino) for base 0.5, final 0.01,
# 5 epochs of 3 iterations, 2 warm-up epochs from 0.1: a linspace warm-up of 6 values, then
# 9 cosine values that never reach the final one (DINO's arange stops one short)
DINO_LR = [0.1, 0.18, 0.26, 0.34, 0.42, 0.5, 0.5, 0.485225, 0.442681, 0.3775, 0.297544, 0.212456, 0.1325, 0.067319, 0.024775]
# DINO's teacher momentum, 0.996 -> 1 over 100 epochs of 10 iterations: steps 0, 250, 500, 999
DINO_MOMENTUM = [0.996, 0.99658579, 0.998, 0.99999999]


def test_cosine_schedule_gives_dinos_values():
    got = cosine_schedule(0.5, 0.01, 5, 3, warmup_epochs=2, start_warmup=0.1)
    np.testing.assert_allclose(got, DINO_LR, atol=5e-7)


def test_ema_momentum_schedule_rises_from_0996_towards_1():
    m = cosine_schedule(0.996, 1.0, 100, 10)
    np.testing.assert_allclose(m[[0, 250, 500, 999]], DINO_MOMENTUM, atol=5e-9)
    assert np.all(np.diff(m) > 0)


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
