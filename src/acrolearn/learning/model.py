"""The paper's model-based tabular learner (Section REINFORCEMENT LEARNING FRAMEWORK).

During an episode every transition (s, a, s', r) is logged; at the episode's end the
counts N(s, a, s') and reward sums are updated from the log, giving
P(s'|s, a) = N(s, a, s') / N(s, a) and R(s, a) = sum r / N(s, a), and policy iteration
(warm-started from the previous episode's values and policy) computes the greedy policy
for the next episode.  Rewards are <= 0 and the learner maximises the expected
discounted return (docs/paper-notes.md, item 2); a pair (s, a) never tried has q = 0, which makes
untried actions optimistic.

The model is stored sparsely as a fixed-width successor list per (s, a) row (``succ``,
``cnt``, ``nk`` slots used), grown when a row fills up; rows are laid out s-major
(row = s * n_actions + a) so the policy-iteration sweeps read memory in order.

Exact policy evaluation solves (I - gamma P_pi) v = R_pi: the compiled path by the
bordered band LU of :mod:`acrolearn.learning.banded` (whose names stay importable from here), the
plain-Python path (and a band too wide to pay off) by SuperLU (:mod:`acrolearn.learning.sparse`,
whose certified rounds spare policy iteration most SuperLU factorisations after the first of
each call); the greedy step is :mod:`acrolearn.learning.greedy`.
"""

from __future__ import annotations

import time

import numpy as np

from acrolearn._jit import JIT_ENABLED, njit
from acrolearn.learning.banded import (  # noqa: F401 (band_lu ... _row_dot: re-exported, their old import path)
    BAND_MAX,
    BAND_PAD,
    _dense_solve,
    _row_dot,
    band_extent,
    band_fill,
    band_lu,
    band_solve,
    band_subst,
    bordered_subst,
    update_solve,
)
from acrolearn.learning.forgetting import FORGET_FLOOR, decay_counts
from acrolearn.learning.gauss_seidel import evaluate_iterative, gauss_seidel, policy_rows  # noqa: F401 (importable here)
from acrolearn.learning.greedy import improve_checked, improve_policy, q_values  # noqa: F401 (importable here)
from acrolearn.learning.sparse import SparseEvaluation


# ----------------------------------------------------------------------------- kernels
def _grow(succ, cnt, width):
    ns = np.full((succ.shape[0], width), -1, dtype=succ.dtype)
    nc = np.zeros((succ.shape[0], width), dtype=cnt.dtype)
    ns[:, : succ.shape[1]] = succ
    nc[:, : cnt.shape[1]] = cnt
    return ns, nc


@njit
def merge_log(succ, cnt, nk, nsa, rsum, log_s, log_a, log_s2, log_r, start, n, n_actions, terminal, restart,
              next_state=-1):
    """Fold transitions ``start..n-1`` of an episode's log into the counts.

    With ``restart`` the terminal state's successor is the state the plant restarted in
    (the next logged state; after the last one, ``next_state`` if >= 0, which lets an
    episode be merged in pieces), recorded for every action, with reward 0.  Returns -1 when
    done, or the index of the first transition whose successor row is full (the caller
    widens the rows and calls again from there).  A transition equal to the previous one
    (most are: a cell spans many steps) reuses its slot without a search.
    """
    width = succ.shape[1]
    last_sa = -1
    last_s2 = -1
    last_j = 0
    for i in range(start, n):
        s = log_s[i]
        s2 = log_s2[i]
        sa = s * n_actions + log_a[i]
        if sa == last_sa and s2 == last_s2:
            nsa[sa] += 1
            rsum[sa] += log_r[i]
            cnt[sa, last_j] += 1
            continue
        m = nk[sa]
        j = 0
        while j < m and succ[sa, j] != s2:
            j += 1
        if j == m and m == width:
            return i
        rs = restart and s2 == terminal and (i + 1 < n or next_state >= 0)
        nxt = -1
        if rs:
            nxt = log_s[i + 1] if i + 1 < n else next_state
            ok = True
            for a in range(n_actions):
                ta = terminal * n_actions + a
                mt = nk[ta]
                if mt == width:
                    found = False
                    for jj in range(mt):
                        if succ[ta, jj] == nxt:
                            found = True
                    if not found:
                        ok = False
            if not ok:
                return i
        nsa[sa] += 1
        rsum[sa] += log_r[i]
        if j == m:
            succ[sa, m] = s2
            cnt[sa, m] = 1
            nk[sa] = m + 1
        else:
            cnt[sa, j] += 1
        last_sa = sa
        last_s2 = s2
        last_j = j
        if rs:
            for a in range(n_actions):
                ta = terminal * n_actions + a
                mt = nk[ta]
                nsa[ta] += 1
                jj = 0
                while jj < mt and succ[ta, jj] != nxt:
                    jj += 1
                if jj == mt:
                    succ[ta, mt] = nxt
                    cnt[ta, mt] = 1
                    nk[ta] = mt + 1
                else:
                    cnt[ta, jj] += 1
            last_sa = -1
    return -1


