"""Which heads the pretraining monitor reads features with: the registry says, not a list."""

from __future__ import annotations

import torch

from adapt.models.heads import HEAD_ARGS, HEADS
from adapt.models.heads.registry import Head, NoArgs
from adapt.training.monitor import monitor_heads


def test_the_untrained_heads_are_offered_and_have_no_trained_parameters():
    assert monitor_heads() == ("cls", "gem", "mean")
    for name in monitor_heads():
        head = HEADS[name](16, **HEADS[name].untrained_settings)
        assert not any(p.requires_grad for p in head.parameters()), name
        out = head(torch.randn(2, 9, 16), torch.randn(2, 16), (3, 3))
        assert out.shape == (2, 16) and torch.allclose(out.norm(dim=-1), torch.ones(2))


def test_a_head_registered_with_untrained_settings_is_offered_without_another_edit(monkeypatch):
    class MaxHead(Head):
        untrained_settings = {}

        def __init__(self, dim: int):
            super().__init__()
            self.dim = dim

    monkeypatch.setitem(HEADS, "max", MaxHead)
    monkeypatch.setitem(HEAD_ARGS, "max", NoArgs)
    assert "max" in monitor_heads() and "salad" not in monitor_heads()
