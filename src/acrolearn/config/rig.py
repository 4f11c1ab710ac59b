"""Rig settings: frozen, validated dataclasses read from ``rig-default.toml`` plus a user file.

The same configuration system as the training config: every field declares its domain
(:mod:`acrolearn.config.domains`), the tables are merged, built and written back by
:mod:`acrolearn.config.tables` and overridden by :mod:`acrolearn.config.overrides`, so that a bad
value raises the same one-line :class:`acrolearn.config.errors.ConfigError` naming the field
(``imu.gyro_range_dps: must be one of 250, 500, 1000, 2000, got 300``).  :func:`learn_config`
turns the ``[learn]`` table and the servo's speed into the training
:class:`acrolearn.config.schema.Config` of the paper's ICO_exp.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

from acrolearn.config import tables
from acrolearn.config.domains import (
    SEED_MAX,
    Limit,
    bound,
    choice,
    flag,
    int_list,
    integer,
    plain_str,
    real,
    table,
    validate,
)
from acrolearn.config.errors import ConfigError, fail, require_name
from acrolearn.config.overrides import apply_overrides
from acrolearn.config.presets import load_preset
from acrolearn.config.schema import Config

GYRO_RANGES_DPS = (250, 500, 1000, 2000)
ACCEL_RANGES_G = (2, 4, 8, 16)
SERVO_BACKENDS = ("pigpio", "rpi-hardware-pwm", "gpiozero")
AXES = ("+x", "-x", "+y", "-y", "+z", "-z")


MAX_RETRIES = Limit(10, "MAX_I2C_RETRIES")
MAX_OVERRUNS = Limit(1_000_000, "MAX_CONSECUTIVE_OVERRUNS")
MAX_PAIRS = Limit(1_000, "MAX_CALIBRATION_PAIRS")


@dataclass(frozen=True)
class ImuSettings:
    bus: int = integer(1, ge=0, le=255)
    address: int = integer(0x68, ge=0x03, le=0x77)
    who_am_i: tuple[int, ...] = int_list((0x68,), ge=0, le=255, min_len=1, max_len=16)
    gyro_range_dps: int = choice(1000, GYRO_RANGES_DPS)
    accel_range_g: int = choice(4, ACCEL_RANGES_G)
    dlpf: int = integer(3, ge=0, le=6)
    sample_rate_hz: float = real(100.0, gt=0, le=8000)
    radius: float = real(0.07, ge=0)
    radial_axis: str = choice("+x", AXES)
    tangential_axis: str = choice("+y", AXES)
    gyro_axis: str = choice("+z", AXES)
    i2c_retries: int = integer(2, ge=0, le=MAX_RETRIES)

    def __post_init__(self):
        if isinstance(self.who_am_i, list):
            object.__setattr__(self, "who_am_i", tuple(self.who_am_i))
        validate(self, "imu")
        div = self.base_rate_hz / self.sample_rate_hz - 1
        if abs(div - round(div)) > 1e-9 or not 0 <= round(div) <= 255:
            rates = ", ".join(f"{self.base_rate_hz / (1 + d):g}" for d in (0, 1, 3, 4, 7, 9, 19))
            fail("imu.sample_rate_hz", f"must be {self.base_rate_hz:g} Hz / (1 + n), n = 0..255 "
                 f"(e.g. {rates}), got {self.sample_rate_hz!r}")
        if len({self.radial_axis[1], self.tangential_axis[1], self.gyro_axis[1]}) != 3:
            fail("imu.radial_axis", "radial, tangential and gyro axes must be three different axes")

    @property
    def base_rate_hz(self) -> float:
        """Gyro output rate: 8 kHz with the low-pass off (DLPF_CFG 0), else 1 kHz."""
        return 8000.0 if self.dlpf == 0 else 1000.0

    @property
    def smplrt_div(self) -> int:
        return int(round(self.base_rate_hz / self.sample_rate_hz - 1))

    @property
    def period(self) -> float:
        return 1.0 / self.sample_rate_hz


@dataclass(frozen=True)
class ServoSettings:
    backend: str = choice("pigpio", SERVO_BACKENDS)
    gpio: int = integer(18, ge=0, le=53)
    pwm_chip: int = integer(0, ge=0, le=255)
    pwm_channel: int = integer(0, ge=0, le=3)
    sysfs_root: str = plain_str("/sys/class/pwm")
    frame_us: float = real(20000.0, ge=2500, le=100000)
    pulse_at_u_min_us: float = real(500.0, ge=100, le=100000)
    pulse_at_u_max_us: float = real(2500.0, ge=100, le=100000)
    pulse_min_us: float = real(500.0, ge=100, le=100000)
    pulse_max_us: float = real(2500.0, ge=100, le=100000)
    u_min_deg: float = real(90.0, ge=0, le=360)
    u_max_deg: float = real(270.0, ge=0, le=360)
    neutral_deg: float = real(180.0, ge=0, le=360)
    speed_dps: float = real(333.0, gt=0)
    accel_limit: float = real(250.0, gt=0)
    angle_step_deg: float = real(0.0, ge=0, le=360, note="(0: the servo's travel in one decision)")

    def __post_init__(self):
        validate(self, "servo")
        bound("servo.pulse_max_us", self.pulse_max_us, gt=self.pulse_min_us)
        if self.pulse_max_us >= self.frame_us:
            fail("servo.pulse_max_us", f"must be below servo.frame_us = {self.frame_us:g}")
        for n in ("pulse_at_u_min_us", "pulse_at_u_max_us"):
            bound(f"servo.{n}", getattr(self, n), ge=self.pulse_min_us, le=self.pulse_max_us)
        if self.pulse_at_u_min_us == self.pulse_at_u_max_us:
            fail("servo.pulse_at_u_max_us", "must differ from servo.pulse_at_u_min_us")
        bound("servo.u_max_deg", self.u_max_deg, gt=self.u_min_deg, le=360)
        bound("servo.neutral_deg", self.neutral_deg, ge=self.u_min_deg, le=self.u_max_deg)
        bound("servo.angle_step_deg", self.angle_step_deg, ge=0, le=self.u_max_deg - self.u_min_deg)

    def travel_deg(self, dt: float) -> float:
        """Largest rest-to-rest move in ``dt`` under the speed and acceleration limits [deg]."""
        v = math.radians(self.speed_dps)
        a = self.accel_limit
        d = v * (dt - v / a) if dt >= 2 * v / a else a * dt * dt / 4
        return math.degrees(d)

    def step_deg(self, dt: float) -> float:
        """The action's angle step: ``angle_step_deg`` or, when 0, :meth:`travel_deg` (the paper's definition)."""
        return self.angle_step_deg if self.angle_step_deg > 0 else self.travel_deg(dt)


@dataclass(frozen=True)
class EstimationSettings:
    tau: float = real(0.5, gt=0)
    still_seconds: float = real(2.0, gt=0)
    still_max_std_dps: float = real(0.5, gt=0)
    bias_max_dps: float = real(20.0, gt=0)
    thetadd_tau: float = real(0.03, ge=0)

    def __post_init__(self):
        validate(self, "estimation")


@dataclass(frozen=True)
class TwinSettings:
    seed: int = integer(1, ge=0, le=SEED_MAX)
    servo_backend: str = choice("pigpio", SERVO_BACKENDS)
    imu_bus_error_rate: float = real(0.0, ge=0, le=1)
    i2c_read_seconds: float = real(0.0004, ge=0)
    gyro_noise_dps: float = real(0.1, ge=0)
    gyro_bias_dps: float = real(1.5)
    gyro_bias_walk_dps: float = real(0.02, ge=0)
    accel_noise: float = real(0.05, ge=0)
    accel_bias: float = real(0.05)
    temperature_c: float = real(30.0, ge=-40, le=85)
    latency_s: float = real(0.02, ge=0)
    physics_dt: float = real(0.01, gt=0, le=0.1)
    start_theta_deg: float = real(0.0, ge=-180, le=180)

    def __post_init__(self):
        validate(self, "twin")


@dataclass(frozen=True)
class RuntimeSettings:
    max_consecutive_overruns: int = integer(5, ge=1, le=MAX_OVERRUNS)
    max_overrun_fraction: float = real(0.05, ge=0, le=1)
    brake_gain: float = real(1.0, gt=0)
    brake_filter_s: float = real(0.1, ge=0)
    brake_rest_energy: float = real(0.05, gt=0)
    brake_rest_rate_dps: float = real(1.0, gt=0)
    brake_rest_seconds: float = real(1.0, ge=0)
    brake_still_max_seconds: float = real(20.0, ge=0)
    brake_max_seconds: float = real(60.0, gt=0)
    settle_seconds: float = real(0.5, ge=0)
    fsync_every_episode: bool = flag(True)

    def __post_init__(self):
        validate(self, "runtime")
        bound("runtime.brake_max_seconds", self.brake_max_seconds, gt=self.brake_still_max_seconds)


@dataclass(frozen=True)
class CalibrationSettings:
    seconds: float = real(20.0, gt=0, le=3600)
    start_deg: float = real(40.0, ge=0, le=179)
    min_amplitude_deg: float = real(10.0, gt=0, le=179)
    max_amplitude_deg: float = real(150.0, gt=0, le=179)
    gyro_saturation: float = real(0.95, gt=0, le=1)
    min_pairs: int = integer(2, ge=1, le=MAX_PAIRS)

    def __post_init__(self):
        validate(self, "calibration")
        bound("calibration.max_amplitude_deg", self.max_amplitude_deg, ge=self.min_amplitude_deg, le=179)


@dataclass(frozen=True)
class LearnSettings:
    preset: str = plain_str("ico", note="(a preset name)")
    set: dict = table(note="(section.field = value: overrides of the training config)")

    def __post_init__(self):
        validate(self, "learn")
        object.__setattr__(self, "set", dict(self.set))


SECTIONS = {"imu": ImuSettings, "servo": ServoSettings, "estimation": EstimationSettings, "twin": TwinSettings,
            "runtime": RuntimeSettings, "calibration": CalibrationSettings}


@dataclass(frozen=True)
class RigSettings:
    imu: ImuSettings = field(default_factory=ImuSettings)
    servo: ServoSettings = field(default_factory=ServoSettings)
    estimation: EstimationSettings = field(default_factory=EstimationSettings)
    twin: TwinSettings = field(default_factory=TwinSettings)
    runtime: RuntimeSettings = field(default_factory=RuntimeSettings)
    calibration: CalibrationSettings = field(default_factory=CalibrationSettings)
    learn: LearnSettings = field(default_factory=LearnSettings)

    def to_dict(self) -> dict:
        return tables.to_dict(self)

    def with_overrides(self, over: dict[str, Any]) -> RigSettings:
        """``{"section.field": value}`` applied (``learn.set.X.Y`` sets a training override)."""
        return from_dict(apply_overrides(self.to_dict(), over, CLASSES))


# section -> its class: the sections of the rig, then the training config's [learn]
CLASSES = {**SECTIONS, "learn": LearnSettings}


def from_dict(d: dict) -> RigSettings:
    """The rig settings of a whole table (every section given or at its defaults), validated with
    the training config they give (:func:`learn_config`)."""
    rs = RigSettings(**tables.sections(d, CLASSES, where="rig settings", other=("provenance",)))
    learn_config(rs)  # validate the training side too
    return rs


def default_toml_text() -> str:
    return (resources.files("acrolearn.config") / "rig-default.toml").read_text()


def load_settings(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> RigSettings:
    """The defaults, a user TOML file over them (missing keys keep the defaults), then overrides."""
    d = tomllib.loads(default_toml_text())
    require_name(path, "--config")
    if path is not None:
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as e:
            raise ConfigError(f"--config: cannot read {p} ({e.strerror or e})") from None
        except UnicodeDecodeError:
            raise ConfigError(f"--config: {p} is not valid TOML (not UTF-8 text)") from None
        try:
            user = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"--config: {p} is not valid TOML ({e})") from None
        d = tables.merge(d, user)
    rs = from_dict(d)
    if overrides:
        rs = rs.with_overrides(overrides)
    return rs


def learn_config(rs: RigSettings, overrides: dict[str, Any] | None = None) -> Config:
    """The training config of ICO_exp: ``[learn]`` preset + ``set``, the servo's range and angle step.

    The action's angle step is the servo's largest rest-to-rest travel in one decision
    (``servo.step_deg(run.dt)``) unless ``learn.set`` gives ``actuator.angle_step_deg``.
    The actuator's acceleration limit is the servo's (it only matters to simulations of
    the learn config; the twin models the servo itself, see :mod:`acrolearn.rig.twin`).
    """
    s = dict(rs.learn.set)
    s.update(overrides or {})
    try:
        base = load_preset(rs.learn.preset, s)
    except ConfigError as e:  # a [learn.set] item's line names it as given (learn.set.run.episodes)
        key = str(e).split(":", 1)[0]
        if key in rs.learn.set and key not in (overrides or {}):
            raise ConfigError(f"learn.set.{e}") from None
        raise
    derived = {"actuator.u_min_deg": rs.servo.u_min_deg, "actuator.u_max_deg": rs.servo.u_max_deg,
               "actuator.u_start_deg": rs.servo.neutral_deg, "actuator.accel_limit": rs.servo.accel_limit}
    if "actuator.angle_step_deg" not in s:
        derived["actuator.angle_step_deg"] = round(rs.servo.step_deg(base.run.dt), 6)
    return base.with_overrides(derived)


def replace_section(rs: RigSettings, section: str, **kw) -> RigSettings:
    """A copy with fields of one section replaced (validated)."""
    return replace(rs, **{section: replace(getattr(rs, section), **kw)})
