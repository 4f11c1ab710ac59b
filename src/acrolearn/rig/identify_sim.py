"""The twin's plant and servo re-simulated under logged commands: what :mod:`.identify` fits.

The servo model is the twin's (:func:`acrolearn.dynamics.actuators.trapezoid_segment`: the
time-optimal trapezoid with cruise speed ``v`` and acceleration limit ``a``), with each logged
command taking effect ``L`` seconds (the latency) after its write, in continuous time.  The
servo's motion depends on the commands alone, so :func:`servo_pieces` computes it once over a
whole log, as pieces of constant elbow acceleration.  Link 1 is then integrated piece by
piece (:func:`acrolearn.dynamics.plant.rk4_segment`, the plant's own RK4 of Eq. (2)) in
shooting windows, each from its own initial state (:func:`simulate`), so that a chaotic swing
cannot carry an early error through the whole log.
"""

from __future__ import annotations

import math

import numpy as np

from acrolearn._jit import njit
from acrolearn.dynamics.actuators import trapezoid_segment
from acrolearn.dynamics.plant import rk4_segment, theta_dd


@njit
def servo_pieces(tc, uc, L, v, a, t_first, t_end):
    """Pieces ``(t_start, u, u_d, u_dd)`` of the elbow's motion under commands ``uc`` written at
    ``tc`` (sorted), each effective at ``tc + L``; the servo rests at ``uc[0]`` from ``t_first``."""
    n = tc.size
    cap = 8 * n + 16
    pt = np.empty(cap)
    pu = np.empty(cap)
    pw = np.empty(cap)
    pa = np.empty(cap)
    k = 0
    u = uc[0]
    w = 0.0
    t0 = tc[0] + L
    if t_first < t0:
        pt[0], pu[0], pw[0], pa[0] = t_first, u, 0.0, 0.0
        k = 1
    t = t0
    for j in range(n):
        c = uc[j]
        t_next = tc[j + 1] + L if j + 1 < n else t_end
        for _ in range(16):
            rem = t_next - t
            if rem <= 1e-12 or k >= cap:
                break
            if w != 0.0 and abs(w) < 1e-9:  # a stop's rounding residue (as the twin: a stopped servo)
                w = 0.0
            acc, dur, final = trapezoid_segment(u, w, c, v, a)
            if dur == math.inf:
                u = c
                w = 0.0
                pt[k], pu[k], pw[k], pa[k] = t, u, 0.0, 0.0
                k += 1
                t = t_next
                break
            d = dur if dur < rem else rem
            pt[k], pu[k], pw[k], pa[k] = t, u, w, acc
            k += 1
            if d == dur and final:
                u = c
                w = 0.0
            else:
                u = u + w * d + 0.5 * acc * d * d
                w = w + acc * d
            t += d
    return pt[:k], pu[:k], pw[:k], pa[:k]


@njit
def elbow_at(pt, pu, pw, pa, ts):
    """The elbow's (u, u_d, u_dd) at times ``ts`` (sorted) from :func:`servo_pieces`."""
    m = ts.size
    u = np.empty(m)
    w = np.empty(m)
    acc = np.empty(m)
    p = 0
    for i in range(m):
        while p + 1 < pt.size and pt[p + 1] <= ts[i]:
            p += 1
        du = ts[i] - pt[p]
        u[i] = pu[p] + pw[p] * du + 0.5 * pa[p] * du * du
        w[i] = pw[p] + pa[p] * du
        acc[i] = pa[p]
    return u, w, acc


@njit
def simulate(P, pt, pu, pw, pa, ts, w0, w1, th0, om0, hmax, out_th, out_om, out_thdd):
    """Link 1 in each window k (samples ``w0[k]`` to ``w1[k] - 1``) from (``th0[k]``, ``om0[k]``)
    at its first sample, under the elbow pieces; theta, theta_d, theta_dd written at every sample."""
    npc = pt.size
    for k in range(w0.size):
        i0 = w0[k]
        t = ts[i0]
        th = th0[k]
        om = om0[k]
        p = 0
        while p + 1 < npc and pt[p + 1] <= t:
            p += 1
        for i in range(i0, w1[k]):
            target = ts[i]
            while t < target - 1e-12:
                nb = target
                if p + 1 < npc and pt[p + 1] < nb:
                    nb = pt[p + 1]
                d = nb - t
                if d > 1e-12:
                    du = t - pt[p]
                    u = pu[p] + pw[p] * du + 0.5 * pa[p] * du * du
                    w = pw[p] + pa[p] * du
                    n = int(math.ceil(d / hmax))
                    th, om, _, _ = rk4_segment(th, om, u, w, pa[p], d, n if n > 0 else 1, P)
                t = nb
                while p + 1 < npc and pt[p + 1] <= t + 1e-12:
                    p += 1
            du = t - pt[p]
            u = pu[p] + pw[p] * du + 0.5 * pa[p] * du * du
            w = pw[p] + pa[p] * du
            out_th[i] = th
            out_om[i] = om
            out_thdd[i] = theta_dd(th, om, u, w, pa[p], P)
