"""Adaptation: counts that forget (learner.forget_episodes), training resumed on a changed plant,
and the recovery time K of experiments/adaptation.py."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from acrolearn._jit import JIT_ENABLED, py_func
from acrolearn.cli import main
from acrolearn.config.errors import ConfigError
from acrolearn.config.identity import config_id
from acrolearn.config.presets import load_preset
from acrolearn.experiments.adaptation import check_changes, recovery, recovery_episode
from acrolearn.learning.forgetting import decay_counts, forget_factor
from acrolearn.learning.model import TabularModel
from acrolearn.learning.train import train, train_batch

SHORT = {"run.episodes": 3, "run.episode_seconds": 4.0}

SCRIPT = textwrap.dedent("""
    import sys, json, numpy as np
    from acrolearn import _jit
    from acrolearn.learning.train import train_batch
    from acrolearn.config.presets import load_preset
    res = train_batch(load_preset("ico", json.loads(sys.argv[1])), [0])
    out = {}
    for r in res:
        out[f"lc{r.run}"] = r.episodes["mean_reward"]
        for k in ("cnt", "nsa", "rsum", "v", "policy"):
            out[f"{k}{r.run}"] = getattr(r.model, k)
    np.savez(sys.argv[2], jit=np.array(_jit.JIT_ENABLED), **out)
