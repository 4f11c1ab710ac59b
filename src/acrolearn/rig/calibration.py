"""c_exp from a free swing (Eq. (10)) and the calibration energy (Eq. (11)).

The paper: release link 1 from theta_s, measure theta_meas where theta_d = 0 and
theta_d,meas at theta = 0; since H~ = theta_d^2/2 + c 2 sin^2(theta/2) is constant,
c_exp = (theta_d,meas^2 / 2) / (2 sin^2(theta_meas / 2)).

From a logged swing (t, theta, theta_d) this finds every turning point (theta_d changes
sign; theta there by linear interpolation) and every bottom crossing (theta changes sign;
theta_d there by interpolation).  Each bottom crossing is paired with the potential
energy 2 sin^2(theta/2) of the turning points before and after it, interpolated to the
crossing's time (damping makes the amplitude decay between them), which gives one c per
half swing; the answer is their median.  It refuses, naming the cause, when the data
cannot give one: no swing or too small a swing (theta near 0), a swing that rotates over
or comes near the top, a saturated gyro, too few half swings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


class CalibrationError(ValueError):
    """The swing cannot give c_exp (one line, with what to do)."""


@dataclass
class CalibrationResult:
    """c_exp of Eq. (10) from a free swing, its spread over half swings, and H~_theta0 of Eq. (11)."""

    c_exp: float  # 1/s^2, median over half swings
    c_values: list = field(default_factory=list)
    c_spread: float = 0.0  # (max - min) / 2 over half swings
    theta_meas_deg: float = 0.0  # first turning point's |theta|
    thetad_meas: float = 0.0  # first bottom crossing's |theta_d| [rad/s]
    H_theta0: float = 0.0  # Eq. (11): theta_d,cal^2 / 2 of the first bottom crossing
    pairs: int = 0


def _wrap_pi(x):
    return (np.asarray(x, dtype=float) + math.pi) % (2 * math.pi) - math.pi


def _crossings(t, x, y):
    """Times and interpolated y where x changes sign (x[i] * x[i+1] < 0 or x[i+1] == 0)."""
    out_t, out_y, out_i = [], [], []
    for i in range(len(x) - 1):
        a, b = x[i], x[i + 1]
        if (a < 0 <= b) or (a > 0 >= b):
            f = a / (a - b) if a != b else 0.0
            out_t.append(t[i] + f * (t[i + 1] - t[i]))
            out_y.append(y[i] + f * (y[i + 1] - y[i]))
            out_i.append(i)
    return np.array(out_t), np.array(out_y), out_i


def _dedupe(ts, ys, min_gap):
    """Merge crossings closer than ``min_gap`` (noise chattering around a sign change)."""
    if len(ts) == 0:
        return ts, ys
    keep_t, keep_y = [ts[0]], [ys[0]]
    for a, b in zip(ts[1:], ys[1:], strict=True):
        if a - keep_t[-1] < min_gap:
            continue
        keep_t.append(a)
        keep_y.append(b)
    return np.array(keep_t), np.array(keep_y)


MIN_SAMPLES = 20  # of a free swing: fewer are refused (``rig calibrate --seconds`` before recording)


def c_exp_from_swing(t, theta, theta_d, cal, gyro_full_scale: float | None = None) -> CalibrationResult:
    """c_exp from a free swing's samples (theta [rad] from hanging down, theta_d [rad/s])."""
    t = np.asarray(t, dtype=float)
    th = _wrap_pi(theta)
    om = np.asarray(theta_d, dtype=float)
    if t.size < MIN_SAMPLES:
        raise CalibrationError(f"calibration: only {t.size} samples; record at least a few swings "
                               f"(calibration.seconds)")
    if gyro_full_scale is not None:
        sat = np.abs(om) >= cal.gyro_saturation * gyro_full_scale
        if sat.any():
            raise CalibrationError(f"calibration: the gyro saturated ({int(sat.sum())} samples at "
                                   f"|theta_d| >= {cal.gyro_saturation * gyro_full_scale:.2f} rad/s); raise "
                                   f"imu.gyro_range_dps or start lower")
    amp = float(np.degrees(np.abs(th).max()))
    if amp > cal.max_amplitude_deg:
        raise CalibrationError(f"calibration: |theta| reached {amp:.0f} deg > {cal.max_amplitude_deg:g} deg "
                               f"(near the top or rotating); start from a lower angle")
    if amp < cal.min_amplitude_deg:
        raise CalibrationError(f"calibration: no swing (|theta| <= {amp:.1f} deg < {cal.min_amplitude_deg:g} deg); "
                               f"release link 1 from about {cal.start_deg:g} deg")
    # a quarter of the shortest period a pendulum with c <= 100/s^2 can have
    gap = 0.25 * 2 * math.pi / 10.0
    tt, th_tp, _ = _crossings(t, om, th)  # turning points: theta_d = 0
    tt, th_tp = _dedupe(tt, th_tp, gap)
    tb, om_b, _ = _crossings(t, th, om)  # bottom crossings: theta = 0
    tb, om_b = _dedupe(tb, om_b, gap)
    ok = np.abs(np.degrees(th_tp)) >= cal.min_amplitude_deg
    tt, th_tp = tt[ok], th_tp[ok]
    if tt.size == 0:
        raise CalibrationError(f"calibration: no turning point with |theta| >= {cal.min_amplitude_deg:g} deg; "
                               f"theta_meas near 0 gives no c_exp (release from higher)")
    pe = 2.0 * np.sin(th_tp / 2.0) ** 2
    cs = []
    for tbi, omi in zip(tb, om_b, strict=True):
        j = np.searchsorted(tt, tbi)
        if j == 0:
            continue  # no turning point before this crossing
        if j < tt.size:
            f = (tbi - tt[j - 1]) / (tt[j] - tt[j - 1])
            p = pe[j - 1] + f * (pe[j] - pe[j - 1])
        else:
            p = pe[j - 1]
        cs.append(0.5 * omi * omi / p)
    if len(cs) < cal.min_pairs:
        raise CalibrationError(f"calibration: {len(cs)} half swing(s) found, need {cal.min_pairs}; record longer "
                               f"(calibration.seconds)")
    first = int(np.searchsorted(tb, tt[0]))
    thd_meas = float(abs(om_b[first])) if first < tb.size else float("nan")
    return CalibrationResult(
        c_exp=float(np.median(cs)), c_values=[float(c) for c in cs], c_spread=float((max(cs) - min(cs)) / 2),
        theta_meas_deg=float(abs(np.degrees(th_tp[0]))), thetad_meas=thd_meas, H_theta0=0.5 * thd_meas**2,
        pairs=len(cs))


