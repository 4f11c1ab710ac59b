"""Rig twin and runtime: the twin is closedloop.Plant, the loop's deadlines, learning, logging, safe stop, resume."""

import math
import os
import signal

import numpy as np
import pytest

from acrolearn.config.rig import learn_config, load_settings, replace_section
from acrolearn.rig.hal.devices import SimClock, open_devices
from acrolearn.rig.loop import OverrunError, RateLoop
from acrolearn.rig.modelfile import MODEL_NAME
from acrolearn.rig.runtime import RigRuntime
from acrolearn.rig.safestop import RigStop
from acrolearn.rig.steplog import LOG_NAME, read_log
from acrolearn.rig.twin import physics_config
from acrolearn.sim.closedloop import Plant


def setup(tmp_path=None, episode_seconds=5.0, **twin):
    rs = load_settings()
    if twin:
        rs = replace_section(rs, "twin", **twin)
    cfg = learn_config(rs, {"run.episode_seconds": episode_seconds, "run.episodes": 2,
                            "task.metric_after_s": episode_seconds / 2})
    d = open_devices(rs, "twin", cfg)
    rt = RigRuntime(rs, cfg, d, out=tmp_path)
    return rs, cfg, d, rt


def test_twin_is_the_closedloop_plant_with_the_servos_limits():
    rs, cfg, d, rt = setup(latency_s=0.0)
    tw = d.twin
    pcfg = physics_config(rs, cfg)
    assert pcfg.actuator.model == "physical" and pcfg.actuator.accel_limit == rs.servo.accel_limit
    assert pcfg.actuator.angle_step_deg / pcfg.run.dt == pytest.approx(rs.servo.speed_dps)
    ref = Plant(pcfg)
    ref.reset(0.3, 0.0, math.pi)
    tw.reset(0.3, 0.0)
    rng = np.random.default_rng(3)
    for k in range(60):
        u = d.servo.set_angle(math.pi + rng.uniform(-1.5, 1.5)) if k % 10 == 0 else d.servo.setpoint
        c = d.servo.map.angle(round(d.servo.map.pulse(u)))  # what the pulse (1 us steps) commands
        d.clock.sleep_until(d.clock.now() + pcfg.run.dt)
        tw.advance_to(d.clock.now())
        ref.step(c)
        tr = tw.truth()
        got = (tr["theta"] % (2 * math.pi), tr["theta_d"], tr["u"])
        assert got == pytest.approx((ref.theta, ref.theta_d, ref.u), abs=1e-12)
        p = tw.plant  # stepped by twin.physics_step: Plant.step's state, bit for bit
        assert (p.theta, p.theta_d, p.u, p.u_d, p.c) == (ref.theta, ref.theta_d, ref.u, ref.u_d, ref.c)


def test_actuation_latency_delays_the_motion():
    rs, cfg, d, rt = setup(latency_s=0.03)
    d.twin.reset(0.0)
    d.servo.set_angle(math.radians(250))
    moved_at = None
    for k in range(10):
        d.clock.sleep_until((k + 1) * 0.01)
        d.twin.advance_to(d.clock.now())
        if moved_at is None and abs(d.twin.truth()["u"] - math.pi) > 1e-9:
            moved_at = k + 1
    assert moved_at == 4  # 30 ms: the step from 30 to 40 ms is the first to move


def test_rate_loop_deadlines_overruns_and_skips():
    clock = SimClock()
    loop = RateLoop(clock, 0.01, max_consecutive=2)
    for _ in range(5):
        loop.wait()
    assert clock.now() == pytest.approx(0.05) and loop.overruns == 0
    clock.advance(0.035)  # a tick's work took 35 ms: deadlines at 60, 70, 80 ms are missed
    late = loop.wait()
    assert loop.overruns == 1 and loop.skipped == 2 and late == pytest.approx(0.005)
    loop.wait()
    assert clock.now() == pytest.approx(0.09)  # back on the absolute schedule, no drift
    assert loop.jitter()["late_max_ms"] == pytest.approx(5.0)
    for _ in range(2):
        clock.advance(0.012)
        loop.wait()
    clock.advance(0.012)
    with pytest.raises(OverrunError, match="3 ticks in a row"):
        loop.wait()


def test_brake_brings_link1_to_rest(tmp_path):
    rs, cfg, d, rt = setup()
    rt.bring_up()
    d.twin.reset(*_on_energy(rt, 4.4))
    rt.est.reset(d.twin.truth()["theta"])
    rec = rt.brake()
    assert rt.energy() < rs.runtime.brake_rest_energy
    e_true = 0.5 * d.twin.truth()["theta_d"] ** 2 + 7.06 * (1 - math.cos(d.twin.truth()["theta"]))
    assert e_true < rs.runtime.brake_rest_energy
    # free decay (d1 only) would need 2 J/d1 * ln(4.4 / 0.05) / 2 ~ 2 minutes
    assert rec["seconds"] < 25 and rec["bias_accepted"]


def _on_energy(rt, e):
    """(theta, theta_d) at the bottom with scaled energy e."""
    return 0.0, math.sqrt(2 * e)


