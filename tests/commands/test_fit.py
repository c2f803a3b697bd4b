"""Every regime through the one loop, exact resume after SIGKILL, the feature cache, NaN stops."""

import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

import adapt.commands.build.training as build_training
from adapt.cli import main
from adapt.commands.build import build_model
from adapt.commands.fit import fit
from adapt.config import load_config
from adapt.errors import ConfigError
from adapt.models.portable import read_model_file
from adapt.training import loop
from adapt.training.distill import METHODS
from adapt.utils.paths import REPO_ROOT
from tests.commands.reference_runs import REGIMES, TOLERANCE, distance, load_reference, perturbed, regime_args, sketch
from tests.training.conftest import train_args

REFERENCE = load_reference()


def weights(run_dir):
    return read_model_file(run_dir / "model.pt")[1]


def digest(state: dict) -> str:
    """The bytes of every tensor of a state dict, in name order (16 hex of their sha1)."""
    h = hashlib.sha1()
    for name in sorted(state):
        h.update(name.encode())
        h.update(state[name].detach().contiguous().reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()[:16]


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def assert_same_weights(a, b, atol=1e-5):
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=atol, rtol=1e-4, msg=k)


@pytest.mark.parametrize("regime", list(REGIMES))
def test_every_regime_trains_and_evaluates(train_route, tmp_path, regime, capsys, one_thread, monkeypatch):
    run_dir = fit(load_config(None, train_args(train_route, tmp_path, regime, *regime_args(regime))))
    err = capsys.readouterr().out.splitlines()
    # it says plainly when nothing trains, and otherwise ends training with one summary line
    nothing = [line for line in err if line.startswith("train.regime=none: nothing is trained")]
    summary = [line for line in err if line.startswith("trained ")]
    assert len(nothing) == (regime == "none") and len(summary) == (regime != "none")
    if summary:
        steps = {"two_stage": 12}.get(regime, 6)
        assert f" {steps} steps in " in summary[0] and "; final loss " in summary[0]
        assert ("loss_ret" in summary[0]) == (regime in ("joint", "head", "two_stage"))
    # on this machine the same config trains to the same bits again
    again = fit(load_config(None, train_args(train_route, tmp_path, f"{regime}-again", *regime_args(regime))))
    assert digest(weights(again)) == digest(weights(run_dir)), "the same config trained to other bits on the same machine"
    # across machines: as close to the reference as TOLERANCE times what one fp32 rounding
    # step of the initial weights moves this run here (tests/commands/reference_runs.py)
    with monkeypatch.context() as m:
        m.setattr(build_training, "build_model", perturbed(build_training.build_model))
        rounded = fit(load_config(None, train_args(train_route, tmp_path, f"{regime}-rounded", *regime_args(regime))))
    mine = sketch(weights(run_dir))
    noise = distance(mine, sketch(weights(rounded)))
    off = distance(mine, REFERENCE["regimes"][regime]["sketch"])
    assert 0 < noise and off <= TOLERANCE * noise, f"{off / noise:.1f} times the fp32 rounding noise away from the reference (tolerance {TOLERANCE:g})"
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["regime"] == regime and set(metrics["queries"]) == {"day_offset", "night"}
    assert all(0 <= q["R@1"] <= q["R@10"] <= 1 for q in metrics["queries"].values())
    assert metrics["train_frames"] == 3 * 24  # train blocks only: 60 % of 40 frames per traversal
    # 2 epochs of 3 steps per stage; two_stage's head stage runs 2 more
    distill, ret = {"joint": (6, 6), "two_stage": (6, 6), "backbone": (6, 0), "head": (0, 6), "none": (0, 0)}[regime]
    assert (metrics["distill_steps"], metrics["retrieval_steps"]) == (distill, ret)
    assert metrics["network"] == ("teacher" if regime == "backbone" else "student")
    assert ("networks" in metrics) == (regime in ("joint", "two_stage", "backbone"))
    if regime == "none":
        assert not (run_dir / "train_log.jsonl").exists()
        return
    rows = [json.loads(r) for r in (run_dir / "train_log.jsonl").read_text().splitlines()]
    stages = {"joint": 1, "two_stage": 2, "backbone": 1, "head": 1}[regime]
    assert len(rows) == stages * 2 * 3 and rows[-1]["global_step"] == len(rows)
    # each row logs the terms of its own stage: two_stage's backbone rows have no InfoNCE term
    assert {r["stage"] for r in rows} == {"joint": {"joint"}, "two_stage": {"backbone", "head"}, "backbone": {"backbone"}, "head": {"head"}}[regime]
    assert all(("loss_ret" in r) == (r["stage"] in ("joint", "head")) and ("loss_dist" in r) == (r["stage"] in ("joint", "backbone")) for r in rows)
    assert all(torch.isfinite(torch.tensor(r["loss"])) for r in rows)
    # one scaling rule for every regime: the warm-up ends at lr * lr_batch / 256 (5e-4 * 16 / 256)
    assert max(r["lr"] for r in rows) == pytest.approx(5e-4 * 16 / 256)


