import pytest
import torch
from torch import nn

from adapt.models.dino_head import DINOHead
from adapt.training.ema import ema_update
from adapt.training.grads import cancel_last_layer_grads, clip_gradients


def test_ema_update_matches_formula_and_ignores_extra_student_modules():
    torch.manual_seed(0)
    teacher = nn.Sequential(nn.Linear(3, 4), nn.Linear(4, 2))
    student = nn.Sequential(nn.Linear(3, 4), nn.Linear(4, 2), nn.Linear(2, 5))
    before = [p.detach().clone() for p in teacher.parameters()]
    ema_update(teacher, student, 0.9)
    for old, t, s in zip(before, teacher.parameters(), student.parameters()):
        torch.testing.assert_close(t, 0.9 * old + 0.1 * s.detach())
    assert all(not p.requires_grad or p.grad is None for p in teacher.parameters())


def test_ema_update_needs_matching_names():
    with pytest.raises(ValueError, match="no parameters named"):
        ema_update(nn.Linear(2, 2), nn.Sequential(nn.Linear(2, 2)), 0.99)


def test_last_layer_gradients_cancelled_only_while_frozen():
    head = DINOHead(8, out_dim=16, hidden=12, bottleneck=4, norm_last_layer=False)
    for epoch, cancelled in [(0, True), (1, False)]:
        head.zero_grad(set_to_none=True)
        head(torch.randn(3, 8)).sum().backward()
        cancel_last_layer_grads(head, epoch, freeze_epochs=1)
        last = [p.grad for n, p in head.named_parameters() if "last_layer" in n]
        assert len(last) == 2 and all((g is None) is cancelled for g in last)
        assert all(p.grad is not None for p in head.mlp.parameters())


def test_clip_gradients_per_parameter():
    a, b = nn.Parameter(torch.zeros(2)), nn.Parameter(torch.zeros(3))
    a.grad, b.grad = torch.tensor([3.0, 4.0]), torch.tensor([0.1, 0.0, 0.0])
    model = nn.Module()
    model.a, model.b = a, b
    norms = clip_gradients(model, 1.0)
    torch.testing.assert_close(norms, torch.tensor([5.0, 0.1]))
    torch.testing.assert_close(a.grad, torch.tensor([0.6, 0.8]), atol=1e-6, rtol=0)
    torch.testing.assert_close(b.grad, torch.tensor([0.1, 0.0, 0.0]))
