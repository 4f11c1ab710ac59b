"""Iterative policy evaluation: Gauss-Seidel sweeps over a policy's equations, read off the counts.

The general learner (``evaluate = "iterative"``, every preset built on ``ico-physical``) evaluates
a policy by sweeps instead of the exact solve of :mod:`acrolearn.learning.banded`: each update
solves one state's own equation, self-transitions included, from the counts as
:class:`acrolearn.learning.model.TabularModel` holds them (``succ``, ``cnt``, ``nk`` slots per
row, ``nsa`` = N(s, a), ``rsum`` the reward sums; rows s-major).  Every sum is taken in the
order of the successor slots, so the compiled and plain-Python paths give the same bits.
"""

from __future__ import annotations

import numpy as np

from acrolearn._jit import njit


@njit
def policy_rows(succ, cnt, nk, nsa, rsum, policy, gamma, n_actions, ptr, col, w, r, den):
    """The policy's equations for :func:`gauss_seidel`, contiguous: state s's successors other
    than s (``col``, their counts as floats ``w``) in ``ptr[s]:ptr[s + 1]``, its reward sum
    ``r`` and ``den`` = N(s, a) - gamma N(s, a, s) (0 where the policy's action is untried)."""
    ns = policy.shape[0]
    pos = 0
    for s in range(ns):
        ptr[s] = pos
        sa = s * n_actions + policy[s]
        n = nsa[sa]
        if n == 0:
            r[s] = 0.0
            den[s] = 0.0
            continue
        self_cnt = 0.0
        for j in range(nk[sa]):
            s2 = succ[sa, j]
            if s2 == s:
                self_cnt += cnt[sa, j]
            else:
                col[pos] = s2
                w[pos] = cnt[sa, j]
                pos += 1
        r[s] = rsum[sa]
        den[s] = n - gamma * self_cnt
    ptr[ns] = pos


@njit
def gauss_seidel(ptr, col, w, r, den, gamma, v, tol, max_sweeps):
    """Gauss-Seidel sweeps over the equations of :func:`policy_rows` until max |delta v| < tol.

    A state whose policy action is untried has v = 0 after the first sweep and stays there,
    so the later sweeps visit only the others (the same values and deltas, in the same order).
    """
    ns = v.shape[0]
    act = np.empty(ns, dtype=np.int64)
    na = 0
    for s in range(ns):
        if den[s] != 0.0:
            act[na] = s
            na += 1
    sweeps = 0
    for it in range(max_sweeps):
        delta = 0.0
        m = ns if it == 0 else na
        for i in range(m):
            s = i if it == 0 else act[i]
            if den[s] == 0.0:
                new = 0.0
            else:
                acc = 0.0
                for k in range(ptr[s], ptr[s + 1]):
                    acc += w[k] * v[col[k]]
                new = (r[s] + gamma * acc) / den[s]
            d = abs(new - v[s])
            if d > delta:
                delta = d
            v[s] = new
        sweeps = it + 1
        if delta < tol:
            break
    return sweeps


@njit
def evaluate_iterative(succ, cnt, nk, nsa, rsum, policy, gamma, n_actions, v, tol, max_sweeps):
    """Gauss-Seidel policy evaluation, warm-started from ``v``, until max |delta v| < tol.

    Each update solves state s's own equation exactly, self-transitions included:
    v(s) = (R + gamma sum_{s' != s} N(s, a, s') v(s')) / (N(s, a) - gamma N(s, a, s)), so a
    state that mostly stays in its cell (a cell spans many control steps) converges in one
    update instead of geometrically.  The policy's equations are gathered first
    (:func:`policy_rows`), so that the sweeps read them in order; every sum is taken in the
    order of the successor slots, as the counts hold them.
    """
    ns = v.shape[0]
    cap = 0
    for s in range(ns):
        cap += nk[s * n_actions + policy[s]]
    ptr = np.empty(ns + 1, dtype=np.int64)
    col = np.empty(cap, dtype=np.int64)
    w = np.empty(cap, dtype=np.float64)
    r = np.empty(ns, dtype=np.float64)
    den = np.empty(ns, dtype=np.float64)
    policy_rows(succ, cnt, nk, nsa, rsum, policy, gamma, n_actions, ptr, col, w, r, den)
    return gauss_seidel(ptr, col, w, r, den, gamma, v, tol, max_sweeps)