def test_the_reference_check_sees_a_five_percent_change_of_the_learning_rate(train_route, tmp_path, one_thread):
    # what the tolerance lets through is a rounding-level difference, not a change of recipe
    lr = load_config(None, []).optim.lr * 1.05
    run_dir = fit(load_config(None, train_args(train_route, tmp_path, "lr", *regime_args("joint"), f"optim.lr={lr}")))
    ref = REFERENCE["regimes"]["joint"]
    assert distance(sketch(weights(run_dir)), ref["sketch"]) > TOLERANCE * ref["noise"]


def test_sketch_distance_estimates_the_weight_distance():
    rng = torch.Generator().manual_seed(0)
    a = {"w": torch.randn(300, 200, generator=rng), "b": torch.randn(7, generator=rng), "mask": torch.ones(3, dtype=torch.bool)}
    b = {k: v + 1e-3 * torch.randn(v.shape, generator=rng) if v.is_floating_point() else v for k, v in a.items()}
    exact = math.sqrt(sum(float((a[k] - b[k]).double().pow(2).sum()) for k in ("w", "b")))
    assert set(sketch(a)) == {"b", "w"} and sketch(a) == sketch({k: v.clone() for k, v in a.items()})
    assert distance(sketch(a), sketch(b)) == pytest.approx(exact, rel=0.5)
    assert distance(sketch(a), sketch(a)) == 0


def test_two_stage_head_stage_starts_from_the_ema_teacher(train_route, tmp_path):
    args = train_args(train_route, tmp_path, "ts", "train.regime=two_stage", "head.name=salad", "train.distill=dino", "train.epochs=1", "train.head_epochs=1")
    state = torch.load(fit(load_config(None, args)) / "checkpoints" / "last.pt", weights_only=True)
    teacher = {k: v for k, v in state["teacher"].items() if k.startswith("backbone.")}
    # the head stage froze the backbone it started from: it still equals the teacher's
    assert_same_weights({k: state["student"][k] for k in teacher}, teacher, atol=0)


def test_head_regime_needs_a_trainable_head(train_route, tmp_path):
    with pytest.raises(ConfigError, match="head 'cls' has nothing to train"):
        fit(load_config(None, train_args(train_route, tmp_path, "x", "train.regime=head", "head.name=cls")))


def test_joint_moves_backbone_and_head(train_route, tmp_path):
    base = fit(load_config(None, train_args(train_route, tmp_path, "base", "train.regime=none", "head.name=salad")))
    joint = fit(load_config(None, train_args(train_route, tmp_path, "joint", "train.regime=joint", "head.name=salad")))
    a, b = weights(base), weights(joint)
    assert not torch.allclose(a["backbone.vit.blocks.0.attn.qkv.weight"], b["backbone.vit.blocks.0.attn.qkv.weight"])
    assert not torch.allclose(a["head.score.0.weight"], b["head.score.0.weight"])
    # the whole backbone trains (train.trainable_blocks=-1), its patch embedding too
    assert not torch.allclose(a["backbone.vit.patch_embed.proj.weight"], b["backbone.vit.patch_embed.proj.weight"])


def test_trainable_blocks_freeze_the_rest(train_route, tmp_path):
    base = fit(load_config(None, train_args(train_route, tmp_path, "b0", "train.regime=none", "head.name=salad")))
    last = fit(load_config(None, train_args(train_route, tmp_path, "b1", "train.regime=joint", "head.name=salad", "train.trainable_blocks=1")))
    a, b = weights(base), weights(last)
    torch.testing.assert_close(a["backbone.vit.blocks.0.attn.qkv.weight"], b["backbone.vit.blocks.0.attn.qkv.weight"])
    torch.testing.assert_close(a["backbone.vit.pos_embed"], b["backbone.vit.pos_embed"])
    assert not torch.allclose(a["backbone.vit.blocks.1.attn.qkv.weight"], b["backbone.vit.blocks.1.attn.qkv.weight"])


