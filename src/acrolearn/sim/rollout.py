"""Closed-loop runs of any controller on :class:`acrolearn.sim.closedloop.Plant`.

:func:`simulate` records a trajectory (theta, theta_d, u, h, command, elbow torque, servo
power); :func:`evaluate` scores a controller as the task does (the grid exit costs the
terminal penalty and restarts link 1, as in training).  A controller is anything with
``reset(plant)`` and ``command(obs) -> setpoint`` (:class:`ControllerLike`; the concrete ones
are in :mod:`acrolearn.control`, a layer above).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from acrolearn.config.schema import Config
from acrolearn.sim.closedloop import Observation, Plant

TRAJ_FIELDS = ("t", "theta", "theta_d", "u", "u_d", "energy", "command", "torque", "power")


class ControllerLike(Protocol):
    """What the closed loop needs of a controller (:class:`acrolearn.control.base.Controller` has it)."""

    def reset(self, plant: Plant) -> None: ...

    def command(self, obs: Observation) -> float: ...


def simulate(controller: ControllerLike, cfg: Config, seconds: float, h0: float | None = None,
             theta0: float = 0.0, theta_d0: float = 0.0, rng: np.random.Generator | None = None,
             phase: float | None = None) -> dict[str, np.ndarray]:
    """Run ``controller`` on the plant of ``cfg`` for ``seconds``; returns the trajectory.

    Start: on the energy level ``h0`` (task units; random phase from ``rng``, or ``phase``)
    or, with ``h0`` None, at (theta0, theta_d0).  The elbow starts at u_start.  Leaving
    the grid is not an event here: the plant just runs on.
    """
    plant = Plant(cfg)
    if h0 is not None:
        plant.reset_to_energy(h0, rng=rng, phase=phase)
    else:
        plant.reset(theta0, theta_d0)
    controller.reset(plant)
    n = int(round(seconds / plant.dt))
    out = np.empty((n + 1, len(TRAJ_FIELDS)))
    obs = plant.observe()
    out[0] = (0.0, obs.theta, obs.theta_d, obs.u, obs.u_d, obs.energy, obs.c, 0.0, 0.0)
    for i in range(n):
        c = controller.command(obs)
        rec = plant.step(c)
        obs = plant.observe()
        out[i + 1] = (rec["t"], rec["theta"], rec["theta_d"], rec["u"], rec["u_d"], rec["energy"], rec["c"],
                      rec["torque"], rec["power"])
    out[0, 7:] = out[1, 7:]
    return {k: out[:, i] for i, k in enumerate(TRAJ_FIELDS)}


SWING_UP_FRACTION = 0.9  # "swung up": the task energy has reached 0.9 E_d


def evaluate(controller: ControllerLike, cfg: Config, seconds: float = 1000.0,
             rng: np.random.Generator | None = None, last_seconds: float = 300.0,
             theta0: float | None = None) -> dict:
    """Greedy evaluation as the task scores it: start from the task's start distribution
    (theta uniform in +-start_theta_deg, at rest), leaving the grid scores the terminal
    penalty and restarts link 1 at rest (as in training); a controller with a
    ``restarted()`` method is told.

    Returns: score = mean reward per step over the last ``last_seconds``; rms = RMS of
    (h - H_d)/alpha there (energy tasks) or of (|theta_d| - target)/target (rotation);
    grid_exits over the whole run; swing_up_s: the first time [s] the energy reaches
    SWING_UP_FRACTION * E_d (energy tasks; None if never).
    """
    from acrolearn.mdp.rewards import PENALTY

    plant = Plant(cfg)
    if theta0 is None:
        rng = rng if rng is not None else np.random.default_rng(0)
        theta0 = (2.0 * rng.random() - 1.0) * math.radians(cfg.task.start_theta_deg)
    plant.reset(theta0, 0.0)
    controller.reset(plant)
    n = int(round(seconds / plant.dt))
    first = n - int(round(min(last_seconds, seconds) / plant.dt))
    rewards = np.empty(n)
    energy = np.empty(n)
    speed = np.empty(n)
    exits = 0
    terminal = plant.terminal
    obs = plant.observe()
    for i in range(n):
        e, r = plant.advance(controller.command(obs))
        speed[i] = abs(plant.theta_d)  # before a restart stops link 1
        if plant.state_index() == terminal:
            r = float(plant.T[PENALTY])
            exits += 1
            plant.restart_after_exit()
            if hasattr(controller, "restarted"):
                controller.restarted()
        rewards[i] = r
        energy[i] = e
        obs = plant.observe()
    target = cfg.target_value
    if cfg.task.kind == "energy":
        dev = (energy[first:] - target) / cfg.energy_coefficient
    else:
        dev = (speed[first:] - target) / target
    up = np.flatnonzero(energy >= SWING_UP_FRACTION * target) if cfg.task.kind == "energy" else np.empty(0)
    return {"score": float(rewards[first:].mean()), "rms": float(np.sqrt(np.mean(dev**2))), "grid_exits": exits,
            "exits_last": int(np.count_nonzero(rewards[first:] == float(plant.T[PENALTY]))),
            "seconds": seconds, "last_seconds": min(last_seconds, seconds),
            "swing_up_s": float((up[0] + 1) * plant.dt) if up.size else None}
