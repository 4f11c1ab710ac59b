"""The robust learner on the twin (ICO_exp_robust): per-episode draws of the twin's plant and
servo, their physics, their log records, and the rig's refusal of a training it cannot run."""

import math

import numpy as np
import pytest

from acrolearn.config.errors import ConfigError
from acrolearn.config.rig import learn_config, load_settings
from acrolearn.dynamics.actuators import AMAX, VMAX
from acrolearn.rig.hal.devices import open_devices
from acrolearn.rig.runtime import RigRuntime, check_learnable
from acrolearn.rig.steplog import LOG_NAME, read_log
from acrolearn.rig.study import experiment_config, experiment_settings, load_study
from acrolearn.rig.twin import TwinDraw, episode_draw, plant_overrides

RANGES = {"learner.random_m2": 0.2, "learner.random_d1_min": 0.25, "learner.random_d1_max": 2.5,
          "learner.random_servo": 0.2, "learner.random_delay_ms": 30.0}
GENERAL = {"learner.elbow_cells": 12, "learner.elbow_memory": "direction", "learner.hold_steps": 1,
           "learner.explore_decisions": 10, "learner.evaluation": "iterative", "learner.tol": 0.01}


def config(**over):
    rs = load_settings()
    return rs, learn_config(rs, {"run.episode_seconds": 3.0, "task.metric_after_s": 1.5, **GENERAL, **over})


def test_draws_lie_in_the_ranges_are_the_episodes_own_and_leave_the_runs_stream_alone():
    _, cfg = config(**RANGES)
    draws = [episode_draw(cfg, 3, k) for k in range(1, 201)]
    m2 = np.array([d.m2_scale for d in draws])
    d1 = np.array([d.d1_scale for d in draws])
    sv = np.array([d.servo_scale for d in draws])
    de = np.array([d.delay_s for d in draws])
    assert m2.min() >= 0.8 and m2.max() <= 1.2 and m2.min() < 0.85 and m2.max() > 1.15
    assert d1.min() >= 0.25 and d1.max() <= 2.5 and d1.min() < 0.5 and d1.max() > 2.2
    assert sv.min() >= 0.8 and sv.max() <= 1.2
    assert de.min() >= 0.0 and de.max() <= 0.030 and de.max() > 0.027  # any time, not whole 0.1 s steps
    assert episode_draw(cfg, 3, 7) == draws[6]  # a resumed run draws what one run in one go draws
    assert episode_draw(cfg, 4, 7) != draws[6]
    rng = np.random.default_rng([3, 7])
    before = rng.random()
    episode_draw(cfg, 3, 7)
    assert np.random.default_rng([3, 7]).random() == before
    _, off = config()
    assert not off.learner.randomized
    d = episode_draw(off, 3, 7)  # every range empty: the settings' own twin
    assert (d.m2_scale, d.d1_scale, d.servo_scale, d.delay_s) == (1.0, 1.0, 1.0, 0.0)


def test_a_rig_plants_link_2_keeps_its_centre_of_mass_and_scales_its_inertia():
    _, cfg = config()
    p0 = cfg.plant_params
    p1 = cfg.with_overrides(plant_overrides(cfg, 1.2, 2.0)).plant_params
    assert p1.m2 == pytest.approx(1.2 * p0.m2) and p1.J2 == pytest.approx(1.2 * p0.J2)
    assert p1.lc2 == pytest.approx(p0.lc2) and p1.d1 == pytest.approx(2.0 * p0.d1)
    assert (p1.m1, p1.J1, p1.l1, p1.l2) == (p0.m1, p0.J1, p0.l1, p0.l2)


def test_redraw_changes_the_twins_physics_and_none_restores_it_bit_for_bit():
    rs, cfg = config(**RANGES)
    twin = open_devices(rs, "twin", cfg).twin
    P0, A0 = twin.plant.P.copy(), twin.plant.A.copy()
    twin.redraw(TwinDraw(1.1, 2.0, 0.8, 0.025))
    P1, A1 = twin.plant.P, twin.plant.A
    pp = cfg.with_overrides(plant_overrides(cfg, 1.1, 2.0)).plant_params
    assert not np.array_equal(P0, P1)
    assert A1[VMAX] == pytest.approx(0.8 * A0[VMAX]) and A1[AMAX] == pytest.approx(0.8 * A0[AMAX])
    assert twin.extra_latency == 0.025 and pp.d1 == pytest.approx(2.0 * cfg.plant_params.d1)
    twin.redraw(None)
    assert np.array_equal(twin.plant.P, P0) and np.array_equal(twin.plant.A, A0) and twin.extra_latency == 0.0


