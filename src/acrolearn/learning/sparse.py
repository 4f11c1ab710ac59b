"""Policy evaluation where the band is too wide: SuperLU, and certified rounds on its factors.

Under the physical actuator the reversal kicks move theta_d by many cells, so
I - gamma P_pi is too wide a band for :mod:`acrolearn.learning.banded`; its exact
evaluation is SuperLU (:func:`exact_values`), one factorisation per policy-iteration round,
whose fill grows with the counts.  SuperLU's COLAMD ordering of the rows is found at the first
factorisation and then again every ``REORDER_EVERY`` changes of the counts; the
factorisations between use it as given, which spares a third of their time (the pattern changes
little from one to the next).  Their values differ from those of COLAMD at every
factorisation in rounding only; the policy after every episode is the same
(tests/test_learner.py).

Policy iteration needs values only to pick the next policy.  A round of
:class:`SparseEvaluation` that follows an exact one solves its system by GMRES (without
restarts, :func:`gmres_right`) preconditioned with the stored factors, from the last values,
and bounds the error of its values against the exact solver's from the residual:

- the later rounds of one policy iteration differ from the round factorised last in the rows
  of a few states (converged within that many steps plus one);
- the first round after an episode has the same policy on new counts: every row whose
  policy action was tried in the episode changed a little (``python benchmarks/bench_core.py
  --pi-physical 300``, 7201 states under the physical actuator: about 17 steps a round, where a
  factorisation costs about 40 solves).

A round may spend at most ``WORTH`` of a factorisation's measured cost in steps; one that does
not converge within them is evaluated exactly, and factors that failed on newer counts are not
tried on them again.  :func:`acrolearn.learning.greedy.improve_checked` then makes the greedy
step of :func:`acrolearn.learning.greedy.improve_policy` only where every comparison it makes
has a slack wider than the error bound could close, so its policy is the one the exact values
give; where it cannot be sure (a near-tie), or the residual is too large, the round is
evaluated exactly.  Values from such a round differ from the exact solver's in rounding only;
where values are kept the caller evaluates the final policy exactly
(:meth:`acrolearn.learning.model.TabularModel.policy_iteration`).  Policies and learning curves
are those of the exact solver after every episode (tests/test_learner.py;
``python benchmarks/bench_speed.py --baseline`` compares them over whole runs).
"""

from __future__ import annotations

import time

import numpy as np

from acrolearn._jit import njit

# the exact (LU) solution's error is assumed below EXACT_RESIDUAL * (|R| + 2 max|v|) in residual
# (50 ulp; SuperLU with partial pivoting reaches a few); it enters the bound amplified by 1/(1 - gamma)
EXACT_RESIDUAL = 1e-14
ACCEPT = 1e-13  # a round's values are used if max |residual| <= this * (|R| + 2 max|v|)
MAX_CHANGED = 64  # a round on the last exact factors: at most this many states changed since them
FIRST_CHANGED = 8  # ... and before a GMRES step's cost has been measured
WORTH = 0.7  # a round on stored factors may cost at most this share of a factorisation
MAX_STEPS = 60  # GMRES steps of one certified round at most
REORDER_EVERY = 8  # COLAMD's ordering of the rows is found anew after the counts changed this many times


@njit
def policy_matrix(succ, cnt, nk, nsa, rsum, policy, gamma, n_actions, indptr, indices, data, b):
    """CSR rows of (I - gamma P_pi) and the right-hand side R_pi; returns nnz.

    Each row holds the diagonal first; a state whose policy action is untried gets the
    row of v(s) = 0.  Written as the transpose in CSC terms by the caller.
    """
    ns = policy.shape[0]
    pos = 0
    for s in range(ns):
        indptr[s] = pos
        sa = s * n_actions + policy[s]
        n = nsa[sa]
        diag = pos
        indices[pos] = s
        data[pos] = 1.0
        pos += 1
        if n == 0:
            b[s] = 0.0
            continue
        inv = 1.0 / n
        b[s] = rsum[sa] * inv
        for j in range(nk[sa]):
            s2 = succ[sa, j]
            p = gamma * cnt[sa, j] * inv
            if s2 == s:
                data[diag] -= p
            else:
                indices[pos] = s2
                data[pos] = -p
                pos += 1
    indptr[ns] = pos
    return pos


