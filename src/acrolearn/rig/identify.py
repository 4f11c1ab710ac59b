"""Identify the twin from the rig's own logs: servo speed, acceleration limit, latency, d1, gyro bias, c.

:func:`fit` takes the sessions of :func:`acrolearn.rig.identify_logs.read_logs`, re-simulates
the twin's servo and plant under the logged commands (:mod:`.identify_sim`) and minimises,
with :func:`scipy.optimize.least_squares`, the error of the simulated link-1 rate plus the
gyro bias against the logged gyro rate, over shooting windows of ``window_s`` seconds, each
with its own initial (theta, theta_d) and its own bias offset beta_k: the gyro's bias walks
(thermal drift), and one constant over the log would leave the walk in the residuals, correlated
over the whole log.  The parameters: servo cruise speed and acceleration limit, latency, d1, the
gyro bias (the mean over the fitted samples of b + beta_k), and the link-1 coefficient
c = (m1 lc1 + m2 l1 - m2 lc2) g / M11(pi) behind c_exp (the small-swing gravity coefficient
with the elbow folded, :func:`acrolearn.rig.calibration.model_c`), which the twin realises
through the flywheel inertia J_SR.  Standard errors (:mod:`acrolearn.rig.identify_errors`):
for the five others the delete-a-block jackknife over the shooting windows (blocks of
neighbouring windows, so that residuals correlated between neighbours count once per block),
each leave-out estimate one Gauss-Newton step from the fit on the Jacobian with the windows'
own parameters profiled out; for the mean bias its windows' own variances and its sensitivity
to the others.  A parameter whose standard error exceeds :data:`UNDETERMINED` is reported as
not determined and keeps its starting value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from acrolearn.config.errors import ConfigError
from acrolearn.dynamics.plant import D1, KA, KB, KC, M0, plant_array
from acrolearn.rig.identify_errors import (
    FREE_GLOBALS,
    MIN_WINDOWS,
    PER_WINDOW,
    bias_parts,
    bias_se,
    jackknife_cov,
    window_scores,
)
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
    scores: np.ndarray | None = None  # per window: the profiled score of the five FREE_GLOBALS (window_scores)
    info: np.ndarray | None = None  # per window: their profiled information
    bias_parts: tuple | None = None  # the mean gyro bias's standard error, in parts (bias_parts)



class Model:
    """The residual function of the fit: x = (v, a, L, d1, b, c, then theta0, theta_d0 and the bias
    offset beta per window); the gyro reads theta_d + b + beta_k in window k."""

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
        self.rows = _window_of_rows(d, self.mask)  # the window of each fitted sample

    def plant(self, d1, c):
        P = self.P.copy()
        P[D1] = d1
        P[M0] = self.K / c + 2.0 * P[KC]
        return P

    def run(self, x):
        v, a, L, d1, b, c = x[:6]
        d = self.d
        pieces = servo_pieces(d.tc, d.uc, L, v, a, d.t_first, d.t_end)
        simulate(self.plant(d1, c), *pieces, d.t, d.w0, d.w1, x[6::PER_WINDOW].copy(), x[7::PER_WINDOW].copy(),
                 self.hmax, self.th, self.om, self.thdd)
        return pieces

    def bias(self, x):
        """The gyro bias at each fitted sample: b + beta of its window."""
        return x[4] + x[8::PER_WINDOW][self.rows]

    def residuals(self, x):
        self.run(x)
        return (self.om[self.mask] + self.bias(x)) - self.d.gm[self.mask]


def jac_sparsity(d: Data, mask: np.ndarray, n_global: int, per_window: int = PER_WINDOW):
    from scipy.sparse import lil_matrix

    rows = np.flatnonzero(mask)
    pos = np.full(mask.size, -1)
    pos[rows] = np.arange(rows.size)
    S = lil_matrix((rows.size, n_global + per_window * d.w0.size), dtype=int)
    S[:, :n_global] = 1
    for k, (a, b) in enumerate(zip(d.w0, d.w1, strict=True)):
        S[pos[a]:pos[b - 1] + 1, n_global + per_window * k:n_global + per_window * (k + 1)] = 1
    return S


def _window_of_rows(d: Data, mask: np.ndarray) -> np.ndarray:
    k = np.full(mask.size, -1)
    for j, (a, b) in enumerate(zip(d.w0, d.w1, strict=True)):
        k[a:b] = j
    return k[mask]


#: a parameter whose standard error exceeds this (relative to its value for RELATIVE ones) is not
#: determined by the logs: it keeps its starting value, and the output says so
UNDETERMINED = {"speed_dps": 0.25, "accel_limit": 0.25, "latency_s": 0.01, "d1": 0.5, "gyro_bias_dps": 1.0,
                "c": 0.1}
RELATIVE = ("speed_dps", "accel_limit", "d1", "c")

#: starting values of c tried, as factors of the settings' c (the best fit of the windows' states wins)
C_STARTS = (1.0, 0.8, 1.25, 0.7, 1.4)

#: starts tried out of a local minimum (see _escape): (index of speed, acceleration limit or latency,
#: factor); the small steps for the narrow valleys next to the minimum of a fast servo with a low
#: acceleration limit (one draw ended 2 % off in acceleration and 0.5 ms in latency, at 5x the
#: cost of the truth)
SERVO_STARTS = ((0, 1.1), (0, 0.9), (1, 1.1), (1, 0.9), (0, 1.25), (0, 0.8),
                (1, 1.02), (1, 0.98), (2, 1.015), (2, 0.985))

#: the solver's finite-difference step (relative, scipy's diff_step) and its restarts (see fit)
DIFF_STEP = 1e-4
RESTARTS = 4

#: central-difference steps of the Jacobian behind the standard errors: (v, a, L, d1, b, c), the windows' own
JAC_STEPS = (1e-3, 1e-2, 2e-4, 2e-5, 1e-4, 1e-3, 1e-4)


def _jacobian(model: Model, x: np.ndarray) -> np.ndarray:
    """The residuals' Jacobian at ``x`` by central differences with steps large enough to step over
    the servo model's branch points (a finite-difference step of the solver's size can land on
    one and give a column that is meaningless); the windows' own parameters in one sweep each
    (they are independent).  The global bias's column (x[4], all ones) is left out."""
    r0 = model.residuals(x)
    cols = len(FREE_GLOBALS)
    J = np.zeros((r0.size, x.size - 1))
    for i, j in enumerate(FREE_GLOBALS):
        h = JAC_STEPS[j] * max(1.0, abs(x[j])) if j in (0, 1, 5) else JAC_STEPS[j]
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= max(0.0, min(h, x[j] - 0.0)) if j in (2, 3) else h  # latency and d1 stay >= 0
        J[:, i] = (model.residuals(xp) - model.residuals(xm)) / (xp[j] - xm[j])
    rows = model.rows
    h = JAC_STEPS[6]
    for off in range(PER_WINDOW):
        xp, xm = x.copy(), x.copy()
        xp[6 + off::PER_WINDOW] += h
        xm[6 + off::PER_WINDOW] -= h
        col = (model.residuals(xp) - model.residuals(xm)) / (2 * h)
        J[np.arange(r0.size), cols + PER_WINDOW * rows + off] = col
    return J


