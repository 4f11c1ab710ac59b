"""Configuration: frozen, validated dataclasses and the TOML presets.

Every parameter of a training lives here, with its unit and the reason for its default
(see ``docs/parameters.md``).  A :class:`Config` is built from a preset (a TOML data
file under ``acrolearn/presets``), optional ``section.field=value`` overrides and
CLI options, and is validated when built: a bad value raises :class:`ConfigError`
naming the field and what is allowed.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from typing import Any

__all__ = [
    "ConfigError",
    "PlantParams",
    "SimPlant",
    "RigPlant",
    "CustomPlant",
    "ActuatorParams",
    "GridParams",
    "TaskParams",
    "LearnerParams",
    "RunParams",
    "Config",
    "ACTION_NAMES",
    "ACTION_ALIASES",
    "list_presets",
    "load_preset",
    "parse_override",
]


class ConfigError(ValueError):
    """A configuration value is not allowed.  The message names the field."""


def _fail(name: str, msg: str):
    raise ConfigError(f"{name}: {msg}")


def _positive(name: str, v: float, allow_zero: bool = False):
    if not isinstance(v, (int, float)) or isinstance(v, bool) or math.isnan(v):
        _fail(name, f"must be a number, got {v!r}")
    if v < 0 or (v == 0 and not allow_zero):
        _fail(name, f"must be {'>= 0' if allow_zero else '> 0'}, got {v!r}")


def _choice(name: str, v: str, allowed: tuple[str, ...]):
    if v not in allowed:
        _fail(name, f"must be one of {', '.join(allowed)}; got {v!r}")


# --------------------------------------------------------------------------- plant
@dataclass(frozen=True)
class PlantParams:
    """Resolved physical parameters of the Acrobot (SI units).

    m1 [kg] mass of link 1 (everything that swings with it, the servo included);
    l1 [m] pivot to elbow; lc1 [m] pivot to link 1's centre of mass; J1 [kg m^2] link 1's
    inertia about the pivot; m2 [kg], l2 [m], lc2 [m] (elbow to link 2's centre of mass),
    J2 [kg m^2] link 2's inertia about the elbow; d1 [N m s] viscous damping of the pivot,
    d2 [N m s] of the elbow (only enters the elbow torque); g [m/s^2].
    """

    m1: float
    l1: float
    lc1: float
    J1: float
    m2: float
    l2: float
    lc2: float
    J2: float
    d1: float
    d2: float
    g: float
    kind: str = "custom"

    def __post_init__(self):
        for n in ("m1", "l1", "J1", "m2", "l2", "J2", "g"):
            _positive(f"plant.{n}", getattr(self, n))
        for n in ("lc1", "lc2"):
            v = getattr(self, n)
            if not isinstance(v, (int, float)) or math.isnan(v):
                _fail(f"plant.{n}", f"must be a number, got {v!r}")
        _positive("plant.lc2", self.lc2)
        _positive("plant.d1", self.d1, allow_zero=True)
        _positive("plant.d2", self.d2, allow_zero=True)

    @property
    def alpha(self) -> float:
        """alpha = m1 lc1 g / J1 [1/s^2], the coefficient of h = H/J1."""
        return self.m1 * self.lc1 * self.g / self.J1


@dataclass(frozen=True)
class SimPlant:
    """The paper's simulation plant (Section SIMULATION): lc = l, J1 = m1 l1^2, J2 = m2 l2^2."""

    m1: float = 2.0  # kg
    l1: float = 4.0  # m
    m2: float = 2.0  # kg  (ICO)
    l2: float = 1.3  # m
    d1: float = 0.08  # N m s
    d2: float = 0.0  # N m s (not needed when u is prescribed; only in M_u)
    g: float = 9.81  # m/s^2
    kind: str = "sim"

    def __post_init__(self):
        self.resolve()

    def resolve(self) -> PlantParams:
        return PlantParams(
            m1=self.m1, l1=self.l1, lc1=self.l1, J1=self.m1 * self.l1**2,
            m2=self.m2, l2=self.l2, lc2=self.l2, J2=self.m2 * self.l2**2,
            d1=self.d1, d2=self.d2, g=self.g, kind="sim",
        )


@dataclass(frozen=True)
class RigPlant:
    """The paper's rig, from Table "Parameters of the physical setup".

    Assumptions (documented in docs/parameters.md): the flywheel (J_SR) is centred on the
    pivot and adds inertia but no gravity torque; servo (m_M at l1), Raspberry Pi (m_pi at
    l_pi) and the two battery cells (m_A at l_A, on the ribs at +-120 deg from the servo
    rib, hence the -sin 30 deg of the lc1 formula) are point masses; link 2 is a uniform
    rod m_r of length l2 with the point mass m_p at its tip.  d1 is not in the paper: 0.002
    N m s gives a free-swing amplitude time constant 2 J/d1 of about a minute ("the
    system's damping is relatively small").
    """

    J_SR: float = 0.036  # kg m^2
    m_M: float = 0.158  # kg
    l1: float = 0.26  # m
    m_A: float = 0.133  # kg
    l_A: float = 0.15  # m
    m_pi: float = 0.042  # kg
    l_pi: float = 0.07  # m
    m_p: float = 0.038  # kg
    m_r: float = 0.042  # kg
    l2: float = 0.1  # m
    d1: float = 0.002  # N m s (assumed)
    d2: float = 0.0  # N m s
    g: float = 9.81  # m/s^2
    kind: str = "rig"

    def __post_init__(self):
        for f in fields(self):
            if f.name != "kind":
                _positive(f"plant.{f.name}", getattr(self, f.name), allow_zero=f.name in ("d1", "d2"))
        self.resolve()

    def resolve(self) -> PlantParams:
        m1 = 2 * self.m_A + self.m_M + self.m_pi
        lc1 = (self.l1 * self.m_M + self.l_pi * self.m_pi - 2 * self.l_A * self.m_A * math.sin(math.radians(30))) / m1
        J1 = self.J_SR + self.m_M * self.l1**2 + self.m_pi * self.l_pi**2 + 2 * self.m_A * self.l_A**2
        m2 = self.m_r + self.m_p
        lc2 = (self.m_r * self.l2 / 2 + self.m_p * self.l2) / m2
        J2 = self.m_r * self.l2**2 / 3 + self.m_p * self.l2**2
        return PlantParams(m1=m1, l1=self.l1, lc1=lc1, J1=J1, m2=m2, l2=self.l2, lc2=lc2, J2=J2,
                           d1=self.d1, d2=self.d2, g=self.g, kind="rig")


@dataclass(frozen=True)
class CustomPlant:
    """Every physical parameter given explicitly (see :class:`PlantParams`)."""

    m1: float = 2.0
    l1: float = 4.0
    lc1: float = 4.0
    J1: float = 32.0
    m2: float = 2.0
    l2: float = 1.3
    lc2: float = 1.3
    J2: float = 3.38
    d1: float = 0.08
    d2: float = 0.0
    g: float = 9.81
    kind: str = "custom"

    def __post_init__(self):
        self.resolve()

    def resolve(self) -> PlantParams:
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "kind"}
        return PlantParams(**d, kind="custom")


