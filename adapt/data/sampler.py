"""Batches of (anchor, temporal positive) frame pairs whose in-batch negatives are true negatives."""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np


class TemporalPairSampler:
    """Batch sampler over the frames of one or more traversals for InfoNCE with in-batch
    negatives.

    ``traversals`` gives, per traversal, either its length (frames 0..L-1) or its frame ids in
    temporal order (e.g. ``Traversal.ids`` after splitting, where gaps are real time gaps).
    Dataset indices are the traversals concatenated in the given order. Every frame with at
    least one other frame within +-k ids of its own traversal can be an anchor, paired with a
    positive drawn uniformly from that window (never itself).

    Rule: two anchors of the same traversal in one batch are at least ``exclusion`` ids apart
    (default and minimum 2k + 1). Their +-k windows then do not overlap, so no image of the
    batch lies within +-k of an anchor other than its own positive. Frames of different
    traversals are never compared: cross-traversal correspondence is not known here.

    Packing, per epoch: there are ``n // batch`` batches for the n anchors. The traversals
    are swept in random order, each from a random frame (wrapping around) in a random
    direction, and each anchor joins a batch that has room and no anchor of its traversal
    closer than ``exclusion``, chosen with probability proportional to the room left. In such
    a sweep only the few batches that took one of the last (or, after the wrap, the first)
    anchors are blocked, so batches fill evenly and stay full even when the rule is tight (a
    600-frame traversal in batches of 64 at exclusion 7, where random first-fit packing
    strands about half the frames); close-but-legal negatives (``exclusion`` apart) still
    occur. The anchors left over (about ``n mod batch``, where the last sweep ends, which
    moves every epoch) and any that find every batch blocked sit the epoch out; only full
    batches are yielded. Near the capacity check's limit fewer batches may come out in some
    epochs; ``len()`` is exact for the current epoch.

    Sharding: every rank computes the same global batches of ``batch_size * num_replicas``
    pairs from ``seed`` and the epoch, and yields its own slice of each, so the union of the
    ranks' batches obeys the rule and all ranks see the same number of batches. Yields lists
    of ``(anchor, positive)`` dataset-index tuples; a dataset whose ``__getitem__`` accepts
    such a tuple returns both images.
    """

    def __init__(
        self,
        traversals: Sequence[int | Sequence[int]],
        batch_size: int,
        k: int = 3,
        exclusion: int | None = None,
        seed: int = 0,
        num_replicas: int = 1,
        rank: int = 0,
    ):
        if k < 1:
            raise ValueError(f"positive window k must be >= 1, got {k}")
        exclusion = 2 * k + 1 if exclusion is None else exclusion
        if exclusion < 2 * k + 1:
            raise ValueError(f"exclusion {exclusion} < 2k + 1 = {2 * k + 1}: positive windows of two anchors could overlap")
        if batch_size < 1 or not 0 <= rank < num_replicas:
            raise ValueError(f"need batch_size >= 1 and 0 <= rank < num_replicas, got {batch_size}, {rank}, {num_replicas}")
        self.ids = [np.arange(t) if isinstance(t, (int, np.integer)) else np.asarray(t, dtype=np.int64) for t in traversals]
        for i, ids in enumerate(self.ids):
            if ids.ndim != 1 or np.any(np.diff(ids) <= 0):
                raise ValueError(f"traversal {i}: frame ids must be strictly increasing")
        self.offsets = np.cumsum([0] + [len(ids) for ids in self.ids[:-1]])
        self.batch_size = batch_size
        self.global_batch = batch_size * num_replicas
        self.k, self.exclusion = k, exclusion
        self.seed, self.rank = seed, rank
        self.epoch = 0
        # per traversal: [lo, hi) positions within +-k ids of each frame, and the anchors
        self._windows = []
        self._anchors = []
        capacity = 0
        for ids in self.ids:
            lo, hi = np.searchsorted(ids, ids - k, "left"), np.searchsorted(ids, ids + k, "right")
            self._windows.append((lo, hi))
            self._anchors.append(np.flatnonzero(hi - lo > 1))
            capacity += _max_spaced(ids[self._anchors[-1]], exclusion)
        if self.global_batch > capacity:
            raise ValueError(
                f"a batch of {self.global_batch} anchors cannot keep {exclusion} frames apart: "
                f"these traversals fit at most {capacity}"
            )
        self._cache: tuple[int, list[list[tuple[int, int]]]] | None = None

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def global_batches(self) -> list[list[tuple[int, int]]]:
        """All ranks' batches of this epoch (deterministic in seed and epoch)."""
        if self._cache is None or self._cache[0] != self.epoch:
            self._cache = (self.epoch, self._pack(np.random.default_rng([self.seed, self.epoch])))
        return self._cache[1]

    def _pack(self, rng: np.random.Generator) -> list[list[tuple[int, int]]]:
        g = self.global_batch
        n_batches = sum(len(a) for a in self._anchors) // g
        room = np.full(n_batches, g)
        far = np.iinfo(np.int64).min // 2
        # frame id of the first and the latest anchor each batch took from the traversal being
        # swept: the nearest taken neighbours on either side of the sweep front
        first, last = np.full(n_batches, far), np.full(n_batches, far)
        batches: list[list[tuple[int, int]]] = [[] for _ in range(n_batches)]
        for t in rng.permutation(len(self.ids)):
            anchors = np.roll(self._anchors[t], -int(rng.integers(max(len(self._anchors[t]), 1))))
            if rng.random() < 0.5:
                anchors = anchors[::-1]
            first[:], last[:] = far, far
            ids, (lo, hi) = self.ids[t], self._windows[t]
            for p in anchors:
                fid = ids[p]
                free = (np.abs(fid - last) >= self.exclusion) & (np.abs(fid - first) >= self.exclusion)
                weight = np.where(free, room, 0).cumsum()
                if not n_batches or weight[-1] == 0:
                    continue
                b = int(np.searchsorted(weight, rng.random() * weight[-1], side="right"))
                q = lo[p] + int(rng.integers(hi[p] - lo[p] - 1))
                q += q >= p
                batches[b].append((int(self.offsets[t] + p), int(self.offsets[t] + q)))
                room[b] -= 1
                if first[b] == far:
                    first[b] = fid
                last[b] = fid
        full = [batches[b] for b in rng.permutation(n_batches) if room[b] == 0]
        for batch in full:
            rng.shuffle(batch)
        return full

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        lo = self.rank * self.batch_size
        for batch in self.global_batches():
            yield batch[lo : lo + self.batch_size]

    def __len__(self) -> int:
        return len(self.global_batches())


def _max_spaced(ids: np.ndarray, spacing: int) -> int:
    """Most ids that can be picked pairwise ``spacing`` apart (greedy from the left is optimal)."""
    count, last = 0, None
    for i in ids:
        if last is None or i - last >= spacing:
            count, last = count + 1, i
    return count
