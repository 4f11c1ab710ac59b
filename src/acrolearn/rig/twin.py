"""The digital twin: the rig plant behind fake devices, driven by the same runtime as the rig.

Physics: :class:`acrolearn.sim.closedloop.Plant` on the learn config's ``rig`` plant (Table
"Parameters of the physical setup") under the ``physical`` actuator, stepped every
``twin.physics_dt`` (the IMU period) with the servo's own limits: cruise speed
``servo.speed_dps`` (the actuator's angle step per physics step is speed x physics_dt, so its
rate limit is the servo's speed) and acceleration limit ``servo.accel_limit`` (the
trapezoidal profile).  No second copy of the physics: every step is :func:`physics_step`, the
physics of ``Plant.step`` (the same compiled actuator and plant functions, the same operations)
fused into one compiled call, less the reward the twin does not use; with
``ACROLEARN_DISABLE_JIT=1`` (the Pi) it is the same function in plain Python.  The twin is the
device, not the runtime, so it may be compiled: the runtime driving it stays plain Python.

Chain: the runtime's :class:`acrolearn.rig.hal.servo.Servo` writes a pulse to a fake backend
(``twin.servo_backend``); each physics step the twin reads the pulse back *from the fake
hardware*, converts it to an angle with the servo map, and applies it after
``twin.latency_s``.  The IMU is :class:`acrolearn.rig.fakes.FakeMPU6050Bus`, whose samples
come from :meth:`Twin.sensor_state` (the plant advanced to the read's time).  Time is the
clock's: a :class:`~acrolearn.rig.hal.devices.SimClock` runs as fast as the CPU allows, a
monotonic clock in real time.

Domain randomisation (``learner.random_*``, the robust learner of docs/general-learner.md):
the twin, unlike a rig, can change its plant between episodes.  :func:`episode_draw` draws one
training episode's plant and servo from the learn config's ranges, in the order and with the
laws of :mod:`acrolearn.learning.domain` (m2 x U(1 - r, 1 + r), d1 x U(min, max), the servo's
speed and acceleration limit x U(1 - r, 1 + r), and a delay); :meth:`Twin.redraw` puts it in
place.  Two differences from the simulated training: the delay is not whole control steps
but any time in [random_delay_min_ms, random_delay_ms], added to ``twin.latency_s``; and the
rig plant's link 2 (rod m_r, tip mass m_p) takes the m2 factor on both masses, so that its
centre of mass stays where it is and J2 scales with m2, as the simulation plant's does.  The
runtime's reward and energy are the rig's (scaled energy, c_exp): a rig does not know which
plant it has.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from acrolearn._jit import njit
from acrolearn.dynamics.actuators import UMAX, UMIN, actuator_array, actuator_step
from acrolearn.dynamics.plant import elbow_torque, plant_array
from acrolearn.learning.domain import DOMAIN_STREAM
from acrolearn.mdp.grid import wrap_angle
from acrolearn.rig.estimation import wrap_pi
from acrolearn.rig.fakes import FakeMPU6050Bus, fake_servo_backend
from acrolearn.rig.hal.servo import Servo
from acrolearn.sim.closedloop import Plant

U_D_ZERO = 1e-9  # rad/s: an elbow speed below this is a stopped servo


def physics_config(rs, cfg):
    """The learn config with the twin's physics step and the servo's speed and acceleration."""
    dt = rs.twin.physics_dt
    return cfg.with_overrides({
        "run.dt": dt,
        "run.substeps": 1,
        "actuator.model": "physical",
        "actuator.angle_step_deg": rs.servo.speed_dps * dt,
        "actuator.accel_limit": rs.servo.accel_limit,
    })


@dataclass(frozen=True)
class TwinDraw:
    """One training episode's twin: factors of m2, d1 and the servo's speed (rate and acceleration
    limits), and the actuation delay [s] added to ``twin.latency_s``."""

    m2_scale: float
    d1_scale: float
    servo_scale: float
    delay_s: float

    def record(self) -> dict:
        """The draw as the episode's log record holds it (``twin_*``: the twin's truth, not a rig's)."""
        return {"twin_m2_scale": self.m2_scale, "twin_d1_scale": self.d1_scale,
                "twin_servo_scale": self.servo_scale, "twin_delay_ms": self.delay_s * 1000.0}


def episode_draw(cfg, seed: int, episode: int) -> TwinDraw:
    """Episode ``episode``'s draw for a run of exploration seed ``seed``, from ``cfg.learner``'s
    ranges: its own generator ``(seed, episode, DOMAIN_STREAM)``, so that a resumed run draws
    what one run in one go draws, and the run's exploration stream is untouched."""
    le = cfg.learner
    rng = np.random.default_rng([int(seed), int(episode), DOMAIN_STREAM])
    m2 = 1.0 + le.random_m2 * (2.0 * rng.random() - 1.0)
    d1 = float(rng.uniform(le.random_d1_min, le.random_d1_max))
    servo = 1.0 + le.random_servo * (2.0 * rng.random() - 1.0)
    delay = float(rng.uniform(le.random_delay_min_ms, le.random_delay_ms)) / 1000.0
    return TwinDraw(m2, d1, servo, delay)


def plant_overrides(cfg, m2_scale: float, d1_scale: float) -> dict:
    """``--set`` overrides that scale the plant's m2 and d1: a rig plant's link 2 is the rod m_r
    and the tip mass m_p, both scaled (lc2 stays, J2 scales with m2)."""
    p = cfg.plant
    over = {"plant.d1": p.d1 * d1_scale}
    if getattr(p, "kind", "") == "rig":
        over.update({"plant.m_r": p.m_r * m2_scale, "plant.m_p": p.m_p * m2_scale})
    else:
        over["plant.m2"] = p.m2 * m2_scale
    return over


