"""The training frames of a route (train blocks only) and the per-epoch step plans over them."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from adapt.augment.clips import clip_frames
from adapt.data.sampler import TemporalPairSampler, pair_anchors
from adapt.data.splits import arc_length
from adapt.data.traversal import Traversal
from adapt.errors import ConfigError
from adapt.training.batches import FrameKeys, StepPlan


class TrainFrames:
    """Train-block frames of several traversals, concatenated in order.

    Positives and clips never cross traversals: the frames of one traversal are a video, the
    correspondence between traversals is the ground truth that adaptation must not use.
    """

    def __init__(self, traversals: Sequence[Traversal]):
        self.traversals = list(traversals)
        self.frames: list[Path] = [f for t in self.traversals for f in t.frames]
        self.offsets = np.cumsum([0] + [len(t) for t in self.traversals[:-1]])
        positions = None
        if any(t.positions is not None for t in self.traversals):
            nan = np.full((1, 2), np.nan)
            positions = np.concatenate([nan.repeat(len(t), 0) if t.positions is None else t.positions for t in self.traversals])
        self.keys = FrameKeys(
            np.repeat(np.arange(len(self.traversals)), [len(t) for t in self.traversals]),
            np.concatenate([t.ids for t in self.traversals]),
            positions,
        )

    def __len__(self) -> int:
        return len(self.frames)


def clip_strides(traversals: Sequence[Traversal], frames: int, seconds: float = 0.0, metres: float = 0.0) -> list[int]:
    """The frame stride inside the clips of each traversal: ``frames``, or where ``seconds``
    (``metres``) is set, the whole number of frames (at least 1) nearest to that time (distance)
    at the traversal's mean step, its duration (distance travelled) over its steps; a
    traversal without timestamps (positions) is a ConfigError naming it and the key."""
    if not (seconds or metres):
        return [frames] * len(traversals)
    key, target = ("video.clip_stride_s", seconds) if seconds else ("video.clip_stride_m", metres)
    strides = []
    for t in traversals:
        if seconds and not t.clock:
            raise ConfigError(
                f"{key}={target:g}: traversal '{t.name}' has no timestamps (its frames are ordered by {t.order}); use video.clip_stride_m or video.clip_stride"
            )
        if metres and t.positions is None:
            raise ConfigError(f"{key}={target:g}: traversal '{t.name}' has no positions; use video.clip_stride_s or video.clip_stride")
        if len(t) < 2:  # no step to measure, and no clip of two frames to space
            strides.append(1)
            continue
        span = float(t.timestamps[-1] - t.timestamps[0]) if seconds else float(arc_length(t.positions)[-1])
        if span <= 0:
            raise ConfigError(
                f"{key}={target:g}: the train block of traversal '{t.name}' {'spans no time' if seconds else 'never moves'}; use video.clip_stride"
            )
        strides.append(max(1, int(np.floor(target * (len(t) - 1) / span + 0.5))))
    return strides


def distill_pool(data: TrainFrames, clips: bool, clip_len: int, clip_stride: int | Sequence[int], clip_spacing: int) -> np.ndarray:
    """What one distillation step draws its batch from: frame indices, or clips (rows of
    ``clip_len`` frame indices) that never cross a traversal; ``clip_stride`` is one frame
    stride for every traversal or one per traversal (``clip_strides``)."""
    if not clips:
        return np.arange(len(data))
    strides = np.broadcast_to(clip_stride, (len(data.traversals),))
    pools = [off + clip_frames(len(t), clip_len, int(s), clip_spacing) for t, off, s in zip(data.traversals, data.offsets, strides)]
    return np.concatenate([p for p in pools if len(p)]) if any(len(p) for p in pools) else np.empty((0, clip_len), int)


def largest_batches(
    data: TrainFrames, pos_window: int, clips: bool, clip_len: int, clip_stride: int | Sequence[int], clip_spacing: int, world_size: int = 1
) -> tuple[int, int]:
    """(retrieval pairs, distillation frames or clips) per rank and step that the train
    blocks can fill: the shortest traversal's anchors and the distillation pool, shared by
    ``world_size`` ranks."""
    anchors = min((len(pair_anchors(t.ids, pos_window)[2]) for t in data.traversals), default=0)
    return anchors // world_size, len(distill_pool(data, clips, clip_len, clip_stride, clip_spacing)) // world_size


def check_pos_window(traversals: Sequence[Traversal], pos_window: int) -> None:
    """InfoNCE's negatives of an anchor are the in-batch frames of its traversal more than
    ``pos_window`` ids away (nearer ones show its place and are masked): a window that spans a
    train block end to end leaves no negative, and the loss is 0 whatever the network does."""
    for t in traversals:
        if len(t) < 2:  # no pair at all: the pair sampler says the block is too short
            continue
        first, last = int(t.ids[0]), int(t.ids[-1])
        if pos_window >= last - first:
            raise ConfigError(
                f"infonce.pos_window={pos_window}: the train block of traversal '{t.name}' spans {last - first} frame ids "
                f"({first}..{last}), so every frame of it is a positive of every other and InfoNCE has no negative; "
                f"set it below {last - first} or train on longer blocks"
            )


def check_mask_radius(traversals: Sequence[Traversal], pos_window: int, radius_m: float, chunk: int = 512) -> None:
    """The metric twin of ``check_pos_window``: in-batch frames within ``radius_m`` metres of an
    anchor are masked too, so a radius that covers a positioned train block leaves no negative
    either. A negative needs a pair more than ``pos_window`` ids apart that is not within the
    radius (or lacks a position); the pairs are scanned in row chunks that stop at the first
    one, which a route of any length finds in its first chunk."""
    if radius_m <= 0:
        return
    for t in traversals:
        if t.positions is None or len(t) < 2:
            continue
        ids, pos = t.ids.astype(np.int64), np.asarray(t.positions, dtype=np.float64)
        span = 0.0
        for start in range(0, len(t), chunk):
            far = np.abs(ids[start : start + chunk, None] - ids[None, :]) > pos_window
            dist = np.sqrt(((pos[start : start + chunk, None] - pos[None, :]) ** 2).sum(-1))
            if (far & ~(dist <= radius_m)).any():  # NaN distances (no position) are not masked
                break
            span = max(span, float(np.nanmax(dist, initial=0.0)))
        else:
            raise ConfigError(
                f"infonce.mask_radius_m: {radius_m:g} m (-1 takes data.radius_m) covers the train block of traversal '{t.name}', "
                f"whose positions span {span:.3g} m, so every frame of it is masked from every other and InfoNCE has no negative; "
                f"set infonce.mask_radius_m below {span:.3g} (0 masks by frame ids only) or train on longer blocks"
            )


class PlanMaker:
    """Builds every rank's ``StepPlan`` for an epoch from ``seed`` and the epoch number alone.

    The distillation branch defines the epoch whenever it runs (one pass over its shuffled
    frames or clips); the retrieval branch then cycles through its pair sampler. Alone, the
    retrieval branch makes one pass of the sampler per epoch. ``steps_per_epoch`` caps both.
    Without ``retrieval`` (no stage runs the retrieval branch) no pair sampler is made, so
    routes too short for a retrieval batch can still be distilled on.
    """

    def __init__(
        self,
        data: TrainFrames,
        *,
        batch_ret: int,
        batch_dist: int,
        pos_window: int,
        clips: bool,
        clip_len: int,
        clip_stride: int | Sequence[int],
        clip_spacing: int,
        steps_per_epoch: int,
        seed: int,
        world_size: int = 1,
        rank: int = 0,
        retrieval: bool = True,
        mask_radius_m: float = 0.0,
    ):
        self.data, self.seed = data, seed
        self.batch_ret, self.batch_dist = batch_ret, batch_dist
        self.world_size, self.rank = world_size, rank
        self.steps_per_epoch = steps_per_epoch
        self.sampler = None
        if retrieval:
            check_pos_window(data.traversals, pos_window)
            check_mask_radius(data.traversals, pos_window, mask_radius_m)
        try:
            if retrieval:
                self.sampler = TemporalPairSampler(
                    [t.ids for t in data.traversals],
                    batch_ret,
                    k=pos_window,
                    seed=seed,
                    num_replicas=world_size,
                    rank=rank,
                    names=[f"'{t.name}'" for t in data.traversals],
                )
        except ValueError as e:
            raise ConfigError(f"train.batch_ret/infonce.pos_window: {e}") from None
        self.pool = distill_pool(data, clips, clip_len, clip_stride, clip_spacing)
        if len(self.pool) < batch_dist * world_size:
            what = f"{clip_len}-frame clips" if clips else "frames"
            raise ConfigError(f"train.batch_dist: {batch_dist * world_size} {what} per step, only {len(self.pool)} in the train blocks")

    def _distill_batches(self, stage: int, epoch: int, n_steps: int) -> list[np.ndarray]:
        rng = np.random.default_rng([self.seed, stage, epoch, 7])
        g = self.batch_dist * self.world_size
        order = np.concatenate([rng.permutation(len(self.pool)) for _ in range(-(-n_steps * g // len(self.pool)))])
        lo = self.rank * self.batch_dist
        return [self.pool[order[s * g + lo : s * g + lo + self.batch_dist]] for s in range(n_steps)]

    def steps(self, retrieval: bool, distill: bool) -> int:
        """Steps of one epoch: one pass of the distillation pool whenever distillation runs
        (the retrieval branch, if it runs too, cycles through its sampler alongside), else
        one pass of the pair sampler (every traversal fills at least one batch, or the sampler
        refused the settings); ``steps_per_epoch`` caps it."""
        n = len(self.pool) // (self.batch_dist * self.world_size) if distill else len(self.sampler)
        return min(n, self.steps_per_epoch) if self.steps_per_epoch else n

    def _retrieval_batches(self, stage: int, epoch: int, n_steps: int) -> list[list[tuple[int, int]]]:
        out: list[list[tuple[int, int]]] = []
        for p in range(-(-n_steps // len(self.sampler))):
            # a different pairing every pass, epoch and stage, still a pure function of the seed
            self.sampler.set_epoch((stage * 100_003 + epoch) * 1_000 + p)
            out += list(self.sampler)
        return out[:n_steps]

    def plan(self, stage: int, epoch: int, retrieval: bool, distill: bool) -> StepPlan:
        n = self.steps(retrieval, distill)
        ret = self._retrieval_batches(stage, epoch, n) if retrieval else None
        dist = self._distill_batches(stage, epoch, n) if distill else None
        return StepPlan(ret, dist, self.seed, stage, epoch, self.rank, self.data.keys)
