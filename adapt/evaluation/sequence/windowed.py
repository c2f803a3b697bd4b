"""SeqSLAM's windowed sequence score (Milford & Wyeth, ICRA 2012; OpenSeqSLAM2.0): the mean
similarity of the last L queries along straight drives through the map at sampled speeds."""

from __future__ import annotations

import numpy as np

from adapt.evaluation.sequence import Matcher, SequenceSettings, register


@register("windowed")
class WindowedMatcher(Matcher):
    """For the current query t and map frame j, the score is the max over the sampled
    velocities v (``settings.sampled_velocities()``) of the mean over k = 0..m-1 of
    S'[t-k, j - [v k]], m = min(L, queries seen), S' the (contrast-normalised) rows and
    [x] x rounded to the nearest integer with halves away from zero (so a drive is one
    integer offset per k, the same for every j, and the reverse drive mirrors the forward
    one). A term whose map frame falls outside 0..N-1 counts as 0, the mean of a
    contrast-normalised row: averaging over the terms inside the map instead let frames near
    map frame 0, whose drives hold fewer terms, win on noise (on 1000-frame synthetic maps,
    R@1 0.60 against 0.69 at a true peak of 0.15 over noise of sd 0.1, L = 10). With L = 1 and
    no contrast the scores are the similarity row itself.

    Cost per step: O(V L N) additions of shifted slices of the stored rows, V the distinct
    drives; memory (L, N + 2 P) for the last L rows, P = [v_max (L - 1)].
    """

    def __init__(self, settings: SequenceSettings, map_size: int):
        super().__init__(settings, map_size)
        k = np.arange(settings.length)
        v = settings.sampled_velocities()[:, None]
        offsets = (np.sign(v) * np.floor(np.abs(v) * k + 0.5)).astype(int)
        # velocities that round to the same offsets are one drive
        self._offsets = np.unique(offsets, axis=0)  # (V, L) map frames back from j at each k
        self._pad = int(np.abs(self._offsets).max())
        # the rows live zero-padded by P on both sides, so that every shifted read is one slice
        # and a read beyond a map end adds 0
        self._rows = np.zeros((settings.length, map_size + 2 * self._pad))
        self.reset()

    def reset(self) -> None:
        self._seen = 0

    def step(self, similarity: np.ndarray) -> np.ndarray:
        """(N,) similarities in, (N,) scores out: the best drive's mean (contrast-normalised)
        similarity over the last min(L, seen) queries."""
        row = self._prepare(similarity)
        length = self.settings.length
        # a ring buffer: query t - k sits in slot (t - k) % L
        self._rows[self._seen % length, self._pad : self._pad + self.map_size] = row
        self._seen += 1
        m = min(length, self._seen)
        recent = [self._rows[(self._seen - 1 - k) % length] for k in range(m)]
        return self._along_drives(recent).max(axis=0) / m

    def drive(self, j: int) -> np.ndarray:
        """(m,) the map frames of the drive that gave map frame ``j`` its last score, for the
        queries t, t-1, ..., t-m+1 (m = min(L, seen)): the trajectory a viewer draws behind a
        match. A frame beyond a map end lies outside 0..N-1 (it added 0)."""
        if not self._seen:
            raise ValueError("drive: no query has been matched since the last reset")
        length, pad = self.settings.length, self._pad
        m = min(length, self._seen)
        recent = [self._rows[(self._seen - 1 - k) % length] for k in range(m)]
        totals = [sum(row[pad + j - d] for row, d in zip(recent, offsets)) for offsets in self._offsets[:, :m]]
        # of drives that tie, the first: step() scored j by their max, so any of them gave it its score
        return j - self._offsets[int(np.argmax(totals)), :m]

    def _along_drives(self, padded: list[np.ndarray]) -> np.ndarray:
        """(V, N) for each drive v and map frame j, the sum over k < len(padded) of
        padded[k][P + j - offset[v, k]], padded[k] a padded (N + 2 P,) row of query t - k."""
        n, pad = self.map_size, self._pad
        out = np.zeros((len(self._offsets), n))
        for total, offsets in zip(out, self._offsets):
            for row, d in zip(padded, offsets):
                total += row[pad - d : pad - d + n]
        return out
