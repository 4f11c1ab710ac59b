"""The logs ``rig identify`` reads: raw records checked, laid end to end, cut into shooting windows.

:func:`read_log` reads a step log with raw records (:mod:`acrolearn.rig.rawlog`: every IMU
sample and servo write with its time stamp) and refuses, in one line naming the file, a log
that is empty, ends in a line cut short, holds no raw records or a value that is not finite (NaN,
infinity), comes from another rig
configuration (the IMU's mounting and rate, the servo's map, the plant's geometry differ from
the settings the fit starts from), or shows no excitation (a servo that never moved).  Of a
log's header it reads only that configuration, which it checks; never the twin's settings or
its true states.  :func:`layout` lays the sessions end to end and cuts them into windows.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acrolearn.config.errors import require_name
from acrolearn.config.schema import ConfigError
from acrolearn.rig.rawlog import IMU, SERVO

IMU_KEYS = ("sample_rate_hz", "radius", "radial_axis", "tangential_axis", "gyro_axis", "gyro_range_dps",
            "accel_range_g")
SERVO_KEYS = ("u_min_deg", "u_max_deg", "neutral_deg", "pulse_at_u_min_us", "pulse_at_u_max_us")
PLANT_FREE = ("d1", "J_SR")  # what the fit may change; the rest of the plant must match
SESSION_GAP_S = 10.0  # logs and sessions are laid end to end with this gap (the servo settles in it)
MIN_MOTION_DEG = 2.0  # a servo whose commands span less did not move


@dataclass
class Session:
    """One start of a runtime in a log: its raw records as arrays."""

    path: str
    t: np.ndarray  # IMU read times [s]
    g: np.ndarray  # gyro [rad/s], sensor axes (n, 3)
    a: np.ndarray  # specific force [m/s^2], sensor axes (n, 3)
    tc: np.ndarray  # servo write times [s]
    uc: np.ndarray  # commanded angles [rad]
    bias_dps: float | None = None  # the runtime's own still-period bias, the fit's first guess
    noise_dps: float | None = None  # the gyro's spread in that still period


def _fail(path, msg):
    raise ConfigError(f"--log: {path}: {msg}")


def _fingerprint(rig_settings: dict, learn_config: dict) -> dict:
    imu = rig_settings.get("imu", {})
    servo = rig_settings.get("servo", {})
    plant = learn_config.get("plant", {})
    fp = {f"imu.{k}": imu.get(k) for k in IMU_KEYS}
    fp.update({f"servo.{k}": servo.get(k) for k in SERVO_KEYS})
    fp.update({f"plant.{k}": v for k, v in plant.items() if k not in PLANT_FREE})
    return fp


def _differs(a, b) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return not math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    return a != b


def _finite(cur: dict, kind: str) -> bool:
    """Whether the record just appended to the session ``cur`` holds finite numbers only."""
    if kind == IMU:
        vals = [cur["t"][-1], *cur["g"][-1], *cur["a"][-1]]
    elif kind == SERVO:
        vals = [cur["tc"][-1], cur["uc"][-1]]
    else:
        vals = [v for v in (cur["bias"], cur["noise"]) if v is not None]
    return all(math.isfinite(v) for v in vals)


def read_log(path, rs, cfg) -> list[Session]:
    """The sessions of one log, checked against the rig settings ``rs`` and config ``cfg``."""
    require_name(path, "--log")
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise ConfigError(f"--log: cannot read {p} ({e.strerror or e})") from None
    if not data.strip():
        _fail(p, "the log is empty; record one with `acrolearn rig excite` (or `rig learn --raw-imu`)")
    if data.startswith(b"\x1f\x8b"):  # not "cut short": the compressed logs of `reproduce experiment`
        _fail(p, "the log is gzip-compressed; give it decompressed (gunzip -k FILE)")
    if not data.endswith(b"\n"):
        _fail(p, "its last line is cut short (truncated mid-line); a log the runtime closed ends in a newline")
    want = _fingerprint(rs.to_dict(), cfg.to_dict())
    sessions: list[dict] = []
    cur = None
    for n, line in enumerate(data.splitlines(), 1):
        try:
            rec = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError):
            _fail(p, f"line {n} is not a JSON record (truncated or not a step log)")
        if not isinstance(rec, dict):
            _fail(p, f"line {n} is not a JSON object")
        kind = rec.get("type")
        if kind == "header":
            got = _fingerprint(rec.get("rig_settings") or {}, rec.get("learn_config") or {})
            for k, v in want.items():
                if _differs(got.get(k), v):
                    _fail(p, f"recorded with another rig configuration ({k} = {got.get(k)!r}, the settings say "
                             f"{v!r}); identify logs of one rig with its own --config")
            cur = {"t": [], "g": [], "a": [], "tc": [], "uc": [], "bias": None, "noise": None}
            sessions.append(cur)
        elif kind in (IMU, SERVO, "bias"):
            if cur is None:
                _fail(p, f"line {n}: a {kind} record before the log's header line")
            try:
                if kind == IMU:
                    g, a = [float(x) for x in rec["g"]], [float(x) for x in rec["a"]]
                    if len(g) != 3 or len(a) != 3:
                        raise ValueError
                    cur["t"].append(float(rec["t"]))
                    cur["g"].append(g)
                    cur["a"].append(a)
                elif kind == SERVO:
                    cur["tc"].append(float(rec["t"]))
                    cur["uc"].append(math.radians(float(rec["u_deg"])))
                elif cur["bias"] is None:
                    cur["bias"] = float(rec["bias_dps"])
                    cur["noise"] = float(rec["std_dps"]) if rec.get("std_dps") is not None else None
            except (KeyError, TypeError, ValueError):
                _fail(p, f"line {n}: a {kind} record without its fields (t, g, a / u_deg / bias_dps)")
            if not _finite(cur, kind):
                _fail(p, f"line {n}: a {kind} record with a value that is not a finite number (NaN or infinity); "
                         f"each of t, g, a / u_deg / bias_dps must be finite")
    out = []
    for s in sessions:
        if len(s["t"]) < 10 or not s["tc"]:
            continue
        t = np.array(s["t"])
        tc = np.array(s["tc"])
        if np.any(np.diff(t) <= 0) or np.any(np.diff(tc) < 0):
            _fail(p, "its time stamps go backwards within a session")
        out.append(Session(str(p), t, np.array(s["g"]), np.array(s["a"]), tc, np.array(s["uc"]), s["bias"],
                           s["noise"]))
    if not out:
        _fail(p, "no raw IMU samples and servo writes; record with `acrolearn rig excite` or `--raw-imu`")
    span = max(float(np.ptp(s.uc)) for s in out)
    if math.degrees(span) < MIN_MOTION_DEG:
        _fail(p, f"no excitation: the servo's commands span {math.degrees(span):.2f} deg < {MIN_MOTION_DEG:g} deg "
                 f"(it never moved); record with `acrolearn rig excite`")
    return out


def read_logs(paths, rs, cfg) -> list[Session]:
    out = []
    for p in paths:
        out += read_log(p, rs, cfg)
    return out


def _axis(v: np.ndarray, name: str) -> np.ndarray:
    return (-1.0 if name[0] == "-" else 1.0) * v[:, "xyz".index(name[1])]


@dataclass
class Data:
    t: np.ndarray
    gm: np.ndarray  # the gyro's rate about the pivot axis [rad/s]
    th_acc: np.ndarray  # the complementary filter's angle (first guesses only)
    tc: np.ndarray
    uc: np.ndarray
    w0: np.ndarray
    w1: np.ndarray
    t_first: float
    t_end: float
    bias0: float


def _filtered_theta(t, g, a, imu, est, bias) -> np.ndarray:
    """theta at every sample as the runtime's complementary filter has it (the windows' first guesses)."""
    from acrolearn.rig.estimation import AngleEstimator
    from acrolearn.rig.hal.mpu6050 import ImuSample

    f = AngleEstimator(imu, est, bias=bias)
    out = np.empty(t.size)
    for i in range(t.size):
        f.update(ImuSample(float(t[i]), *a[i], *g[i], 0.0))
        out[i] = f.theta_u
    return out


def layout(sessions: list[Session], imu, window_s: float, est) -> Data:
    """Sessions end to end (``SESSION_GAP_S`` apart) and cut into shooting windows."""
    ts, gs, ths, tcs, ucs, w0, w1 = [], [], [], [], [], [], []
    off = 0.0
    n0 = 0
    nw = max(5, int(round(window_s / imu.period)))
    for s in sessions:
        shift = off - min(s.t[0], s.tc[0])
        t = s.t + shift
        keep = t >= s.tc[0] + shift  # samples from the first servo write on (its state is known)
        t = t[keep]
        gm = _axis(s.g[keep], imu.gyro_axis)
        ts.append(t)
        gs.append(gm)
        ths.append(_filtered_theta(t, s.g[keep], s.a[keep], imu, est, math.radians(s.bias_dps or 0.0)))
        tcs.append(s.tc + shift)
        ucs.append(s.uc)
        m = t.size
        starts = list(range(0, m, nw))
        if len(starts) > 1 and m - starts[-1] < nw // 2:
            starts.pop()
        for j, a in enumerate(starts):
            b = starts[j + 1] if j + 1 < len(starts) else m
            if b - a >= 5:
                w0.append(n0 + a)
                w1.append(n0 + b)
        n0 += m
        off = float(t[-1]) + SESSION_GAP_S
    t = np.concatenate(ts)
    biases = [s.bias_dps for s in sessions if s.bias_dps is not None]
    return Data(t, np.concatenate(gs), np.concatenate(ths), np.concatenate(tcs), np.concatenate(ucs),
                 np.array(w0, dtype=np.int64), np.array(w1, dtype=np.int64), float(t[0]) - 1.0,
                 float(t[-1]) + 1.0, math.radians(float(np.median(biases))) if biases else 0.0)