def system(model, gamma: float, policy):
    """(A^T as CSC, R_pi) of ``policy`` on the model: the rows of A are the columns of A^T."""
    from scipy.sparse import csc_matrix

    ns = model.n_states
    cap = ns + int(model.nk.max(initial=0)) * ns
    indptr = np.empty(ns + 1, dtype=np.int32)
    indices = np.empty(cap, dtype=np.int32)
    data = np.empty(cap, dtype=np.float64)
    b = np.empty(ns, dtype=np.float64)
    nnz = policy_matrix(model.succ, model.cnt, model.nk, model.nsa, model.rsum, policy, gamma,
                        model.n_actions, indptr, indices, data, b)
    return csc_matrix((data[:nnz], indices[:nnz], indptr), shape=(ns, ns)), b


def exact_values(model, gamma: float, policy, rows=None):
    """The exact evaluation of ``policy`` on the model by SuperLU: (values, the factors).

    SuperLU orders A^T's columns (the rows of A) by COLAMD; ``rows``, an ordering kept from
    an earlier factorisation (its ``perm_c``), is used instead, which spares COLAMD and the
    symbolic work behind it (on the same matrix the factors are the same to the bit).
    The factors are then of A^T with its columns in that order.
    """
    from scipy.sparse.linalg import splu

    at, b = system(model, gamma, policy)
    if rows is None:
        lu = splu(at, permc_spec="COLAMD")
        return lu.solve(b, trans="T"), lu  # A^T^T v = b
    lu = splu(at[:, rows], permc_spec="NATURAL")  # the rows of A (equations) permuted, not the unknowns
    return lu.solve(b[rows], trans="T"), lu


class SparseEvaluation:
    """The exact evaluation without the band (SuperLU), and certified rounds on its factors.

    Kept on the model between rounds: the factors of the last exact evaluation, the counts
    and the policy they are of.  A later round, on the same counts or on newer ones, is
    solved by GMRES preconditioned with those factors (each step a solve with them instead of
    a new factorisation) while that costs less than ``WORTH`` of a factorisation: on the same
    counts its policy may differ from theirs in at most ``MAX_CHANGED`` states.  Also kept:
    the ordering of the rows SuperLU found last (``rows``), given to the factorisations until
    the counts have changed ``REORDER_EVERY`` times since (about once an episode: the model's
    counts change with every merged piece of the episode's log).
    """

    def __init__(self):
        self.lu = None
        self.version = -1
        self.policy = None
        self.gamma = None
        self.factor_seconds = 0.0  # of the last exact evaluation
        self.step_seconds = 0.0  # of one GMRES step (a solve with the factors, a product)
        self.factorisations = 0  # exact evaluations (SuperLU factorisations) so far ...
        self.certified = 0  # ... and rounds solved on the last factors instead (for the benchmarks)
        self.rows = None  # the ordering of the rows of A SuperLU factorises in (from its COLAMD) ...
        self.rows_version = -1  # ... found on these counts
        self.lu_rows = None  # the ordering self.lu was factorised in (None: SuperLU's own COLAMD)
        self.failed_version = -2  # the counts of factors whose round on newer counts did not converge
        self.steps = 0  # GMRES steps (solves with the factors) in certified rounds, converged or not ...
        self.failed = 0  # ... and the rounds that did not converge (then evaluated exactly)
        self.carried = 0  # certified rounds on newer counts than the factors'

    def exact(self, model, gamma: float, policy) -> np.ndarray:
        t0 = time.perf_counter()
        if self.rows is None or model._version - self.rows_version >= REORDER_EVERY:
            v, self.lu = exact_values(model, gamma, policy)
            self.rows = np.argsort(self.lu.perm_c).astype(np.int32)
            self.rows_version = model._version
            self.lu_rows = None
        else:
            v, self.lu = exact_values(model, gamma, policy, self.rows)
            self.lu_rows = self.rows
        self.factor_seconds = time.perf_counter() - t0
        self.factorisations += 1
        self.version = model._version
        self.policy = policy.copy()
        self.gamma = gamma
        return v

    def approximate(self, model, gamma: float):
        """(values, bound on max |q - q of the exact values| over tried pairs), or None (evaluate exactly)."""
        if self.lu is None or self.gamma != gamma:
            return None
        same = self.version == model._version
        c = int(np.count_nonzero(model.policy != self.policy))
        # worth it while the steps cost less than a factorisation (as measured)
        worth = FIRST_CHANGED if self.step_seconds <= 0.0 else WORTH * self.factor_seconds / self.step_seconds - 2
        if same and c > min(worth, MAX_CHANGED):
            return None
        kmax = int(min(max(worth, 2), MAX_STEPS))
        if not same and self.failed_version == self.version:
            return None  # these factors already failed on newer counts
        at, b = system(model, gamma, model.policy)
        a = at.T.tocsr()
        rows = self.lu_rows  # the row order the factors are of

        def solve(x):
            return self.lu.solve(x if rows is None else x[rows], trans="T")

        vmax = float(np.abs(model.v).max(initial=0.0))
        scale = float(np.abs(b).max(initial=0.0)) + 2.0 * vmax
        t0 = time.perf_counter()
        v, steps = gmres_right(a, b, model.v, solve, 0.25 * ACCEPT * scale, kmax)
        if steps:  # a round that needed no step says nothing of a step's cost
            self.step_seconds = (time.perf_counter() - t0) / steps
        self.steps += steps
        vmax = float(np.abs(v).max(initial=0.0))
        scale = float(np.abs(b).max(initial=0.0)) + 2.0 * vmax
        ulp = (int(model.nk.max(initial=1)) + 3) * 1.2e-16 * scale  # rounding of one row's sum
        res = float(np.abs(b - a @ v).max(initial=0.0)) + ulp
        if not np.isfinite(res) or res > ACCEPT * scale:
            if not same:
                self.failed_version = self.version
            self.failed += 1
            return None
        # ||A^-1||_inf <= 1 / (1 - gamma) (P_pi row-stochastic or zero): each solution's distance
        # to the true one is at most its residual over (1 - gamma); q = R + gamma P v moves by at
        # most as much, plus the rounding of its own sum in each of the two
        self.certified += 1
        self.carried += not same
        return v, (res + EXACT_RESIDUAL * scale) / (1.0 - gamma) + 2.0 * ulp