def test_feature_cache_matches_uncached_training(train_route, tmp_path):
    common = ["train.regime=head", "head.name=salad", "head.salad.dropout=0.0"]
    cached = fit(load_config(None, train_args(train_route, tmp_path, "cached", *common, "cache.features=memory")))
    disk = fit(load_config(None, train_args(train_route, tmp_path, "disk", *common, "cache.features=disk", f"cache.features_dir={tmp_path / 'fc'}")))
    plain = fit(load_config(None, train_args(train_route, tmp_path, "plain", *common, "cache.features=none")))
    assert list((tmp_path / "fc").glob("*.f16"))
    # tokens are stored in fp16: the heads agree to fp16 precision, not bit for bit
    assert_same_weights(weights(cached), weights(plain), atol=2e-3)
    assert_same_weights(weights(cached), weights(disk), atol=1e-6)


def test_nan_loss_stops_with_step_and_terms_and_keeps_checkpoint(train_route, tmp_path, monkeypatch, capsys):
    calls = {"n": 0}
    real = loop.retrieval_loss

    def poisoned(*a, **k):
        calls["n"] += 1
        out = real(*a, **k)
        return out * float("nan") if calls["n"] == 3 else out

    monkeypatch.setattr(loop, "retrieval_loss", poisoned)
    args = train_args(train_route, tmp_path, "nan", "train.regime=joint", "head.name=salad", "train.checkpoint_every=1")
    assert main(["train", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "non-finite loss in stage joint, epoch 0, step 2" in err and "loss_ret=nan" in err and "loss_dist=" in err
    state = torch.load(tmp_path / "nan" / "checkpoints" / "last.pt", weights_only=True)
    # the checkpoint before step 2 holds the weights that gave the NaN: the one before it is kept
    assert (state["epoch"], state["step"]) == (0, 1)
    assert not (tmp_path / "nan" / "checkpoints" / "unconfirmed.pt").exists()
    assert not (tmp_path / "nan" / "metrics.json").exists()


def test_sigkill_mid_epoch_then_resume_equals_uninterrupted(train_route, tmp_path):
    args = train_args(train_route, tmp_path, "", "train.regime=joint", "head.name=salad", "train.checkpoint_every=1", "train.steps_per_epoch=5")
    full = fit(load_config(None, [*args, "name=full"]))
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "adapt", "train", *args, "name=killed"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpt = tmp_path / "killed" / "checkpoints" / "last.pt"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if ckpt.exists() and torch.load(ckpt, weights_only=True)["global_step"] >= 3:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    state = torch.load(ckpt, weights_only=True)
    assert 3 <= state["global_step"] < 10 and not (tmp_path / "killed" / "metrics.json").exists()
    assert main(["train", "--resume", str(tmp_path / "killed")]) == 0
    assert_same_weights(weights(full), weights(tmp_path / "killed"))
    log = [json.loads(r) for r in (tmp_path / "killed" / "train_log.jsonl").read_text().splitlines()]
    assert [r["global_step"] for r in log] == list(range(1, 11))


def test_resume_refuses_a_different_config(train_route, tmp_path):
    args = train_args(train_route, tmp_path, "r", "train.regime=joint", "head.name=salad", "train.steps_per_epoch=1")
    fit(load_config(None, args))
    with pytest.raises(ConfigError, match="holds a run of another config; resume it with"):
        fit(load_config(None, [*args, "train.l_ret=0.5"]))


def _part(tree: dict, prefix: str) -> dict:
    return {k[len(prefix) :]: v for k, v in tree.items() if k.startswith(prefix)}


def _fingerprint_of(cfg, backbone: dict, head: dict) -> str:
    model, _ = build_model(cfg)
    model.backbone.load_state_dict(backbone)
    model.head.load_state_dict(head)
    return model.fingerprint()


def test_backbone_regime_evaluates_the_ema_teacher(train_route, tmp_path):
    cfg = load_config(None, train_args(train_route, tmp_path, "bb", "train.regime=backbone", "head.name=gem"))
    run_dir = fit(cfg)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    state = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)
    head = _part(state["student"], "head.")
    teacher = _fingerprint_of(cfg, _part(state["teacher"], "backbone."), head)
    student = _fingerprint_of(cfg, _part(state["student"], "backbone."), head)
    assert metrics["network"] == "teacher" and teacher != student
    assert metrics["rank_fingerprints"] == [teacher]
    # the student is evaluated too, into its own per-query rows, for comparisons network for network
    assert set(metrics["networks"]) == {"teacher", "student"} and metrics["networks"]["teacher"] == metrics["queries"]
    student_rows = (run_dir / "per_query.student.jsonl").read_text().splitlines()
    assert len(student_rows) == len((run_dir / "per_query.jsonl").read_text().splitlines()) > 0
    assert_same_weights(
        weights(run_dir), {**{f"backbone.{k}": v for k, v in _part(state["teacher"], "backbone.").items()}, **{f"head.{k}": v for k, v in head.items()}}
    )


def test_eval_network_can_be_chosen_but_needs_a_teacher(train_route, tmp_path):
    args = train_args(train_route, tmp_path, "st", "train.regime=backbone", "head.name=gem", "eval.network=student", "train.steps_per_epoch=1")
    assert json.loads((fit(load_config(None, args)) / "metrics.json").read_text())["network"] == "student"
    with pytest.raises(ConfigError, match="eval.network=teacher: regime 'head' trains no EMA teacher"):
        fit(load_config(None, train_args(train_route, tmp_path, "x", "train.regime=head", "head.name=salad", "eval.network=teacher")))


@pytest.mark.parametrize("regime, head", [("backbone", "gem"), ("two_stage", "salad")])
def test_dora_distillation_in_the_backbone_stages(train_route, tmp_path, regime, head):
    args = train_args(
        train_route, tmp_path, regime, f"train.regime={regime}", f"head.name={head}", "train.distill=dora", "train.epochs=1", "train.head_epochs=1"
    )
    run_dir = fit(load_config(None, args))
    rows = [json.loads(r) for r in (run_dir / "train_log.jsonl").read_text().splitlines()]
    assert [r["stage"] for r in rows] == ["backbone"] * 3 + ["head"] * 3 * (regime == "two_stage")
    assert all(math.isfinite(r["loss"]) for r in rows) and all(r["loss_dist"] > 0 for r in rows[:3])


def test_dora_distillation_trains_finite_and_resumes_exactly(train_route, tmp_path, monkeypatch):
    args = train_args(train_route, tmp_path, "", "train.regime=joint", "head.name=salad", "train.distill=dora", "train.checkpoint_every=1")
    full = fit(load_config(None, [*args, "name=full"]))
    rows = [json.loads(r) for r in (full / "train_log.jsonl").read_text().splitlines()]
    assert len(rows) == 6 and all(math.isfinite(r["loss_dist"]) and r["loss_dist"] > 0 for r in rows)
    calls = {"n": 0}
    real = METHODS["dora"].loss

    def interrupted(*a, **k):
        calls["n"] += 1
        if calls["n"] == 5:  # the second epoch's second step: mid-epoch, after a checkpoint
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(METHODS["dora"], "loss", interrupted)
    with pytest.raises(KeyboardInterrupt):
        fit(load_config(None, [*args, "name=cut"]))
    monkeypatch.setattr(METHODS["dora"], "loss", real)
    assert torch.load(tmp_path / "cut" / "checkpoints" / "last.pt", weights_only=True)["global_step"] == 4
    assert_same_weights(weights(full), weights(fit(load_config(None, [*args, "name=cut"]))))


def test_monitor_draws_the_recall_curve_without_changing_what_trains(train_route, tmp_path):
    plain = fit(load_config(None, train_args(train_route, tmp_path, "plain", "train.regime=joint", "head.name=salad")))
    watched = fit(load_config(None, train_args(train_route, tmp_path, "watched", "train.regime=joint", "head.name=salad", "eval.monitor_every=4")))
    assert_same_weights(weights(plain), weights(watched), atol=0)
    assert not (plain / "monitor.jsonl").exists()
    rows = [json.loads(r) for r in (watched / "monitor.jsonl").read_text().splitlines()]
    # before the first step, every 4 steps and after the last (6 = 2 epochs of 3 steps)
    assert [r["global_step"] for r in rows] == [0, 4, 6]
    final = json.loads((watched / "metrics.json").read_text())["queries"]
    for q in ("day_offset", "night"):
        assert rows[-1][f"R@1/salad/{q}"] == pytest.approx(final[q]["R@1"])
        assert rows[-1][f"R@5/salad/{q}"] == pytest.approx(final[q]["R@5"])
