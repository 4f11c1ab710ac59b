"""The rig's runtime: a learn or run session of the tabular learner on an IMU, a servo and a clock.

One tick per IMU sample (``imu.sample_rate_hz``) at absolute deadlines t0 + k T of an
injectable clock (simulated for tests and the twin, ``time.monotonic`` on the rig): read
the IMU, update the complementary filter.  Every ``run.dt / T`` ticks is a decision:
discretise (theta, theta_d) on the learn config's grid, take the learner's policy action
(epsilon-greedy), move the servo setpoint by the action (``acrolearn.dynamics.actuators.apply_action``)
and write it.  A tick that starts after its deadline is an overrun: counted, logged, and
ticks it missed entirely are skipped (the schedule never drifts); too many in a row or in
an episode stop the rig.

The learner is the paper's (the state is the grid cell) or the general learner of
docs/general-learner.md (``[learner]``: elbow cells, elbow memory, held decisions, decaying
and temporally extended exploration; states by :mod:`acrolearn.mdp.encoding`).  The rig does not
measure the elbow angle u: the general learner's state uses the commanded servo setpoint,
which the runtime knows, and the elbow memory follows the setpoint's motion.

Between episodes the transitions are merged and policy iteration runs in a thread while
the braking function (link 2 as an active damper: elbow at neutral - gain * theta_d, low-passed)
brings link 1 to rest; at rest the gyro bias is re-estimated.  A grid exit inside an
episode (terminal state) gets the penalty, the brake brings link 1 to rest, and the
episode goes on from there (the simulation's restart: the learner records the terminal
state's successor as the rest state).

Every decision is one JSON line, handed to the operating system at once (a header line per
start with version, commit, rig settings and learn config; ``episode`` and ``stop`` lines),
so a SIGKILL loses at most the step in flight; the log is fsync'd at every episode end
(``runtime.fsync_every_episode``) and when it is closed.  An append that fails (a full disk,
a file-size limit) is cut back to the last complete line, and a line cut short by a kill is
cut off when the log is opened again: the log only ever holds complete lines.  The model is
saved (npz via :func:`acrolearn.store.artifacts.save_model`, written to a temporary file, fsync'd
and renamed over ``model.npz``) after every episode; the next start reads it before anything
is appended (a model that cannot be read is refused), drives the servo to neutral first and
resumes from it.  Any device error, SIGINT/SIGTERM or too many overruns: servo to neutral, a
``stop`` line, log flushed and synced, :class:`RigStop` raised (:class:`RigInterrupted` for a
signal).  ``saved_episodes`` and ``current_episode`` say what is saved when it stops.

Its parts, one job each: :mod:`.loop` (the fixed-rate loop), :mod:`.episode` (one episode of
the learner, the decisions of :class:`acrolearn.learning.agent.Agent`), :mod:`.braking`
(bring-up, still period, braking), :mod:`.steplog` (the step log), :mod:`.modelfile` (the
model file, resume) and :mod:`.safestop` (signals, the safe stop).  The names other modules
import from here (``LOG_NAME``, ``MODEL_NAME``, ``RigStop``, ``RigInterrupted``,
``OverrunError``, ``RateLoop``, ``read_log``) are those parts' own.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from pathlib import Path

import numpy as np

from acrolearn.config.errors import ConfigError
from acrolearn.config.schema import Config
from acrolearn.dynamics.actuators import action_codes, actuator_array
from acrolearn.learning.forgetting import forget_factor
from acrolearn.learning.model import TabularModel
from acrolearn.mdp.encoding import encoded_states, encoder_array
from acrolearn.mdp.grid import TERMINAL, grid_array
from acrolearn.mdp.rewards import energy_and_reward, task_array
from acrolearn.provenance import provenance
from acrolearn.rig import braking, modelfile, safestop
from acrolearn.rig.episode import run_episode
from acrolearn.rig.estimation import AngleEstimator
from acrolearn.rig.loop import OverrunError, RateLoop
from acrolearn.rig.modelfile import MODEL_NAME
from acrolearn.rig.rawlog import imu_record, servo_record
from acrolearn.rig.safestop import Interrupted, RigInterrupted, RigStop
from acrolearn.rig.steplog import LOG_NAME, StepLog, read_log
from acrolearn.rig.steplog import rnd as _r

__all__ = ["LOG_NAME", "MODEL_NAME", "OverrunError", "RateLoop", "RigInterrupted", "RigRuntime", "RigStop",
           "read_log"]


def check_learnable(cfg: Config, twin: bool):
    """Refuse (ConfigError) a training that the device cannot run: domain randomisation
    (``learner.random_*``) redraws the plant between episodes, which only the twin can do.
    A policy learned so runs on a rig as any other does (``rig run``)."""
    if cfg.learner.randomized and not twin:
        raise ConfigError("learner.random_*: domain randomisation redraws the plant between episodes, which only "
                          "the twin can do; use --device twin, or on a rig leave random_m2, random_servo and "
                          "random_delay_ms at 0 and random_d1_min, random_d1_max at 1")


class RigRuntime:
    """ICO_exp (the paper's learner, or the general learner) on an IMU, a servo and a clock (rig or twin)."""

    def __init__(self, rs, cfg: Config, devices, out: Path | None = None, seed: int | None = None, echo=None,
                 raw: bool = False):
        self.rs = rs
        self.cfg = cfg
        self.dev = devices
        self.imu = devices.imu
        self.servo = devices.servo
        self.clock = devices.clock
        self.twin = devices.twin
        self.echo = echo or (lambda msg: None)
        n = cfg.run.dt / rs.imu.period
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ConfigError(f"imu.sample_rate_hz: run.dt = {cfg.run.dt} s must be a whole number of IMU periods "
                              f"({rs.imu.period * 1e3:g} ms)")
        self.ticks_per_decision = int(round(n))
        # the general learner's encoded space (the paper's learner: the grid, band-ordered)
        self.general = not cfg.learner.is_paper_learner
        self.G = grid_array(cfg.grid)
        self.T = task_array(cfg)
        self.A = actuator_array(cfg.actuator, cfg.run.dt, cfg.run.substeps)
        self.codes = action_codes(cfg.actuator.actions)
        self.terminal = int(self.G[TERMINAL])
        self.E = encoder_array(cfg)
        self.n_states = encoded_states(cfg)
        self.model_terminal = self.n_states - 1  # the learner's terminal state (the grid's for the paper)
        self.loop = RateLoop(self.clock, rs.imu.period, rs.runtime.max_consecutive_overruns)
        self.est = AngleEstimator(rs.imu, rs.estimation)
        self.out = Path(out) if out is not None else None
        self.log: StepLog | None = None
        self.seed = cfg.run.seed if seed is None else seed
        self._stop_signal: str | None = None
        self.stop_flag = None  # an object with is_set() (threading.Event): set, the runtime stops as on SIGTERM
        # compute times [s], device I/O excluded: the filter per tick; policy, setpoint, servo
        # write, discretisation and reward per decision
        self.compute_tick: list[float] = []
        self.compute_decision: list[float] = []
        self.episode_overruns = 0
        self.bias_history: list[float] = []
        self._tick_compute = 0.0
        self._last_sample = None
        self.saved_episodes: int | None = None  # the episodes of the model on disk (None: not known yet)
        self.current_episode: int | None = None  # the episode in flight (its steps, brake, policy iteration, save)
        self.servo_neutral_ok: bool | None = None  # did the safe stop reach the servo
        self.raw = bool(raw)  # every IMU sample and servo write in the step log (acrolearn.rig.rawlog)
        if self.raw:
            self.servo.on_write = lambda u: self._write(servo_record(self.clock.now(), u))

    # -- plumbing ------------------------------------------------------------------------
    def _write(self, rec: dict):
        if self.log is not None:
            self.log.write(rec)

    def tick(self):
        """One IMU period: wait for the deadline, read, filter.  Returns the lateness [s]."""
        if self._stop_signal or (self.stop_flag is not None and self.stop_flag.is_set()):
            raise Interrupted(self._stop_signal or "SIGTERM")
        over0 = self.loop.overruns
        late = self.loop.wait()
        self.episode_overruns += self.loop.overruns - over0
        s = self.imu.read()
        self._last_sample = s
        if self.raw:
            self._write(imu_record(s))
        c0 = time.perf_counter()
        self.est.update(s)
        self._tick_compute = time.perf_counter() - c0
        return late

    def energy(self) -> float:
        return float(energy_and_reward(self.est.theta_d, math.cos(self.est.theta), self.T)[0])

    # -- bring-up, still period, braking (acrolearn.rig.braking) ---------------------------------
    def still(self, seconds: float):
        """Ticks with the servo held for ``seconds``: the gyro bias test (:func:`.braking.still`)."""
        return braking.still(self, seconds)

    def warm_up(self):
        """Every per-step function called once before the loop runs (:func:`.braking.warm_up`)."""
        braking.warm_up(self)

    def bring_up(self, tries: int = 3):
        """Servo to neutral, IMU configured, gyro bias from a still period (:func:`.braking.bring_up`)."""
        return braking.bring_up(self, tries)

    def brake(self) -> dict:
        """Link 2 as an active damper until link 1 rests, then a bias re-estimate (:func:`.braking.brake`)."""
        return braking.brake(self)

    # -- the learner ------------------------------------------------------------------------
    def new_model(self) -> TabularModel:
        """An empty model of this runtime's state space (:func:`.modelfile.new_model`)."""
        return modelfile.new_model(self)

    @property
    def gamma_decision(self) -> float:
        """The discount of one transition: gamma per control step, gamma^k for a decision of k steps."""
        le = self.cfg.learner
        return le.gamma ** le.hold_steps if self.general else le.gamma

    def episode(self, k: int, model: TabularModel, rng: np.random.Generator) -> dict:
        """One episode of ``run.episode_seconds``, every step logged (:func:`.episode.run_episode`)."""
        return run_episode(self, k, model, rng)

    # -- the model file (acrolearn.rig.modelfile) -----------------------------------------------
    def save(self, model: TabularModel, episodes_done: int):
        """Write ``model.npz`` atomically (:func:`.modelfile.save`)."""
        modelfile.save(self, model, episodes_done)

    def load(self) -> tuple[TabularModel, int]:
        """The saved model and its episode count, or a fresh model and 0 (:func:`.modelfile.load`)."""
        return modelfile.load(self)

    def files_changed(self):
        """The output folder's manifest kept up to date (:func:`.modelfile.files_changed`)."""
        modelfile.files_changed(self)

    def load_model(self, path) -> tuple[TabularModel, int]:
        """A model file that must fit this runtime's config (:func:`.modelfile.load_model`)."""
        return modelfile.load_model(self, path)

    # -- sessions ---------------------------------------------------------------------------
    def header(self, kind: str) -> dict:
        return {"type": "header", "kind": kind, "time_unix": round(time.time(), 3), **provenance(),
                "device": "twin" if self.twin is not None else "pi", "rig_settings": self.rs.to_dict(),
                "learn_config": self.cfg.to_dict()}

    def learn(self, episodes: int | None = None, on_episode=None) -> list[dict]:
        """Run (or resume) the learning: episodes until ``episodes`` (default run.episodes) are done.

        With ``learner.random_*`` on (the twin only), each episode runs on its own draw of the
        twin's plant and servo (:meth:`acrolearn.rig.twin.Twin.randomize`), logged in its record
        as ``twin_*``; the twin is back at its settings' plant when the learning ends."""
        if self.out is None:
            raise ValueError("learn needs an output folder")
        check_learnable(self.cfg, twin=self.twin is not None)
        randomized = self.cfg.learner.randomized
        total = self.cfg.run.episodes if episodes is None else int(episodes)
        results = []
        model, done = self.load()  # before anything is appended: a model that cannot be read is refused
        self.saved_episodes = done
        with self._session():
            self._write({**self.header("learn"), "resume_from_episode": done})
            if done >= total:
                self._write({"type": "done", "episodes": done})
                return results
            if done:
                self.echo(f"resuming after episode {done} from {self.out / MODEL_NAME}")
            self.bring_up()
            self.brake()
            for k in range(done + 1, total + 1):
                self.current_episode = k
                rng = np.random.default_rng([self.seed, k])
                drawn = self.twin.randomize(self.seed, k) if randomized else {}
                try:
                    st = self.episode(k, model, rng)
                finally:
                    if randomized:
                        self.twin.redraw(None)  # the brake and the safe stop on the settings' plant
                st.update(drawn)
                log_s, log_a, log_s2, log_r = st.pop("log")
                n_tr = st.pop("transitions", st["n"])
                restart = self.cfg.task.terminal_model == "restart"
                model.merge(log_s, log_a, log_s2, log_r, n_tr, self.model_terminal, restart)
                if self.cfg.learner.forget_episodes > 0:  # as in training (acrolearn.learning.train)
                    model.forget(forget_factor(self.cfg.learner.forget_episodes))
                info: dict = {}

                def work(info=info):
                    info.update(model.policy_iteration(self.gamma_decision, self.cfg.learner.evaluation,
                                                       self.cfg.learner.tol, self.cfg.learner.max_policy_iterations))

                th = threading.Thread(target=work, name="policy-iteration")
                # the loop thread gets the GIL back within 0.5 ms (default 5 ms) while both run
                switch = sys.getswitchinterval()
                sys.setswitchinterval(5e-4)
                th.start()
                waited = 0
                try:
                    brake = self.brake()
                    if not getattr(self.clock, "simulated", False):
                        # real time: a policy iteration that outlasts the brake (the general
                        # learner's larger space in plain Python) must not stall the loop; the
                        # servo holds neutral while the filter and the schedule go on
                        while th.is_alive():
                            self.tick()
                            waited += 1
                finally:
                    th.join()
                    sys.setswitchinterval(switch)
                self.save(model, k)
                st.update({"pi_iterations": info.get("iterations"), "pi_seconds": info.get("seconds"),
                           "brake_seconds": brake["seconds"]})
                if waited:
                    st["pi_wait_seconds"] = round(waited * self.rs.imu.period, 3)
                self._write({"type": "episode",
                             **{key: (_r(v, 6) if isinstance(v, float) else v) for key, v in st.items()}})
                self.log.sync()
                self.current_episode = None
                results.append(st)
                if on_episode:
                    on_episode(st)
                if self._stop_signal or (self.stop_flag is not None and self.stop_flag.is_set()):
                    raise Interrupted(self._stop_signal or "SIGTERM")  # since the last tick: everything is saved
            self._write({"type": "done", "episodes": total})
        return results

    def _session(self):
        """A learn or run session that ends in the safe stop (:func:`.safestop.session`)."""
        return safestop.session(self)

    def run_policy(self, model: TabularModel, on_episode=None) -> dict:
        """Run a learned policy with no exploration and no learning: bring-up, brake, one
        episode of ``run.episode_seconds`` (the config's epsilon must be 0), brake; every
        step is logged as in :meth:`learn`, and the same safe stop applies."""
        if self.out is None:
            raise ValueError("run_policy needs an output folder")
        if self.cfg.learner.epsilon != 0.0:
            raise ConfigError("learner.epsilon: a policy run explores nothing; must be 0")
        with self._session():
            self._write(self.header("run"))
            self.bring_up()
            self.brake()
            rng = np.random.default_rng([self.seed, 1])
            st = self.episode(1, model, rng)
            st.pop("log")
            st.pop("transitions", None)
            st["brake_seconds"] = self.brake()["seconds"]
            self._write({"type": "episode", **{k: (_r(v, 6) if isinstance(v, float) else v) for k, v in st.items()}})
            self._write({"type": "done", "episodes": 1})
            if on_episode:
                on_episode(st)
            return st

    def safe_stop(self, reason: str):
        """Servo to neutral (if it still answers), a stop line, the log synced (:func:`.safestop.safe_stop`)."""
        safestop.safe_stop(self, reason)