PLANT_KINDS = {"sim": SimPlant, "rig": RigPlant, "custom": CustomPlant}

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

    model: str = "paper"
    angle_step_deg: float = 2.0
    accel_limit: float = math.inf
    u_min_deg: float = 90.0
    u_max_deg: float = 270.0
    u_start_deg: float = 180.0
    actions: tuple[str, ...] = ("a1", "a2")

    def __post_init__(self):
        _choice("actuator.model", self.model, ("paper", "physical"))
        _positive("actuator.angle_step_deg", self.angle_step_deg)
        _positive("actuator.accel_limit", self.accel_limit)
        if not (0.0 <= self.u_min_deg < self.u_max_deg <= 360.0):
            _fail("actuator.u_min_deg", f"need 0 <= u_min_deg < u_max_deg <= 360, got {self.u_min_deg}, {self.u_max_deg}")
        if not (self.u_min_deg <= self.u_start_deg <= self.u_max_deg):
            _fail("actuator.u_start_deg", f"must lie in [u_min_deg, u_max_deg] = [{self.u_min_deg}, {self.u_max_deg}]")
        acts = tuple(ACTION_ALIASES.get(a, a) if isinstance(a, str) else a for a in self.actions)
        if not acts:
            _fail("actuator.actions", f"needs at least one of {', '.join(ACTION_NAMES)}")
        for a in acts:
            if a not in ACTION_NAMES:
                _fail("actuator.actions", f"must be one of {', '.join(ACTION_NAMES)} (a_idle = a3); got {a!r}")
        if len(set(acts)) != len(acts):
            _fail("actuator.actions", f"contains a duplicate: {list(acts)}")
        object.__setattr__(self, "actions", acts)


