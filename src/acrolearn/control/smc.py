"""The paper's sliding-mode controller: track the target orbit of Eq. (14).

Its derivation is in ``docs/controllers.md``; the target orbit is :mod:`acrolearn.control.orbit`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from acrolearn._jit import njit
from acrolearn.control.base import Controller
from acrolearn.control.orbit import orbit_time, target_trajectory, wrap_pi
from acrolearn.dynamics.actuators import STEP, actuator_step
from acrolearn.mdp.grid import TWO_PI
from acrolearn.sim.closedloop import Observation, Plant


@njit
def best_setpoint(theta, theta_d, u0, u_d, step, frac, th_d1, om_d1, want, lam, P, A):
    """The candidate setpoint u0 + f * step (f in ``frac``) whose one-step prediction
    (:func:`acrolearn.dynamics.actuators.actuator_step`) gives the sliding variable
    s1 = (theta_dot - om_d1) + lam * wrap(theta - th_d1) closest to ``want``; the first of equals.

    One compiled call per control step instead of one per candidate: the same double
    operations as the loop in Python (tests compare the two bit for bit).
    """
    best = math.inf
    best_c = u0
    for i in range(frac.shape[0]):
        c = u0 + frac[i] * step
        th, om, u, w, st, ct = actuator_step(theta, theta_d, u0, u_d, c, P, A)
        s1 = (om - om_d1) + lam * ((th - th_d1 + math.pi) % TWO_PI - math.pi)
        err = abs(s1 - want)
        if err < best - 1e-15:
            best = err
            best_c = c
    return best_c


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
        self.frac = np.linspace(-1.0, 1.0, max(int(self.n_candidates), 2))
        self._orbit_at = (math.nan, 0.0, 0.0)  # (time on the orbit, theta_d, theta_dot_d): the last point asked for

    def _orbit(self, t: float) -> tuple[float, float]:
        """The target orbit's point at orbit time ``t``; a step's prediction target is the next
        step's surface point (the same float time), so each point is computed once."""
        if t != self._orbit_at[0]:
            th, om = target_trajectory(t, self.H, self.alpha)
            self._orbit_at = (t, float(th), float(om))
        return self._orbit_at[1], self._orbit_at[2]

    def surface(self, t, theta, theta_d):
        th_d, om_d = self._orbit(float(t + self.t0))
        return (theta_d - om_d) + self.lam * wrap_pi(theta - th_d)

    def command(self, obs: Observation) -> float:
        s = self.surface(obs.t, obs.theta, obs.theta_d)
        sat = max(-1.0, min(1.0, s / self.phi))
        want = s - self.dt * (self.q * s + self.eta * sat)
        th_d1, om_d1 = self._orbit(float(obs.t + self.dt + self.t0))
        return float(best_setpoint(obs.theta, obs.theta_d, obs.u, obs.u_d, self.step, self.frac, th_d1, om_d1,
                                   float(want), float(self.lam), self.plant.P, self.plant.A))