""")


def test_forgetting_is_off_by_default_and_keeps_every_config_id():
    cfg = load_preset("ico-physical")
    assert cfg.learner.forget_episodes == 0.0 and forget_factor(0.0) == 1.0
    assert config_id(cfg.with_overrides({"learner.forget_episodes": 0.0})) == config_id(cfg)
    assert config_id(load_preset("ico-adaptive")) != config_id(cfg)
    m = TabularModel(4, 2)
    assert m.cnt.dtype == np.int32 and m.nsa.dtype == np.int64 and not m.weighted  # the paper's counts


@pytest.mark.parametrize("bad", [-1.0, float("nan"), "x", 1e-9, 0.001])
def test_a_bad_time_constant_is_refused_naming_the_field(bad):
    # 1e-9, 0.001: exp(-1/tau) underflows to 0, which the model's forget() refuses mid-training
    with pytest.raises(ConfigError, match="forget_episodes"):
        load_preset("ico", {"learner.forget_episodes": bad})


def test_the_shortest_time_constant_trains():
    from acrolearn.config.learner import MIN_FORGET_EPISODES

    cfg = load_preset("ico", {**SHORT, "run.runs": 1, "run.episode_seconds": 1.0,
                              "learner.forget_episodes": MIN_FORGET_EPISODES})
    (res,) = train(cfg, workers=1)
    assert res.model.weighted and np.isfinite(res.episodes["mean_reward"]).all()


def test_decay_scales_every_count_and_empties_rows_below_the_floor():
    rng = np.random.default_rng(0)
    for f in (decay_counts, py_func(decay_counts)):
        cnt = rng.random((6, 3)) * 5
        succ = rng.integers(0, 4, (6, 3)).astype(np.int32)
        nk = np.array([3, 2, 0, 3, 1, 3], dtype=np.int32)
        nsa = cnt.sum(axis=1) * (nk > 0)
        nsa[3] = 1e-3  # falls below the floor
        rsum = -rng.random(6)
        c0, n0, r0 = cnt.copy(), nsa.copy(), rsum.copy()
        assert f(succ, cnt, nk, nsa, rsum, 0.5, 1e-2) == 1
        keep = np.array([1, 1, 0, 0, 1, 1], bool)
        np.testing.assert_array_equal(nsa[keep], n0[keep] * 0.5)
        np.testing.assert_array_equal(rsum[keep], r0[keep] * 0.5)
        np.testing.assert_array_equal(cnt[0], c0[0] * 0.5)
        assert nk[3] == 0 and nsa[3] == 0 and rsum[3] == 0 and (succ[3] == -1).all() and (cnt[3] == 0).all()
    with pytest.raises(ValueError, match="integer counts"):
        TabularModel(4, 2).forget(0.5)


@pytest.mark.skipif(not JIT_ENABLED, reason="compares the compiled path with the plain-Python one")
def test_forgetting_compiled_and_plain_python_paths_agree(tmp_path):
    over = {**SHORT, "run.episode_seconds": 2.0, "learner.forget_episodes": 2.0}
    path = tmp_path / "py.npz"
    env = dict(os.environ, ACROLEARN_DISABLE_JIT="1")
    subprocess.run([sys.executable, "-c", SCRIPT, json.dumps(over), str(path)], check=True, env=env)
    py = dict(np.load(path))
    assert not py["jit"]
    for r in train_batch(load_preset("ico", over), [0]):
        assert r.model.weighted and r.model.nsa.max() < 3 * 200  # decayed: below the steps of 3 episodes
        np.testing.assert_allclose(py[f"lc{r.run}"], r.episodes["mean_reward"], rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(py[f"policy{r.run}"], r.model.policy)
        for k in ("cnt", "nsa", "rsum", "v"):
            np.testing.assert_allclose(py[f"{k}{r.run}"], getattr(r.model, k), rtol=1e-9, atol=1e-9, err_msg=k)


def test_training_resumed_equals_training_in_one_go_and_goes_on_on_a_changed_plant():
    cfg = load_preset("ico-adaptive", {**SHORT, "run.episode_seconds": 2.0})
    one = train_batch(cfg, [0, 1])
    first = train_batch(cfg.with_overrides({"run.episodes": 1}), [0, 1])
    second = train_batch(cfg.with_overrides({"run.episodes": 2}), [0, 1], resume=first)
    for a, b in zip(one, second, strict=True):
        np.testing.assert_array_equal(b.episodes["episode"], [2, 3])
        np.testing.assert_array_equal(a.episodes["mean_reward"][1:], b.episodes["mean_reward"])
        np.testing.assert_array_equal(a.model.cnt, b.model.cnt)
        np.testing.assert_array_equal(a.model.policy, b.model.policy)
    assert first[0].model.nsa.sum() < second[0].model.nsa.sum()  # resume trained a copy
    changed = train_batch(cfg.with_overrides({"run.episodes": 2, "plant.m2": 1.5}), [0, 1], resume=first)
    assert not np.array_equal(changed[0].episodes["mean_reward"], second[0].episodes["mean_reward"])
    with pytest.raises(ValueError, match="does not fit"):  # integer counts resumed by a forgetting learner
        train_batch(cfg, [0], resume=train_batch(load_preset("ico-physical", {**SHORT, "run.episodes": 1}), [0]))


def test_a_resumed_randomised_training_draws_on_where_it_stopped():
    """Domain randomisation and forgetting together: two parts draw the plants one training in one
    go draws (the draws of the episodes done are replayed, not started again)."""
    cfg = load_preset("ico-robust", {**SHORT, "run.episode_seconds": 2.0, "learner.forget_episodes": 5.0})
    one = train_batch(cfg, [0, 1])
    first = train_batch(cfg.with_overrides({"run.episodes": 1}), [0, 1])
    second = train_batch(cfg.with_overrides({"run.episodes": 2}), [0, 1], resume=first)
    for a, b in zip(one, second, strict=True):
        for k in ("plant_m2", "plant_d1", "servo_speed", "delay_steps", "mean_reward"):
            np.testing.assert_array_equal(a.episodes[k][1:], b.episodes[k], err_msg=k)
        assert len(set(a.episodes["plant_m2"])) == 3  # every episode drew a plant of its own
        np.testing.assert_array_equal(a.model.cnt, b.model.cnt)


def test_a_delay_change_trains_with_that_fixed_delay():
    """The adaptation's delay (30 ms) is training's fixed delay: every episode delays by 3 steps at
    dt = 10 ms; the other draws stay at the nominal plant; min > max is one line naming the field."""
    from acrolearn.config.errors import ConfigError
    from acrolearn.experiments.adaptation import changed_config

    cfg = load_preset("ico-physical", {**SHORT, "run.episode_seconds": 2.0})
    (r,) = train_batch(changed_config(cfg, "delay", 30.0), [0])
    np.testing.assert_array_equal(r.episodes["delay_steps"], [3, 3, 3])
    np.testing.assert_array_equal(r.episodes["plant_m2"], [cfg.plant_params.m2] * 3)
    (n,) = train_batch(cfg, [0])
    assert not np.array_equal(n.episodes["mean_reward"], r.episodes["mean_reward"])  # the delay acts
    with pytest.raises(ConfigError, match="learner.random_delay_min_ms"):
        cfg.with_overrides({"learner.random_delay_min_ms": 40.0, "learner.random_delay_ms": 30.0})


def test_recovery_episode_of_a_synthetic_curve():
    n = 40
    ks = np.array([5, 8, 12, 20])  # each run: -3 before its own recovery episode, -0.3 from it on
    lc = np.array([np.where(np.arange(1, n + 1) < k, -3.0, -0.3) for k in ks])
    # one-episode window: the mean is within 0.2 of -0.3 only once every run has recovered
    assert recovery_episode(lc, -0.3, window=1) == 20
    # ten-episode window over the episodes after the change: at k >= 14 the window of the run that recovers
    # at 20 holds 29 - k bad episodes (the others fewer: 21 - k, ...); the mean is -0.3 - 2.7 * bad / 40,
    # >= -0.5 for bad <= 2.96: at k = 27 (2 bad), not at k = 26 (3 bad)
    m = np.array([np.convolve(x, np.ones(10), "full")[:n] / np.minimum(np.arange(1, n + 1), 10) for x in lc]).mean(0)
    want = int(np.max(np.nonzero(m < -0.5)[0])) + 2
    assert recovery_episode(lc, -0.3) == want == 27
    assert recovery_episode(lc, -0.3 + 1.0) is None  # the reference is never approached
    assert recovery_episode(lc + 10, -0.3) == 1  # above the reference from the first episode: recovered
    r = recovery(lc, [-0.3, -0.3, -0.31, -0.29])
    assert r["K"] == 27 and r["reached"] and r["ci_low"] <= 27 <= r["ci_high"] <= n + 1
    r = recovery(lc - 1, [-0.3, -0.3, -0.31, -0.29])
    assert r["K"] is None and r["ci_high"] == n + 1


#: a sweep of a few seconds (without the fix the two cases below ran it and exited 0)
QUICK_SWEEP = ["--train-episodes", "1", "--seeds", "1", "--start-set", "random", "--seconds", "1",
               "--perturbation", "m2"]


@pytest.mark.parametrize("argv, field", [
    (["--adapt", "5", "--perturbation", "noise"], "--perturbation"),
    (["--adapt", "5", "--perturbation", "bogus"], "--perturbation"),
    (["--adapt", "5", "--learner", "no-such-preset"], "--learner: unknown preset 'no-such-preset'; allowed: "),
    (["--adapt", "5", "--physical-policy", "m.npz"], "--adapt"),
    (["--adapt", "5", "--train-episodes", "3"], "--train-episodes"),
    (["--adapt", "0"], "--adapt"),
    (["--adapt", "5", "--adapt-episodes", "-1"], "--adapt-episodes"),
    # the sweep's options do nothing with --adapt: refused, not silently ignored
    (["--adapt", "5", "--seeds", "2"], "--seeds: not with --adapt"),
    (["--adapt", "5", "--seconds", "10"], "--seconds: not with --adapt"),
    (["--adapt", "5", "--last-seconds", "10"], "--last-seconds: not with --adapt"),
    (["--adapt", "5", "--start-set", "random"], "--start-set: not with --adapt"),
    # one run has no interval: refused naming the option (was "reference runs: at least 2", no option named)
    (["--adapt", "5", "--train-runs", "1"], "--train-runs: must be >= 2 with --adapt"),
    # --adapt's options without --adapt: the full sweep ran (for hours) without what was asked
    (["--adapt-episodes", "3", *QUICK_SWEEP], "--adapt-episodes: only with --adapt"),
    (["--learner", "ico", *QUICK_SWEEP], "--learner: only with --adapt"),
    # given twice: trained twice (the second replaced the first); the sweep's rows were doubled
    (["--adapt", "5", "--learner", "ico", "--learner", "ico"], "--learner: ico is given twice"),
    (["--adapt", "5", "--perturbation", "m2", "--perturbation", "m2"], "--perturbation: m2 is given twice"),
    ([*QUICK_SWEEP, "--perturbation", "m2"], "--perturbation: m2 is given twice"),
])
def test_bad_adaptation_input_is_one_line_and_exit_2(argv, field, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["robustness", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and field in err, err
    assert not out.exists()
    assert check_changes(None) == ["m2", "servo", "d1", "delay"]



def test_weighted_counts_are_saved_loaded_and_used_by_the_rig_learner(tmp_path):
    from types import SimpleNamespace

    from acrolearn.learning.modelfile import load_model, save_model
    from acrolearn.rig import modelfile as rig_modelfile

    cfg = load_preset("ico", {**SHORT, "run.episode_seconds": 1.0, "learner.forget_episodes": 2.0})
    model = train_batch(cfg, [0])[0].model
    save_model(tmp_path / "m.npz", model, cfg)
    back, _, _ = load_model(tmp_path / "m.npz", expect=cfg)
    assert back.weighted and back.cnt.dtype == np.float64
    np.testing.assert_array_equal(back.nsa, model.nsa)
    model.nsa[0] = np.nan
    save_model(tmp_path / "bad.npz", model, cfg)
    with pytest.raises(ConfigError, match="nsa holds a value that is not finite"):
        load_model(tmp_path / "bad.npz", expect=cfg)
    rt = SimpleNamespace(cfg=cfg, general=False, codes=[0, 1], n_states=cfg.grid.grid_states)
    assert rig_modelfile.new_model(rt).weighted  # the rig's learner (rig.runtime) forgets as training does


def test_robustness_adapt_trains_ten_runs_by_default(monkeypatch, tmp_path, capsys):
    # the sweep's default of one run made `robustness --adapt N` fail whatever N was
    from acrolearn.experiments import adaptation

    seen = []
    monkeypatch.setattr(adaptation, "run", lambda cfg, *a, **k: seen.append((cfg.run.runs, k)) or 1 / 0)
    with pytest.raises(ZeroDivisionError):
        main(["robustness", "--adapt", "5", "--learner", "ico", "--out", str(tmp_path / "o")])
    assert seen == [(10, {"at": 5, "after": 100, "workers": None})]


def test_robustness_adapt_writes_k_with_provenance(tmp_path, capsys):
    out = tmp_path / "adapt"
    argv = ["robustness", "--adapt", "1", "--adapt-episodes", "2", "--learner", "ico", "--train-runs", "2",
            "--perturbation", "m2", "--workers", "1", "--out", str(out)]
    assert main(argv) == 0
    assert "ico: nominal final LC30" in capsys.readouterr().out
    doc = json.loads((out / "adaptation.json").read_text())
    assert doc["acrolearn_version"] and "git_commit" in doc and (out / ".acrolearn-manifest.json").is_file()
    res = doc["learners"]["ico"]
    assert res["at"] == 1 and res["runs"] == res["reference_runs"] == 2 and list(res["changes"]) == ["m2"]
    ch = res["changes"]["m2"]
    assert np.array(ch["lc_after_runs"]).shape == (2, 2) and ch["recovery"]["horizon"] == 2
    assert ch["recovery"]["reference"] == pytest.approx(ch["reference_final_lc30"]["mean"])
    assert main(argv) == 2  # an existing output is not replaced without --overwrite
