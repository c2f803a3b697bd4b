import subprocess
import sys

import pytest
import torch

from adapt.errors import ConfigError
from adapt.utils.device import autocast, native_bf16, resolve_device, resolve_precision

# Page-fault counts are not reproducible here (the kernel reclaims idle pages on its own), so
# the test reads glibc's own books: where 24 MiB activation buffers live, and whether their
# memory stays with the process once freed.
MALLINFO = """
import ctypes, sys, torch
from adapt.utils.device import keep_freed_memory

class Info(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = Info
tuned = keep_freed_memory() if sys.argv[1] == "tuned" else None
before = libc.mallinfo2()
buffers = [torch.ones(3 << 22, dtype=torch.float16) for _ in range(3)]  # 3 x 24 MiB
live = libc.mallinfo2()
del buffers
freed = libc.mallinfo2()
print(tuned, (live.hblkhd - before.hblkhd) >> 20, freed.fordblks >> 20)
"""


def _mallinfo(mode: str) -> tuple[str, int, int]:
    out = subprocess.run([sys.executable, "-c", MALLINFO, mode], capture_output=True, text=True, check=True).stdout.split()
    return out[0], int(out[1]), int(out[2])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="mallopt is glibc's")
def test_keep_freed_memory_serves_activations_from_the_heap_and_keeps_them():
    tuned, mmapped_mib, kept_mib = _mallinfo("tuned")
    assert tuned == "True" and mmapped_mib == 0 and kept_mib >= 72
    # glibc's defaults: the first large buffers are fresh mmaps, unmapped again when freed
    _, mmapped_mib, _ = _mallinfo("default")
    assert mmapped_mib >= 72


def test_resolve_device_and_autocast_errors():
    assert resolve_device("cpu") == torch.device("cpu")
    with pytest.raises(ConfigError, match="unknown device 'tpu9'"):
        resolve_device("tpu9")
    with pytest.raises(ConfigError, match="fp16 is for CUDA"):
        autocast(torch.device("cpu"), "fp16")


@pytest.mark.parametrize(
    "amx, avx512_bf16, want",
    [
        (True, False, "bf16"),  # Intel Sapphire Rapids and later
        (False, True, "bf16"),  # AMD Zen 4, Intel Cooper Lake
        (False, False, "fp32"),  # AVX2-only CPUs (AMD Zen 3) and AVX512 without BF16: bf16 is emulated
    ],
)
def test_auto_precision_is_bf16_only_where_the_cpu_multiplies_it(monkeypatch, amx, avx512_bf16, want):
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16)
    cpu = torch.device("cpu")
    assert native_bf16(cpu) == (want == "bf16")
    assert resolve_precision("auto", cpu) == want
    # a precision the user names is kept, whatever the CPU
    assert [resolve_precision(p, cpu) for p in ("bf16", "fp32")] == ["bf16", "fp32"]


@pytest.mark.parametrize("supported, want", [(True, "bf16"), (False, "fp32")])
def test_auto_precision_on_cuda_asks_the_gpu(monkeypatch, supported, want):
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: supported)
    assert resolve_precision("auto", torch.device("cuda")) == want


def test_every_auto_precision_resolves_for_its_device(monkeypatch):
    from adapt.commands.build import eval_precision, extract_options, train_precision
    from adapt.config import load_config
    from adapt.evaluation.extract import ExtractOptions

    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False)
    cfg = load_config(None, ["runtime.device=cpu"])
    assert (cfg.eval.precision, cfg.runtime.precision) == ("auto", "auto")
    assert eval_precision(cfg) == train_precision(cfg) == "fp32"
    assert extract_options(cfg).precision == ExtractOptions((32, 32)).precision == "fp32"
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: True)
    assert eval_precision(cfg) == train_precision(cfg) == extract_options(cfg).precision == "bf16"
