"""The rig's sensing in the simulation's closed loop: theta and theta_d as the rig's estimator gives them.

The sim plant has no IMU.  :class:`ImuObserved` wraps a controller so that it sees link 1's
angle and rate as the rig sees them: the twin's fake MPU-6050
(:class:`acrolearn.rig.fakes.FakeMPU6050Bus`, its sensor model :func:`~acrolearn.rig.fakes.imu_sample_words`),
read through the rig's own driver (:class:`acrolearn.rig.hal.mpu6050.MPU6050`), samples the
*true* plant state, and the rig's complementary filter (:class:`acrolearn.rig.estimation.AngleEstimator`)
turns the samples into (theta, theta_d); the controller's observation carries those (and the
energy computed from them) instead of the true ones.  u, u_d and the setpoint stay as the
plant gives them (the rig knows its setpoint).  Nothing of the sensor or the filter is
written again here: the wrapper only supplies the true state and the clock.

Levels: the twin's sensor errors (``twin.gyro_noise_dps``, ``gyro_bias_dps``,
``gyro_bias_walk_dps``, ``accel_noise``, ``accel_bias``) times ``level`` (:func:`scaled_twin`);
quantisation (the configured ranges) and the filter's own lag stay at every level.  The
robustness sweep (:mod:`acrolearn.experiments.robustness`, perturbation ``imu``) takes
:class:`TwinImu` by composition and does not wrap at level 0 (the ideal measurement).

Timing, chosen to be faithful to the runtime (:mod:`acrolearn.rig.runtime`): one sample per
IMU period (``imu.sample_rate_hz``); a control step of the plant (``run.dt``) must be a whole
number n of periods, as the runtime demands.  The decision at t_k uses the sample read at
t_k, which is the true state at t_k exactly (the plant's observation).  The sample's theta_dd
(for the accelerometer's tangential correction) is the backward difference of theta_d over one
sample period, as the twin's :meth:`~acrolearn.rig.twin.Twin.sensor_state` gives it.  For n > 1
the plant exposes no state inside its step (its sub-steps run inside one compiled call), so
the n - 1 samples between t_{k-1} and t_k are of the state interpolated over the step: a cubic
Hermite curve through theta and theta_d at both ends (theta_d its derivative), which is exact at
the ends and the derivative-consistent path between them.  The ICO presets have run.dt = 10 ms
= the rig's IMU period: n = 1, no interpolation.

Bring-up as on the rig (:func:`acrolearn.rig.braking.bring_up`): before the first decision a
still period (``estimation.still_seconds`` of samples with link 1 held at its start angle)
gives the gyro bias and the start angle (:func:`acrolearn.rig.estimation.still_bias`), and
the filter starts from them.  The still test's refusal does not apply: link 1 is held exactly
still, so a spread above ``estimation.still_max_std_dps`` (the gyro noise itself at about 5x)
is noise, not motion, and the mean is used.  A grid exit restarts link 1 at rest at once (the
simulation's restart); the rig brakes to rest and re-estimates the bias, here a still period
at the restart state does both and the filter starts again from it (the rig's brake would
have tracked link 1 down to rest).  Sensor time runs through the still periods (the bias
random walk goes on); the plant's time does not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from acrolearn.config.errors import ConfigError
from acrolearn.config.rig import RigSettings, load_settings
from acrolearn.control.base import Controller
from acrolearn.mdp.rewards import energy_and_reward
from acrolearn.rig.estimation import AngleEstimator, still_bias, wrap_pi
from acrolearn.rig.fakes import FakeMPU6050Bus
from acrolearn.rig.hal.mpu6050 import MPU6050
from acrolearn.sim.closedloop import Observation, Plant

#: the sensor-error fields of ``[twin]`` that a level multiplies
SCALED_FIELDS = ("gyro_noise_dps", "gyro_bias_dps", "gyro_bias_walk_dps", "accel_noise", "accel_bias")
MAX_LEVEL = 100.0


def check_level(level) -> float:
    """``level`` as a float in [0, MAX_LEVEL]; ConfigError naming the allowed range otherwise."""
    try:
        lev = float(level)
    except (TypeError, ValueError):
        lev = math.nan
    if not 0.0 <= lev <= MAX_LEVEL:
        raise ConfigError(f"--perturbation imu: level must be a multiple of the twin's IMU noise and bias in "
                          f"[0, {MAX_LEVEL:g}], got {level!r}")
    return lev


def scaled_twin(twin, level: float):
    """The ``[twin]`` settings with the IMU's noise, bias and bias walk times ``level``."""
    lev = check_level(level)
    return replace(twin, **{f: getattr(twin, f) * lev for f in SCALED_FIELDS})


