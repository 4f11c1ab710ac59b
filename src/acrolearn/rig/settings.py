"""Rig settings: frozen, validated dataclasses read from ``rig-default.toml`` plus a user file.

A bad value raises :class:`acrolearn.config.ConfigError` naming the field (``imu.gyro_range_dps:
must be one of 250, 500, 1000, 2000; got 300``).  :func:`learn_config` turns the ``[learn]``
table and the servo's speed into the training :class:`acrolearn.config.Config` of the paper's
ICO_exp.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

from ..config import Config, ConfigError, _coerce, load_preset

GYRO_RANGES_DPS = (250, 500, 1000, 2000)
ACCEL_RANGES_G = (2, 4, 8, 16)
SERVO_BACKENDS = ("pigpio", "rpi-hardware-pwm", "gpiozero")
AXES = ("+x", "-x", "+y", "-y", "+z", "-z")


def _fail(name, msg):
    raise ConfigError(f"{name}: {msg}")


def _num(name, v, lo=None, hi=None, lo_open=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
        _fail(name, f"must be a number, got {v!r}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        _fail(name, f"must be {'>' if lo_open else '>='} {lo}, got {v!r}")
    if hi is not None and v > hi:
        _fail(name, f"must be <= {hi}, got {v!r}")


def _int(name, v, lo=None, hi=None):
    if isinstance(v, bool) or not isinstance(v, int):
        _fail(name, f"must be an integer, got {v!r}")
    _num(name, v, lo, hi)


def _one_of(name, v, allowed):
    if v not in allowed:
        _fail(name, f"must be one of {', '.join(str(a) for a in allowed)}; got {v!r}")


@dataclass(frozen=True)
class ImuSettings:
    bus: int = 1
    address: int = 0x68
    who_am_i: tuple[int, ...] = (0x68,)
    gyro_range_dps: int = 1000
    accel_range_g: int = 4
    dlpf: int = 3
    sample_rate_hz: float = 100.0
    radius: float = 0.07
    radial_axis: str = "+x"
    tangential_axis: str = "+y"
    gyro_axis: str = "+z"
    i2c_retries: int = 2

    def __post_init__(self):
        _int("imu.bus", self.bus, 0)
        _int("imu.address", self.address, 0x03, 0x77)
        for w in self.who_am_i:
            _int("imu.who_am_i", w, 0, 255)
        _one_of("imu.gyro_range_dps", self.gyro_range_dps, GYRO_RANGES_DPS)
        _one_of("imu.accel_range_g", self.accel_range_g, ACCEL_RANGES_G)
        _int("imu.dlpf", self.dlpf, 0, 6)
        _num("imu.sample_rate_hz", self.sample_rate_hz, 0, lo_open=True)
        div = self.base_rate_hz / self.sample_rate_hz - 1
        if abs(div - round(div)) > 1e-9 or not 0 <= round(div) <= 255:
            rates = ", ".join(f"{self.base_rate_hz / (1 + d):g}" for d in (0, 1, 3, 4, 7, 9, 19))
            _fail("imu.sample_rate_hz", f"must be {self.base_rate_hz:g} Hz / (1 + n), n = 0..255 "
                  f"(e.g. {rates}); got {self.sample_rate_hz!r}")
        _num("imu.radius", self.radius, 0)
        for n in ("radial_axis", "tangential_axis", "gyro_axis"):
            _one_of(f"imu.{n}", getattr(self, n), AXES)
        if len({self.radial_axis[1], self.tangential_axis[1], self.gyro_axis[1]}) != 3:
            _fail("imu.radial_axis", "radial, tangential and gyro axes must be three different axes")
        _int("imu.i2c_retries", self.i2c_retries, 0, 10)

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
    backend: str = "pigpio"
    gpio: int = 18
    pwm_chip: int = 0
    pwm_channel: int = 0
    sysfs_root: str = "/sys/class/pwm"
    frame_us: float = 20000.0
    pulse_at_u_min_us: float = 500.0
    pulse_at_u_max_us: float = 2500.0
    pulse_min_us: float = 500.0
    pulse_max_us: float = 2500.0
    u_min_deg: float = 90.0
    u_max_deg: float = 270.0
    neutral_deg: float = 180.0
    speed_dps: float = 333.0
    accel_limit: float = 250.0
    angle_step_deg: float = 0.0

    def __post_init__(self):
        _one_of("servo.backend", self.backend, SERVO_BACKENDS)
        _int("servo.gpio", self.gpio, 0, 53)
        _int("servo.pwm_chip", self.pwm_chip, 0)
        _int("servo.pwm_channel", self.pwm_channel, 0, 3)
        _num("servo.frame_us", self.frame_us, 2500, 100000)
        _num("servo.pulse_min_us", self.pulse_min_us, 100)
        _num("servo.pulse_max_us", self.pulse_max_us, self.pulse_min_us, lo_open=True)
        if self.pulse_max_us >= self.frame_us:
            _fail("servo.pulse_max_us", f"must be below servo.frame_us = {self.frame_us:g}")
        for n in ("pulse_at_u_min_us", "pulse_at_u_max_us"):
            _num(f"servo.{n}", getattr(self, n), self.pulse_min_us, self.pulse_max_us)
        if self.pulse_at_u_min_us == self.pulse_at_u_max_us:
            _fail("servo.pulse_at_u_max_us", "must differ from servo.pulse_at_u_min_us")
        _num("servo.u_min_deg", self.u_min_deg, 0, 360)
        _num("servo.u_max_deg", self.u_max_deg, self.u_min_deg, 360, lo_open=True)
        _num("servo.neutral_deg", self.neutral_deg, self.u_min_deg, self.u_max_deg)
        _num("servo.speed_dps", self.speed_dps, 0, lo_open=True)
        _num("servo.accel_limit", self.accel_limit, 0, lo_open=True)
        _num("servo.angle_step_deg", self.angle_step_deg, 0, self.u_max_deg - self.u_min_deg)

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
    tau: float = 0.5
    still_seconds: float = 2.0
    still_max_std_dps: float = 0.5
    bias_max_dps: float = 20.0
    thetadd_tau: float = 0.03

    def __post_init__(self):
        _num("estimation.tau", self.tau, 0, lo_open=True)
        _num("estimation.still_seconds", self.still_seconds, 0, lo_open=True)
        _num("estimation.still_max_std_dps", self.still_max_std_dps, 0, lo_open=True)
        _num("estimation.bias_max_dps", self.bias_max_dps, 0, lo_open=True)
        _num("estimation.thetadd_tau", self.thetadd_tau, 0)


@dataclass(frozen=True)
class TwinSettings:
    seed: int = 1
    servo_backend: str = "pigpio"
    imu_bus_error_rate: float = 0.0
    i2c_read_seconds: float = 0.0004
    gyro_noise_dps: float = 0.1
    gyro_bias_dps: float = 1.5
    gyro_bias_walk_dps: float = 0.02
    accel_noise: float = 0.05
    accel_bias: float = 0.05
    temperature_c: float = 30.0
    latency_s: float = 0.02
    physics_dt: float = 0.01
    start_theta_deg: float = 0.0

    def __post_init__(self):
        _int("twin.seed", self.seed, 0)
        _one_of("twin.servo_backend", self.servo_backend, SERVO_BACKENDS)
        _num("twin.imu_bus_error_rate", self.imu_bus_error_rate, 0, 1)
        _num("twin.i2c_read_seconds", self.i2c_read_seconds, 0)
        for n in ("gyro_noise_dps", "gyro_bias_walk_dps", "accel_noise", "latency_s"):
            _num(f"twin.{n}", getattr(self, n), 0)
        _num("twin.gyro_bias_dps", self.gyro_bias_dps)
        _num("twin.accel_bias", self.accel_bias)
        _num("twin.temperature_c", self.temperature_c, -40, 85)
        _num("twin.physics_dt", self.physics_dt, 0, 0.1, lo_open=True)
        _num("twin.start_theta_deg", self.start_theta_deg, -180, 180)


@dataclass(frozen=True)
class RuntimeSettings:
    max_consecutive_overruns: int = 5
    max_overrun_fraction: float = 0.05
    brake_gain: float = 1.0
    brake_filter_s: float = 0.1
    brake_rest_energy: float = 0.05
    brake_rest_rate_dps: float = 1.0
    brake_rest_seconds: float = 1.0
    brake_still_max_seconds: float = 20.0
    brake_max_seconds: float = 60.0
    settle_seconds: float = 0.5
    fsync_every_episode: bool = True

    def __post_init__(self):
        _int("runtime.max_consecutive_overruns", self.max_consecutive_overruns, 1)
        _num("runtime.max_overrun_fraction", self.max_overrun_fraction, 0, 1)
        _num("runtime.brake_gain", self.brake_gain, 0, lo_open=True)
        _num("runtime.brake_filter_s", self.brake_filter_s, 0)
        _num("runtime.brake_rest_energy", self.brake_rest_energy, 0, lo_open=True)
        _num("runtime.brake_rest_rate_dps", self.brake_rest_rate_dps, 0, lo_open=True)
        _num("runtime.brake_rest_seconds", self.brake_rest_seconds, 0)
        _num("runtime.brake_still_max_seconds", self.brake_still_max_seconds, 0)
        _num("runtime.brake_max_seconds", self.brake_max_seconds, self.brake_still_max_seconds, lo_open=True)
        _num("runtime.settle_seconds", self.settle_seconds, 0)
        if not isinstance(self.fsync_every_episode, bool):
            _fail("runtime.fsync_every_episode", f"must be true or false, got {self.fsync_every_episode!r}")


@dataclass(frozen=True)
class CalibrationSettings:
    seconds: float = 20.0
    start_deg: float = 40.0
    min_amplitude_deg: float = 10.0
    max_amplitude_deg: float = 150.0
    gyro_saturation: float = 0.95
    min_pairs: int = 2

    def __post_init__(self):
        _num("calibration.seconds", self.seconds, 0, lo_open=True)
        _num("calibration.start_deg", self.start_deg, 0, 179)
        _num("calibration.min_amplitude_deg", self.min_amplitude_deg, 0, lo_open=True)
        _num("calibration.max_amplitude_deg", self.max_amplitude_deg, self.min_amplitude_deg, 179)
        _num("calibration.gyro_saturation", self.gyro_saturation, 0, 1, lo_open=True)
        _int("calibration.min_pairs", self.min_pairs, 1)


@dataclass(frozen=True)
class LearnSettings:
    preset: str = "ico"
    set: dict = field(default_factory=dict)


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
        out = {}
        for s in SECTIONS:
            obj = getattr(self, s)
            out[s] = {f.name: (list(v) if isinstance(v := getattr(obj, f.name), tuple) else v) for f in fields(obj)}
        out["learn"] = {"preset": self.learn.preset, "set": dict(self.learn.set)}
        return out

    def with_overrides(self, over: dict[str, Any]) -> "RigSettings":
        """``{"section.field": value}`` applied (``learn.set.X.Y`` sets a training override)."""
        d = self.to_dict()
        for key, value in over.items():
            parts = key.split(".")
            if parts[0] == "learn" and len(parts) >= 3 and parts[1] == "set":
                d["learn"]["set"][".".join(parts[2:])] = value
            elif len(parts) == 2 and (parts[0] in SECTIONS or parts[0] == "learn"):
                d[parts[0]][parts[1]] = value
            else:
                _fail(key, f"unknown rig setting; use section.field with section one of {', '.join(SECTIONS)}, learn")
        return from_dict(d)


def _merge(base: dict, over: dict) -> dict:
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def from_dict(d: dict) -> RigSettings:
    unknown = set(d) - set(SECTIONS) - {"learn", "provenance"}
    if unknown:
        _fail(sorted(unknown)[0], f"unknown section; allowed: {', '.join(SECTIONS)}, learn")
    kw = {}
    for s, klass in SECTIONS.items():
        sec = d.get(s, {})
        if not isinstance(sec, dict):
            _fail(s, "must be a table")
        names = {f.name for f in fields(klass)}
        for k in sec:
            if k not in names:
                _fail(f"{s}.{k}", f"unknown setting; allowed in [{s}]: {', '.join(sorted(names))}")
        kw[s] = klass(**{k: _coerce(klass, k, v, s) for k, v in sec.items()})
    learn = dict(d.get("learn", {}))
    for k in learn:
        if k not in ("preset", "set"):
            _fail(f"learn.{k}", "unknown setting; allowed in [learn]: preset, set")
    if not isinstance(learn.get("preset", "ico"), str):
        _fail("learn.preset", "must be a preset name")
    if not isinstance(learn.get("set", {}), dict):
        _fail("learn.set", "must be a table of section.field = value")
    kw["learn"] = LearnSettings(preset=learn.get("preset", "ico"), set=dict(learn.get("set", {})))
    rs = RigSettings(**kw)
    learn_config(rs)  # validate the training side too
    return rs


def default_toml_text() -> str:
    return (resources.files("acrolearn.rig") / "rig-default.toml").read_text()


def load_settings(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> RigSettings:
    """The defaults, a user TOML file over them (missing keys keep the defaults), then overrides."""
    d = tomllib.loads(default_toml_text())
    if path is not None:
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as e:
            raise ConfigError(f"--config: cannot read {p} ({e.strerror or e})") from None
        try:
            user = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"--config: {p} is not valid TOML ({e})") from None
        d = _merge(d, user)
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
    base = load_preset(rs.learn.preset, s)
    derived = {"actuator.u_min_deg": rs.servo.u_min_deg, "actuator.u_max_deg": rs.servo.u_max_deg,
               "actuator.u_start_deg": rs.servo.neutral_deg, "actuator.accel_limit": rs.servo.accel_limit}
    if "actuator.angle_step_deg" not in s:
        derived["actuator.angle_step_deg"] = round(rs.servo.step_deg(base.run.dt), 6)
    return base.with_overrides(derived)


def replace_section(rs: RigSettings, section: str, **kw) -> RigSettings:
    """A copy with fields of one section replaced (validated)."""
    return replace(rs, **{section: replace(getattr(rs, section), **kw)})
