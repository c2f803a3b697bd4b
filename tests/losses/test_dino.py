import math

import pytest
import torch

from adapt.losses.dino import dino_loss, update_center


def naive_dino(student, teacher, center, s_temp, t_temp, skip):
    """Loop over (teacher view, student view) pairs and samples, averaging as DINO does."""
    teacher, student, center = [t.tolist() for t in teacher], [s.tolist() for s in student], center.tolist()
    total, terms = 0.0, 0
    for iq, t in enumerate(teacher):
        for v, s in enumerate(student):
            if skip and v == iq:
                continue
            per_sample = []
            for b in range(len(t)):
                z = [(t[b][k] - center[0][k]) / t_temp for k in range(len(t[b]))]
                zmax = max(z)
                q = [math.exp(zi - zmax) for zi in z]
                q = [qi / sum(q) for qi in q]
                y = [s[b][k] / s_temp for k in range(len(s[b]))]
                lse = max(y) + math.log(sum(math.exp(yi - max(y)) for yi in y))
                per_sample.append(-sum(qi * (yi - lse) for qi, yi in zip(q, y)))
            total += sum(per_sample) / len(per_sample)
            terms += 1
    return total / terms


@pytest.mark.parametrize("skip", [True, False])
def test_matches_loop_over_crop_pairs(skip):
    torch.manual_seed(0)
    teacher = [torch.randn(3, 6).double() for _ in range(2)]
    student = [torch.randn(3, 6).double() for _ in range(5)]
    center = torch.randn(1, 6).double() * 0.1
    out = dino_loss(student, teacher, center, 0.1, 0.04, n_global=2, skip_same_view=skip)
    expected = naive_dino(student, teacher, center, 0.1, 0.04, skip)
    assert out.item() == pytest.approx(expected, rel=1e-5)


def test_stacked_tensors_equal_lists_and_gradient_is_student_only():
    torch.manual_seed(0)
    teacher = torch.randn(2 * 4, 10, requires_grad=True)
    student = torch.randn(6 * 4, 10, requires_grad=True)
    center = torch.zeros(1, 10)
    stacked = dino_loss(student, teacher, center, n_global=2, n_student=6)
    listed = dino_loss(list(student.chunk(6)), list(teacher.chunk(2)), center, n_global=2)
    torch.testing.assert_close(stacked, listed)
    stacked.backward()
    assert teacher.grad is None and student.grad.abs().sum() > 0


def test_centring_shifts_the_teacher_target():
    torch.manual_seed(0)
    teacher, student = [torch.randn(4, 5)], [torch.randn(4, 5), torch.randn(4, 5)]
    center = torch.randn(1, 5)
    a = dino_loss(student, teacher, center, n_global=1)
    b = dino_loss(student, [teacher[0] - center], torch.zeros(1, 5), n_global=1)
    torch.testing.assert_close(a, b)


def test_update_center_is_an_ema_of_the_batch_mean():
    center = torch.tensor([[1.0, 2.0]])
    teacher = [torch.tensor([[0.0, 0.0], [2.0, 4.0]]), torch.tensor([[4.0, 8.0]])]
    new = update_center(center, teacher, momentum=0.9)
    mean = torch.tensor([[2.0, 4.0]])
    torch.testing.assert_close(new, 0.9 * center + 0.1 * mean)
    torch.testing.assert_close(center, torch.tensor([[1.0, 2.0]]))  # pure: input untouched


def test_no_pairs_left_is_an_error():
    with pytest.raises(ValueError, match="no"):
        dino_loss([torch.randn(2, 3)], [torch.randn(2, 3)], torch.zeros(1, 3), n_global=1)