def test_learn_logs_every_step_saves_and_resumes(tmp_path):
    rs, cfg, d, rt = setup(tmp_path)
    res = rt.learn(2)
    assert [r["episode"] for r in res] == [1, 2]
    recs = read_log(tmp_path / LOG_NAME)
    head = recs[0]
    assert head["type"] == "header" and head["git_commit"] and head["acrolearn_version"]
    assert head["learn_config"]["task"]["c_exp"] == 7.06 and head["rig_settings"]["imu"]["gyro_range_dps"] == 1000
    steps = [r for r in recs if r["type"] == "step"]
    assert len(steps) == 2 * 50 and [s["i"] for s in steps[:3]] == [0, 1, 2]
    assert all(s["power_w"] is not None for s in steps) and any(abs(s["power_w"]) > 1e-4 for s in steps)
    # the logged estimate matches the twin's true state
    errs = [abs((s["theta"] - s["true_theta"] + math.pi) % (2 * math.pi) - math.pi) for s in steps]
    assert max(errs) < math.radians(3)
    eps = [r for r in recs if r["type"] == "episode"]
    assert [e["episode"] for e in eps] == [1, 2] and eps[0]["swing_reward"] is not None
    assert eps[0]["hold_reward"] is not None and eps[0]["pi_iterations"] >= 1
    from acrolearn.store.artifacts import load_model

    model, mcfg, meta = load_model(tmp_path / MODEL_NAME, expect=cfg)
    assert meta["episodes_done"] == 2 and model.nsa[: cfg.grid.grid_states * 2].sum() >= 100
    # SIGKILL mid-write: a torn last line; the next start resumes from the saved model
    with open(tmp_path / LOG_NAME, "a") as f:
        f.write('{"type":"step","ep":3,"i":0,"t":0.1,"the')
    rs2, cfg2, d2, rt2 = setup(tmp_path)
    res2 = rt2.learn(3)
    assert [r["episode"] for r in res2] == [3]
    assert d2.twin.servo.backend.fake.writes[0] == (rs.servo.gpio, 1500)  # neutral first
    recs = read_log(tmp_path / LOG_NAME)
    heads = [r for r in recs if r["type"] == "header"]
    assert len(heads) == 2 and heads[1]["resume_from_episode"] == 2
    model3, _, meta3 = load_model(tmp_path / MODEL_NAME, expect=cfg)
    assert meta3["episodes_done"] == 3 and model3.nsa.sum() > model.nsa.sum()


def test_safe_stop_on_a_device_error(tmp_path):
    rs, cfg, d, rt = setup(tmp_path)
    n = {"k": 0}
    bus = d.twin.bus
    orig = bus.read_i2c_block_data

    def failing(addr, reg, length):
        n["k"] += 1
        if n["k"] > 800:
            bus.online = False  # the IMU's cable came loose mid-episode
        return orig(addr, reg, length)

    bus.read_i2c_block_data = failing
    with pytest.raises(RigStop, match="burst reads in a row failed"):
        rt.learn(2)
    recs = read_log(tmp_path / LOG_NAME)
    last = recs[-1]
    assert last["type"] == "stop" and last["servo_neutral"] and "burst reads" in last["reason"]
    assert d.twin.servo.backend.fake.writes[-1] == (rs.servo.gpio, 1500)
    # it failed inside episode 1: its steps so far are logged, no episode was completed or saved
    assert any(r["type"] == "step" for r in recs) and not any(r["type"] == "episode" for r in recs)
    assert not (tmp_path / MODEL_NAME).exists()


def test_safe_stop_on_sigterm_and_on_overruns(tmp_path):
    rs, cfg, d, rt = setup(tmp_path / "a")
    with pytest.raises(RigStop, match="interrupted by SIGTERM"):
        rt.learn(3, on_episode=lambda st: os.kill(os.getpid(), signal.SIGTERM))
    recs = read_log(tmp_path / "a" / LOG_NAME)
    assert recs[-1]["type"] == "stop" and [r["episode"] for r in recs if r["type"] == "episode"] == [1]
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # handlers restored
    rs, cfg, d, rt = setup(tmp_path / "b")
    rt.bring_up()
    d.twin.bus.tw = replace_section(rs, "twin", i2c_read_seconds=0.015).twin  # reads now take 15 ms > 10 ms
    rt.log = None
    with pytest.raises(OverrunError, match="in a row"):
        for _ in range(20):
            rt.tick()


def test_decision_period_must_be_whole_imu_periods():
    from acrolearn.config.errors import ConfigError

    rs = replace_section(load_settings(), "imu", sample_rate_hz=1000 / 7)
    cfg = learn_config(rs)
    with pytest.raises(ConfigError, match="imu.sample_rate_hz: run.dt = 0.1 s must be a whole number of IMU periods"):
        RigRuntime(rs, cfg, open_devices(rs, "twin", cfg))


def test_brake_falls_back_to_low_energy_and_stops_when_it_cannot_brake():
    rs = load_settings(overrides={"runtime.brake_rest_rate_dps": 0.01, "runtime.brake_still_max_seconds": 8.0})
    cfg = learn_config(rs)
    d = open_devices(rs, "twin", cfg)
    rt = RigRuntime(rs, cfg, d)
    rt.bring_up()
    d.twin.reset(0.0, math.sqrt(2 * 1.0))
    rt.est.reset(0.0)
    rec = rt.brake()  # 0.01 deg/s is below the gyro noise: never "still", low energy counts after 8 s
    assert not rec["still"] and 8.0 < rec["seconds"] < 12.0 and rt.energy() < rs.runtime.brake_rest_energy
    rs = load_settings(overrides={"runtime.brake_gain": 0.001, "runtime.brake_max_seconds": 10.0,
                                  "runtime.brake_still_max_seconds": 5.0})
    d = open_devices(rs, "twin", cfg)
    rt = RigRuntime(rs, cfg, d)
    rt.bring_up()
    d.twin.reset(0.0, math.sqrt(2 * 1.0))
    rt.est.reset(0.0)
    with pytest.raises(RigStop, match="brake: link 1 still moving after 10 s"):
        rt.brake()  # no damping: the energy stays up
