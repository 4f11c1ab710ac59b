"""Standard errors of ``rig identify``'s fit (:func:`acrolearn.rig.identify.fit`), from the
shooting windows' profiled scores.

The fit's own: :func:`jackknife_cov`, the delete-a-block jackknife over windows, for the five
free globals (servo speed, acceleration limit, latency, d1, c), and :func:`bias_se` for the
mean gyro bias.  :func:`hac_cov` is the sandwich alternative that benchmarks/bench_identify.py
compares them with.  The layout is the fit's: per window the global columns first
(``n_global``), then the window's own (initial theta, theta_d, bias offset).
"""

from __future__ import annotations

import math

import numpy as np

#: per shooting window: its initial (theta, theta_d) and its gyro-bias offset from the global bias
PER_WINDOW = 3
#: the parameters the solver moves: all but the global bias x[4], the windows' reference (see fit)
FREE_GLOBALS = (0, 1, 2, 3, 5)

#: consecutive shooting windows deleted together by the jackknife (neighbours share the gyro bias's walk)
BLOCK_WINDOWS = 2
#: the fewest shooting windows a fit takes: two jackknife blocks (one block gives standard errors of 0)
MIN_WINDOWS = BLOCK_WINDOWS + 1


def window_scores(J: np.ndarray, r: np.ndarray, window: np.ndarray, n_global: int = len(FREE_GLOBALS),
                  per_window: int = PER_WINDOW):
    """Per window k: the score s_k = Jt_k' r_k and the information Jt_k' Jt_k of the global
    parameters, Jt_k the window's global Jacobian columns with its own ``per_window`` columns
    (initial state, bias offset) projected out (profiled away, as the fit's normal equations do)."""
    nk = int(window.max()) + 1
    s = np.zeros((nk, n_global))
    info = np.zeros((nk, n_global, n_global))
    for k in range(nk):
        rows = window == k
        G = J[rows, :n_global]
        C = J[rows, n_global + per_window * k:n_global + per_window * (k + 1)]
        Gt = G - C @ np.linalg.lstsq(C, G, rcond=None)[0]
        s[k] = Gt.T @ r[rows]
        info[k] = Gt.T @ Gt
    return s, info


def bias_parts(J: np.ndarray, r: np.ndarray, window: np.ndarray, n_global: int = len(FREE_GLOBALS)):
    """What the standard error of the mean gyro bias b_bar = sum_k w_k (b + beta_k) (w_k the
    window's share of the samples) is made of: its own part sum_k w_k^2 s_k^2 [(C_k'C_k)^-1]_beta
    (s_k^2 the window's residual variance, C_k its three own columns) and the vector q with
    b_bar's sensitivity q' dtheta to the free globals' errors.  The two parts are uncorrelated
    for white noise (the profiled global columns are orthogonal to C_k), so
    var(b_bar) = own + q' cov(theta) q (:func:`bias_se`)."""
    nk = int(window.max()) + 1
    n = window.size
    own = 0.0
    q = np.zeros(n_global)
    for k in range(nk):
        rows = window == k
        G = J[rows, :n_global]
        C = J[rows, n_global + PER_WINDOW * k:n_global + PER_WINDOW * (k + 1)]
        w = rows.sum() / n
        CtC_inv = np.linalg.pinv(C.T @ C)
        coef = CtC_inv @ C.T @ G  # the window's own parameters' response to the globals
        res = r[rows] - C @ (CtC_inv @ C.T @ r[rows])
        s2 = float(res @ res) / max(1, rows.sum() - PER_WINDOW)
        own += w * w * s2 * CtC_inv[2, 2]
        q -= w * coef[2]
    return own, q


def bias_se(parts, cov: np.ndarray) -> float:
    own, q = parts
    return math.sqrt(max(0.0, own + float(q @ cov @ q)))


def jackknife_cov(s: np.ndarray, info: np.ndarray, block: int = BLOCK_WINDOWS) -> np.ndarray:
    """Delete-a-block jackknife over shooting windows (blocks of ``block`` consecutive windows,
    Kuensch 1989), each leave-out estimate one Gauss-Newton step from the fit,
    delta_b = (A - A_b)^-1 s_b (A the profiled information, the linearised CR3 estimator):
    cov = (B-1)/B sum_b (delta_b - mean)(delta_b - mean)'.  A window that carries much of a
    parameter's information (a servo that reached its cruise speed in a few steps only) moves
    its leave-out estimate by more than its score alone says: the sandwich misses that."""
    nk = s.shape[0]
    groups = np.arange(nk) // block
    nb = int(groups.max()) + 1
    A = info.sum(axis=0)
    deltas = np.zeros((nb, s.shape[1]))
    for b in range(nb):
        sel = groups == b
        deltas[b] = np.linalg.pinv(A - info[sel].sum(axis=0)) @ s[sel].sum(axis=0)
    dev = deltas - deltas.mean(axis=0)
    return (nb - 1.0) / nb * dev.T @ dev


def hac_cov(s: np.ndarray, info: np.ndarray, lags: float | None = None) -> np.ndarray:
    """Sandwich A^-1 S A^-1 with S the window scores' Bartlett-weighted (Newey-West) long-run
    covariance; ``lags`` None: Andrews' (1991) automatic bandwidth from AR(1) fits of the
    scores (1.1447 (alpha(1) n)^(1/3))."""
    nk = s.shape[0]
    if lags is None:
        num = den = 0.0
        for z in s.T:
            rho = float(np.clip(np.dot(z[1:], z[:-1]) / max(np.dot(z[:-1], z[:-1]), 1e-300), -0.97, 0.97))
            sig2 = float(np.mean((z[1:] - rho * z[:-1]) ** 2)) if nk > 1 else 0.0
            num += 4 * rho ** 2 * sig2 ** 2 / ((1 - rho) ** 6 * (1 + rho) ** 2)
            den += sig2 ** 2 / (1 - rho) ** 4
        lags = 1.1447 * (num / max(den, 1e-300) * nk) ** (1 / 3)
    S = s.T @ s
    for lag in range(1, min(nk, int(math.ceil(lags)) + 1)):
        w = 1.0 - lag / (lags + 1.0)
        if w <= 0:
            break
        C = s[:-lag].T @ s[lag:]
        S += w * (C + C.T)
    Ainv = np.linalg.pinv(info.sum(axis=0))
    return nk / max(1.0, nk - 1.0) * Ainv @ S @ Ainv
