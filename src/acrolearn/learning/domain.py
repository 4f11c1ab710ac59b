"""Domain randomisation of training (docs/general-learner.md, "Robust training").

With ``learner.random_*`` on, every training episode of every run draws its own plant and servo:
m2 x U(1 - random_m2, 1 + random_m2), d1 x U(random_d1_min, random_d1_max), the servo speed
(``actuator.servo_speed``: rate and acceleration limits) x U(1 - random_servo, 1 + random_servo)
and an actuation delay of round(random_delay_min_ms / dt) ... round(random_delay_ms / dt) whole
control steps (the shortest 0 by default), uniformly, in that order.  The draws come from a
generator of their own, seeded by ``(run.seed + r,``
:data:`DOMAIN_STREAM` ``)``: the run's own stream (exploration, starts) is the one it is without
randomisation.  The draw is made between episodes, in the training driver; the compiled kernel
gets that run's plant, servo and task arrays (the task's E_d follows the drawn plant, as the
robustness sweep's perturbed plant does) and the delay in its per-run state, so every run is
stepped alone (its results still do not depend on its batch).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acrolearn.config.learner import delay_steps_range
from acrolearn.config.schema import Config
from acrolearn.dynamics.actuators import actuator_array
from acrolearn.dynamics.plant import plant_array
from acrolearn.learning.kernel import S_DELAY, S_DELAY_BUF, run_steps
from acrolearn.mdp.rewards import task_array

DOMAIN_STREAM = 0xD0A1  # the second entropy word of the draws' generator: a stream apart from the run's

DRAW_COLUMNS = ("plant_m2", "plant_d1", "servo_speed", "delay_steps")


@dataclass(frozen=True)
class Draw:
    """One episode's plant and servo: m2 [kg], d1 [N m s], servo_speed, delay [control steps]."""

    m2: float
    d1: float
    servo_speed: float
    delay_steps: int


class Domains:
    """The per-episode draws of the runs ``runs`` of ``cfg`` (:attr:`on` False: none, the nominal plant).

    ``episodes_done``: a training resumed after that many episodes draws on from there, so that two
    parts draw what one training in one go draws (the draws of the episodes done are replayed)."""

    def __init__(self, cfg: Config, runs: list[int], episodes_done: int = 0):
        self.cfg = cfg
        self.on = cfg.learner.randomized
        self.min_delay, self.max_delay = delay_steps_range(cfg.learner, cfg.run.dt)
        self.rngs = [np.random.default_rng((cfg.run.seed + r, DOMAIN_STREAM)) for r in runs]
        self.arrays: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = [None] * len(runs)
        if self.on:
            for b in range(len(runs)):
                for _ in range(episodes_done):
                    self.draw(b)

    def draw(self, b: int) -> Draw:
        """The next episode's draw of the batch's run ``b``."""
        le, rng = self.cfg.learner, self.rngs[b]
        m2 = self.cfg.plant_params.m2 * (1.0 + le.random_m2 * (2.0 * rng.random() - 1.0))
        d1 = self.cfg.plant_params.d1 * rng.uniform(le.random_d1_min, le.random_d1_max)
        servo = self.cfg.actuator.servo_speed * (1.0 + le.random_servo * (2.0 * rng.random() - 1.0))
        return Draw(m2, d1, servo, int(rng.integers(self.min_delay, self.max_delay + 1)))

    def config_of(self, d: Draw) -> Config:
        """``cfg`` with the plant and servo of draw ``d`` (the delay is not a config field)."""
        return self.cfg.with_overrides({"plant.m2": d.m2, "plant.d1": d.d1, "actuator.servo_speed": d.servo_speed})

    def start_episode(self, states: np.ndarray) -> list[Draw]:
        """Draw every run's episode and set its delay (the setpoints in flight: the start setpoint)."""
        out = []
        for b in range(len(self.rngs)):
            d = self.draw(b)
            pcfg = self.config_of(d)
            self.arrays[b] = (plant_array(pcfg.plant_params), actuator_array(pcfg.actuator, pcfg.run.dt,
                                                                              pcfg.run.substeps), task_array(pcfg))
            states[b, S_DELAY] = d.delay_steps
            states[b, S_DELAY_BUF:S_DELAY_BUF + d.delay_steps] = states[b, 4]
            out.append(d)
        return out

    def run_steps(self, c, policies, eps, states, raw, t0, t1, logs, rec_every, rec, nrec, stats, gamma, t_end,
                  ntr, step=run_steps) -> int:
        """:func:`acrolearn.learning.kernel.run_steps` for each run alone, on its drawn arrays
        (``step``: the kernel, or its plain-Python ``run_steps.py_func``)."""
        out = nrec
        for b, (P, A, T) in enumerate(self.arrays):
            one = slice(b, b + 1)
            out = step(P, A, c.G, T, c.actions, policies[one], eps, states[one], raw[one], t0, t1,
                       *(x[one] for x in logs), rec_every, rec[one], nrec, stats[one], c.E, gamma, t_end, ntr[one])
        return out
