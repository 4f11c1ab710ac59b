"""The paper's sliding-mode controller: track the target orbit of Eq. (14).

Its derivation is in ``docs/controllers.md``; the target orbit is :mod:`acrolearn.control.orbit`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from acrolearn.control.base import Controller
from acrolearn.control.orbit import orbit_time, target_trajectory, wrap_pi
from acrolearn.dynamics.actuators import STEP, actuator_step
from acrolearn.sim.closedloop import Observation, Plant


@dataclass
class SlidingMode(Controller):
    """The paper's sliding-mode controller: track the target orbit of Eq. (14).

    Sliding surface on the tracking error e = wrap(theta - theta_d(t)),
    s = (theta_dot - theta_dot_d(t)) + lam * e.  Each control step the controller asks for
    the discrete reaching law s_{k+1} = s_k - dt (q s_k + eta sat(s_k / phi)) (boundary
    layer phi) and picks, among ``n_candidates`` elbow setpoints within the servo's reach
    (u + j * step, j in [-1, 1]), the one whose one-step prediction with the plant model
    (:func:`acrolearn.dynamics.actuators.actuator_step`, the same model as the plant) comes closest.
    The elbow angle is the actuator; its effect enters theta_dd through the coupling and
    gravity terms (derivation: docs/controllers.md).  The target's time origin is set at
    the start so that the orbit point matches the pendulum's phase.
    """

    lam: float = 1.0  # 1/s
    q: float = 1.0  # 1/s
    eta: float = 0.5  # rad/s^2
    phi: float = 0.2  # rad/s, boundary layer
    n_candidates: int = 9
    name: str = "smc"

    def reset(self, plant: Plant):
        self.plant = plant
        self.alpha = float(plant.T[1])
        self.H = float(plant.T[2])
        self.dt = plant.dt
        self.step = float(plant.A[STEP])
        obs = plant.observe()
        self.t0 = orbit_time(obs.theta, obs.theta_d, self.H, self.alpha) - obs.t
        # Python floats: the candidates' arithmetic below is the same double operations as with
        # numpy scalars, without their per-operation cost (every step runs it n_candidates times)
        self.frac = np.linspace(-1.0, 1.0, max(int(self.n_candidates), 2)).tolist()

    def surface(self, t, theta, theta_d):
        th_d, om_d = target_trajectory(t + self.t0, self.H, self.alpha)
        return (theta_d - float(om_d)) + self.lam * wrap_pi(theta - float(th_d))

    def command(self, obs: Observation) -> float:
        s = self.surface(obs.t, obs.theta, obs.theta_d)
        sat = max(-1.0, min(1.0, s / self.phi))
        want = s - self.dt * (self.q * s + self.eta * sat)
        th_d1, om_d1 = target_trajectory(obs.t + self.dt + self.t0, self.H, self.alpha)
        th_d1, om_d1 = float(th_d1), float(om_d1)
        P, A = self.plant.P, self.plant.A
        theta, theta_d, u0, u_d, step, lam = obs.theta, obs.theta_d, obs.u, obs.u_d, self.step, self.lam
        best, best_c = math.inf, u0
        for f in self.frac:
            c = u0 + f * step
            th, om, u, w, st, ct = actuator_step(theta, theta_d, u0, u_d, c, P, A)
            s1 = (om - om_d1) + lam * wrap_pi(th - th_d1)
            err = abs(s1 - want)
            if err < best - 1e-15:
                best, best_c = err, c
        return best_c
