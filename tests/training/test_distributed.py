"""Two gloo processes under torchrun train one model: identical weights on both ranks."""

import json
import os
import socket
import subprocess
import sys

import torch

from adapt.utils.paths import REPO_ROOT
from tests.training.conftest import train_args


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_rank_training_keeps_ranks_identical(train_route, tmp_path):
    args = train_args(train_route, tmp_path, "ddp", "train.regime=joint", "head.name=salad", "train.batch_ret=2", "train.batch_dist=1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", f"--master_port={free_port()}", "--master_addr=127.0.0.1", "-m", "adapt", "train", *args]
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    metrics = json.loads((tmp_path / "ddp" / "metrics.json").read_text())
    a, b = metrics["rank_fingerprints"]
    assert a == b
    # logged and checkpointed by rank 0 only: one row per step, not two
    rows = (tmp_path / "ddp" / "train_log.jsonl").read_text().splitlines()
    assert len(rows) == 2 * 3
    state = torch.load(tmp_path / "ddp" / "checkpoints" / "last.pt", weights_only=True)
    assert state["global_step"] == 6
