"""Robust training: domain randomisation of m2, d1, the servo speed and the actuation delay per
training episode (learner.random_*), its draws, the delay in the compiled kernel, and bad ranges."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from acrolearn.cli import main
from acrolearn.config.errors import ConfigError
from acrolearn.config.presets import load_preset
from acrolearn.dynamics.actuators import USTART
from acrolearn.learning.domain import Domains
from acrolearn.learning.kernel import (
    REC_FIELDS,
    S_DELAY,
    S_DELAY_BUF,
    STATE_SIZE,
    STATS_SIZE,
    Compiled,
    run_steps,
)
from acrolearn.sim.closedloop import Plant

RANGES = {"learner.random_m2": 0.2, "learner.random_d1_min": 0.25, "learner.random_d1_max": 2.5,
          "learner.random_servo": 0.2, "learner.random_delay_ms": 30.0}


def _inputs(c, B, n, seed=0):
    """A batch's kernel inputs for n steps from rest: states, raw draws, logs, records, statistics."""
    states = np.zeros((B, STATE_SIZE))
    states[:, :5] = (0.1, 0.0, c.A[USTART], 0.0, c.A[USTART])
    states[:, 10] = 1.0
    raw = np.random.default_rng(seed).integers(0, 2**63, size=(B, (n + 1) // 2), dtype=np.int64).astype(np.uint64)
    logs = tuple(np.zeros((B, n), dtype=np.int64) for _ in range(3)) + (np.zeros((B, n)),)
    return states, raw, logs, np.zeros((B, n + 1, len(REC_FIELDS))), np.zeros((B, STATS_SIZE)), np.zeros(B, np.int64)


def test_off_by_default_and_the_paper_presets_draw_nothing():
    for p in ("ico", "ico-physical"):
        cfg = load_preset(p)
        assert not cfg.learner.randomized and not Domains(cfg, [0]).on
    assert load_preset("ico-robust").learner.randomized


def test_draws_are_in_range_reproducible_and_apart_from_the_runs_stream():
    cfg = load_preset("ico-physical", RANGES)
    a, b = Domains(cfg, [0, 3]), Domains(cfg, [3])
    draws = [a.draw(1) for _ in range(200)]
    assert draws == [b.draw(0) for _ in range(200)]  # run 3's draws whatever its batch
    m2, d1 = cfg.plant_params.m2, cfg.plant_params.d1
    assert all(0.8 * m2 <= d.m2 <= 1.2 * m2 and 0.25 * d1 <= d.d1 <= 2.5 * d1 for d in draws)
    assert all(0.8 <= d.servo_speed <= 1.2 and 0 <= d.delay_steps <= 3 for d in draws)
    assert {d.delay_steps for d in draws} == {0, 1, 2, 3}
    assert len({d.m2 for d in draws}) == 200
    # the draws do not consume the run's own generator (exploration, starts)
    assert a.rngs[1].random() != np.random.default_rng(cfg.run.seed + 3).random()
    pcfg = a.config_of(draws[0])
    assert pcfg.plant.m2 == draws[0].m2 and pcfg.actuator.servo_speed == draws[0].servo_speed


def test_compiled_and_plain_python_kernels_agree_on_drawn_plants():
    cfg = load_preset("ico-physical", {**RANGES, "run.episode_seconds": 1.0})
    c = Compiled.from_config(cfg)
    n, B = cfg.run.steps_per_episode, 2
    out = []
    for step in (run_steps, run_steps.py_func):
        dom = Domains(cfg, [0, 1])
        states, raw, logs, rec, stats, ntr = _inputs(c, B, n)
        draws = dom.start_episode(states)
        pol = np.random.default_rng(1).integers(0, 2, size=(B, c.n_states))
        nrec = dom.run_steps(c, pol, 0.3, states, raw, 0, n, logs, 1, rec, 0, stats, cfg.learner.gamma, n, ntr,
                             step=step)
        out.append((draws, nrec, states, logs, rec, stats, ntr))
    (d0, n0, *a), (d1, n1, *b) = out
    assert d0 == d1 and n0 == n1 == n
    assert {d.delay_steps for d in d0} != {0}  # a delay is exercised
    for x, y in zip(a, b, strict=True):
        for xx, yy in zip(x if isinstance(x, tuple) else (x,), y if isinstance(y, tuple) else (y,), strict=True):
            np.testing.assert_allclose(xx, yy, rtol=0, atol=1e-9)


def test_the_kernels_delay_is_the_sweeps():
    """A kernel episode with a delay of 3 steps against closedloop.Plant stepped by the same actions
    through a queue of 3 setpoints, as robustness.Perturbed delays a controller's commands."""
    cfg = load_preset("ico", {"actuator.model": "physical", "run.episode_seconds": 2.0})
    c = Compiled.from_config(cfg)
    n, d = cfg.run.steps_per_episode, 3
    acts = np.random.default_rng(2).integers(0, 2, size=n)
    bits = np.floor((acts + 0.5) / 2 * 2.0**32).astype(np.uint64)  # eps = 1: step t's uniform picks acts[t]
    states, raw, logs, rec, stats, ntr = _inputs(c, 1, n)
    raw[0] = 0
    raw[0, : (n + 1) // 2] = bits[0::2] << np.uint64(32)
    raw[0, : n // 2] |= bits[1::2]
    states[0, S_DELAY] = d
    states[0, S_DELAY_BUF:S_DELAY_BUF + d] = c.A[USTART]
    run_steps(c.P, c.A, c.G, c.T, c.actions, np.zeros((1, c.n_states), np.int64), 1.0, states, raw, 0, n, *logs,
              1, rec, 0, stats, c.E, cfg.learner.gamma, n, ntr)
    np.testing.assert_array_equal(logs[1][0], acts)
    plant = Plant(cfg)
    plant.reset(0.1, 0.0)
    q = deque([plant.c] * d)
    for t, a in enumerate(acts):
        q.append(plant.setpoint_after(int(a) + 1))
        plant.step(q.popleft())
        assert rec[0, t, 3] == pytest.approx(plant.u, abs=1e-12), t
        assert rec[0, t, 1] == pytest.approx(plant.theta, abs=1e-6), t


@pytest.mark.parametrize("item,field", [
    ("learner.random_d1_min=3", "learner.random_d1_min"),  # above random_d1_max = 1
    ("learner.random_delay_ms=500", "learner.random_delay_ms"),  # 50 steps > MAX_DELAY_STEPS
    ("learner.random_m2=1.5", "learner.random_m2"),
])
def test_bad_ranges_are_refused_with_one_line(item, field, tmp_path, capsys):
    with pytest.raises(ConfigError, match=field):
        load_preset("ico-physical", {item.split("=")[0]: float(item.split("=")[1])})
    out = tmp_path / "o"
    assert main(["train", "--preset", "ico-physical", "--episodes", "1", "--quiet", "--out", str(out),
                 "--set", item]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and not out.exists()


def test_a_too_long_delay_is_refused_naming_the_allowed_maximum_once():
    # the message named the limit twice ("MAX_DELAY_STEPS, the kernel's delay buffer = 16 control steps
    # (MAX_DELAY_STEPS, the kernel's delay buffer = 16) = 160 ms")
    with pytest.raises(ConfigError) as e:
        load_preset("ico-physical", {"learner.random_delay_ms": 1000.0})
    assert str(e.value) == ("learner.random_delay_ms: must round to at most 16 control steps of dt = 0.01 s "
                            "(160 ms; limit MAX_DELAY_STEPS, the kernel's delay buffer), got 1000")


def test_a_randomised_training_records_its_draws():
    cfg = load_preset("ico-physical", {**RANGES, "run.episodes": 2, "run.episode_seconds": 2.0})
    from acrolearn.learning.train import train_batch

    r = train_batch(cfg, [0])[0]
    dom = Domains(cfg, [0])
    want = [dom.draw(0) for _ in range(2)]
    assert list(r.episodes["plant_m2"]) == [d.m2 for d in want]
    assert list(r.episodes["delay_steps"]) == [d.delay_steps for d in want]
    assert np.isfinite(r.episodes["mean_reward"]).all()
