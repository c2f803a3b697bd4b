"""Divergence: the run stops, keeps the last checkpoint whose weights were bounded and gave a
finite loss, and says what was in force and what to change."""

import pytest
import torch

from adapt.cli import main
from adapt.training import loop
from tests.training.conftest import train_args


def _last(run_dir):
    return torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)


def _max_weight(state) -> float:
    return max(float(v.abs().max()) for v in state["student"].values() if v.is_floating_point() and v.numel())


def test_exploding_weights_stop_before_they_are_checkpointed(train_route, tmp_path, monkeypatch, capsys):
    """The loss is still finite, but the weights after step 1 are 1000x: that checkpoint is
    never written, last.pt stays the one before, whose weights are ordinary."""
    real, calls = loop.ema_update, {"n": 0}

    def explode(teacher, student, momentum):
        real(teacher, student, momentum)
        calls["n"] += 1
        if calls["n"] == 2:
            with torch.no_grad():
                for p in student.parameters():
                    p.mul_(1000.0)

    monkeypatch.setattr(loop, "ema_update", explode)
    args = train_args(train_route, tmp_path, "boom", "train.regime=joint", "head.name=salad", "train.checkpoint_every=1", "optim.clip_grad=0")
    assert main(["train", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "weights diverged by global step 2 (stage 0, epoch 0, step 2 would run next)" in err and "over 20x the run's start" in err
    assert "optim.clip_grad=0 (off)" in err and "try a lower optim.lr, optim.clip_grad=1.0 under another name=" in err
    state = _last(tmp_path / "boom")
    assert (state["epoch"], state["step"]) == (0, 1) and _max_weight(state) < 100
    assert not (tmp_path / "boom" / "checkpoints" / "unconfirmed.pt").exists()
    assert not (tmp_path / "boom" / "model.pt").exists()


@pytest.mark.parametrize(
    "precision, advice",
    [
        ("fp32", "try a lower optim.lr, optim.clip_grad below 3 under another name="),
        ("bf16", "try a lower optim.lr, optim.clip_grad below 3, runtime.precision=fp32 under another name="),
    ],
)
def test_nan_message_names_lr_clip_precision_and_what_to_try(train_route, tmp_path, monkeypatch, capsys, precision, advice):
    real, calls = loop.retrieval_loss, {"n": 0}

    def poisoned(*a, **k):
        calls["n"] += 1
        out = real(*a, **k)
        return out * float("nan") if calls["n"] == 2 else out

    monkeypatch.setattr(loop, "retrieval_loss", poisoned)
    args = train_args(train_route, tmp_path, "nan", "train.regime=joint", "head.name=salad", "optim.clip_grad=3", f"runtime.precision={precision}")
    assert main(["train", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    # half-way through the 3-step warm-up from 0 to optim.lr * optim.lr_batch / 256
    assert "non-finite loss in stage joint, epoch 0, step 1" in err and "lr 1.56e-05 (optim.lr=0.0005 at optim.lr_batch=16)" in err
    assert f"optim.clip_grad=3, precision {precision}" in err and advice in err
    # checkpoints only at epoch ends: none was written before the NaN
    assert "last good checkpoint: none yet" in err
