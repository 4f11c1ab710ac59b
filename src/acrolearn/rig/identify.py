"""Identify the twin from the rig's own logs: servo speed, acceleration limit, latency, d1, gyro bias, c.

:func:`fit` takes the sessions of :func:`acrolearn.rig.identify_logs.read_logs`, re-simulates
the twin's servo and plant under the logged commands (:mod:`.identify_sim`) and minimises,
with :func:`scipy.optimize.least_squares`, the error of the simulated link-1 rate (plus the
gyro bias) against the logged gyro rate, over shooting windows of ``window_s`` seconds, each
with its own initial (theta, theta_d).  The parameters: servo cruise speed and acceleration
limit, latency, d1, the gyro bias, and the link-1 coefficient
c = (m1 lc1 + m2 l1 - m2 lc2) g / M11(pi) behind c_exp (the small-swing gravity coefficient
with the elbow folded, :func:`acrolearn.rig.calibration.model_c`), which the twin realises
through the flywheel inertia J_SR.  Standard errors come from the delete-a-block jackknife
over the shooting windows (:func:`jackknife_cov`: blocks of :data:`BLOCK_WINDOWS` neighbouring
windows, so that residuals correlated within a window or between neighbours, e.g. the gyro
bias's walk, count once per block), each leave-out estimate one Gauss-Newton step from the
fit on the Jacobian with the windows' states profiled out; :func:`hac_cov` is the sandwich
alternative (Newey-West over windows, fixed or Andrews' automatic bandwidth) that
benchmarks/bench_identify.py compares it with.  A parameter whose standard error exceeds
:data:`UNDETERMINED` is reported as not determined and keeps its starting value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from acrolearn.config.errors import ConfigError
from acrolearn.dynamics.plant import D1, KA, KB, KC, M0, plant_array
from acrolearn.rig.identify_logs import Data, Session, layout
from acrolearn.rig.identify_sim import elbow_at, servo_pieces, simulate

#: name, unit, lower and upper bound (in the unit named)
PARAMS = (("speed_dps", "deg/s", 30.0, 2000.0), ("accel_limit", "rad/s^2", 10.0, 5000.0),
          ("latency_s", "s", 0.0, 0.2), ("d1", "N m s", 0.0, 0.05), ("gyro_bias_dps", "deg/s", -20.0, 20.0),
          ("c", "1/s^2", 1.0, 50.0))


@dataclass
class Fit:
    params: dict  # name -> {"value", "se", "unit", "start"}
    settings: dict  # the fitted settings: dotted rig-setting name -> value
    se: dict  # dotted rig-setting name -> standard error
    residual_rms_dps: float
    samples: int
    seconds: float
    windows: int
    nfev: int
    cost: float
    series: dict = field(default_factory=dict)  # t, measured, simulated, elbow (for the figures)
    undetermined: list = field(default_factory=list)  # parameters kept at their starting values
    scores: np.ndarray | None = None  # per window: the profiled score of the six parameters (window_scores)
    info: np.ndarray | None = None  # per window: their profiled information


class Model:
    """The residual function of the fit: x = (v, a, L, d1, b, c, then theta0, theta_d0 per window)."""

    def __init__(self, d: Data, P: np.ndarray, hmax: float):
        self.d = d
        self.P = P
        self.K = P[KB] - P[KA]
        self.hmax = hmax
        n = d.t.size
        self.th = np.empty(n)
        self.om = np.empty(n)
        self.thdd = np.empty(n)
        self.mask = np.zeros(n, dtype=bool)
        for a, b in zip(d.w0, d.w1, strict=True):
            self.mask[a:b] = True

    def plant(self, d1, c):
        P = self.P.copy()
        P[D1] = d1
        P[M0] = self.K / c + 2.0 * P[KC]
        return P

    def run(self, x):
        v, a, L, d1, b, c = x[:6]
        d = self.d
        pieces = servo_pieces(d.tc, d.uc, L, v, a, d.t_first, d.t_end)
        simulate(self.plant(d1, c), *pieces, d.t, d.w0, d.w1, x[6::2].copy(), x[7::2].copy(), self.hmax,
                 self.th, self.om, self.thdd)
        return pieces

    def residuals(self, x):
        self.run(x)
        return (self.om[self.mask] + x[4]) - self.d.gm[self.mask]


def jac_sparsity(d: Data, mask: np.ndarray, n_global: int):
    from scipy.sparse import lil_matrix

    rows = np.flatnonzero(mask)
    pos = np.full(mask.size, -1)
    pos[rows] = np.arange(rows.size)
    S = lil_matrix((rows.size, n_global + 2 * d.w0.size), dtype=int)
    S[:, :n_global] = 1
    for k, (a, b) in enumerate(zip(d.w0, d.w1, strict=True)):
        S[pos[a]:pos[b - 1] + 1, n_global + 2 * k:n_global + 2 * k + 2] = 1
    return S


def _window_of_rows(d: Data, mask: np.ndarray) -> np.ndarray:
    k = np.full(mask.size, -1)
    for j, (a, b) in enumerate(zip(d.w0, d.w1, strict=True)):
        k[a:b] = j
    return k[mask]


#: consecutive shooting windows deleted together by the jackknife (neighbours share the gyro bias's walk)
BLOCK_WINDOWS = 2
#: the fewest shooting windows a fit takes: two jackknife blocks (one block gives standard errors of 0)
MIN_WINDOWS = BLOCK_WINDOWS + 1


def window_scores(J: np.ndarray, r: np.ndarray, window: np.ndarray, n_global: int = 6):
    """Per window k: the score s_k = Jt_k' r_k and the information Jt_k' Jt_k of the global
    parameters, Jt_k the window's global Jacobian columns with its own two state columns
    projected out (the states profiled away, as the fit's normal equations do)."""
    nk = int(window.max()) + 1
    s = np.zeros((nk, n_global))
    info = np.zeros((nk, n_global, n_global))
    for k in range(nk):
        rows = window == k
        G = J[rows, :n_global]
        C = J[rows, n_global + 2 * k:n_global + 2 * k + 2]
        Gt = G - C @ np.linalg.lstsq(C, G, rcond=None)[0]
        s[k] = Gt.T @ r[rows]
        info[k] = Gt.T @ Gt
    return s, info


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


#: a parameter whose standard error exceeds this (relative to its value for RELATIVE ones) is not
#: determined by the logs: it keeps its starting value, and the output says so
UNDETERMINED = {"speed_dps": 0.25, "accel_limit": 0.25, "latency_s": 0.01, "d1": 0.5, "gyro_bias_dps": 1.0,
                "c": 0.1}
RELATIVE = ("speed_dps", "accel_limit", "d1", "c")

#: starting values of c tried, as factors of the settings' c (the best fit of the windows' states wins)
C_STARTS = (1.0, 0.8, 1.25, 0.7, 1.4)

#: starts tried out of a local minimum (see _escape): (index of speed or acceleration limit, factor)
SERVO_STARTS = ((0, 1.1), (0, 0.9), (1, 1.1), (1, 0.9), (0, 1.25), (0, 0.8))

#: the solver's finite-difference step (relative, scipy's diff_step) and its restarts (see fit)
DIFF_STEP = 1e-4
RESTARTS = 4

#: central-difference steps of the Jacobian behind the standard errors: (v, a, L, d1, b, c), window states
JAC_STEPS = (1e-3, 1e-2, 2e-4, 2e-5, 1e-4, 1e-3, 1e-4)


def _jacobian(model: Model, x: np.ndarray) -> np.ndarray:
    """The residuals' Jacobian at ``x`` by central differences with steps large enough to step over
    the servo model's branch points (a finite-difference step of the solver's size can land on
    one and give a column that is meaningless); the windows' states in two sweeps (they are
    independent)."""
    r0 = model.residuals(x)
    J = np.zeros((r0.size, x.size))
    for j in range(6):
        h = JAC_STEPS[j] * max(1.0, abs(x[j])) if j in (0, 1, 5) else JAC_STEPS[j]
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= max(0.0, min(h, x[j] - 0.0)) if j in (2, 3) else h  # latency and d1 stay >= 0
        J[:, j] = (model.residuals(xp) - model.residuals(xm)) / (xp[j] - xm[j])
    rows = _window_of_rows(model.d, model.mask)
    h = JAC_STEPS[6]
    for off in (0, 1):
        xp, xm = x.copy(), x.copy()
        xp[6 + off::2] += h
        xm[6 + off::2] -= h
        col = (model.residuals(xp) - model.residuals(xm)) / (2 * h)
        J[np.arange(r0.size), 6 + 2 * rows + off] = col
    return J


def _escape(model, res, states, full, lo, hi):
    """Out of a local minimum of the servo's parameters: a servo that reaches its cruise speed
    in few of the log's steps leaves the fit a valley in speed (and acceleration) with more
    than one floor.  Each of :data:`SERVO_STARTS` scales the fitted speed or acceleration
    limit; the windows' states are re-fitted alone under it (cheap); the best start that
    lowers the cost is fitted in full, and kept where the full fit ends lower."""
    for _ in range(2):
        best = None
        for j, f in SERVO_STARTS:
            xg = res.x.copy()
            xg[j] = float(np.clip(xg[j] * f, lo[j], hi[j]))
            rw = states(xg, 15)
            if rw.cost < res.cost * (1.0 - 1e-3) and (best is None or rw.cost < best[0]):
                xg[6:] = rw.x
                best = (rw.cost, xg)
        if best is None:
            return res
        r1 = full(best[1])
        if r1.cost >= res.cost * (1.0 - 1e-6):
            return res
        res = r1
    return res


def fit(sessions: list[Session], rs, cfg, window_s: float = 2.0, hmax: float = 0.005) -> Fit:
    """Fit the six parameters (see the module's docstring) to the sessions' raw records."""
    from scipy.optimize import least_squares

    from acrolearn.rig.calibration import model_c

    d = layout(sessions, rs.imu, window_s, rs.estimation)
    if d.w0.size < MIN_WINDOWS:
        raise ConfigError(f"--window: the logs give {d.w0.size} shooting windows of {window_s:g} s; a fit needs at "
                          f"least {MIN_WINDOWS} (MIN_WINDOWS): give a shorter --window or a longer log")
    P = plant_array(cfg.plant_params)
    model = Model(d, P, hmax)
    start = np.array([math.radians(rs.servo.speed_dps), rs.servo.accel_limit, rs.twin.latency_s,
                      cfg.plant_params.d1, d.bias0, model_c(cfg.plant_params)])
    lo = np.array([math.radians(PARAMS[0][2]), PARAMS[1][2], PARAMS[2][2], PARAMS[3][2],
                   math.radians(PARAMS[4][2]), PARAMS[5][2]])
    hi = np.array([math.radians(PARAMS[0][3]), PARAMS[1][3], PARAMS[2][3], PARAMS[3][3],
                   math.radians(PARAMS[4][3]), PARAMS[5][3]])
    start = np.clip(start, lo, hi)
    nwin = d.w0.size
    x0 = np.empty(6 + 2 * nwin)
    x0[:6] = start
    x0[6::2] = d.th_acc[d.w0]
    x0[7::2] = d.gm[d.w0] - start[4]
    big = np.full(2 * nwin, np.inf)
    lo_all = np.concatenate([lo, -big])
    hi_all = np.concatenate([hi, big])
    scale = np.concatenate([[1.0, 50.0, 0.01, 0.001, 0.005, 0.5], np.full(2 * nwin, 0.05)])
    S = jac_sparsity(d, model.mask, 6)
    # first the windows' initial states under the starting globals, then everything
    Sw = S[:, 6:]

    def states(xg, nfev):
        def r_windows(z):
            x = xg.copy()
            x[6:] = z
            return model.residuals(x)

        return least_squares(r_windows, xg[6:], jac_sparsity=Sw, x_scale=scale[6:], method="trf", max_nfev=nfev)

    # c sets link 1's swing frequency: a start 20 % off puts a 2 s window half a swing out of
    # phase, a local minimum; so the starts of c are tried first, on the windows' states alone
    best = None
    for f in C_STARTS:
        xg = x0.copy()
        xg[5] = float(np.clip(start[5] * f, lo[5], hi[5]))
        rw = states(xg, 15)
        if best is None or rw.cost < best[0]:
            best = (rw.cost, xg[5], rw.x)
    x0[5], x0[6:] = best[1], best[2]
    x0[6:] = states(x0, 50).x
    # finite differences with steps of DIFF_STEP, not the solver's ~1e-8: the re-simulation has
    # branch points (a segment reaching its cruise speed or not, the RK4 sub-step count of a piece),
    # and a tiny step that lands on one gives a Jacobian column that is meaningless, the trust
    # region collapses and the solver stops (xtol) far from the minimum; a restart from where it
    # stopped, with a fresh trust region, until the cost no longer falls
    res = None
    for _ in range(RESTARTS):
        r0 = least_squares(model.residuals, x0, jac_sparsity=S, bounds=(lo_all, hi_all), x_scale=scale,
                           method="trf", max_nfev=200, xtol=1e-10, ftol=1e-10, diff_step=DIFF_STEP)
        done = res is not None and r0.cost > res.cost * (1.0 - 1e-6)
        if res is None or r0.cost < res.cost:
            res = r0
        if done:
            break
        x0 = res.x
    res = _escape(model, res, states, lambda z: least_squares(
        model.residuals, z, jac_sparsity=S, bounds=(lo_all, hi_all), x_scale=scale, method="trf", max_nfev=200,
        xtol=1e-10, ftol=1e-10, diff_step=DIFF_STEP), lo_all, hi_all)
    x = res.x
    r = model.residuals(x)
    scores, info = window_scores(_jacobian(model, x), r, _window_of_rows(d, model.mask))
    se = np.sqrt(np.clip(np.diag(jackknife_cov(scores, info)), 0.0, None))
    pieces = model.run(x)
    out = _result(d, model, cfg, x, se, start, res, pieces)
    out.scores, out.info = scores, info
    return out


def _result(d, model, cfg, x, se, start, res, pieces) -> Fit:
    v, a, L, d1, b, c = x[:6]
    deg = math.degrees
    params = {
        "speed_dps": {"value": deg(v), "se": deg(se[0]), "unit": "deg/s", "start": deg(start[0])},
        "accel_limit": {"value": a, "se": se[1], "unit": "rad/s^2", "start": start[1]},
        "latency_s": {"value": L, "se": se[2], "unit": "s", "start": start[2]},
        "d1": {"value": d1, "se": se[3], "unit": "N m s", "start": start[3]},
        "gyro_bias_dps": {"value": deg(b), "se": deg(se[4]), "unit": "deg/s", "start": deg(start[4])},
        "c": {"value": c, "se": se[5], "unit": "1/s^2", "start": start[5]},
    }
    undetermined = [k for k, p in params.items() if p["se"] > UNDETERMINED[k] * (abs(p["value"]) if k in RELATIVE
                                                                                   else 1.0)]
    vals = [float(val) for val in x[:6]]
    for i, k in enumerate(params):
        if k in undetermined:  # the data cannot tell: the starting value stays
            params[k]["determined"] = False
            vals[i] = float(start[i])
    v, a, L, d1, b, c = vals
    # c -> the flywheel inertia J_SR that gives it (M11(pi) = K / c; J_SR moves M0 one for one)
    j_sr = cfg.plant.J_SR + (model.K / c + 2.0 * model.P[KC] - model.P[M0])
    j_se = model.K / (c * c) * se[5]
    settings = {"servo.speed_dps": round(deg(v), 3), "servo.accel_limit": round(float(a), 3),
                "twin.latency_s": round(float(L), 5), "twin.gyro_bias_dps": round(deg(b), 4),
                "learn.set.plant.d1": float(f"{d1:.5g}"), "learn.set.plant.J_SR": float(f"{j_sr:.6g}"),
                "learn.set.task.c_exp": round(float(c), 4)}
    ses = {"servo.speed_dps": deg(se[0]), "servo.accel_limit": float(se[1]), "twin.latency_s": float(se[2]),
           "twin.gyro_bias_dps": deg(se[4]), "learn.set.plant.d1": float(se[3]), "learn.set.plant.J_SR": j_se,
           "learn.set.task.c_exp": float(se[5])}
    m = model.mask
    u, _, _ = elbow_at(*pieces, d.t)
    series = {"t": d.t[m], "measured": d.gm[m], "simulated": model.om[m] + x[4], "elbow": u[m],
              "w0": d.w0, "w1": d.w1, "t_all": d.t}
    rms = float(np.sqrt(np.mean(res.fun ** 2)))
    return Fit(params=params, settings=settings, se=ses, residual_rms_dps=deg(rms), samples=int(m.sum()),
               undetermined=undetermined,
               seconds=float(m.sum() * (d.t[1] - d.t[0]) if d.t.size > 1 else 0.0), windows=int(d.w0.size),
               nfev=int(res.nfev), cost=float(res.cost), series=series)