# --------------------------------------------------------------------------- grid
@dataclass(frozen=True)
class GridParams:
    """The state grid: theta in [0, 360) deg in cells of dtheta_deg, theta_d in
    [-thetad_max, thetad_max) rad/s in cells of dthetad; one terminal state outside."""

    dtheta_deg: float = 10.0
    dthetad: float = 0.25
    thetad_max: float = 5.0

    def __post_init__(self):
        _positive("grid.dtheta_deg", self.dtheta_deg)
        _positive("grid.dthetad", self.dthetad)
        _positive("grid.thetad_max", self.thetad_max)
        n = 360.0 / self.dtheta_deg
        if abs(n - round(n)) > 1e-9:
            _fail("grid.dtheta_deg", f"must divide 360 deg into whole cells (e.g. 5, 8, 10, 12, 20), got {self.dtheta_deg}")
        m = 2 * self.thetad_max / self.dthetad
        if abs(m - round(m)) > 1e-9:
            _fail("grid.dthetad", f"must divide 2*thetad_max = {2 * self.thetad_max} rad/s into whole cells, got {self.dthetad}")

    @property
    def n_theta(self) -> int:
        return int(round(360.0 / self.dtheta_deg))

    @property
    def n_thetad(self) -> int:
        return int(round(2 * self.thetad_max / self.dthetad))

    @property
    def n_states(self) -> int:
        """(cells of theta) x (cells of theta_d) + 1 terminal state."""
        return self.n_theta * self.n_thetad + 1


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

    kind: str = "energy"
    energy: str = "h"
    c_exp: float = 7.06
    target: float = 1.3
    target_unit: str = "alpha"
    terminal_penalty: float = -100.0
    terminal_model: str = "restart"
    start_theta_deg: float = 20.0
    metric_after_s: float = 0.0

    def __post_init__(self):
        _choice("task.kind", self.kind, ("energy", "rotation"))
        _choice("task.energy", self.energy, ("h", "scaled"))
        _positive("task.c_exp", self.c_exp)
        _positive("task.target", self.target)
        _choice("task.target_unit", self.target_unit, ("alpha", "sqrt_alpha", "abs"))
        if self.kind == "energy" and self.target_unit == "sqrt_alpha":
            _fail("task.target_unit", "an energy target is 'alpha' or 'abs'")
        if self.kind == "rotation" and self.target_unit == "alpha":
            _fail("task.target_unit", "a rotation target is 'sqrt_alpha' or 'abs'")
        if not isinstance(self.terminal_penalty, (int, float)) or self.terminal_penalty > 0:
            _fail("task.terminal_penalty", f"must be a number <= 0, got {self.terminal_penalty!r}")
        _choice("task.terminal_model", self.terminal_model, ("restart", "absorbing"))
        _positive("task.start_theta_deg", self.start_theta_deg, allow_zero=True)
        if self.start_theta_deg > 180:
            _fail("task.start_theta_deg", f"must be in [0, 180], got {self.start_theta_deg}")
        _positive("task.metric_after_s", self.metric_after_s, allow_zero=True)