@njit
def physics_step(th, om, u, w, setpoint, P, A, dt):
    """One physics step toward ``setpoint``: ``Plant.step``'s state update and servo power.

    Returns ``(theta wrapped to [0, 2 pi), theta_d, u, u_d, setpoint clipped, power [W])``,
    the power being M_u (at the step's start, mean elbow speed) times the mean elbow speed.
    """
    c = min(max(setpoint, A[UMIN]), A[UMAX])
    th1, om1, u1, w1, _st, _ct = actuator_step(th, om, u, w, c, P, A)
    w_mean = (u1 - u) / dt
    torque = elbow_torque(th, om, u, w_mean, 0.0, P)
    return wrap_angle(th1), om1, u1, w1, c, torque * w_mean


class Twin:
    def __init__(self, rs, cfg, clock, tmpdir=None):
        self.rs = rs
        self.cfg = cfg
        self.clock = clock
        self.pcfg = physics_config(rs, cfg)
        self.plant = Plant(self.pcfg)
        self.dt = self.plant.dt
        self.extra_latency = 0.0  # s, a randomised episode's delay (redraw)
        self.nominal = (self.plant.P.copy(), self.plant.A.copy())  # the settings' own plant and servo
        backend, self.probe = fake_servo_backend(rs.servo, rs.twin.servo_backend, tmpdir)
        self.servo = Servo(backend, rs.servo)
        self.bus = FakeMPU6050Bus(self.sensor_state, rs.imu, rs.twin, clock=clock.now,
                                  g=cfg.plant_params.g, advance=getattr(clock, "advance", None),
                                  rng=np.random.default_rng(rs.twin.seed))
        p = self.plant
        physics_step(p.theta, p.theta_d, p.u, p.u_d, p.u, p.P, p.A, self.dt)  # compile / warm before any deadline
        self.reset(math.radians(rs.twin.start_theta_deg), 0.0)

    def reset(self, theta: float, theta_d: float = 0.0, u: float | None = None):
        """Put link 1 at (theta, theta_d), the elbow at ``u`` (neutral), at the clock's time."""
        self.plant.reset(theta, theta_d, self.servo.map.neutral if u is None else u)
        self.theta_u = float(theta)  # unwrapped true angle
        self.theta_dd = 0.0
        self.t = self.clock.now()
        self.active = self.plant.u  # setpoint the servo is executing
        self.seen = None  # last pulse read from the fake hardware
        self.queue: deque = deque()
        self.work = 0.0  # J, servo work since the last power_since()
        self.work_t = 0.0
        self.held = False  # True: a hand holds link 1 still (time passes, the plant does not move)

    def redraw(self, draw: TwinDraw | None):
        """From now on, the plant and servo of ``draw`` (None: the settings' own); the state is kept."""
        if draw is None:
            self.plant.P, self.plant.A = (a.copy() for a in self.nominal)
            self.extra_latency = 0.0
            return
        cfg = self.cfg.with_overrides(plant_overrides(self.cfg, draw.m2_scale, draw.d1_scale))
        pcfg = physics_config(self.rs, cfg)
        pcfg = pcfg.with_overrides({"actuator.servo_speed": pcfg.actuator.servo_speed * draw.servo_scale})
        self.plant.P = plant_array(pcfg.plant_params)
        self.plant.A = actuator_array(pcfg.actuator, pcfg.run.dt, pcfg.run.substeps)
        self.extra_latency = draw.delay_s

    def randomize(self, seed: int, episode: int) -> dict:
        """Episode ``episode``'s draw (:func:`episode_draw`) put in place; returns its log record."""
        draw = episode_draw(self.cfg, seed, episode)
        self.redraw(draw)
        return draw.record()

    # -- physics -----------------------------------------------------------------------
    def advance_to(self, t: float):
        """Step the plant while a whole physics step fits before ``t``."""
        lat = self.rs.twin.latency_s + self.extra_latency
        while self.t + self.dt <= t + 1e-9:
            p = self.probe()
            if p is not None and p != self.seen:
                self.seen = p
                self.queue.append((self.t + lat, self.servo.map.angle(p)))
            while self.queue and self.queue[0][0] <= self.t + 1e-9:
                self.active = self.queue.popleft()[1]
            if self.held:
                self.theta_dd = 0.0
                self.t += self.dt
                continue
            p = self.plant
            th0, om0 = p.theta, p.theta_d
            if p.u_d != 0.0 and abs(p.u_d) < U_D_ZERO:
                # a rounding residue of a stop (down to a denormal) is a stopped servo: the
                # trapezoid would brake it for |u_d| / a ~ 0 s at a time and never move again
                p.u_d = 0.0
            p.theta, p.theta_d, p.u, p.u_d, p.c, power = physics_step(th0, om0, p.u, p.u_d, float(self.active),
                                                                      p.P, p.A, self.dt)
            p.t += self.dt
            self.theta_u += wrap_pi(p.theta - th0)
            self.theta_dd = (p.theta_d - om0) / self.dt
            self.work += power * self.dt
            self.work_t += self.dt
            self.t += self.dt

    def sensor_state(self, t: float):
        """(theta, theta_d, theta_dd) at time ``t``: what the fake IMU measures."""
        self.advance_to(t)
        return self.theta_u, self.plant.theta_d, self.theta_dd

    def truth(self) -> dict:
        p = self.plant
        return {"t": self.t, "theta": self.theta_u, "theta_d": p.theta_d, "u": p.u, "u_d": p.u_d,
                "setpoint": self.active}

    def power_since(self) -> float:
        """Mean servo power M_u u_d [W] since the last call (the plant's per-step ``power``)."""
        w = self.work / self.work_t if self.work_t > 0 else 0.0
        self.work = 0.0
        self.work_t = 0.0
        return w