def _escape(model, res, states, full, lo, hi):
    """Out of a local minimum of the servo's parameters: a servo that reaches its cruise speed
    in few of the log's steps leaves the fit a valley in speed (and acceleration) with more
    than one floor.  Each of :data:`SERVO_STARTS` scales the fitted speed, acceleration
    limit or latency; the windows' own parameters are re-fitted alone under it (cheap); the best start that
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
    x0 = np.empty(6 + PER_WINDOW * nwin)
    x0[:6] = start
    x0[6::PER_WINDOW] = d.th_acc[d.w0]
    x0[7::PER_WINDOW] = d.gm[d.w0] - start[4]
    x0[8::PER_WINDOW] = 0.0
    big = np.full(PER_WINDOW * nwin, np.inf)
    lo_all = np.concatenate([lo, -big])
    hi_all = np.concatenate([hi, big])
    scale = np.concatenate([[1.0, 50.0, 0.01, 0.001, 0.005, 0.5], np.tile([0.05, 0.05, 0.005], nwin)])
    S = jac_sparsity(d, model.mask, 6)
    # the solver moves every parameter but the global bias: b stays at the still period's
    # estimate while each window's offset beta_k follows the bias's walk; b + the mean offset is
    # the fitted bias (recentred below)
    free = np.ones(x0.size, dtype=bool)
    free[4] = False
    S_free = S[:, np.flatnonzero(free)]
    # first the windows' own parameters under the starting globals, then everything
    Sw = S[:, 6:]

    def states(xg, nfev):
        def r_windows(z):
            x = xg.copy()
            x[6:] = z
            return model.residuals(x)

        return least_squares(r_windows, xg[6:], jac_sparsity=Sw, x_scale=scale[6:], method="trf", max_nfev=nfev)

    def full(xs):
        def r_free(z):
            x = xs.copy()
            x[free] = z
            return model.residuals(x)

        out = least_squares(r_free, xs[free], jac_sparsity=S_free, bounds=(lo_all[free], hi_all[free]),
                            x_scale=scale[free], method="trf", max_nfev=200, xtol=1e-10, ftol=1e-10,
                            diff_step=DIFF_STEP)
        x = xs.copy()
        x[free] = out.x
        out.x = x
        return out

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
        r0 = full(x0)
        done = res is not None and r0.cost > res.cost * (1.0 - 1e-6)
        if res is None or r0.cost < res.cost:
            res = r0
        if done:
            break
        x0 = res.x
    res = _escape(model, res, states, full, lo_all, hi_all)
    x = res.x.copy()
    # the fitted bias: the mean over the fitted samples (the windows' offsets recentred on it)
    w = np.bincount(model.rows, minlength=nwin) / model.rows.size
    shift = float(w @ x[8::PER_WINDOW])
    x[4] += shift
    x[8::PER_WINDOW] -= shift
    r = model.residuals(x)
    J = _jacobian(model, x)
    scores, info = window_scores(J, r, model.rows)
    cov = jackknife_cov(scores, info)
    parts = bias_parts(J, r, model.rows)
    se = np.zeros(6)
    se[list(FREE_GLOBALS)] = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    se[4] = bias_se(parts, cov)
    pieces = model.run(x)
    out = _result(d, model, cfg, x, se, start, res, pieces)
    out.scores, out.info, out.bias_parts = scores, info, parts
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
    series = {"t": d.t[m], "measured": d.gm[m], "simulated": model.om[m] + model.bias(x), "elbow": u[m],
              "w0": d.w0, "w1": d.w1, "t_all": d.t}
    rms = float(np.sqrt(np.mean(res.fun ** 2)))
    return Fit(params=params, settings=settings, se=ses, residual_rms_dps=deg(rms), samples=int(m.sum()),
               undetermined=undetermined,
               seconds=float(m.sum() * (d.t[1] - d.t[0]) if d.t.size > 1 else 0.0), windows=int(d.w0.size),
               nfev=int(res.nfev), cost=float(res.cost), series=series)
