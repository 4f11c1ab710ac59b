"""The engine: compiled vs plain-Python twins, determinism, batch and worker independence."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from acrolearn.engine import train, train_batch, train_run

from conftest import small_cfg

SCRIPT = textwrap.dedent("""
    import sys, json, numpy as np
    from acrolearn import _jit
    from acrolearn.config import load_preset
    from acrolearn.engine import train_batch
    over = json.loads(sys.argv[1])
    cfg = load_preset(over.pop("preset"), over)
    res = train_batch(cfg, [0, 1])
    out = {}
    for r in res:
        out[f"lc{r.run}"] = r.episodes["mean_reward"]
        out[f"v{r.run}"] = r.model.v
        out[f"pol{r.run}"] = r.model.policy
        for ep, rec in r.recordings.items():
            out[f"rec{r.run}_{ep}"] = rec
    np.savez(sys.argv[2], jit=np.array(_jit.JIT_ENABLED), **out)
""")


@pytest.mark.parametrize("model", ["paper", "physical"])
def test_compiled_and_plain_python_paths_agree(tmp_path, model):
    over = {"preset": "ico", "run.episodes": 3, "run.episode_seconds": 4.0, "actuator.model": model,
            "run.record_episodes": [1, 3], "run.record_every": 1}
    if model == "physical":
        over["actuator.accel_limit"] = 2000.0  # exercise the trapezoidal path too
        over["actuator.actions"] = ["a1", "a2", "a4", "a5"]
    outs = {}
    for jit in ("0", "1"):
        env = dict(os.environ, ACROLEARN_DISABLE_JIT="1" if jit == "0" else "0")
        path = tmp_path / f"out{jit}.npz"
        subprocess.run([sys.executable, "-c", SCRIPT, json.dumps(over), str(path)], check=True, env=env)
        outs[jit] = dict(np.load(path))
    assert not outs["0"]["jit"] and outs["1"]["jit"]
    for k in outs["1"]:
        if k == "jit":
            continue
        a, b = outs["0"][k], outs["1"][k]
        if k.startswith("pol"):
            np.testing.assert_array_equal(a, b)
        else:
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9, err_msg=k)


def test_same_seed_same_results():
    cfg = small_cfg()
    a = train_run(cfg, 0)
    b = train_run(cfg, 0)
    np.testing.assert_array_equal(a.episodes["mean_reward"], b.episodes["mean_reward"])
    np.testing.assert_array_equal(a.model.v, b.model.v)
    c = train_run(cfg, 1)
    assert not np.array_equal(a.episodes["mean_reward"], c.episodes["mean_reward"])


@pytest.mark.parametrize("model", ["paper", "physical"])
def test_batch_does_not_change_a_run(model):
    cfg = small_cfg(**{"actuator.model": model})
    alone = train_batch(cfg, [1])[0]
    together = {r.run: r for r in train_batch(cfg, [0, 1, 2])}[1]
    np.testing.assert_array_equal(alone.episodes["mean_reward"], together.episodes["mean_reward"])
    np.testing.assert_array_equal(alone.model.policy, together.model.policy)
    np.testing.assert_array_equal(alone.recordings[1], together.recordings[1])


def test_worker_count_does_not_change_results():
    cfg = small_cfg(**{"run.runs": 3})
    one = train(cfg, workers=1)
    two = train(cfg, workers=2, max_batch=1)
    for a, b in zip(one, two):
        assert a.run == b.run
        np.testing.assert_array_equal(a.episodes["mean_reward"], b.episodes["mean_reward"])


def test_learning_curve_columns_are_consistent():
    cfg = small_cfg(**{"task.metric_after_s": 10.0, "run.record_every": 1})
    r = train_run(cfg, 0)
    e = r.episodes
    n = cfg.run.steps_per_episode
    # every column of a recorded episode, recomputed from its per-step recording (t, theta,
    # theta_d, u, energy, reward) with the paper's energy h = theta_d^2/2 + alpha (1 - cos theta)
    # and reward -(h - 1.3 alpha)^2, or the terminal penalty at a grid exit
    alpha = cfg.plant_params.alpha
    for ep in (1, 4):
        rec = r.recordings[ep]
        i = ep - 1
        assert rec.shape == (n, 6)
        np.testing.assert_allclose(rec[:, 0], np.arange(1, n + 1) * cfg.run.dt, rtol=1e-12)
        h = 0.5 * rec[:, 2] ** 2 + alpha * (1.0 - np.cos(rec[:, 1]))
        np.testing.assert_allclose(rec[:, 4], h, rtol=1e-9, atol=1e-12)
        exit_ = np.abs(rec[:, 2]) >= cfg.grid.thetad_max
        np.testing.assert_array_equal(rec[exit_, 5], cfg.task.terminal_penalty)
        np.testing.assert_allclose(rec[~exit_, 5], -(h[~exit_] - 1.3 * alpha) ** 2, rtol=1e-9, atol=1e-12)
        assert e["grid_exits"][i] == exit_.sum()
        assert e["mean_reward"][i] == pytest.approx(rec[:, 5].mean(), rel=1e-12)
        assert e["mean_energy"][i] == pytest.approx(h.mean(), rel=1e-9)
        assert e["max_energy"][i] == pytest.approx(h.max(), rel=1e-9)
        assert e["mean_abs_thetad"][i] == pytest.approx(np.abs(rec[:, 2]).mean(), rel=1e-12)
        assert e["mean_reward_after"][i] == pytest.approx(rec[1000:, 5].mean(), rel=1e-12)
        u = np.concatenate([[np.radians(cfg.actuator.u_start_deg)], rec[:, 3]])
        assert e["elbow_travel"][i] == pytest.approx(np.abs(np.diff(u)).sum(), rel=1e-9)
    half = n // 2
    np.testing.assert_allclose(e["mean_reward"], (e["mean_reward_after"] * (n - half) + e["mean_reward_before"] * half) / n)
    assert e["episode"].tolist() == [1, 2, 3, 4]
    assert set(r.recordings) == {1, 4}


def test_an_episode_in_pieces_equals_one_piece(monkeypatch):
    """Pieces of 256 steps (the kernel re-anchors its sin/cos every 256) change nothing."""
    from acrolearn import engine

    cfg = small_cfg(**{"run.episode_seconds": 13.37, "task.terminal_penalty": -100.0})
    whole = train_batch(cfg, [0, 1])
    monkeypatch.setattr(engine, "CHUNK", 256)
    pieces = train_batch(cfg, [0, 1])
    for a, b in zip(whole, pieces):
        np.testing.assert_array_equal(a.episodes["mean_reward"], b.episodes["mean_reward"])
        np.testing.assert_array_equal(a.episodes["grid_exits"], b.episodes["grid_exits"])
        np.testing.assert_array_equal(a.model.cnt, b.model.cnt)
        np.testing.assert_array_equal(a.model.v, b.model.v)
        for ep in a.recordings:
            np.testing.assert_array_equal(a.recordings[ep], b.recordings[ep])