def model_c(params) -> float:
    """The rig model's small-swing gravity coefficient with the elbow folded (u = pi) [1/s^2].

    With u fixed at pi, link 1 plus link 2 is a compound pendulum: its energy is exactly
    M11(pi) theta_d^2 / 2 + K (1 - cos theta), K = (m1 lc1 + m2 l1 - m2 lc2) g, so a free
    swing gives c_exp = K / M11(pi) at any amplitude (less a little for the damping).
    """
    p = params
    K = (p.m1 * p.lc1 + p.m2 * p.l1 - p.m2 * p.lc2) * p.g
    M11 = p.J1 + p.J2 + p.m2 * (p.l1**2 - 2 * p.l1 * p.lc2)
    return K / M11


def record_free_swing(rt, seconds: float):
    """Ticks of the runtime for ``seconds`` with the servo at neutral: (t, theta, theta_d) lists
    (+ truth on the twin)."""
    rt.servo.neutral()
    rt.loop.start()
    n = int(round(seconds / rt.rs.imu.period))
    t, th, om, tth, tom = [], [], [], [], []
    for _ in range(n):
        rt.tick()
        t.append(rt._last_sample.t)
        th.append(rt.est.theta_u)
        om.append(rt.est.theta_d)
        if rt.twin is not None:
            tr = rt.twin.truth()
            tth.append(tr["theta"])
            tom.append(tr["theta_d"])
    return t, th, om, tth, tom