# --------------------------------------------------------------------------- learner
@dataclass(frozen=True)
class LearnerParams:
    """The paper's model-based tabular learner.

    gamma: discount per decision (0 < gamma < 1); epsilon: exploration probability in
    [0, 1]; evaluation: ``exact`` (sparse LU solve of the Bellman equation of the current
    policy) or ``iterative`` (Gauss-Seidel sweeps until max |delta v| < tol, warm-started,
    the paper's literal description); max_policy_iterations bounds the improvement loop
    after each episode; successor_slots is the initial width of the sparse successor list
    (it grows when a state-action pair sees more successors).

    The general learner ("Beyond the paper"; all off by default, which is the paper's
    learner): elbow_cells N >= 1 adds the elbow angle u in N equal cells of
    [u_min, u_max] to the state (1: not in the state); elbow_memory adds the sign of the
    last elbow motion (``direction``) or the last action (``last_action``) to the state
    (``none``: neither); hold_steps k >= 1 holds each decision for k control steps (one
    transition = k steps, its reward the discounted sum of theirs, discounted by gamma^k
    to the next decision); epsilon_decay >= 0 makes the exploration probability
    epsilon / (1 + epsilon_decay * episode) (0: constant, the paper's);
    explore_decisions Z >= 1 repeats an exploratory action for 1 ... Z decisions, uniformly
    (temporally extended epsilon-greedy, Dabney, Ostrovski and Barreto, ICLR 2021; 1: one
    decision, the paper's).  The duration comes from the same uniform draw that chose the
    action, so the random stream is the same with and without it.
    """

    gamma: float = 0.999
    epsilon: float = 0.1
    evaluation: str = "exact"
    tol: float = 1e-3
    max_policy_iterations: int = 100
    successor_slots: int = 8
    elbow_cells: int = 1
    elbow_memory: str = "none"
    hold_steps: int = 1
    epsilon_decay: float = 0.0
    explore_decisions: int = 1

    def __post_init__(self):
        if not isinstance(self.gamma, (int, float)) or not (0.0 < self.gamma < 1.0):
            _fail("learner.gamma", f"must satisfy 0 < gamma < 1, got {self.gamma!r}")
        if not isinstance(self.epsilon, (int, float)) or not (0.0 <= self.epsilon <= 1.0):
            _fail("learner.epsilon", f"must lie in [0, 1], got {self.epsilon!r}")
        _choice("learner.evaluation", self.evaluation, ("exact", "iterative"))
        _positive("learner.tol", self.tol)
        if not isinstance(self.max_policy_iterations, int) or self.max_policy_iterations < 1:
            _fail("learner.max_policy_iterations", f"must be an integer >= 1, got {self.max_policy_iterations!r}")
        if not isinstance(self.successor_slots, int) or not (1 <= self.successor_slots <= 4096):
            _fail("learner.successor_slots", f"must be an integer in [1, 4096], got {self.successor_slots!r}")
        if not isinstance(self.elbow_cells, int) or not (1 <= self.elbow_cells <= 360):
            _fail("learner.elbow_cells", f"must be an integer in [1, 360] (1: elbow angle not in the state), "
                  f"got {self.elbow_cells!r}")
        _choice("learner.elbow_memory", self.elbow_memory, ("none", "direction", "last_action"))
        if not isinstance(self.hold_steps, int) or not (1 <= self.hold_steps <= 1000):
            _fail("learner.hold_steps", f"must be an integer in [1, 1000], got {self.hold_steps!r}")
        if not isinstance(self.epsilon_decay, (int, float)) or not (0.0 <= self.epsilon_decay < math.inf):
            _fail("learner.epsilon_decay", f"must be a number >= 0, got {self.epsilon_decay!r}")
        if not isinstance(self.explore_decisions, int) or not (1 <= self.explore_decisions <= 10_000):
            _fail("learner.explore_decisions", f"must be an integer in [1, 10000] (1: the paper's one-decision "
                  f"exploration), got {self.explore_decisions!r}")

    @property
    def is_paper_learner(self) -> bool:
        """True when none of the general learner's options is on."""
        return (self.elbow_cells == 1 and self.elbow_memory == "none" and self.hold_steps == 1
                and self.epsilon_decay == 0.0 and self.explore_decisions == 1)

    def epsilon_at(self, episode: int) -> float:
        """Exploration probability in episode ``episode`` (0-based)."""
        return self.epsilon / (1.0 + self.epsilon_decay * episode)


