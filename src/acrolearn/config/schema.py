"""The training configuration: frozen, validated dataclasses of its sections and the whole :class:`Config`.

Every parameter of a training lives here (the plant's in :mod:`acrolearn.config.plants`), with
its unit and the reason for its default (see ``docs/parameters.md``).  A :class:`Config` is
built from a preset (:mod:`acrolearn.config.presets`), optional ``section.field=value``
overrides (:mod:`acrolearn.config.overrides`) and CLI options, and is validated when built: a
bad value raises :class:`acrolearn.config.errors.ConfigError` naming the field and what is
allowed.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from typing import Any

from acrolearn.config import tables
from acrolearn.config.domains import (
    SEED_MAX,
    Limit,
    choice,
    int_list,
    integer,
    plain_str,
    real,
    str_list,
    validate,
)
from acrolearn.config.errors import ConfigError, fail
from acrolearn.config.learner import LearnerParams, check_random_delay
from acrolearn.config.overrides import apply_overrides
from acrolearn.config.plants import PLANT_KINDS, PlantParams, SimPlant

__all__ = [
    "ActuatorParams",
    "GridParams",
    "TaskParams",
    "LearnerParams",
    "RunParams",
    "Config",
    "SECTIONS",
    "ACTION_NAMES",
    "ACTION_ALIASES",
    "MAX_EPISODES",
    "MAX_RUNS",
    "MAX_SUBSTEPS",
    "MAX_STEPS_PER_EPISODE",
    "MAX_STATES",
    "MAX_MODEL_BYTES",
    "SEED_MAX",
    "model_bytes",
]

# Named limits of the sizes (a value above one is refused with the limit's name).  The
# paper's largest run is 10 runs x 600 episodes x 200,000 steps and 34,561 states.
MAX_EPISODES = Limit(1_000_000, "MAX_EPISODES")
MAX_RUNS = Limit(10_000, "MAX_RUNS")
MAX_SUBSTEPS = Limit(1_000, "MAX_SUBSTEPS")
MAX_STEPS_PER_EPISODE = Limit(10_000_000, "MAX_STEPS_PER_EPISODE")
MAX_STATES = Limit(2_000_000, "MAX_STATES")
MAX_MODEL_BYTES = Limit(2 * 1024**3, "MAX_MODEL_BYTES")


def model_bytes(n_states: int, n_actions: int, slots: int = 8) -> int:
    """Bytes of a :class:`acrolearn.learning.model.TabularModel`'s arrays (successors and counts of
    ``slots`` per state-action pair, visit counts, rewards, values, policy and Q)."""
    nsa = n_states * n_actions
    return nsa * (8 * slots + 4 + 8 + 8) + n_states * (8 + 8 + 8 * n_actions)


# --------------------------------------------------------------------------- actuator
ACTION_NAMES = ("a1", "a2", "a3", "a4", "a5")
# The experimental study's a_idle (Table "Examined Acrobot configurations", C_idle) is a3, "do
# nothing": the setpoint stays, so the elbow stays where the last step put it; the paper's hold
# discussion calls C_idle's action set A_3 = {a1, a2, a3}.  A Pi with a hobby servo has no elbow
# feedback, so "keep the elbow where it is" can only mean keeping the commanded angle.
ACTION_ALIASES = {"a_idle": "a3"}


@dataclass(frozen=True)
class ActuatorParams:
    """The elbow servo and the action set.

    model: ``paper`` (constant elbow rate while it moves, u_dd = 0 everywhere, as the
    paper's simulation assumes) or ``physical`` (rate limit plus acceleration limit; every
    change of elbow speed acts on link 1 through the coupling term).  angle_step_deg [deg]
    is the setpoint step of a1/a2 per control step; the rate limit is angle_step / dt.
    accel_limit [rad/s^2]: ``inf`` applies speed changes as impulses (the momentum-
    consistent theta_d jump); a finite value gives a trapezoidal velocity profile.
    """

    model: str = choice("paper", ("paper", "physical"))
    angle_step_deg: float = real(2.0, gt=0, le=360)
    accel_limit: float = real(math.inf, gt=0, inf=True, note="(inf: speed changes as impulses)")
    u_min_deg: float = real(90.0, ge=0, le=360)
    u_max_deg: float = real(270.0, ge=0, le=360)
    u_start_deg: float = real(180.0, ge=0, le=360)
    actions: tuple[str, ...] = str_list(("a1", "a2"), ACTION_NAMES, min_len=1, max_len=len(ACTION_NAMES),
                                        item_note="(a_idle = a3)")
    # a faster or slower servo (its supply): the rate limit angle_step / dt and accel_limit times
    # servo_speed; the commanded step of a1/a2 stays angle_step_deg (the robustness sweep)
    servo_speed: float = real(1.0, gt=0, le=10, note="(rate and acceleration limits x this)", since="0.2")

    def __post_init__(self):
        if isinstance(self.actions, (list, tuple)):
            object.__setattr__(self, "actions", tuple(ACTION_ALIASES.get(a, a) if isinstance(a, str) else a
                                                      for a in self.actions))
        validate(self, "actuator")
        if not (0.0 <= self.u_min_deg < self.u_max_deg <= 360.0):
            fail("actuator.u_min_deg", f"need 0 <= u_min_deg < u_max_deg <= 360, "
                 f"got {self.u_min_deg}, {self.u_max_deg}")
        if not (self.u_min_deg <= self.u_start_deg <= self.u_max_deg):
            fail("actuator.u_start_deg", f"must lie in [u_min_deg, u_max_deg] = [{self.u_min_deg}, {self.u_max_deg}]")
        if len(set(self.actions)) != len(self.actions):
            fail("actuator.actions", f"contains a duplicate: {list(self.actions)}")


# --------------------------------------------------------------------------- grid
@dataclass(frozen=True)
class GridParams:
    """The state grid: theta in [0, 360) deg in cells of dtheta_deg, theta_d in
    [-thetad_max, thetad_max) rad/s in cells of dthetad; one terminal state outside."""

    dtheta_deg: float = real(10.0, gt=0, le=360)
    dthetad: float = real(0.25, gt=0)
    thetad_max: float = real(5.0, gt=0)

    def __post_init__(self):
        validate(self, "grid")
        if self.dthetad > 2 * self.thetad_max:
            fail("grid.dthetad", f"must be <= 2*thetad_max = {2 * self.thetad_max:g} rad/s, got {self.dthetad!r}")
        cells = (360.0 / self.dtheta_deg) * (2 * self.thetad_max / self.dthetad)
        if not cells + 1 <= MAX_STATES:
            fail("grid.dtheta_deg", f"dtheta_deg = {self.dtheta_deg:g}, dthetad = {self.dthetad:g} and thetad_max = "
                 f"{self.thetad_max:g} give {cells + 1:.4g} states; allowed at most {MAX_STATES:,} (MAX_STATES)")
        n = 360.0 / self.dtheta_deg
        if abs(n - round(n)) > 1e-9:
            fail("grid.dtheta_deg", f"must divide 360 deg into whole cells (e.g. 5, 8, 10, 12, 20), "
                 f"got {self.dtheta_deg}")
        m = 2 * self.thetad_max / self.dthetad
        if abs(m - round(m)) > 1e-9:
            fail("grid.dthetad", f"must divide 2*thetad_max = {2 * self.thetad_max} rad/s into whole cells, "
                 f"got {self.dthetad}")

    @property
    def n_theta(self) -> int:
        return int(round(360.0 / self.dtheta_deg))

    @property
    def n_thetad(self) -> int:
        return int(round(2 * self.thetad_max / self.dthetad))

    @property
    def grid_states(self) -> int:
        """States of the (theta, theta_d) grid: (cells of theta) x (cells of theta_d) + 1 terminal state
        (as :func:`acrolearn.mdp.grid.grid_states`)."""
        return self.n_theta * self.n_thetad + 1

    @property
    def n_states(self) -> int:
        """Deprecated name of :attr:`grid_states` (kept for one release)."""
        return self.grid_states


# --------------------------------------------------------------------------- task
@dataclass(frozen=True)
class TaskParams:
    """What is rewarded.

    kind ``energy``: reward -(E - E_d)^2 with E = h (energy = ``h``: h = H/J1, coefficient
    alpha = m1 lc1 g / J1) or the scaled energy H~ (energy = ``scaled``, coefficient c_exp).
    kind ``rotation``: reward -(theta_d,target - |theta_d|)^2.
    target, target_unit: E_d = target * alpha (``alpha``), or theta_d,target = target *
    sqrt(alpha) (``sqrt_alpha``), or the value itself (``abs``), alpha being the energy
    coefficient.  terminal_penalty: reward of the step that leaves the grid;
    terminal_model ``restart``: link 1 restarts at rest in the same episode and the
    learner sees the terminal state lead to the restart state; ``absorbing``: the terminal
    state has value 0.  start_theta_deg: episodes start at theta uniform in +-start_theta_deg,
    theta_d = 0.  metric_after_s: the learning-curve statistics ``lc_after`` average only
    the steps after this time (rotation: 20 s; rig: the hold phase after 20 s).
    """

    kind: str = choice("energy", ("energy", "rotation"))
    energy: str = choice("h", ("h", "scaled"))
    c_exp: float = real(7.06, gt=0)
    target: float = real(1.3, gt=0)
    target_unit: str = choice("alpha", ("alpha", "sqrt_alpha", "abs"))
    terminal_penalty: float = real(-100.0, le=0)
    terminal_model: str = choice("restart", ("restart", "absorbing"))
    start_theta_deg: float = real(20.0, ge=0, le=180)
    metric_after_s: float = real(0.0, ge=0)

    def __post_init__(self):
        validate(self, "task")
        if self.kind == "energy" and self.target_unit == "sqrt_alpha":
            fail("task.target_unit", "an energy target is 'alpha' or 'abs'")
        if self.kind == "rotation" and self.target_unit == "alpha":
            fail("task.target_unit", "a rotation target is 'sqrt_alpha' or 'abs'")


# --------------------------------------------------------------------------- run
@dataclass(frozen=True)
class RunParams:
    """Episodes, time step, seeds and what is recorded.

    dt [s]: control step (one decision, one transition); substeps: RK4 steps per dt;
    record_episodes: episodes (1-based; negative counts from the end) whose trajectory is
    kept, sampled every record_every control steps.
    """

    episodes: int = integer(300, ge=1, le=MAX_EPISODES)
    episode_seconds: float = real(1000.0, gt=0)
    dt: float = real(0.01, gt=0)
    substeps: int = integer(1, ge=1, le=MAX_SUBSTEPS)
    runs: int = integer(10, ge=1, le=MAX_RUNS, identity=False)  # run r has seed + r
    seed: int = integer(0, ge=0, le=SEED_MAX)
    record_episodes: tuple[int, ...] = int_list((1, 100, -1), ge=-MAX_EPISODES, le=MAX_EPISODES, nonzero=True,
                                                note="(1-based; negative counts from the end)")
    record_every: int = integer(10, ge=1, le=MAX_STEPS_PER_EPISODE)

    def __post_init__(self):
        object.__setattr__(self, "record_episodes", tuple(self.record_episodes)
                           if isinstance(self.record_episodes, (list, tuple)) else self.record_episodes)
        validate(self, "run")
        if self.seed + self.runs - 1 > SEED_MAX:
            fail("run.seed", f"run.seed + run.runs - 1 must be <= {SEED_MAX} (SEED_MAX, the largest int64: the "
                 f"engine's seeds), "
                 f"got {self.seed} + {self.runs} - 1")
        steps = self.episode_seconds / self.dt
        if not steps <= MAX_STEPS_PER_EPISODE:
            fail("run.episode_seconds", f"episode_seconds / dt = {steps:.4g} steps per episode; allowed at most "
                 f"{MAX_STEPS_PER_EPISODE:,} (MAX_STEPS_PER_EPISODE)")
        if self.steps_per_episode < 1:
            fail("run.episode_seconds", f"must be at least one time step (run.dt = {self.dt:g} s), "
                 f"got {self.episode_seconds:g}")

    @property
    def steps_per_episode(self) -> int:
        return int(round(self.episode_seconds / self.dt))


# --------------------------------------------------------------------------- config
# section -> its class (the plant: its variants, picked by the table's kind)
CLASSES = {"plant": PLANT_KINDS, "actuator": ActuatorParams, "grid": GridParams, "task": TaskParams,
           "learner": LearnerParams, "run": RunParams}
SECTIONS = tuple(CLASSES)


@dataclass(frozen=True)
class Config:
    """A whole, validated training configuration."""

    name: str = plain_str("ico", identity=False)
    description: str = plain_str("", identity=False)
    plant: Any = field(default_factory=SimPlant)
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    grid: GridParams = field(default_factory=GridParams)
    task: TaskParams = field(default_factory=TaskParams)
    learner: LearnerParams = field(default_factory=LearnerParams)
    run: RunParams = field(default_factory=RunParams)

    def __post_init__(self):
        validate(self, "config")
        check_random_delay(self.learner, self.run.dt)
        ns = self.encoded_states
        need = model_bytes(ns, len(self.actuator.actions), self.learner.successor_slots)
        if ns > MAX_STATES or need > MAX_MODEL_BYTES:
            le = self.learner
            blame = ("learner.successor_slots" if ns <= MAX_STATES else "learner.elbow_cells" if le.elbow_cells > 1
                     else "learner.elbow_memory" if le.elbow_memory != "none" else "grid.dtheta_deg")
            fail(blame, f"the grid's {self.grid.grid_states - 1:,} cells x elbow_cells {le.elbow_cells} x "
                 f"elbow_memory {le.elbow_memory!r} give {ns:,} states, whose model arrays need about "
                 f"{need / 2**20:,.0f} MiB; allowed at most {MAX_STATES:,} states (MAX_STATES) and "
                 f"{MAX_MODEL_BYTES / 2**20:,.0f} MiB (MAX_MODEL_BYTES)")

    @property
    def encoded_states(self) -> int:
        """States of the learner's encoded space (as :func:`acrolearn.mdp.encoding.encoded_states`), terminal
        included; the grid's :attr:`GridParams.grid_states` for the paper's learner."""
        le = self.learner
        d = {"none": 1, "direction": 2, "last_action": len(self.actuator.actions)}[le.elbow_memory]
        d *= 1 + le.stall_levels if le.stall_seconds > 0 else 1  # the stall bit or levels
        return (self.grid.grid_states - 1) * le.elbow_cells * d + 1

    @property
    def n_states(self) -> int:
        """Deprecated name of :attr:`encoded_states` (kept for one release)."""
        return self.encoded_states

    # ---- derived quantities -------------------------------------------------
    @property
    def plant_params(self) -> PlantParams:
        return self.plant.resolve()

    @property
    def energy_coefficient(self) -> float:
        """alpha of h (task.energy = h) or c_exp (task.energy = scaled) [1/s^2]."""
        return self.plant_params.alpha if self.task.energy == "h" else self.task.c_exp

    @property
    def target_value(self) -> float:
        """E_d [rad^2/s^2] (energy) or theta_d,target [rad/s] (rotation)."""
        a = self.energy_coefficient
        unit = self.task.target_unit
        if unit == "abs":
            return float(self.task.target)
        if unit == "alpha":
            return float(self.task.target * a)
        return float(self.task.target * math.sqrt(a))

    # ---- (de)serialisation (acrolearn.config.tables, the rig's settings use the same) ------------
    def to_dict(self) -> dict:
        return tables.to_dict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Config:
        kw = tables.sections(d, CLASSES, other=("name", "description", "provenance"))
        return cls(name=str(d.get("name", "custom")), description=str(d.get("description", "")), **kw)

    def with_overrides(self, overrides: dict[str, Any]) -> Config:
        """A new config with ``{"section.field": value}`` applied (validated)."""
        return Config.from_dict(apply_overrides(self.to_dict(), overrides, CLASSES, top=("name", "description")))

    def to_toml(self) -> str:
        import tomli_w

        return tomli_w.dumps(self.to_dict())

    @classmethod
    def from_toml(cls, text: str) -> Config:
        try:
            d = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"config: not valid TOML ({e})") from None
        return cls.from_dict(d)
