"""Single-traversal batches of (anchor, temporal positive) frame pairs for InfoNCE with
in-batch negatives, as the paper trains them."""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np


def pair_anchors(ids: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For a traversal's increasing frame ids: the [lo, hi) positions within +-k ids of each
    frame, and the positions of the frames that have another frame there (the anchors)."""
    lo, hi = np.searchsorted(ids, ids - k, "left"), np.searchsorted(ids, ids + k, "right")
    return lo, hi, np.flatnonzero(hi - lo > 1)


class TemporalPairSampler:
    """Batch sampler over the frames of one or more traversals; every batch is one traversal's.

    ``traversals`` gives, per traversal, either its length (frames 0..L-1) or its frame ids in
    temporal order (e.g. ``Traversal.ids`` after splitting, where gaps are real time gaps).
    Dataset indices are the traversals concatenated in the given order. Every frame with at
    least one other frame within +-k ids of its own traversal can be an anchor, paired with a
    positive drawn uniformly from that window (never itself).

    A batch never mixes traversals, so the same place on another pass is never a negative
    (cross-traversal correspondence is the ground truth that training must not use). Inside a
    batch, anchors are distinct frames, but nothing keeps them apart: a frame may be one
    anchor's positive and another anchor, or within +-k of another anchor. InfoNCE masks such
    near-duplicates instead of contrasting them (``adapt.losses.infonce.near_duplicate_mask``),
    which lets a 64-anchor batch come from a 120-frame train block.

    Epoch: a traversal with m anchors gives ``round(m / batch)`` batches (halves up) from a
    fresh permutation of its anchors. When that is fewer than m / batch, the anchors past the
    last full batch sit the epoch out (a different set every epoch); when more, the last
    batch is topped up with anchors drawn from the earlier batches of the epoch, so it still
    has distinct anchors. Each traversal's frames are thus covered about once per epoch, and
    the traversals' shares of the batches follow their anchor counts. The batches of all
    traversals are then put in random order. ``len()`` is the same every epoch.

    Sharding: every rank computes the same global batches of ``batch_size * num_replicas``
    pairs from ``seed`` and the epoch, and yields its own slice of each, so the ranks' slices
    are disjoint, come from one traversal, and all ranks see the same number of batches.
    Yields lists of ``(anchor, positive)`` dataset-index tuples; a dataset whose
    ``__getitem__`` accepts such a tuple returns both images.
    """

    def __init__(
        self,
        traversals: Sequence[int | Sequence[int]],
        batch_size: int,
        k: int = 3,
        seed: int = 0,
        num_replicas: int = 1,
        rank: int = 0,
        names: Sequence[str] | None = None,
    ):
        if k < 1:
            raise ValueError(f"positive window k must be >= 1, got {k}")
        if batch_size < 1 or not 0 <= rank < num_replicas:
            raise ValueError(f"need batch_size >= 1 and 0 <= rank < num_replicas, got {batch_size}, {rank}, {num_replicas}")
        self.ids = [np.arange(t) if isinstance(t, (int, np.integer)) else np.asarray(t, dtype=np.int64) for t in traversals]
        names = list(names) if names is not None else [str(i) for i in range(len(self.ids))]
        for name, ids in zip(names, self.ids):
            if ids.ndim != 1 or np.any(np.diff(ids) <= 0):
                raise ValueError(f"traversal {name}: frame ids must be strictly increasing")
        self.offsets = np.cumsum([0] + [len(ids) for ids in self.ids[:-1]])
        self.batch_size = batch_size
        self.global_batch = g = batch_size * num_replicas
        self.k = k
        self.seed, self.rank = seed, rank
        self.epoch = 0
        # per traversal: [lo, hi) positions within +-k ids of each frame, and the anchors
        self._windows = []
        self._anchors = []
        for name, ids in zip(names, self.ids):
            lo, hi, anchors = pair_anchors(ids, k)
            if len(anchors) < g:
                raise ValueError(
                    f"traversal {name} is too short for a batch of {g} distinct anchors: {len(anchors)} of its "
                    f"{len(ids)} frames have another frame within +-{k} ids"
                )
            self._windows.append((lo, hi))
            self._anchors.append(anchors)
        self._counts = [int(np.floor(len(a) / g + 0.5)) for a in self._anchors]
        self._cache: tuple[int, list[list[tuple[int, int]]]] | None = None

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def global_batches(self) -> list[list[tuple[int, int]]]:
        """All ranks' batches of this epoch (deterministic in seed and epoch)."""
        if self._cache is None or self._cache[0] != self.epoch:
            self._cache = (self.epoch, self._draw(np.random.default_rng([self.seed, self.epoch])))
        return self._cache[1]

    def _draw(self, rng: np.random.Generator) -> list[list[tuple[int, int]]]:
        g = self.global_batch
        batches = []
        for t, (anchors, n) in enumerate(zip(self._anchors, self._counts)):
            order = rng.permutation(anchors)
            if n * g > len(order):
                used = order[: (n - 1) * g]
                order = np.concatenate([order, rng.choice(used, n * g - len(order), replace=False)])
            lo, hi = self._windows[t]
            for b in range(n):
                p = rng.permutation(order[b * g : (b + 1) * g])
                q = lo[p] + rng.integers(0, hi[p] - lo[p] - 1)
                q += q >= p
                off = int(self.offsets[t])
                batches.append([(off + int(i), off + int(j)) for i, j in zip(p, q)])
        return [batches[i] for i in rng.permutation(len(batches))]

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        lo = self.rank * self.batch_size
        for batch in self.global_batches():
            yield batch[lo : lo + self.batch_size]

    def __len__(self) -> int:
        return sum(self._counts)