# --------------------------------------------------------------------------- run
@dataclass(frozen=True)
class RunParams:
    """Episodes, time step, seeds and what is recorded.

    dt [s]: control step (one decision, one transition); substeps: RK4 steps per dt;
    record_episodes: episodes (1-based; negative counts from the end) whose trajectory is
    kept, sampled every record_every control steps.
    """

    episodes: int = 300
    episode_seconds: float = 1000.0
    dt: float = 0.01
    substeps: int = 1
    runs: int = 10
    seed: int = 0
    record_episodes: tuple[int, ...] = (1, 100, -1)
    record_every: int = 10

    def __post_init__(self):
        if not isinstance(self.episodes, int) or self.episodes < 1:
            _fail("run.episodes", f"must be an integer >= 1, got {self.episodes!r}")
        _positive("run.episode_seconds", self.episode_seconds)
        _positive("run.dt", self.dt)
        if not isinstance(self.substeps, int) or self.substeps < 1:
            _fail("run.substeps", f"must be an integer >= 1, got {self.substeps!r}")
        if not isinstance(self.runs, int) or self.runs < 1:
            _fail("run.runs", f"must be an integer >= 1, got {self.runs!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            _fail("run.seed", f"must be an integer >= 0, got {self.seed!r}")
        if not isinstance(self.record_every, int) or self.record_every < 1:
            _fail("run.record_every", f"must be an integer >= 1, got {self.record_every!r}")
        object.__setattr__(self, "record_episodes", tuple(int(e) for e in self.record_episodes))
        if self.steps_per_episode < 1:
            _fail("run.episode_seconds", "must be at least one time step dt")

    @property
    def steps_per_episode(self) -> int:
        return int(round(self.episode_seconds / self.dt))


# --------------------------------------------------------------------------- config
SECTIONS = ("plant", "actuator", "grid", "task", "learner", "run")


@dataclass(frozen=True)
class Config:
    """A whole, validated training configuration."""

    name: str = "ico"
    description: str = ""
    plant: Any = field(default_factory=SimPlant)
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    grid: GridParams = field(default_factory=GridParams)
    task: TaskParams = field(default_factory=TaskParams)
    learner: LearnerParams = field(default_factory=LearnerParams)
    run: RunParams = field(default_factory=RunParams)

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

    # ---- (de)serialisation --------------------------------------------------
    def to_dict(self) -> dict:
        out: dict[str, Any] = {"name": self.name, "description": self.description}
        for s in SECTIONS:
            obj = getattr(self, s)
            d = {}
            for f in fields(obj):
                v = getattr(obj, f.name)
                d[f.name] = list(v) if isinstance(v, tuple) else v
            out[s] = d
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "Config":
        d = dict(d)
        d.pop("provenance", None)
        unknown = set(d) - set(SECTIONS) - {"name", "description"}
        if unknown:
            _fail(sorted(unknown)[0], f"unknown section; allowed: {', '.join(SECTIONS)}")
        kw: dict[str, Any] = {"name": str(d.get("name", "custom")), "description": str(d.get("description", ""))}
        for s in SECTIONS:
            sec = dict(d.get(s, {}))
            if not isinstance(sec, dict):
                _fail(s, "must be a table")
            if s == "plant":
                kind = sec.pop("kind", "sim")
                if kind not in PLANT_KINDS:
                    _fail("plant.kind", f"must be one of {', '.join(PLANT_KINDS)}; got {kind!r}")
                klass = PLANT_KINDS[kind]
            else:
                klass = {"actuator": ActuatorParams, "grid": GridParams, "task": TaskParams,
                         "learner": LearnerParams, "run": RunParams}[s]
            names = {f.name for f in fields(klass)} - ({"kind"} if s == "plant" else set())
            for k in sec:
                if k not in names:
                    _fail(f"{s}.{k}", f"unknown parameter; allowed in [{s}]: {', '.join(sorted(names))}")
            sec = {k: _coerce(klass, k, v, s) for k, v in sec.items()}
            try:
                kw[s] = klass(**sec)
            except TypeError as e:  # pragma: no cover - guarded above
                _fail(s, str(e))
        return cls(**kw)

    def with_overrides(self, overrides: dict[str, Any]) -> "Config":
        """A new config with ``{"section.field": value}`` applied (validated)."""
        d = self.to_dict()
        for key, value in overrides.items():
            parts = key.split(".")
            if len(parts) == 1 and parts[0] in ("name", "description"):
                d[parts[0]] = value
                continue
            if len(parts) != 2 or parts[0] not in SECTIONS:
                _fail(key, f"unknown parameter; use section.field with section one of {', '.join(SECTIONS)}")
            sec, name = parts
            if sec == "plant" and name == "kind" and value != d["plant"].get("kind"):
                d["plant"] = {"kind": value}
                continue
            d[sec][name] = value
        return Config.from_dict(d)

    def to_toml(self) -> str:
        import tomli_w

        return tomli_w.dumps(self.to_dict())

    @classmethod
    def from_toml(cls, text: str) -> "Config":
        try:
            d = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"config: not valid TOML ({e})") from None
        return cls.from_dict(d)