def gmres_right(a, b, x0, psolve, tol: float, kmax: int):
    """Right-preconditioned GMRES without restarts, from x0: (x, steps).

    Stops when the Arnoldi estimate of ||b - a x||_2 is at most ``tol`` or after ``kmax``
    steps; each step is one ``psolve`` (the stored factors) and one product with ``a``.
    Modified Gram-Schmidt, done twice (the basis stays orthogonal to rounding).
    """
    n = b.shape[0]
    r = b - a @ x0
    beta = float(np.linalg.norm(r))
    if beta <= tol or kmax < 1:
        return x0.copy(), 0
    V = np.empty((kmax + 1, n))
    Z = np.empty((kmax, n))
    H = np.zeros((kmax + 1, kmax))
    g = np.zeros(kmax + 1)
    cs = np.zeros(kmax)
    sn = np.zeros(kmax)
    V[0] = r / beta
    g[0] = beta
    k = 0
    for k in range(kmax):  # noqa: B007 (k + 1 steps are used after the loop)
        Z[k] = psolve(V[k])
        w = a @ Z[k]
        for _ in range(2):
            h = V[: k + 1] @ w
            H[: k + 1, k] += h
            w -= h @ V[: k + 1]
        hn = float(np.linalg.norm(w))
        H[k + 1, k] = hn
        if hn > 0.0:
            V[k + 1] = w / hn
        for i in range(k):  # the earlier Givens rotations
            t = cs[i] * H[i, k] + sn[i] * H[i + 1, k]
            H[i + 1, k] = -sn[i] * H[i, k] + cs[i] * H[i + 1, k]
            H[i, k] = t
        d = float(np.hypot(H[k, k], H[k + 1, k]))
        cs[k], sn[k] = H[k, k] / d, H[k + 1, k] / d
        H[k, k], H[k + 1, k] = d, 0.0
        g[k + 1] = -sn[k] * g[k]
        g[k] = cs[k] * g[k]
        if abs(g[k + 1]) <= tol or hn == 0.0:
            break
    m = k + 1
    from scipy.linalg import solve_triangular

    y = solve_triangular(H[:m, :m], g[:m])
    return x0 + y @ Z[:m], m
