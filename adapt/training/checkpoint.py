"""Atomic training checkpoints that a resumed run continues from exactly.

Everything that decides the rest of a run is saved: student, teacher, optimiser, grad scaler,
DINO centre, the position (stage, step) and the python/numpy/torch RNG states. The data
order needs no saving: it is a function of the seed and the position (``batches.StepPlan``).
Files hold only tensors and plain containers, so they load with ``weights_only=True``.
"""

from __future__ import annotations

import json
import os
import random
from pathlib import Path

import numpy as np
import torch

from adapt.errors import DataError
from adapt.utils.io import atomic_path, load_torch_file

RNG_KEYS = ("python", "numpy", "torch", "cuda")
# what StageRunner._restore and resume_state read from a checkpoint
RESUME_KEYS = ("config", "stage", "epoch", "step", "global_step", "elapsed_s", "student", "teacher", "center", "optimizer", "scaler", "rng")


def rng_state() -> dict:
    version, mt, gauss = random.getstate()
    name, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "python": [version, list(mt), gauss],
        "numpy": {"keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos), "has_gauss": int(has_gauss), "cached": float(cached)},
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }


def set_rng_state(state: dict) -> None:
    version, mt, gauss = state["python"]
    random.setstate((version, tuple(mt), gauss))
    n = state["numpy"]
    np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"]))
    torch.set_rng_state(state["torch"])
    if state["cuda"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(path: Path, state: dict) -> None:
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def load_checkpoint(path: Path, required: tuple[str, ...] = ()) -> dict:
    """A training checkpoint that holds every key in ``required`` (and a complete ``rng`` when
    that is required), else a DataError naming the file and the first key missing."""
    state = load_torch_file(path, "checkpoint")
    if not isinstance(state, dict):
        raise DataError(f"checkpoint: {path} holds a {type(state).__name__}, not a training checkpoint")
    missing = [k for k in required if k not in state]
    if not missing and "rng" in required:
        rng = state["rng"]
        missing = [f"rng.{k}" for k in RNG_KEYS if not isinstance(rng, dict) or k not in rng]
    if missing:
        raise DataError(f"checkpoint: {path} has no '{missing[0]}' (not a complete checkpoint of this version); start the run afresh")
    return state


class CheckpointKeeper:
    """``last.pt`` of a run, written through a waiting file: a new checkpoint becomes
    ``last.pt`` only once the next step's loss is finite (``confirm``), since one whose weights
    give a NaN at once is no last good checkpoint (a resume would diverge right away). Only
    the main rank writes."""

    def __init__(self, path: Path, main: bool = True):
        self.path, self.main = path, main
        self.waiting = path.with_name("unconfirmed.pt")
        self.awaiting = False

    def clear_waiting(self) -> None:
        """A killed run's waiting checkpoint: last.pt resumes exactly all the same."""
        if self.main:
            self.waiting.unlink(missing_ok=True)

    def save(self, state: dict) -> None:
        if self.main:
            save_checkpoint(self.waiting, state)
        self.awaiting = True

    def confirm(self) -> None:
        if self.awaiting and self.main:
            os.replace(self.waiting, self.path)
        self.awaiting = False

    def discard(self) -> None:
        if self.main:
            self.waiting.unlink(missing_ok=True)
        self.awaiting = False


def truncate_log(path: Path, global_step: int) -> list[dict]:
    """Drop the rows of a JSON-lines log after ``global_step`` (a resumed run logs those steps
    again) and a line cut short by a kill; returns the rows kept."""
    if not path.is_file():
        return []
    kept = []
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if row["global_step"] <= global_step:
            kept.append(row)
    path.write_text("".join(json.dumps(r) + "\n" for r in kept))
    return kept


# past this many bytes of weights a continuation state is kept in half precision: it starts a
# new schedule, whose first steps move the weights far more than fp16's rounding
HALF_ABOVE = 64 * 2**20
CONTINUATION = "adapt-continuation-1"


def _floats(state: dict, dtype) -> dict:
    return {k: v.to(dtype) if v.is_floating_point() else v for k, v in state.items()}


def save_continuation(path: Path, checkpoint: dict) -> None:
    """What a later run starts from (``train.init_state``) out of a finished run's last
    checkpoint: student, EMA teacher and DINO centre; no optimiser (a continuation starts its
    own schedule) and no RNG."""
    parts = {k: checkpoint[k] or {} for k in ("student", "teacher")}
    size = sum(v.numel() * v.element_size() for p in parts.values() for v in p.values() if v.is_floating_point())
    dtype = torch.float16 if size > HALF_ABOVE else torch.float32
    center = checkpoint.get("center")
    state = {"format": CONTINUATION, **{k: _floats(p, dtype) for k, p in parts.items()}, "center": None if center is None else center.detach().float().cpu()}
    save_checkpoint(path, state)


def load_continuation(path: Path) -> dict:
    state = load_torch_file(path, "train.init_state")
    if not isinstance(state, dict) or state.get("format") != CONTINUATION:
        raise DataError(f"train.init_state: {path} is not a continuation state (a route version's state.pt)")
    return state


def start_from(state: dict, path: Path, student, teacher_of) -> object:
    """Load ``state`` (``load_continuation``) into ``student`` (its DINO centre too), then
    build its teacher with ``teacher_of(student)`` (None: no teacher) and load the saved
    teacher where there is one; returns the teacher."""
    try:
        student.load_state_dict(state["student"])
        teacher = teacher_of(student)
        if teacher is not None and state["teacher"]:
            teacher.load_state_dict(state["teacher"])
    except RuntimeError as e:
        reason = next((line.strip() for line in str(e).splitlines()[1:] if line.strip()), str(e).splitlines()[0])
        raise DataError(f"train.init_state: {path} does not fit this config's network ({reason}); start afresh (route adapt --from-start)") from None
    head = getattr(student, "dino_head", None)
    if head is not None and state.get("center") is not None and state["center"].shape == head.start_center.shape:
        head.start_center.copy_(state["center"])
    return teacher
