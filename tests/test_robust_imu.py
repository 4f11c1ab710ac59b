"""The robustness sweep's ``imu`` perturbation: the controller sees theta and theta_d as the rig's
estimator computes them from the twin's fake-IMU samples (acrolearn.rig.observer)."""

from __future__ import annotations

import json
import math
import pickle

import numpy as np
import pytest

from acrolearn.cli import main
from acrolearn.config.errors import ConfigError
from acrolearn.config.presets import load_preset
from acrolearn.config.rig import load_settings
from acrolearn.control.factory import load_gains, make_controller
from acrolearn.experiments import robustness as R
from acrolearn.rig.estimation import wrap_pi
from acrolearn.rig.observer import ImuObserved, TwinImu, hermite, scaled_twin
from acrolearn.sim.closedloop import Plant
from acrolearn.sim.rollout import evaluate

PHYS = load_preset("ico", {"actuator.model": "physical"})
GAINS = load_gains("physical", target="ico")


def _spec(pert, level, observer, seconds=8.0, seed=3):
    return ("pumping", GAINS["pumping"], PHYS.to_toml(), pert, level, seed, math.radians(6.0), seconds, 4.0, observer)


class _Refuses:
    """An observer that must not be used."""

    def __call__(self, *a):
        raise AssertionError("level 0 must not wrap the controller")


def test_level_0_is_exactly_the_unperturbed_score_path():
    assert R.PERTURBATIONS["imu"][2] == (0.0, 1.0, 2.0, 5.0) and R.NOMINAL["imu"] == 0.0
    assert R.level_name("imu", 0.0) == "nominal" and "imu" not in R.COMBINED
    assert R.perturbed_config(PHYS, "imu", 5.0) == PHYS  # the plant is not changed
    ref = R._job(_spec("noise", 0.0, None))
    assert R._job(_spec("imu", 0.0, _Refuses())) == ref
    # and the same as the controller alone, unwrapped
    bare = evaluate(make_controller("pumping", GAINS["pumping"], cfg=PHYS), PHYS, 8.0, last_seconds=4.0,
                    theta0=math.radians(6.0))
    assert bare == ref
    assert R._job(_spec("imu", 1.0, TwinImu())) != ref


def _errors(level, cfg=PHYS, seconds=10.0):
    inner = make_controller("pumping", GAINS["pumping"], cfg=cfg)
    ctrl = ImuObserved(inner, load_settings(), level, seed=3, record=True)
    evaluate(ctrl, cfg, seconds, last_seconds=seconds, theta0=math.radians(6.0))
    a = np.array(ctrl.trace)
    return ctrl, np.array([wrap_pi(x) for x in a[:, 2] - a[:, 0]]), a[:, 3] - a[:, 1]


def test_the_estimators_error_has_the_twins_noise_statistics():
    tw = load_settings().twin
    assert scaled_twin(tw, 2.0).gyro_noise_dps == pytest.approx(2 * tw.gyro_noise_dps)
    assert scaled_twin(tw, 2.0).accel_bias == pytest.approx(2 * tw.accel_bias) and scaled_twin(tw, 2.0).seed == tw.seed
    ctrl, eth0, eom0 = _errors(0.0)  # the ideal sensor through the filter: quantisation only
    assert len(ctrl.trace) == 1000
    rms = {0.0: np.sqrt(np.mean(eth0**2))}
    sd = {0.0: np.std(eom0)}
    for lev in (1.0, 5.0):
        _, eth, eom = _errors(lev)
        rms[lev], sd[lev] = np.sqrt(np.mean(eth**2)), np.std(eom)
        # theta_d is the bias-corrected gyro: its scatter is the twin's gyro noise times the level
        assert sd[lev] == pytest.approx(math.radians(lev * tw.gyro_noise_dps), rel=0.15)
    assert sd[0.0] < 0.15 * sd[1.0] and sd[5.0] / sd[1.0] == pytest.approx(5.0, rel=0.15)
    # theta: the filter's own error at 0 (quantisation, lag), then the accelerometer's bias and noise
    assert rms[0.0] < math.radians(0.25) and rms[0.0] < rms[1.0] < rms[5.0] and rms[5.0] > 3 * rms[1.0]
    assert np.abs(eth0).max() < math.radians(1.0)  # the filter tracks the swing


