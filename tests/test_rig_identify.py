"""``rig excite`` / ``rig identify``: the fit recovers a drawn twin from a log stripped of the truth;
bad logs are refused in one line, exit 2, nothing written; ``--raw-imu`` on ``rig learn``.

One seeded draw (60 s of excitation); the coverage over 50 draws is benchmarks/bench_identify.py.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from acrolearn.cli.rig import main
from acrolearn.config.rig import load_settings

TOL = {"speed_dps": ("rel", 0.10), "accel_limit": ("rel", 0.10), "latency_s": ("abs", 0.005), "d1": ("rel", 0.20),
       "c": ("rel", 0.02)}
TRUTH = {"speed_dps": "servo.speed_dps", "accel_limit": "servo.accel_limit", "latency_s": "twin.latency_s",
         "d1": "learn.set.plant.d1", "c": "c"}


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err):
    lines = err.strip().splitlines()
    return len(lines) == 1 and lines[0].startswith("acrolearn: error: ") and "Traceback" not in err


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    from acrolearn.rig.identify_twin import draw, record

    d = tmp_path_factory.mktemp("excite")
    over = draw(np.random.default_rng([15, 3]), load_settings())
    truth = record(d, over, seconds=60.0, seed=3)
    return d / "steps.jsonl", truth


def records(path):
    return [json.loads(line) for line in Path(path).read_text().splitlines()]


def test_the_log_holds_what_a_rig_records_and_no_truth(drawn):
    log, truth = drawn
    recs = records(log)
    head = [r for r in recs if r["type"] == "header"]
    assert len(head) == 1 and "twin" not in head[0]["rig_settings"]
    assert head[0]["rig_settings"]["servo"]["speed_dps"] == 333.0  # the default, not the drawn value
    assert head[0]["learn_config"]["plant"]["J_SR"] == 0.036
    assert not any(k.startswith("true_") for r in recs for k in r)
    imu = [r for r in recs if r["type"] == "imu"]
    servo = [r for r in recs if r["type"] == "servo"]
    assert len(imu) >= 6000 and len(servo) > 150  # every 10 ms sample, commands between decisions too
    t = np.array([r["t"] for r in imu])
    assert np.all(np.diff(t) > 0) and t[-1] - t[0] <= 120.0
    u = np.array([r["u_deg"] for r in servo])
    s = load_settings().servo
    assert s.u_min_deg <= u.min() and u.max() <= s.u_max_deg and np.ptp(u) > 60  # within the limits, and moving
    # the drawn values are at least 20 % from the defaults
    assert abs(truth["servo.speed_dps"] / 333.0 - 1) >= 0.2 and abs(truth["servo.accel_limit"] / 250.0 - 1) >= 0.2
    assert truth["twin.latency_s"] >= 0.024 and truth["learn.set.plant.d1"] >= 0.0024


def test_identify_recovers_the_drawn_twin_and_writes_settings_that_load(drawn, tmp_path, capsys):
    log, truth = drawn
    out = tmp_path / "id"
    code, stdout, err = run(["rig", "identify", "--log", log, "--out", out, "--json"], capsys)
    assert code == 0, err
    res = json.loads(stdout)
    for name, (kind, tol) in TOL.items():
        got = res["params"][name]["value"]
        want = truth[TRUTH[name]]
        err_ = abs(got - want) / (abs(want) if kind == "rel" else 1.0)
        assert err_ <= tol, (name, got, want)
        assert res["params"][name]["se"] > 0
    assert abs(res["params"]["gyro_bias_dps"]["value"] - truth["gyro_bias_mean_dps"]) < 0.1
    # the settings load as --config, carry the fitted values, and every fitted value its standard error
    text = (out / "identified.toml").read_text()
    rs = load_settings(out / "identified.toml")
    assert math.isclose(rs.servo.speed_dps, res["params"]["speed_dps"]["value"], rel_tol=1e-4)
    assert math.isclose(rs.twin.latency_s, res["params"]["latency_s"]["value"], abs_tol=1e-5)
    assert math.isclose(rs.learn.set["plant.d1"], res["params"]["d1"]["value"], rel_tol=1e-4)
    from acrolearn.config.rig import learn_config
    from acrolearn.rig.calibration import model_c

    assert math.isclose(model_c(learn_config(rs).plant_params), truth["c"], rel_tol=0.02)
    assert sum("# identified: +-" in ln for ln in text.splitlines()) == 7
    assert tomllib.loads(text)["servo"]["speed_dps"] == rs.servo.speed_dps
    names = {p.name for p in out.iterdir()}
    assert {"identified.toml", "fit.json", "residuals.csv", "fit_motion.png", "fit_motion.svg",
            "fit_residuals.png", "fit_residuals.svg"} <= names
    fit = json.loads((out / "fit.json").read_text())
    assert fit["provenance"]["acrolearn_version"] and fit["residual_rms_dps"] < 0.5 and not fit["poor_fit"]
    assert 0 < fit["still_noise_dps"] < 0.5


def _bad(tmp_path, log, capsys, *extra):
    out = tmp_path / "id"
    code, _, err = run(["rig", "identify", "--log", log, "--out", out, *extra], capsys)
    assert code == 2 and one_line(err), err
    assert not out.exists()
    return err


def _empty(lines):
    return ""


def _cut(lines):
    return "".join(lines[:500]) + lines[500][: len(lines[500]) // 2]


def _other_rig(lines):
    head = json.loads(lines[0])
    head["rig_settings"]["imu"]["radius"] = 0.05
    return json.dumps(head) + "\n" + "".join(lines[1:])


def _still(lines):
    recs = [json.loads(ln) for ln in lines]
    for r in recs:
        if r["type"] == "servo":
            r["u_deg"] = 180.0
    return "".join(json.dumps(r) + "\n" for r in recs)


def _gzipped(lines):
    import gzip

    return gzip.compress("".join(lines).encode())


def _no_raw(lines):
    return "".join(ln for ln in lines if '"type":"imu"' not in ln)


def _nonfinite(kind, key, value):
    """A log whose every ``kind`` record has ``key`` set to ``value`` (json writes NaN, Infinity)."""
    def make(lines):
        recs = [json.loads(ln) for ln in lines]
        for r in recs:
            if r["type"] == kind:
                r[key] = value
        return "".join(json.dumps(r) + "\n" for r in recs)

    return make


@pytest.mark.parametrize("make, says", [(_empty, "is empty"), (_cut, "truncated mid-line"),
                                        (_other_rig, "another rig configuration (imu.radius"),
                                        (_still, "no excitation"), (_no_raw, "no raw IMU samples"),
                                        # was "its last line is cut short (truncated mid-line)"
                                        (_gzipped, "the log is gzip-compressed; give it decompressed"),
                                        # NaN gyro samples made the fit's start NaN: a traceback from scipy
                                        (_nonfinite("imu", "g", [math.nan] * 3), "not a finite number"),
                                        (_nonfinite("imu", "t", math.inf), "not a finite number"),
                                        (_nonfinite("servo", "u_deg", math.nan), "not a finite number"),
                                        (_nonfinite("bias", "bias_dps", -math.inf), "not a finite number")],
                         ids=["empty", "truncated", "other-rig", "no-excitation", "no-raw", "gzip", "nan-gyro",
                              "inf-time", "nan-servo", "inf-bias"])
def test_a_bad_log_is_refused_in_one_line_with_nothing_written(drawn, tmp_path, capsys, make, says):
    log, _ = drawn
    bad = tmp_path / "bad.jsonl"
    text = make(Path(log).read_text().splitlines(keepends=True))
    bad.write_bytes(text if isinstance(text, bytes) else text.encode())
    assert says in _bad(tmp_path, bad, capsys)


def test_bad_options_are_refused_in_one_line_with_nothing_written(drawn, tmp_path, capsys):
    log, _ = drawn
    assert "another rig configuration (servo.neutral_deg" in _bad(tmp_path, log, capsys, "--set",
                                                                    "servo.neutral_deg=170")
    assert "--window" in _bad(tmp_path, log, capsys, "--window", "0")


def _first_seconds(log, tmp_path, seconds):
    recs = [json.loads(ln) for ln in Path(log).read_text().splitlines()]
    short = tmp_path / "short.jsonl"
    short.write_text("".join(json.dumps(r) + "\n" for r in recs if r.get("t", 0.0) < seconds))
    return short


@pytest.mark.parametrize("extra, says", [
    # one jackknife block: every standard error 0, every parameter "determined"
    (lambda log, tmp: ["--window", "20"], "--window: the logs give 1 shooting windows of 20 s; a fit needs at least 3"),
    # its samples weighed twice: the standard errors shrank, undetermined parameters were taken as fitted
    (lambda log, tmp: ["--log", str(tmp / "." / log.name)], "is given twice; give each value once"),
], ids=["window-longer-than-the-log", "log-given-twice"])
def test_a_fit_without_standard_errors_is_refused(drawn, tmp_path, capsys, extra, says):
    log, _ = drawn
    short = _first_seconds(log, tmp_path, 25.0)
    assert says in _bad(tmp_path, short, capsys, *extra(short, tmp_path))


def test_rig_learn_raw_imu_logs_every_sample_and_servo_write(tmp_path, capsys):
    out = tmp_path / "learn"
    code, _, err = run(["rig", "learn", "--device", "twin", "--episodes", "1", "--out", out, "--raw-imu",
                        "--set", "learn.set.run.episode_seconds=3.0", "--set", "learn.set.task.metric_after_s=1.0"],
                       capsys)
    assert code == 0, err
    recs = records(out / "steps.jsonl")
    imu = [r for r in recs if r["type"] == "imu"]
    steps = [r for r in recs if r["type"] == "step"]
    assert len(steps) == 30 and len(imu) >= 300 and any(r["type"] == "servo" for r in recs)
    assert all(len(r["g"]) == 3 and len(r["a"]) == 3 for r in imu)
    assert np.all(np.diff([r["t"] for r in imu]) > 0)


def test_jackknife_standard_errors_cover_a_fit_whose_information_sits_in_few_windows():
    """A linear shooting-window problem (six shared parameters, two states per window) whose
    first parameter is seen in three of 40 windows only: the jackknife's +-2 SE covers the truth
    far more often than the sandwich over windows (which under-covers it), and about 95 % of
    the time for the parameters that every window shows."""
    from acrolearn.rig.identify_errors import hac_cov, jackknife_cov, window_scores

    rng = np.random.default_rng(7)
    nk, m = 40, 30
    win = np.repeat(np.arange(nk), m)
    G = rng.normal(size=(nk * m, 6))
    G[win >= 3, 0] = 0.0  # parameter 0: information from windows 0-2 only
    J = np.zeros((nk * m, 6 + 2 * nk))
    J[:, :6] = G
    for k in range(nk):
        J[win == k, 6 + 2 * k:8 + 2 * k] = rng.normal(size=(m, 2))
    cover = {"jk": [], "nw": []}
    Jp = np.linalg.pinv(J)
    for _ in range(200):
        e = rng.normal(size=nk * m) * np.repeat(rng.uniform(0.5, 2.0, nk), m)
        x = Jp @ e
        th = x[:6]
        s, info = window_scores(J, e - J @ x, win, n_global=6, per_window=2)
        for name, cov in (("jk", jackknife_cov(s, info, 1)), ("nw", hac_cov(s, info, 0))):
            cover[name].append(np.abs(th) <= 2 * np.sqrt(np.diag(cov)))
    jk, nw = np.mean(cover["jk"], axis=0), np.mean(cover["nw"], axis=0)
    assert 0.84 <= jk[0] <= 0.99 and nw[0] < jk[0] - 0.05, (jk, nw)
    assert np.all((jk[1:] > 0.9) & (jk[1:] <= 0.995)), jk


def test_standard_errors_cover_a_fit_whose_gyro_bias_walks():
    """A linear shooting-window problem laid out as the fit's (five globals, then per window two
    states and a bias offset) under white noise plus a random-walk bias: the jackknife's +-2 SE
    of the globals and bias_se's of the mean bias (against the walk's mean over the samples, the
    value a walking bias is reported as) cover about 95 % of the time."""
    from acrolearn.rig.identify_errors import bias_parts, bias_se, jackknife_cov, window_scores

    rng = np.random.default_rng(11)
    nk, m = 40, 30
    win = np.repeat(np.arange(nk), m)
    t = np.tile(np.linspace(0.0, 1.0, m), nk)
    G = np.column_stack([rng.normal(size=nk * m) for _ in range(3)] + [np.sin(7 * t + win), t * np.cos(5 * t)])
    J = np.zeros((nk * m, 5 + 3 * nk))
    J[:, :5] = G
    for k in range(nk):
        rows = win == k
        J[rows, 5 + 3 * k:7 + 3 * k] = np.column_stack([np.cos(3 * t[rows]), np.sin(3 * t[rows])])
        J[rows, 7 + 3 * k] = 1.0
    Jp = np.linalg.pinv(J)
    cover = []
    for _ in range(300):
        walk = np.cumsum(rng.normal(scale=0.15, size=nk * m))
        e = rng.normal(size=nk * m) + walk
        x = Jp @ e
        r = e - J @ x
        s, info = window_scores(J, r, win)
        cov = jackknife_cov(s, info)
        se = np.sqrt(np.diag(cov))
        b_bar = float(np.mean(x[7::3]))  # every window holds m samples
        b_se = bias_se(bias_parts(J, r, win), cov)
        cover.append(np.r_[np.abs(x[:5]) <= 2 * se, abs(b_bar - walk.mean()) <= 2 * b_se])
    c = np.mean(cover, axis=0)
    assert np.all((c >= 0.88) & (c <= 0.99)), c
