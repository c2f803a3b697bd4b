"""The reference weights of test_fit's tiny training runs, and the distance a machine may stray.

    python -m tests.commands.reference_runs      # rewrites tests/commands/reference_runs.json

Bit-identical weights hold only within one machine: on another CPU oneDNN, MKL and ATen's
vectorised kernels sum in another order and round the last bits differently, and training
carries those bits on. So what a run is compared with across machines is a distance, in
units of what fp32 rounding alone does to that very run: the same config trained again
from initial weights that differ by one rounding step (each weight times 1 +- 2^-24, the
relative spacing of fp32) moves the final weights by ``noise``. A code change that keeps the
results may move them as far as another CPU's kernels do; measured on the AMD EPYC (Zen 3,
AVX2) that wrote the reference, with the kernels switched by ATEN_CPU_CAPABILITY=default,
ONEDNN_MAX_CPU_ISA=SSE41 and two threads instead of one, that was 0.02 to 1.03 noise in every
regime; a learning rate 1 % higher moved joint training 8.9 noise. The tests allow
``TOLERANCE`` = 8 noise.

The reference cannot hold 4M weights per regime, so it holds their CountSketch: every
element of a tensor is added, with a random sign, to one of ``BUCKETS`` buckets, both drawn
from a generator seeded by the tensor's name. The sketch is the same linear map on every
machine, and the norm of the difference of two sketches estimates the norm of the
difference of the weights.
"""

from __future__ import annotations

import json
import platform
import re
import sys
import tempfile
import zlib
from pathlib import Path

import numpy as np
import torch

REFERENCE = Path(__file__).with_name("reference_runs.json")
BUCKETS = 16
TOLERANCE = 8.0
# train.regime -> (head.name, further overrides): one head per regime, as test_fit runs them
REGIMES = {
    "joint": ("salad", ()),
    "two_stage": ("crisalad", ("train.head_epochs=2", "train.distill=dino")),
    "backbone": ("gem", ()),
    "head": ("netvlad", ("head.netvlad.clusters=4",)),
    "none": ("vlad", ("head.vlad.clusters=4",)),
}


def regime_args(regime: str) -> list[str]:
    head, extra = REGIMES[regime]
    return [f"train.regime={regime}", f"head.name={head}", *extra]


def sketch(state: dict[str, torch.Tensor]) -> dict[str, list[float]]:
    """The CountSketch of every floating-point tensor of ``state``."""
    out = {}
    for name in sorted(state):
        t = state[name]
        if not t.is_floating_point():
            continue
        values = t.detach().double().reshape(-1).numpy()
        rng = np.random.default_rng(zlib.crc32(name.encode()))
        buckets = rng.integers(0, BUCKETS, len(values))
        signs = rng.integers(0, 2, len(values)) * 2.0 - 1.0
        out[name] = np.bincount(buckets, weights=signs * values, minlength=BUCKETS).tolist()
    return out


def distance(a: dict[str, list[float]], b: dict[str, list[float]]) -> float:
    """The estimated L2 distance of the two weight sets whose sketches these are."""
    if a.keys() != b.keys():
        raise ValueError(f"the sketches cover other tensors: {sorted(a.keys() ^ b.keys())[:5]}")
    return float(np.sqrt(sum(((np.asarray(a[k]) - np.asarray(b[k])) ** 2).sum() for k in a)))


def perturbed(build_model, seed: int = 1):
    """``build_model`` (of ``adapt.commands.build``) with every initial weight multiplied by
    1 +- 2^-24 (random signs from ``seed``): one fp32 rounding step."""

    def perturbed_build_model(cfg):
        model, weights = build_model(cfg)
        g = torch.Generator().manual_seed(seed)
        with torch.no_grad():
            for p in model.parameters():
                p.mul_(1 + 2.0**-24 * (torch.randint(0, 2, p.shape, generator=g) * 2 - 1))
        return model, weights

    return perturbed_build_model


def load_reference() -> dict:
    return json.loads(REFERENCE.read_text())


def _train(root: Path, out: Path, name: str, regime: str) -> dict[str, torch.Tensor]:
    from adapt.commands.fit import fit
    from adapt.config import load_config
    from adapt.models.portable import read_model_file
    from tests.training.conftest import train_args

    run = fit(load_config(None, train_args(root, out, name, *regime_args(regime))))
    return read_model_file(run / "model.pt")[1]


def main() -> int:
    import adapt.commands.build.training as build_training
    from adapt.utils.io import atomic_write_text
    from tests.conftest import write_generic_traversal

    torch.set_num_threads(1)
    tmp = Path(tempfile.mkdtemp(prefix="reference_runs-"))
    root = tmp / "route"
    for seed, name in enumerate(["day", "day_offset", "night"]):  # the train_route fixture
        write_generic_traversal(root / name, 40, seed, spacing=10.0)
    regimes = {}
    for regime in REGIMES:
        plain = sketch(_train(root, tmp, f"{regime}-plain", regime))
        real = build_training.build_model
        build_training.build_model = perturbed(real)
        try:
            ulp = sketch(_train(root, tmp, f"{regime}-ulp", regime))
        finally:
            build_training.build_model = real
        regimes[regime] = {"noise": distance(plain, ulp), "sketch": plain}
    made_with = {
        "command": "python -m tests.commands.reference_runs",
        "cpu": next(
            (ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines() if ln.startswith("model name")), platform.processor()
        ),
        "aten_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "torch": torch.__version__,
        "python": platform.python_version(),
        "threads": 1,
    }
    text = json.dumps({"made_with": made_with, "buckets": BUCKETS, "regimes": regimes}, indent=1)
    # one line per tensor's sketch, so a regenerated file diffs by tensor
    text = re.sub(r"\[\s+([^\[\]]*?)\s+\]", lambda m: "[" + re.sub(r",\s+", ", ", m.group(1)) + "]", text)
    atomic_write_text(REFERENCE, text + "\n")
    print(f"wrote {REFERENCE}: " + ", ".join(f"{r} noise {v['noise']:.3g}" for r, v in regimes.items()), file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
