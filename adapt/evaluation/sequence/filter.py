"""A discrete Bayes filter (an HMM over the map frames): the robot's belief of where on the
route it is, moved along by its speed range and sharpened by every query's similarities."""

from __future__ import annotations

import math

import numpy as np

from adapt.evaluation.sequence import Matcher, SequenceSettings, register


@register("filter")
class FilterMatcher(Matcher):
    """The posterior over the N map frames after each query; its memory is the belief, so
    ``settings.length`` (and ``velocities``) do not apply.

    Every step but the first (which starts from the uniform prior):

    1. predict: the belief moves by an integer shift drawn evenly from
       floor(v_min)..ceil(v_max) map frames (and their negatives when ``reverse``); mass
       that leaves the map over either end is dropped and the rest renormalised (no wrap);
       when nothing is left (the whole belief drove off an end) it starts over from uniform;
    2. relocalise: mix in ``relocalise`` of uniform mass, so that the filter can recover
       after being lost or off the route;
    3. update: multiply by the likelihood exp((s'_j - max s') / temperature) of the
       (contrast-normalised) row s' and renormalise.

    The scores are that (N,) posterior, summing to 1, times one factor per step where
    ``agreement`` > 0: exp(-(max s' - s'_top) / agreement), with top the posterior's argmax. A
    belief carried over a few frames from another route stays as sure as before, since those
    frames favour no map frame; but the frame just taken does not show the place it is sure
    of, and the factor says so. One factor per row leaves the ranking, and every R@K, the
    posterior's; only the score a confidence threshold reads falls. Cost per step
    O(N (2 ceil(v_max) + 1)), one short convolution.
    """

    def __init__(self, settings: SequenceSettings, map_size: int):
        super().__init__(settings, map_size)
        shifts = set(range(math.floor(settings.v_min), math.ceil(settings.v_max) + 1))
        if settings.reverse:
            shifts |= {-s for s in shifts}
        self._reach = max(abs(s) for s in shifts)
        # index reach + s holds shift s, so that a full convolution read from `reach` on moves by s
        self._kernel = np.zeros(2 * self._reach + 1)
        self._kernel[[self._reach + s for s in shifts]] = 1.0 / len(shifts)
        self.reset()

    def reset(self) -> None:
        self._belief = None

    def step(self, similarity: np.ndarray) -> np.ndarray:
        """(N,) similarities in, the (N,) posterior over map frames out."""
        row = self._prepare(similarity)
        n, s = self.map_size, self.settings
        uniform = np.full(n, 1.0 / n)
        if self._belief is None:
            prior = uniform
        else:
            moved = np.convolve(self._belief, self._kernel)[self._reach : self._reach + n]
            total = moved.sum()
            prior = (1 - s.relocalise) * (moved / total if total > 0 else uniform) + s.relocalise / n
        # in logs: a sharp likelihood times a confident belief underflows to all zeros in a plain
        # product; the max subtracted here stands for the likelihood's max s' and the normaliser
        with np.errstate(divide="ignore"):
            log_posterior = np.log(prior) + row / s.temperature
        posterior = np.exp(log_posterior - log_posterior.max())
        self._belief = posterior / posterior.sum()
        if s.agreement == 0:
            return self._belief.copy()
        return self._belief * math.exp((row[self._belief.argmax()] - row.max()) / s.agreement)