# ----------------------------------------------------------------------------- model
ITERATIVE_CHUNK_SWEEPS = 32  # sweeps between improvements in iterative (modified) policy iteration


class TabularModel:
    """Counts, values and policy of the paper's learner for ``n_states`` x ``n_actions``.

    The counts are integers (``cnt`` int32, ``nsa`` int64), or with ``weighted`` float64
    weights that :meth:`forget` can scale (``learner.forget_episodes``).
    """

    def __init__(self, n_states: int, n_actions: int, slots: int = 8, order=None, weighted: bool = False):
        self.n_states = int(n_states)
        self.n_actions = int(n_actions)
        # position of each state in the exact solver's band ordering; the state placed
        # last is the border (the grid's terminal state), see grid.solver_order
        self.order = (np.arange(self.n_states, dtype=np.int64) if order is None
                      else np.ascontiguousarray(order, dtype=np.int64))
        if self.order.shape != (self.n_states,) or not np.array_equal(np.sort(self.order), np.arange(self.n_states)):
            raise ValueError("order must be a permutation of the states")
        self.border = int(np.argmax(self.order))
        self._band = None  # band solver buffers
        self._fact = None  # what the factors in self._band belong to
        self._work = None
        self._slu = None  # the exact evaluation without the band (SuperLU) and its certified rounds
        self._approx = False  # self.v from a certified round, not the exact solver
        self._version = 0  # bumped whenever the counts change
        nsa = self.n_states * self.n_actions
        self.succ = np.full((nsa, slots), -1, dtype=np.int32)
        self.cnt = np.zeros((nsa, slots), dtype=np.float64 if weighted else np.int32)
        self.nk = np.zeros(nsa, dtype=np.int32)
        self.nsa = np.zeros(nsa, dtype=np.float64 if weighted else np.int64)
        self.rsum = np.zeros(nsa, dtype=np.float64)
        self.v = np.zeros(self.n_states, dtype=np.float64)
        self.policy = np.zeros(self.n_states, dtype=np.int64)
        self._q = np.zeros((self.n_states, self.n_actions))
        self._iwork = np.zeros(self.n_states, dtype=np.int64)

    def __getstate__(self):  # the SuperLU factors do not pickle (a run's result crosses processes)
        return {**self.__dict__, "_slu": None}

    # -- learning ------------------------------------------------------------
    def merge(self, log_s, log_a, log_s2, log_r, n: int, terminal: int, restart: bool, next_state: int = -1):
        """Fold an episode's transition log into the counts, widening rows as needed.

        ``next_state``: the state logged after the last of these ``n`` transitions when
        the episode goes on (a log merged in pieces), else -1.
        """
        self._version += 1
        i = 0
        while True:
            i = merge_log(self.succ, self.cnt, self.nk, self.nsa, self.rsum, log_s, log_a, log_s2, log_r,
                          i, n, self.n_actions, terminal, restart, next_state)
            if i < 0:
                return
            self.succ, self.cnt = _grow(self.succ, self.cnt, 2 * self.succ.shape[1])

    @property
    def weighted(self) -> bool:
        """Float counts that :meth:`forget` can scale (else the paper's integer counts)."""
        return self.cnt.dtype.kind == "f"

    def forget(self, factor: float) -> int:
        """Scale every count and reward sum by ``factor`` in (0, 1] (weighted counts only); rows
        that fall below :data:`FORGET_FLOOR` become untried.  Returns the rows emptied."""
        if not self.weighted:
            raise ValueError("forget: the model has integer counts (build it with weighted=True)")
        if not 0.0 < factor <= 1.0:
            raise ValueError(f"forget: factor must be in (0, 1], got {factor}")
        self._version += 1
        return int(decay_counts(self.succ, self.cnt, self.nk, self.nsa, self.rsum, factor, FORGET_FLOOR))

    def q(self, gamma: float) -> np.ndarray:
        return q_values(self.succ, self.cnt, self.nk, self.nsa, self.rsum, self.v, gamma, self.n_actions, self._q)

    def evaluate(self, gamma: float, method: str = "exact", tol: float = 1e-3, max_sweeps: int = 1_000_000) -> int:
        """Evaluate the current policy into ``self.v``; returns sweeps (1 for exact).

        ``exact``: a direct solve, by the band LU when compiled, else SuperLU (both to
        rounding).  ``iterative``: Gauss-Seidel sweeps until max |delta v| < ``tol``.
        """
        self._approx = False
        if method == "iterative":
            return evaluate_iterative(self.succ, self.cnt, self.nk, self.nsa, self.rsum, self.policy, gamma,
                                      self.n_actions, self.v, tol, max_sweeps)
        if JIT_ENABLED and self._evaluate_band(gamma):
            return 1
        self._exact_superlu(gamma)
        return 1

    def _exact_superlu(self, gamma: float) -> None:
        """The exact evaluation without the band (SuperLU) of the current policy."""
        if self._slu is None:
            self._slu = SparseEvaluation()
        self.v[:] = self._slu.exact(self, gamma, self.policy)
        self._approx = False

    def _evaluate_fast(self, gamma: float, certify: bool) -> float:
        """One round of exact policy iteration's evaluation (compiled path): the band LU, or
        where the band is too wide and ``certify``, GMRES on the last SuperLU factors
        (``self._approx`` set; returns the bound on the q-values' error), else SuperLU."""
        self._approx = False
        if self._evaluate_band(gamma):
            return 0.0
        out = self._slu.approximate(self, gamma) if certify and self._slu is not None else None
        if out is not None:
            self.v[:], delta = out
            self._approx = True
            return delta
        self._exact_superlu(gamma)
        return 0.0

    def _evaluate_band(self, gamma: float) -> bool:
        """Exact evaluation by the bordered band LU (compiled path); False if the band is too wide.

        The factors are kept; while the counts and gamma stay the same, a policy that
        differs from the factorised one in a few states is evaluated from them by a
        low-rank update (:func:`update_solve`), as the later rounds of a policy
        iteration are.
        """
        f = self._fact
        if f is not None and f["version"] == self._version and f["gamma"] == gamma:
            changed = np.flatnonzero(self.policy != f["policy"])
            if changed.size <= f["max_changed"]:
                ab, prow, rhs, col, row = self._band
                c = changed.size
                if self._work is None or self._work[0].shape[0] < c + 2:
                    self._work = (np.empty((f["max_changed"] + 2, self.n_states)),
                                  np.empty((f["max_changed"], f["max_changed"])))
                X, C = self._work
                res = update_solve(self.succ, self.cnt, self.nk, self.nsa, self.rsum, self.policy, f["policy"],
                                   changed, gamma, self.n_actions, self.order, ab, self.n_states - 1, f["kl"],
                                   f["ku"], f["w"], col, row, f["den"], X, C, rhs)
                if res <= 1e-9 * max(1.0, float(np.abs(rhs).max())):
                    self.v[:] = rhs[self.order]
                    return True
        self._fact = None
        kl, ku = band_extent(self.succ, self.nk, self.nsa, self.policy, self.n_actions, self.order, self.border)
        ku = max(BAND_PAD, -(-ku // BAND_PAD) * BAND_PAD)
        if kl * ku > BAND_MAX:
            return False
        m = self.n_states - 1
        w = kl + ku + 1
        if self._band is None or self._band[0].shape[0] < m * w or self._band[1].shape[0] < ku:
            self._band = (np.empty(m * w), np.empty(ku), np.empty(m + 1), np.empty(m), np.empty(m))
        ab, prow, rhs, col, row = self._band
        e = band_fill(self.succ, self.cnt, self.nk, self.nsa, self.rsum, self.policy, gamma, self.n_actions,
                      self.order, self.border, kl, w, ab, rhs, col, row)
        den = band_solve(ab, m, kl, ku, w, prow, rhs, col, row, e)
        self.v[:] = rhs[self.order]
        # a low-rank update costs one pair of substitutions (4 m (kl + ku) flops) per two
        # changed states, a new factorisation m kl ku flops (measured: break-even near 10)
        self._fact = {"version": self._version, "gamma": gamma, "policy": self.policy.copy(), "kl": kl, "ku": ku,
                      "w": w, "den": den, "max_changed": max(2, min(10, kl * ku // (2 * (kl + ku))))}
        return True

    def policy_iteration(self, gamma: float, method: str = "exact", tol: float = 1e-3, max_iter: int = 100,
                         exact_at_end: bool = True) -> dict:
        """Warm-started policy iteration; returns iterations, sweeps and seconds.

        ``exact``: every round's policy is the one the exact evaluation gives.  With
        ``exact_at_end`` False (training between episodes), where the band is too wide
        (compiled path), a later round may be solved on the last factors and its greedy step
        certified against the error of its values (:mod:`acrolearn.learning.sparse`); the values
        left are then that round's (equal to rounding; the policy is the same).  With
        ``exact_at_end`` (the default) every round is exact, as :meth:`evaluate` gives it.
        """
        t0 = time.perf_counter()
        sweeps = 0
        it = 0
        if method == "iterative":
            # modified policy iteration: improve after at most CHUNK_SWEEPS sweeps; stop when
            # the policy is stable *and* its evaluation has converged (max |delta v| < tol),
            # the same end point as evaluating every policy to the tolerance, reached with
            # fewer sweeps spent on policies that are about to change
            k = 0
            while k < max_iter:
                n = self.evaluate(gamma, method, tol, max_sweeps=ITERATIVE_CHUNK_SWEEPS)
                sweeps += n
                converged = n < ITERATIVE_CHUNK_SWEEPS
                changed = improve_policy(self.q(gamma), self.policy)
                if changed:
                    k += 1
                elif converged:
                    break
            return {"iterations": k + 1, "sweeps": sweeps, "seconds": time.perf_counter() - t0}
        changed = 0
        for it in range(1, max_iter + 1):  # noqa: B007 (the count is returned)
            if JIT_ENABLED:
                delta = self._evaluate_fast(gamma, certify=not exact_at_end)
            else:
                self.evaluate(gamma, method, tol)
            sweeps += 1
            if not self._approx:
                changed = improve_policy(self.q(gamma), self.policy)
            else:
                changed = improve_checked(self.q(gamma), self.policy, self.succ, self.cnt, self.nk, self.nsa,
                                          self.rsum, delta, self._iwork)
                if changed < 0:  # too close to call on these values: the exact ones decide
                    self._exact_superlu(gamma)
                    changed = improve_policy(self.q(gamma), self.policy)
            if changed == 0:
                break
        return {"iterations": it, "sweeps": sweeps, "seconds": time.perf_counter() - t0}

    def greedy_action(self, s: int) -> int:
        return int(self.policy[s])

    # -- persistence ---------------------------------------------------------
    def arrays(self) -> dict[str, np.ndarray]:
        return {"succ": self.succ, "cnt": self.cnt, "nk": self.nk, "nsa": self.nsa, "rsum": self.rsum,
                "v": self.v, "policy": self.policy}

    @classmethod
    def from_arrays(cls, n_states: int, n_actions: int, arrs: dict, order=None) -> TabularModel:
        m = cls(n_states, n_actions, slots=1, order=order)
        m.succ = np.ascontiguousarray(arrs["succ"], dtype=np.int32)
        weighted = np.asarray(arrs["cnt"]).dtype.kind == "f"  # forgetting counts stay float
        m.cnt = np.ascontiguousarray(arrs["cnt"], dtype=np.float64 if weighted else np.int32)
        m.nk = np.ascontiguousarray(arrs["nk"], dtype=np.int32)
        m.nsa = np.ascontiguousarray(arrs["nsa"], dtype=np.float64 if weighted else np.int64)
        m.rsum = np.ascontiguousarray(arrs["rsum"], dtype=np.float64)
        m.v = np.ascontiguousarray(arrs["v"], dtype=np.float64)
        m.policy = np.ascontiguousarray(arrs["policy"], dtype=np.int64)
        return m
