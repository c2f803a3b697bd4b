import subprocess
import sys

import pytest
import torch

from adapt.errors import ConfigError
from adapt.utils.device import autocast, resolve_device

# a ViT-S forward's buffer pattern at batch 32: activations of 19 MB and 14 MB that live
# across a few ops, then die; minor page faults counted over the last repetitions
FAULTS = """
import resource, sys, torch
from adapt.utils.device import keep_freed_memory
tuned = keep_freed_memory() if sys.argv[1] == "tuned" else None
def forward():
    x = torch.ones(32, 197, 1536, dtype=torch.bfloat16)
    for _ in range(6):
        a = torch.ones(32, 6, 197, 197, dtype=torch.bfloat16)
        y = torch.ones(32, 197, 1536, dtype=torch.bfloat16)
        del a
        x, y = y, None
for _ in range(3):
    forward()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(5):
    forward()
print(tuned, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(mode: str) -> tuple[str, int]:
    out = subprocess.run([sys.executable, "-c", FAULTS, mode], capture_output=True, text=True, check=True).stdout.split()
    return out[0], int(out[1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="mallopt is glibc's")
def test_keep_freed_memory_stops_refaulting_activation_buffers():
    tuned, faults = _faults("tuned")
    _, default_faults = _faults("default")
    # 5 forwards touch ~1.3 GB of buffers: 330k pages if every buffer came from fresh mmaps
    assert tuned == "True" and faults < 2000, (faults, default_faults)
    assert faults < default_faults / 10


def test_resolve_device_and_autocast_errors():
    assert resolve_device("cpu") == torch.device("cpu")
    with pytest.raises(ConfigError, match="unknown device 'tpu9'"):
        resolve_device("tpu9")
    with pytest.raises(ConfigError, match="fp16 is for CUDA"):
        autocast(torch.device("cpu"), "fp16")