def test_a_restart_is_a_still_period_at_rest_then_the_filter_starts_again():
    ctrl, _, _ = _errors(5.0, seconds=2.0)
    n0, t0 = ctrl.imu.samples, ctrl.t
    ctrl.restarted()
    rest = Plant(PHYS)
    rest.reset(0.0, 0.0)
    seen = ctrl.observe(rest.observe())
    assert ctrl.imu.samples == n0 + 200 + 1 and ctrl.t == pytest.approx(t0 + 2.01)
    assert abs(wrap_pi(seen.theta)) < math.radians(1.0) and abs(seen.theta_d) < math.radians(2.0)
    assert seen.energy != rest.observe().energy and seen.u == rest.u and seen.c == rest.c


def test_samples_between_control_steps_follow_the_interpolated_state():
    th, om = hermite(0.3, 2.0, 0.5, -1.0, 0.1, 0.0)
    assert (th, om) == pytest.approx((0.3, 2.0))
    assert hermite(0.3, 2.0, 0.5, -1.0, 0.1, 1.0) == pytest.approx((0.5, -1.0))
    s = 0.37
    d = (hermite(0.3, 2.0, 0.5, -1.0, 0.1, s + 1e-6)[0] - hermite(0.3, 2.0, 0.5, -1.0, 0.1, s - 1e-6)[0]) / 2e-7
    assert d == pytest.approx(hermite(0.3, 2.0, 0.5, -1.0, 0.1, s)[1], rel=1e-6)
    cfg3 = PHYS.with_overrides({"run.dt": 0.03})  # three IMU samples per control step
    ctrl, eth, eom = _errors(1.0, cfg3, 6.0)
    assert ctrl.n == 3 and ctrl.imu.samples == 200 + 1 + 3 * (len(ctrl.trace) - 1)
    assert np.abs(eth).max() < math.radians(3.0) and np.std(eom) < math.radians(0.3)
    with pytest.raises(ConfigError, match="imu.sample_rate_hz"):
        _errors(1.0, PHYS.with_overrides({"run.dt": 0.015}), 1.0)


@pytest.mark.parametrize("level", [-1.0, math.nan, "x", 1e3])
def test_a_bad_level_is_refused(level):
    with pytest.raises(ConfigError, match="--perturbation imu: level"):
        TwinImu()(make_controller("pumping", GAINS["pumping"], cfg=PHYS), level)


def test_imu_needs_the_observer_and_the_observer_pickles():
    ctrls = {"p": ("pumping", GAINS["pumping"], PHYS)}
    with pytest.raises(ConfigError, match="--perturbation: imu needs"):
        R.run(ctrls, ["imu"], random_starts=1, seconds=1.0, last_seconds=1.0, workers=1, fixed_starts=False)
    obs = pickle.loads(pickle.dumps(TwinImu()))
    assert obs == TwinImu()


def test_the_cli_runs_imu_and_refuses_bad_names(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(R, "default_controllers", lambda *a, **k: {"pumping": ("pumping", GAINS["pumping"], PHYS)})
    out = tmp_path / "rb"
    argv = ["robustness", "--perturbation", "imu", "--seeds", "1", "--start-set", "random", "--seconds", "4",
            "--last-seconds", "2", "--workers", "1", "--json"]
    assert main([*argv, "--out", str(out)]) == 0
    scores = json.loads(capsys.readouterr().out)
    assert list(scores["pumping"]["imu"]) == ["nominal", "1", "2", "5"]
    saved = json.loads((out / "robustness.json").read_text())
    assert {r["level"] for r in saved["rows"]} == {0.0, 1.0, 2.0, 5.0} and (out / "robustness-imu.png").is_file()
    for bad in (["--perturbation", "imu5"], ["--adapt", "5", "--perturbation", "imu"]):
        assert main(["robustness", *bad, "--out", str(tmp_path / "no")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--perturbation" in err and "Traceback" not in err, err
        assert not (tmp_path / "no").exists()
