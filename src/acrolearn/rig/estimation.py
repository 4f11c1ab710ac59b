"""theta and theta_d of link 1 from the MPU-6050: gyro bias, accelerometer angle, complementary filter.

Sensor at radius r from the pivot on link 1, axes (``imu.radial_axis`` etc.): radial e_r
points from the pivot out through the sensor, tangential e_t along increasing theta, the
gyro axis along the pivot.  The accelerometer measures the specific force f = a - g_vec::

    f . e_r = -r theta_d^2 - g cos(theta)        (centripetal)
    f . e_t =  r theta_dd  + g sin(theta)        (tangential)

so with the gyro's theta_d (and theta_dd from differentiating it)
theta_acc = atan2(f_t - r theta_dd, -(f_r + r theta_d^2)), exact for any swing.  The
complementary filter integrates the gyro and pulls toward theta_acc with time constant
``tau``: theta <- theta + omega dt + dt/(tau + dt) * wrap(theta_acc - (theta + omega dt)).
theta is kept unwrapped internally (full rotations count); :attr:`theta` is wrapped to
[0, 2 pi) as the grid wants it.

The gyro bias is the mean rate over a still period (the paper: "based on the initial
gyroscope reading"); it is refused when the rate's spread shows that link 1 moved.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

TWO_PI = 2.0 * math.pi


def wrap_pi(x: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (x + math.pi) % TWO_PI - math.pi


@dataclass(frozen=True)
class StillResult:
    accepted: bool
    bias: float  # rad/s on the rate axis
    std: float  # rad/s
    theta0: float  # rad, accelerometer angle (wrapped to [0, 2 pi))
    accel_norm: float  # m/s^2, mean |f| (g at rest)
    n: int
    reason: str = ""


def accel_angle(f_rad: float, f_tan: float, theta_d: float = 0.0, theta_dd: float = 0.0, r: float = 0.0) -> float:
    """theta from the radial and tangential specific force, corrected for the sensor's acceleration."""
    return math.atan2(f_tan - r * theta_dd, -(f_rad + r * theta_d * theta_d))


def still_bias(samples, imu, est) -> StillResult:
    """Gyro bias and start angle from samples taken with link 1 at rest.

    Refused (``accepted`` False, with the reason) when the rate's standard deviation exceeds
    ``estimation.still_max_std_dps`` (link 1 moved: hold it still), the mean exceeds
    ``estimation.bias_max_dps`` (a broken sensor or the wrong axis), or |f| is not near g.
    """
    n = len(samples)
    if n < 10:
        return StillResult(False, 0.0, 0.0, 0.0, 0.0, n, f"only {n} samples in the still period (need >= 10)")
    w = [s.axis(imu.gyro_axis, "g") for s in samples]
    mean = sum(w) / n
    std = math.sqrt(sum((x - mean) ** 2 for x in w) / (n - 1))
    fr = sum(s.axis(imu.radial_axis, "a") for s in samples) / n
    ft = sum(s.axis(imu.tangential_axis, "a") for s in samples) / n
    fz = sum(s.axis(_third_axis(imu), "a") for s in samples) / n
    norm = math.sqrt(fr * fr + ft * ft + fz * fz)
    th0 = accel_angle(fr, ft) % TWO_PI
    reason = ""
    if std > math.radians(est.still_max_std_dps):
        reason = (f"gyro spread {math.degrees(std):.2f} deg/s > {est.still_max_std_dps} deg/s: link 1 moved "
                  f"during the still period; hold it still (or brake longer) and retry")
    elif abs(mean) > math.radians(est.bias_max_dps):
        reason = (f"gyro bias {math.degrees(mean):.1f} deg/s > {est.bias_max_dps} deg/s: wrong imu.gyro_axis "
                  f"or a faulty sensor")
    elif not 0.8 * 9.81 < norm < 1.2 * 9.81:
        reason = f"|accel| = {norm:.2f} m/s^2 at rest, not g: check imu.accel_range_g and the sensor"
    return StillResult(reason == "", mean, std, th0, norm, n, reason)


def _third_axis(imu) -> str:
    used = {imu.radial_axis[1], imu.tangential_axis[1]}
    return "+" + next(a for a in "xyz" if a not in used)


class AngleEstimator:
    """Complementary filter for theta (with the centripetal/tangential correction) and theta_d."""

    def __init__(self, imu, est, bias: float = 0.0, theta0: float = 0.0):
        self.imu = imu
        self.est = est
        self.r = imu.radius
        self.reset(theta0, bias)

    def reset(self, theta0: float, bias: float | None = None):
        if bias is not None:
            self.bias = float(bias)
        self.theta_u = float(theta0)  # unwrapped
        self.theta_d = 0.0
        self.theta_dd = 0.0
        self.t = None

    @property
    def theta(self) -> float:
        """theta wrapped to [0, 2 pi)."""
        return self.theta_u % TWO_PI

    def update(self, s) -> tuple[float, float]:
        """Fold in one sample; returns (theta in [0, 2 pi), theta_d)."""
        w = s.axis(self.imu.gyro_axis, "g") - self.bias
        if self.t is None:
            dt = 0.0
        else:
            dt = s.t - self.t
        self.t = s.t
        w_prev = self.theta_d
        if dt > 0:
            tau = self.est.thetadd_tau
            k = dt / (tau + dt) if tau > 0 else 1.0
            self.theta_dd += k * ((w - w_prev) / dt - self.theta_dd)
        self.theta_d = w
        fr = s.axis(self.imu.radial_axis, "a")
        ft = s.axis(self.imu.tangential_axis, "a")
        th_acc = accel_angle(fr, ft, w, self.theta_dd, self.r)
        pred = self.theta_u + 0.5 * (w + w_prev) * dt
        if dt <= 0:  # first sample: start from the accelerometer
            self.theta_u = self.theta_u + wrap_pi(th_acc - self.theta_u)
        else:
            self.theta_u = pred + dt / (self.est.tau + dt) * wrap_pi(th_acc - pred)
        return self.theta, self.theta_d
