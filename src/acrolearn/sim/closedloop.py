"""The plant in a closed loop, one control step at a time, for any controller.

:class:`Plant` holds the state of link 1 and the elbow and advances it by one control
step toward an elbow setpoint with the same compiled actuator and plant functions the
training engine uses (:func:`acrolearn.dynamics.actuators.actuator_step`), so a controller sees
exactly the plant the learner learned on.  The Gymnasium environments
(:mod:`acrolearn.envs`) and the closed-loop runs (:mod:`acrolearn.sim.rollout`) are built
on it.

State: theta [rad] (link 1 from hanging down, wrapped to [0, 2 pi)), theta_d [rad/s],
u [rad] (elbow angle, pi = folded), u_d [rad/s], c [rad] (the servo setpoint).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from acrolearn.config.schema import Config
from acrolearn.dynamics.actuators import (
    AMAX,
    DT,
    MODEL,
    PAPER,
    UMAX,
    UMIN,
    USTART,
    actuator_array,
    actuator_step,
    apply_action,
)
from acrolearn.dynamics.plant import elbow_torque, plant_array
from acrolearn.mdp.grid import grid_array, state_index, wrap_angle
from acrolearn.mdp.rewards import energy_and_reward, task_array


@dataclass(frozen=True)
class Observation:
    """What a controller sees at the start of a control step."""

    t: float  # s
    theta: float  # rad, [0, 2 pi)
    theta_d: float  # rad/s
    u: float  # rad, elbow angle
    u_d: float  # rad/s
    c: float  # rad, current servo setpoint
    energy: float  # the task's energy (h [rad^2/s^2] or the scaled energy)


class Plant:
    """The closed loop, with state, stepped by setpoints: not ``dynamics.plant`` (equations), ``SimPlant`` (numbers).

    It holds link 1's and the elbow's state and steps it toward elbow setpoints under one
    actuator model, integrating the stateless equations of :mod:`acrolearn.dynamics.plant`
    with the parameters of a whole :class:`Config` (its plant is
    :class:`acrolearn.config.schema.SimPlant`, the paper's simulation, or ``RigPlant``).
    """

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.P = plant_array(cfg.plant_params)
        self.A = actuator_array(cfg.actuator, cfg.run.dt, cfg.run.substeps)
        self.G = grid_array(cfg.grid)
        self.T = task_array(cfg)
        self.dt = cfg.run.dt
        self.reset()

    # ---- state -----------------------------------------------------------------------
    def reset(self, theta: float = 0.0, theta_d: float = 0.0, u: float | None = None):
        self.theta = wrap_angle(float(theta))
        self.theta_d = float(theta_d)
        self.u = float(self.A[USTART] if u is None else u)
        if not (self.A[UMIN] - 1e-12 <= self.u <= self.A[UMAX] + 1e-12):
            raise ValueError(f"u: elbow angle {math.degrees(self.u):.1f} deg outside "
                             f"[{math.degrees(self.A[UMIN]):.0f}, {math.degrees(self.A[UMAX]):.0f}] deg")
        self.u_d = 0.0
        self.c = self.u
        self.t = 0.0
        return self.observe()

    def reset_to_energy(self, energy: float, rng: np.random.Generator | None = None, phase: float | None = None):
        """Start on the energy level ``energy`` (task units) at a random (or given) phase.

        Below the separatrix the pendulum starts at rest at the turning angle
        theta0 = 2 arcsin(sqrt(E / (2 coeff))) (phase 0) or at the bottom with the matching
        speed (phase pi/2); a random phase picks a point of the orbit uniformly in angle.
        """
        coeff = self.T[1]
        e = max(float(energy), 0.0)
        if phase is None:
            phase = float(rng.uniform(0, 2 * math.pi)) if rng is not None else 0.0
        if e < 2 * coeff:
            th_max = 2 * math.asin(math.sqrt(e / (2 * coeff)))
            th = th_max * math.cos(phase)
            om2 = 2 * (e - coeff * (1 - math.cos(th)))
            om = math.copysign(math.sqrt(max(om2, 0.0)), math.sin(phase) or 1.0)
        else:
            th = phase
            om = math.sqrt(max(2 * (e - coeff * (1 - math.cos(th))), 0.0))
        return self.reset(th, om)

    def restart_after_exit(self):
        """The in-episode restart after leaving the grid (as in training): link 1 at rest at
        theta = 0, the elbow keeps its angle and setpoint and stops."""
        self.theta = 0.0
        self.theta_d = 0.0
        self.u_d = 0.0

    @property
    def terminal(self) -> int:
        """The grid's terminal state index."""
        return int(self.G[5])

    def observe(self) -> Observation:
        e, _ = energy_and_reward(self.theta_d, math.cos(self.theta), self.T)
        return Observation(self.t, self.theta, self.theta_d, self.u, self.u_d, self.c, e)

    @property
    def energy(self) -> float:
        return energy_and_reward(self.theta_d, math.cos(self.theta), self.T)[0]

    def state_index(self) -> int:
        """The tabular state of the grid (terminal outside it)."""
        return int(state_index(self.theta, self.theta_d, self.G))

    # ---- stepping ----------------------------------------------------------------------
    def setpoint_after(self, code: int) -> float:
        """The setpoint that action ``code`` (1..5: a1..a5) gives from the current one."""
        return float(apply_action(int(code), self.c, self.A))

    def step(self, setpoint: float) -> dict:
        """One control step toward ``setpoint`` (clipped to the elbow's range).

        Returns the step's record: reward, energy, elbow torque M_u at the step's start
        [N m] and servo power M_u * u_d [W] (for the paper model with its constant speed).
        """
        th0, om0, u0 = self.theta, self.theta_d, self.u
        e, r = self.advance(setpoint)
        # mean elbow speed over the step: the servo's average motion
        w_mean = (self.u - u0) / self.dt
        torque = float(elbow_torque(th0, om0, u0, w_mean, 0.0, self.P))
        return {"t": self.t, "theta": self.theta, "theta_d": self.theta_d, "u": self.u, "u_d": self.u_d, "c": self.c,
                "energy": e, "reward": r, "torque": torque, "power": torque * w_mean, "elbow_speed": w_mean}

    def advance(self, setpoint: float) -> tuple[float, float]:
        """:meth:`step` without its record: the state moves the same; returns (energy, reward).

        The closed-loop scores (:func:`acrolearn.sim.rollout.evaluate`) need no torque or record."""
        A = self.A
        c = min(max(float(setpoint), A[UMIN]), A[UMAX])
        th, om, u, w, st, ct = actuator_step(self.theta, self.theta_d, self.u, self.u_d, c, self.P, A)
        self.theta, self.theta_d, self.u, self.u_d, self.c = wrap_angle(th), om, u, w, c
        self.t += self.dt
        return energy_and_reward(om, ct, self.T)

    def is_paper_model(self) -> bool:
        return self.A[MODEL] == PAPER

    @property
    def accel_limit(self) -> float:
        return float(self.A[AMAX])

    @property
    def control_dt(self) -> float:
        return float(self.A[DT])
