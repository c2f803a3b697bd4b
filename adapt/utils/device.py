"""Device and mixed-precision choices shared by evaluation and training."""

from __future__ import annotations

import contextlib
import ctypes
import logging
import platform

import torch

from adapt.errors import ConfigError

log = logging.getLogger(__name__)

# glibc mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device '{name}' requested but CUDA is not available")
    try:
        return torch.device(name)
    except RuntimeError:
        raise ConfigError(f"unknown device '{name}'") from None


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` multiplies bf16 natively, so that bf16 runs faster than fp32.

    CUDA: the GPU's own answer (Ampere and later). CPU: AMX-BF16 (Intel Sapphire Rapids and
    later) or AVX512-BF16 (AMD Zen 4 and later, Intel Cooper Lake). Elsewhere oneDNN and MKL
    emulate bf16 through fp32 conversions: on the AVX2-only AMD EPYC (Zen 3) of this
    project's build machines a bf16 linear layer took 9x the fp32 one, a plain bf16 matmul 58x
    (reports/bench/precision.md).
    """
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type != "cpu":
        return False
    return bool(torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported())


def cpu_name() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux, else what ``platform`` says): results that
    hold per machine (exact resume, the digits of a table) name the machine they came from."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def resolve_precision(precision: str, device: torch.device) -> str:
    """``auto`` resolved for ``device``: bf16 where it is native (``native_bf16``), else fp32;
    any other precision as given."""
    if precision != "auto":
        return precision
    return "bf16" if native_bf16(device) else "fp32"


def autocast(device: torch.device, precision: str):
    """bf16 autocast where the hardware has it: on CPUs with AMX it runs ViT-S about 3x faster
    than fp32, and on CUDA it needs no grad scaler. fp16 is for older GPUs."""
    if precision == "fp32":
        return contextlib.nullcontext()
    dtype = torch.float16 if precision == "fp16" else torch.bfloat16
    if precision == "fp16" and device.type != "cuda":
        raise ConfigError("precision fp16 is for CUDA; use bf16 or fp32 on CPU")
    return torch.autocast(device_type=device.type, dtype=dtype)


def keep_freed_memory() -> bool:
    """Let glibc reuse freed activation buffers instead of returning them to the kernel.

    PyTorch's CPU allocator is plain malloc. By default glibc serves every buffer above 128 KiB
    to 32 MiB from fresh mmap pages (or trims them off the heap once freed), so each forward
    pass page-faults and zeroes its activations again: about 100k faults per batch of 32 at
    224 px, a sixth of bf16 extraction time (reports/bench/compute.md). Serving buffers up to
    glibc's 32 MiB ceiling from the heap and keeping up to 1 GiB of free heap does what
    jemalloc or tcmalloc would, without preloading them. No-op (False) off glibc.
    """
    try:
        libc = ctypes.CDLL("libc.so.6")
        ok = all(libc.mallopt(k, v) == 1 for k, v in ((_M_MMAP_THRESHOLD, 32 << 20), (_M_TRIM_THRESHOLD, 1 << 30), (_M_TOP_PAD, 64 << 20)))
    except (OSError, AttributeError):
        ok = False
    if not ok:
        log.debug("mallopt unavailable: the C allocator keeps its defaults")
    return ok
