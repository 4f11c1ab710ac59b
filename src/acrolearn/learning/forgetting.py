"""Counts that forget (``learner.forget_episodes``, docs/general-learner.md, "Adaptation").

With a time constant tau > 0 every count N(s, a, s'), N(s, a) and reward sum of the model is
multiplied by exp(-1/tau) after each episode (:meth:`acrolearn.learning.model.TabularModel.forget`),
so a transition seen k episodes ago weighs exp(-k/tau).  The model's P and R are ratios of
counts: a row that sees no new data keeps its estimate, and when the plant changes the new
transitions outweigh the old ones within a few tau.  The counts are then float64 weights
(``TabularModel(weighted=True)``); policy iteration reads them as it reads integer counts.
"""

from __future__ import annotations

import math

from acrolearn._jit import njit

__all__ = ["FORGET_FLOOR", "decay_counts", "forget_factor"]

#: a row weighing less than this (about 230 time constants without a visit) is emptied
FORGET_FLOOR = 1e-100


def forget_factor(tau: float) -> float:
    """The factor exp(-1/tau) applied after each episode (1.0: tau = 0, never forget)."""
    return math.exp(-1.0 / tau) if tau > 0 else 1.0


@njit
def decay_counts(succ, cnt, nk, nsa, rsum, factor, floor):
    """Multiply every count N(s, a, s'), N(s, a) and reward sum by ``factor`` (forgetting counts).

    P(s'|s, a) = N(s, a, s') / N(s, a) and R(s, a) = sum r / N(s, a) are ratios: a row that
    sees no new data keeps its estimate, new data outweighs it.  A row whose weight N(s, a)
    falls below ``floor`` is emptied (untried again, q = 0), so no count ever becomes
    subnormal.  Returns the number of rows emptied.
    """
    emptied = 0
    for sa in range(nsa.shape[0]):
        if nsa[sa] == 0:
            continue
        n = nsa[sa] * factor
        if n < floor:
            for j in range(nk[sa]):
                succ[sa, j] = -1
                cnt[sa, j] = 0
            nk[sa] = 0
            nsa[sa] = 0
            rsum[sa] = 0.0
            emptied += 1
            continue
        nsa[sa] = n
        rsum[sa] *= factor
        for j in range(nk[sa]):
            cnt[sa, j] *= factor
    return emptied
