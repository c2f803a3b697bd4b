"""Training checkpoints: round trip, exact RNG restore, atomic writes and refusal of incomplete files."""

import json
import random

import numpy as np
import pytest
import torch

from adapt.errors import DataError
from adapt.training.checkpoint import (
    RESUME_KEYS,
    RNG_KEYS,
    CheckpointKeeper,
    load_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
    truncate_log,
)


def draws():
    return random.random(), random.gauss(0, 1), np.random.rand(3).tolist(), np.random.randn(), torch.rand(3).tolist()


def complete_state(**over):
    model = torch.nn.Linear(3, 2)
    state = {
        "config": {"name": "run", "train": {"epochs": 2, "betas": [0.9, 0.999]}},
        "stage": 1,
        "epoch": 0,
        "step": 7,
        "global_step": 19,
        "elapsed_s": 12.5,
        "student": model.state_dict(),
        "teacher": model.state_dict(),
        "center": torch.randn(1, 8),
        "optimizer": None,
        "scaler": {"scale": 1024.0},
        "rng": rng_state(),
    }
    return {**state, **over}


def assert_equal(a, b):
    """Nested dicts/lists of tensors and plain values, compared exactly."""
    assert type(a) is type(b)
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_equal(a[k], b[k])
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert_equal(x, y)
    elif isinstance(a, torch.Tensor):
        assert a.dtype == b.dtype and torch.equal(a, b)
    else:
        assert a == b


def test_round_trip_of_tensors_and_nested_state(tmp_path):
    state = complete_state(optimizer=[{"step": torch.tensor(3.0), "exp_avg": torch.randn(2, 3, dtype=torch.float64)}, {"lr": 0.1}])
    state["center"] = state["center"].to(torch.bfloat16)
    path = tmp_path / "ckpt" / "last.pt"  # the folder does not exist yet
    save_checkpoint(path, state)
    back = load_checkpoint(path, RESUME_KEYS)
    assert_equal(back, state)


def test_rng_state_restores_every_generator_exactly(tmp_path):
    random.seed(1)
    np.random.seed(2)
    torch.manual_seed(3)
    draws()
    # each gaussian draw leaves its pair's second value cached: that is state too
    assert random.getstate()[2] is not None and np.random.get_state()[3] == 1
    path = tmp_path / "rng.pt"
    save_checkpoint(path, {"rng": rng_state()})
    want = draws()
    draws()  # move every generator on
    set_rng_state(load_checkpoint(path, ("rng",))["rng"])
    assert draws() == want


def test_rng_state_keys_and_types_load_with_weights_only(tmp_path):
    state = rng_state()
    assert set(state) == set(RNG_KEYS)
    assert state["numpy"]["keys"].dtype == torch.int64 and state["numpy"]["keys"].shape == (624,)
    save_checkpoint(tmp_path / "rng.pt", state)
    assert_equal(torch.load(tmp_path / "rng.pt", weights_only=True), state)


def test_an_existing_file_is_replaced_whole_and_no_temp_file_stays(tmp_path):
    path = tmp_path / "last.pt"
    save_checkpoint(path, {"big": torch.zeros(50_000)})
    big = path.stat().st_size
    save_checkpoint(path, {"small": torch.ones(3)})
    assert path.stat().st_size < big / 10
    assert_equal(load_checkpoint(path), {"small": torch.ones(3)})
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]


class Unsaveable:
    class Refused(Exception):
        pass

    def __reduce__(self):
        raise self.Refused


def test_a_failed_save_keeps_the_old_file(tmp_path):
    path = tmp_path / "last.pt"
    save_checkpoint(path, {"step": 1})
    before = path.read_bytes()
    with pytest.raises(Unsaveable.Refused):
        save_checkpoint(path, {"step": 2, "center": torch.zeros(1000), "hook": Unsaveable()})  # fails once its temp file exists
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["last.pt"]


@pytest.mark.parametrize("missing", ["step", "optimizer", "rng"])
def test_a_missing_resume_key_is_refused_naming_the_file_and_key(tmp_path, missing):
    path = tmp_path / "old.pt"
    state = complete_state()
    del state[missing]
    save_checkpoint(path, state)
    with pytest.raises(DataError, match=f"checkpoint: {path} has no '{missing}' .*start the run afresh"):
        load_checkpoint(path, RESUME_KEYS)
    assert load_checkpoint(path)["stage"] == 1  # nothing required, nothing refused


@pytest.mark.parametrize("rng", [{"python": [], "numpy": {}, "torch": torch.zeros(1)}, "not a dict"])
def test_an_incomplete_rng_state_is_refused(tmp_path, rng):
    path = tmp_path / "old.pt"
    save_checkpoint(path, complete_state(rng=rng))
    first = "cuda" if isinstance(rng, dict) else "python"
    with pytest.raises(DataError, match=f"{path} has no 'rng.{first}'"):
        load_checkpoint(path, RESUME_KEYS)


def test_a_file_that_is_not_a_dict_is_refused(tmp_path):
    path = tmp_path / "weights.pt"
    save_checkpoint(path, [torch.zeros(2)])
    with pytest.raises(DataError, match=f"checkpoint: {path} holds a list, not a training checkpoint"):
        load_checkpoint(path, RESUME_KEYS)


def test_a_kept_checkpoint_becomes_last_only_when_confirmed(tmp_path):
    last = tmp_path / "last.pt"
    keeper = CheckpointKeeper(last)
    keeper.save({"step": 1})
    assert keeper.waiting.is_file() and not last.exists()
    keeper.confirm()
    assert load_checkpoint(last)["step"] == 1 and not keeper.waiting.exists()
    keeper.save({"step": 2})
    keeper.discard()
    # the discarded one never replaces the last good checkpoint
    assert load_checkpoint(last)["step"] == 1 and not keeper.waiting.exists()
    keeper.confirm()  # nothing waits: nothing changes
    assert load_checkpoint(last)["step"] == 1


def test_only_the_main_rank_writes_checkpoints(tmp_path):
    keeper = CheckpointKeeper(tmp_path / "last.pt", main=False)
    keeper.save({"step": 1})
    keeper.confirm()
    assert list(tmp_path.iterdir()) == []


def test_truncate_log_keeps_rows_up_to_the_step_and_drops_a_cut_line(tmp_path):
    log = tmp_path / "train_log.jsonl"
    log.write_text("".join(json.dumps({"global_step": s, "loss": s / 10}) + "\n" for s in range(1, 6)) + '{"global_step": 6, "lo')
    kept = truncate_log(log, 3)
    assert [r["global_step"] for r in kept] == [1, 2, 3]
    assert [json.loads(line)["global_step"] for line in log.read_text().splitlines()] == [1, 2, 3]
    assert truncate_log(tmp_path / "absent.jsonl", 3) == [] and not (tmp_path / "absent.jsonl").exists()