def _coerce(klass, name, value, section):
    """Bring TOML/CLI values to the dataclass field's type, or fail naming the field."""
    ftype = {f.name: f.type for f in fields(klass)}[name]
    t = str(ftype)
    full = f"{section}.{name}"
    if "tuple" in t:
        if isinstance(value, str):
            value = [v.strip() for v in value.split(",") if v.strip()]
        if not isinstance(value, (list, tuple)):
            _fail(full, f"must be a list, got {value!r}")
        return tuple(value)
    if t in ("float", "<class 'float'>"):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(full, f"must be a number, got {value!r}")
        return float(value)
    if t in ("int", "<class 'int'>"):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(full, f"must be an integer, got {value!r}")
        return value
    if t in ("str", "<class 'str'>"):
        if not isinstance(value, str):
            _fail(full, f"must be a string, got {value!r}")
        return value
    return value


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``section.field=value``; the value is read as TOML, else as a bare string."""
    if "=" not in text:
        raise ConfigError(f"--set: expected section.field=value, got {text!r}")
    key, raw = text.split("=", 1)
    key = key.strip()
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


# --------------------------------------------------------------------------- presets
def _preset_tables() -> dict[str, tuple[str, dict]]:
    out: dict[str, tuple[str, dict]] = {}
    root = resources.files("acrolearn") / "presets"
    for entry in sorted(root.iterdir(), key=lambda p: p.name):
        if not entry.name.endswith(".toml"):
            continue
        data = tomllib.loads(entry.read_text())
        for name, table in data.items():
            if isinstance(table, dict) and "description" in table:
                out[name] = (entry.name, table)
    return out


def list_presets() -> dict[str, str]:
    """Preset name -> one-line description."""
    return {k: v[1]["description"] for k, v in _preset_tables().items()}


def _merge(base: dict, over: dict) -> dict:
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            if k == "plant" and "kind" in v and v["kind"] != out[k].get("kind"):
                out[k] = dict(v)
            else:
                out[k].update(v)
        else:
            out[k] = v
    return out


def _resolve_preset_dict(name: str, tables, seen=()) -> dict:
    if name not in tables:
        raise ConfigError(f"preset: unknown preset {name!r}; allowed: {', '.join(tables)}")
    if name in seen:
        raise ConfigError(f"preset: {name!r} derives from itself")
    table = dict(tables[name][1])
    base = table.pop("base", None)
    table.pop("states", None)
    table.pop("paper", None)
    d = _resolve_preset_dict(base, tables, seen + (name,)) if base else {}
    d = _merge(d, table)
    d["name"] = name
    d["description"] = table.get("description", "")
    return d


def load_preset(name: str, overrides: dict[str, Any] | None = None) -> Config:
    """The preset ``name`` as a validated :class:`Config`, with overrides applied."""
    tables = _preset_tables()
    cfg = Config.from_dict(_resolve_preset_dict(name, tables))
    if overrides:
        cfg = cfg.with_overrides(overrides)
    return cfg


def preset_expected_states(name: str) -> int | None:
    """The state count the paper's table gives for a preset, where it gives one."""
    t = _preset_tables()
    if name not in t:
        raise ConfigError(f"preset: unknown preset {name!r}; allowed: {', '.join(t)}")
    return t[name][1].get("states")