def hermite(th0, om0, th1, om1, h, s):
    """(theta, theta_d) at fraction ``s`` of a step of ``h`` s on the cubic through both ends' values."""
    s2, s3 = s * s, s * s * s
    th = (2 * s3 - 3 * s2 + 1) * th0 + (s3 - 2 * s2 + s) * h * om0 + (-2 * s3 + 3 * s2) * th1 + (s3 - s2) * h * om1
    om = ((6 * s2 - 6 * s) * th0 + (-6 * s2 + 6 * s) * th1) / h + (3 * s2 - 4 * s + 1) * om0 + (3 * s2 - 2 * s) * om1
    return th, om


class ImuObserved(Controller):
    """``inner`` sees (theta, theta_d) from the rig's estimator on fake-IMU samples of the true state."""

    def __init__(self, inner: Controller, rs: RigSettings, level: float, seed: int = 0, record: bool = False):
        self.inner = inner
        self.rs = rs
        self.level = check_level(level)
        self.seed = int(seed)
        self.twin = scaled_twin(rs.twin, self.level)
        self.record = bool(record)
        #: with ``record``, per decision: (true theta, true theta_d, estimated theta, estimated theta_d)
        self.trace: list[tuple[float, float, float, float]] = []

    @property
    def name(self):
        return self.inner.name

    # -- the sensor's side: the true state and the sensor clock --------------------------------
    def _source(self, t):
        return self._state

    def _sleep(self, d):
        self.t += max(float(d), 0.0)

    def _read(self, theta, theta_d, theta_dd):
        """One sample one IMU period after the last, of the given true state."""
        self.t += self.period
        self._state = (theta, theta_d, theta_dd)
        return self.imu.read()

    def reset(self, plant: Plant):
        self.inner.reset(plant)
        n = plant.dt / self.rs.imu.period
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ConfigError(f"imu.sample_rate_hz: run.dt = {plant.dt} s must be a whole number of IMU periods "
                              f"({self.rs.imu.period * 1e3:g} ms) for --perturbation imu")
        self.n = int(round(n))
        self.period = self.rs.imu.period
        self.T = plant.T
        self.t = 0.0
        self._state = (plant.theta, 0.0, 0.0)
        # the twin's generator, one stream per start; the same standard normals at every level
        bus = FakeMPU6050Bus(self._source, self.rs.imu, self.twin, clock=lambda: self.t,
                             g=plant.cfg.plant_params.g, rng=np.random.default_rng((self.rs.twin.seed, self.seed)))
        self.imu = MPU6050(bus, self.rs.imu, clock=lambda: self.t, sleep=self._sleep)
        self.imu.configure()
        self.est = AngleEstimator(self.rs.imu, self.rs.estimation)
        self._prev = None
        self.trace = []

    def restarted(self):
        self._prev = None  # link 1 was put at rest: a still period before the next decision
        if hasattr(self.inner, "restarted"):
            self.inner.restarted()

    def _still(self, theta):
        k = max(10, int(round(self.rs.estimation.still_seconds / self.period)))
        samples = [self._read(theta, 0.0, 0.0) for _ in range(k)]
        res = still_bias(samples, self.rs.imu, self.rs.estimation)  # its refusal: see the module's docstring
        self.est.reset(res.theta0, res.bias)

    def observe(self, obs: Observation) -> Observation:
        """The observation with theta, theta_d and the energy as the rig's estimator gives them."""
        if self._prev is None:
            self._still(obs.theta)
            s = self._read(obs.theta, obs.theta_d, 0.0)
            self.est.update(s)
        else:
            th0, om0 = self._prev
            th1 = th0 + wrap_pi(obs.theta - th0)
            om_last = om0
            for j in range(1, self.n + 1):
                if j == self.n:
                    th, om = th1, obs.theta_d
                else:
                    th, om = hermite(th0, om0, th1, obs.theta_d, self.n * self.period, j / self.n)
                self.est.update(self._read(th, om, (om - om_last) / self.period))
                om_last = om
        self._prev = (obs.theta, obs.theta_d)
        th, om = self.est.theta, self.est.theta_d
        if self.record:
            self.trace.append((obs.theta, obs.theta_d, th, om))
        return replace(obs, theta=th, theta_d=om, energy=energy_and_reward(om, math.cos(th), self.T)[0])

    def command(self, obs: Observation) -> float:
        return self.inner.command(self.observe(obs))


@dataclass(frozen=True)
class TwinImu:
    """The ``observer`` of :func:`acrolearn.experiments.robustness.run`: ``TwinImu()(ctrl, level, seed)``
    wraps ``ctrl`` in :class:`ImuObserved` on the rig settings ``rs`` (default: the packaged ones)."""

    rs: RigSettings = field(default_factory=load_settings)

    def __call__(self, inner: Controller, level: float, seed: int = 0) -> ImuObserved:
        return ImuObserved(inner, self.rs, level, seed)
