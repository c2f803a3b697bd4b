"""Two gloo processes under torchrun train one model through DistributedDataParallel: identical
weights on both ranks."""

import json
import os
import socket
import subprocess
import sys

import pytest
import torch

from adapt.utils.paths import REPO_ROOT
from tests.training.conftest import train_args


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# joint: both branches in one forward pass; two_stage: a wrapper per stage, the second over
# the head alone on cached tokens of the frozen backbone
@pytest.mark.parametrize(
    "regime, stages, extra",
    [
        ("joint", ["joint"], []),
        ("two_stage", ["backbone", "head"], ["train.distill=dino", "train.epochs=1", "train.head_epochs=1"]),
    ],
)
def test_two_rank_training_keeps_ranks_identical(train_route, tmp_path, regime, stages, extra):
    args = train_args(train_route, tmp_path, "ddp", f"train.regime={regime}", "head.name=salad", "train.batch_ret=2", "train.batch_dist=1", *extra)
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc_per_node=2",
        f"--master_port={free_port()}",
        "--master_addr=127.0.0.1",
        "-m",
        "adapt",
        "train",
        *args,
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    # every stage trained through DDP's wrapper, announced once (rank 0)
    wrapped = [line for line in done.stdout.splitlines() if "DistributedDataParallel" in line]
    assert wrapped == [f"stage {s}: DistributedDataParallel over 2 ranks (gloo)" for s in stages]
    metrics = json.loads((tmp_path / "ddp" / "metrics.json").read_text())
    a, b = metrics["rank_fingerprints"]
    assert a == b
    # logged and checkpointed by rank 0 only: one row per step, not two
    rows = [json.loads(r) for r in (tmp_path / "ddp" / "train_log.jsonl").read_text().splitlines()]
    assert [r["stage"] for r in rows] == [s for s in stages for _ in range(6 // len(stages))]
    state = torch.load(tmp_path / "ddp" / "checkpoints" / "last.pt", weights_only=True)
    assert state["global_step"] == 6
