"""The target orbit of the sliding-mode controller: the free pendulum on the energy level H_d.

Eq. (14) of the paper in Jacobi elliptic functions, its period, and the time
on the orbit nearest in phase to a state (where :class:`acrolearn.control.smc.SlidingMode`
sets the target's time origin).  Pure functions of (H, alpha); SciPy's ``ellipj(u, m)``
takes m = k^2.
"""

from __future__ import annotations

import math

import numpy as np

from acrolearn.mdp.grid import TWO_PI


def wrap_pi(x):
    """Angle wrapped to (-pi, pi]."""
    return (x + math.pi) % TWO_PI - math.pi


def target_trajectory(t, H: float, alpha: float):
    """Eq. (14): the free pendulum's orbit on the energy level ``H`` (per unit inertia).

    Below the separatrix (H < 2 alpha, k = sqrt(H / (2 alpha)) < 1):
        theta_d(t) = 2 arcsin(k sn(sqrt(alpha) t, k)), theta_dot_d(t) = 2 k sqrt(alpha) cn(sqrt(alpha) t, k),
    period 4 K(k^2) / sqrt(alpha).  Above it (k > 1, the rotating branch):
        theta_d(t) = 2 am(k sqrt(alpha) t, 1/k), theta_dot_d(t) = 2 k sqrt(alpha) dn(k sqrt(alpha) t, 1/k),
    one revolution in 2 K(1/k^2) / (k sqrt(alpha)).  SciPy's ``ellipj(u, m)`` takes m = k^2.
    Returns ``(theta, theta_dot)`` (theta in (-pi, pi] below, unwrapped above).
    """
    from scipy.special import ellipj

    if not isinstance(t, float):  # a float (the controller's every step) is taken as it is: the same values
        t = np.asarray(t, dtype=float)
    k = math.sqrt(H / (2.0 * alpha))
    w = math.sqrt(alpha)
    if k < 1.0:
        sn, cn, dn, ph = ellipj(w * t, k * k)
        return 2.0 * np.arcsin(k * sn), 2.0 * k * w * cn
    sn, cn, dn, ph = ellipj(k * w * t, 1.0 / (k * k))
    return 2.0 * ph, 2.0 * k * w * dn


def orbit_period(H: float, alpha: float) -> float:
    """Period of :func:`target_trajectory` [s] (one revolution on the rotating branch)."""
    from scipy.special import ellipk

    k = math.sqrt(H / (2.0 * alpha))
    if k < 1.0:
        return 4.0 * ellipk(k * k) / math.sqrt(alpha)
    return 2.0 * ellipk(1.0 / (k * k)) / (k * math.sqrt(alpha))


def orbit_time(theta: float, theta_d: float, H: float, alpha: float) -> float:
    """The time on the target orbit whose point is nearest in phase to (theta, theta_d)."""
    from scipy.special import ellipkinc

    k = math.sqrt(H / (2.0 * alpha))
    w = math.sqrt(alpha)
    th = wrap_pi(theta)
    if k < 1.0:
        s = max(-1.0, min(1.0, math.sin(th / 2.0) / k))
        x = ellipkinc(math.asin(s), k * k) / w  # on the branch with cn >= 0 (theta_dot >= 0)
        if theta_d < 0:
            x = 2.0 * orbit_period(H, alpha) / 4.0 - x
        return float(x)
    phi = th / 2.0
    sign = 1.0 if theta_d >= 0 else -1.0
    x = ellipkinc(phi, 1.0 / (k * k)) / (k * w)
    return float(sign * x)