def _elbow_moves_at(rs, cfg, draw):
    """Time [s] from a setpoint step to the elbow's first movement, on a twin under ``draw``."""
    d = open_devices(rs, "twin", cfg)
    tw = d.twin
    tw.redraw(draw)
    u0 = tw.plant.u
    t0 = d.clock.now()
    d.servo.set_angle(u0 + math.radians(20.0))
    for _ in range(200):
        d.clock.advance(0.001)
        tw.advance_to(d.clock.now())
        if abs(tw.plant.u - u0) > 1e-9:
            return d.clock.now() - t0
    raise AssertionError("the elbow never moved")


def test_the_drawn_delay_adds_to_the_twins_latency():
    rs, cfg = config(**RANGES)
    base = _elbow_moves_at(rs, cfg, None)
    late = _elbow_moves_at(rs, cfg, TwinDraw(1.0, 1.0, 1.0, 0.030))
    assert late - base == pytest.approx(0.030, abs=0.011)  # one physics step (10 ms) of resolution


def test_a_randomised_twin_run_logs_each_episodes_draw_and_ends_on_the_settings_plant(tmp_path):
    rs, cfg = config(**RANGES, **{"run.episodes": 2})
    d = open_devices(rs, "twin", cfg)
    rt = RigRuntime(rs, cfg, d, out=tmp_path, seed=5)
    P0 = d.twin.plant.P.copy()
    rt.learn(2)
    eps = [r for r in read_log(tmp_path / LOG_NAME) if r["type"] == "episode"]
    for k, e in enumerate(eps, start=1):
        want = episode_draw(cfg, 5, k).record()
        assert {key: e[key] for key in want} == pytest.approx(want, abs=1e-6)
    assert eps[0]["twin_m2_scale"] != eps[1]["twin_m2_scale"]
    assert np.array_equal(d.twin.plant.P, P0) and d.twin.extra_latency == 0.0


def test_the_paper_learner_on_the_twin_draws_nothing(tmp_path):
    rs = load_settings()
    cfg = learn_config(rs, {"run.episode_seconds": 2.0, "task.metric_after_s": 1.0, "run.episodes": 1})
    rt = RigRuntime(rs, cfg, open_devices(rs, "twin", cfg), out=tmp_path)
    rt.learn(1)
    ep = next(r for r in read_log(tmp_path / LOG_NAME) if r["type"] == "episode")
    assert not any(k.startswith("twin_") for k in ep)


def test_a_rig_refuses_randomised_training_before_its_devices_open(tmp_path, capsys, monkeypatch):
    _, cfg = config(**RANGES)
    with pytest.raises(ConfigError, match=r"^learner\.random_\*: .*only the twin"):
        check_learnable(cfg, twin=False)
    check_learnable(cfg, twin=True)
    from acrolearn.cli import main

    monkeypatch.chdir(tmp_path)
    code = main(["rig", "learn", "--device", "pi", "--out", "r", "--set", "learn.set.learner.random_delay_ms=30"])
    so, se = capsys.readouterr()
    assert code == 2 and se.count("\n") == 1 and "learner.random_*" in se and "--device twin" in se, se
    assert so == "" and list(tmp_path.iterdir()) == []


def test_the_ico_exp_robust_preset_is_the_general_preset_with_ico_robusts_ranges():
    st = load_study()
    rob, gen = st.experiments["ICO_exp_robust"], st.experiments["ICO_exp_general"]
    assert {k: v for k, v in rob.set.items() if k not in gen.set} == {f"learn.set.{k}": v for k, v in RANGES.items()}
    assert all(rob.set[k] == v for k, v in gen.set.items())
    cfg = experiment_config(rob, experiment_settings(rob))
    assert cfg.learner.randomized and cfg.name == "ICO_exp_robust"
    from acrolearn.config.presets import load_preset

    robust = load_preset("ico-robust").learner
    for k in RANGES:
        f = k.split(".")[1]
        assert getattr(cfg.learner, f) == getattr(robust, f)
