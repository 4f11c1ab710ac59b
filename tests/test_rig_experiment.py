"""The experimental study on the twin: presets, a_idle, the swing-up / hold split, `reproduce experiment`."""

import json
import math
import tomllib

import numpy as np
import pytest

from acrolearn.analysis import rig_curves as curves
from acrolearn.cli import main
from acrolearn.config.errors import ConfigError
from acrolearn.config.schema import ActuatorParams
from acrolearn.dynamics.actuators import action_codes, actuator_array, apply_action
from acrolearn.rig.experiment import (
    experiment_config,
    experiment_settings,
    load_study,
    paper_curve,
    parse_only,
    run_job,
)

# the paper's Table "Examined Acrobot configurations" and the combined setup after it
PAPER_STATES = {"ICO_exp": 1441, "C_fine": 1801, "C_coarse": 721, "C_idle": 1441, "C_long": 1441, "C_mass": 1441,
                "C_coarse_long": 721, "C_coarse_long_idle": 721}
SHORT = ["--set", "learn.set.run.episode_seconds=6.0", "--set", "learn.set.task.metric_after_s=3.0"]


def test_presets_load_with_the_papers_state_counts():
    st = load_study()
    # the paper's eight, then ICO_exp_general (tests/test_rig_general.py) and ICO_exp_robust (test_rig_robust.py)
    assert st.names == list(PAPER_STATES) + ["ICO_exp_general", "ICO_exp_robust"] and st.runs == 2
    cfgs = {}
    for n, exp in ((n, st.experiments[n]) for n in PAPER_STATES):
        cfg = experiment_config(exp, experiment_settings(exp))
        assert cfg.grid.grid_states == exp.states == PAPER_STATES[n], n
        cfgs[n] = cfg
    ico = cfgs["ICO_exp"]
    assert (ico.grid.dtheta_deg, ico.grid.dthetad, ico.actuator.actions) == (10.0, 0.25, ("a1", "a2"))
    assert (ico.run.dt, ico.run.episode_seconds, ico.run.episodes, ico.task.c_exp, ico.task.target) == \
        (0.1, 40.0, 100, 7.06, 4.4)
    assert (cfgs["C_fine"].grid.n_theta, cfgs["C_fine"].grid.n_thetad) == (36, 50)
    assert (cfgs["C_coarse"].grid.n_theta, cfgs["C_coarse"].grid.n_thetad) == (18, 40)
    assert cfgs["C_idle"].actuator.actions == ("a1", "a2", "a3")
    assert cfgs["C_long"].run.episode_seconds == 80.0 and cfgs["C_long"].run.episodes == 100
    assert cfgs["C_mass"].plant.m_p == 0.076 and cfgs["C_mass"].plant_params.m2 == pytest.approx(0.118)
    assert cfgs["C_coarse_long"].actuator.actions == ("a1", "a2") and cfgs["C_coarse_long"].run.episode_seconds == 80
    assert cfgs["C_coarse_long_idle"].actuator.actions == ("a1", "a2", "a3")
    for n, exp in ((n, st.experiments[n]) for n in PAPER_STATES):  # all but the preset's own change is ICO_exp's
        c = cfgs[n]
        assert (c.actuator.angle_step_deg, c.learner.gamma, c.task.metric_after_s) == \
            (ico.actuator.angle_step_deg, ico.learner.gamma, 20.0)
        for f in exp.paper.values():
            x, y = paper_curve(f)
            assert x.size == y.size > 40
    x, y = paper_curve(st.experiments["ICO_exp"].paper["energy_mean"])
    assert x[-1] == 100 and y[-1] == pytest.approx(4.299, abs=1e-3)


def test_only_names_and_unknown_names():
    st = load_study()
    assert parse_only(st, "C_mass, ICO_exp") == ["ICO_exp", "C_mass"]
    with pytest.raises(ConfigError, match="--only: unknown experiment 'C_huge'; allowed: ICO_exp, C_fine"):
        parse_only(st, "ICO_exp,C_huge")


def test_a_idle_is_a3_and_keeps_the_elbow_where_it_is():
    assert ActuatorParams(actions=("a1", "a2", "a_idle")).actions == ("a1", "a2", "a3")
    with pytest.raises(ConfigError, match=r"actuator.actions: must be one of a1, a2, a3, a4, a5 \(a_idle = a3\)"):
        ActuatorParams(actions=("a1", "a_nope"))
    A = actuator_array(ActuatorParams(angle_step_deg=20.0), 0.1, 1)
    assert list(action_codes(ActuatorParams(actions=("a1", "a2", "a_idle")).actions)) == [1, 2, 3]
    c = math.radians(150.0)
    assert apply_action(3, c, A) == c  # the setpoint stays (a1 / a2 move it)
    assert apply_action(1, c, A) == pytest.approx(math.radians(130.0))

    # on the twin: after a step the elbow comes to rest at the setpoint and a_idle keeps it there
    from acrolearn.config.rig import learn_config, load_settings
    from acrolearn.rig.hal.devices import open_devices

    rs = load_settings(overrides={"learn.set.actuator.actions": ["a1", "a2", "a_idle"]})
    cfg = learn_config(rs)
    d = open_devices(rs, "twin", cfg)
    A = actuator_array(cfg.actuator, cfg.run.dt, cfg.run.substeps)
    c = apply_action(2, d.servo.map.neutral, A)  # a2: + the angle step
    d.servo.set_angle(c)
    us = []
    for k in range(6):
        if k >= 2:
            c = apply_action(int(action_codes(cfg.actuator.actions)[2]), c, A)  # a_idle
            d.servo.set_angle(c)
        d.clock.sleep(cfg.run.dt)
        d.twin.advance_to(d.clock.now())
        us.append(d.twin.truth()["u"])
    assert us[1] == pytest.approx(math.pi + math.radians(cfg.actuator.angle_step_deg), abs=2e-3)
    assert max(abs(u - us[1]) for u in us[1:]) < 1e-9 and d.twin.truth()["u_d"] == 0.0


def _episode(ep, seconds, dt, f):
    t = np.round(np.arange(1, int(round(seconds / dt)) + 1) * dt, 3)
    return np.full(t.size, ep), t, f(t)


def test_split_means_on_synthetic_episodes():
    # episode 1: 40 s, reward -4 in (0, 20] s and -1 after; episode 2: 80 s (C_long), -2 then -t/80
    e1, t1, r1 = _episode(1, 40.0, 0.1, lambda t: np.where(t <= 20.0, -4.0, -1.0))
    e2, t2, r2 = _episode(2, 80.0, 0.1, lambda t: np.where(t <= 20.0, -2.0, -t / 80.0))
    ep, t, r = np.r_[e1, e2], np.r_[t1, t2], np.r_[r1, r2]
    eps, sw, ho = curves.split_means(ep, t, r, 20.0)
    assert list(eps) == [1, 2]
    assert sw == pytest.approx([-4.0, -2.0], abs=1e-12)
    hold2 = -np.arange(201, 801) * 0.1 / 80.0  # steps ending at 20.1 .. 80.0 s
    assert ho == pytest.approx([-1.0, hold2.mean()], abs=1e-12)
    # the step ending at 20.0 s is the last swing-up step: 200 + 200 steps in a 40 s episode
    m = (ep == 1)
    assert np.sum(t[m] <= 20.0 + 1e-9) == 200
    # a hold window that stops at 40 s (the ICO_exp split applied to the 80 s episode)
    _, _, ho40 = curves.split_means(ep, t, r, 20.0, 40.0)
    assert ho40[1] == pytest.approx(-np.arange(201, 401).mean() * 0.1 / 80.0)
    # empty windows are NaN, bad windows raise
    _, (w,) = curves.window_means(ep, t, r, [(50.0, 60.0)])
    assert math.isnan(w[0]) and w[1] == pytest.approx(-np.arange(501, 601).mean() * 0.1 / 80.0)
    with pytest.raises(ValueError, match="must be after"):
        curves.split_means(ep, t, r, 20.0, 10.0)
    with pytest.raises(ValueError, match="one length"):
        curves.window_means(ep, t[:-1], r, [(0, 1)])
    assert curves.first_reach([1, 2, 3], [1.0, 4.35, 4.2], 4.3) == 2
    assert curves.first_reach([1, 2], [1.0, 2.0], 4.3) is None
    assert curves.at_episodes([1, 3], [5.0, 6.0], (1, 2, 3)) == {1: 5.0, 2: None, 3: 6.0}
    from acrolearn.rig.experiment import block_means

    assert block_means(np.arange(1, 16), np.r_[np.ones(10), 3 * np.ones(5)]) == {"1-10": 1.0, "11-20": 3.0}


def test_steps_from_log_keeps_each_completed_episode_once():
    def step(ep, i, r):
        return {"type": "step", "ep": ep, "i": i, "t": round((i + 1) * 0.1, 3), "r": r, "E": -r, "power_w": None}

    recs = [{"type": "header"}, step(1, 0, -1.0), step(1, 1, -1.0), {"type": "episode", "episode": 1},
            step(2, 0, -5.0), {"type": "stop"},  # episode 2 cut short ...
            {"type": "header"}, step(2, 0, -2.0), step(2, 1, -2.0), {"type": "episode", "episode": 2},  # ... re-run
            step(3, 0, -9.0)]  # a kill in episode 3
    s = curves.steps_from_log(recs)
    assert list(s["ep"]) == [1, 1, 2, 2] and list(s["r"]) == [-1, -1, -2, -2] and np.isnan(s["power_w"]).all()
    tab = curves.episode_table(s, 0.1)
    assert list(tab["swingup_reward"]) == [-1.0, -2.0] and list(tab["hold_energy"]) == [1.0, 2.0]


def _read(capsys):
    out, err = capsys.readouterr()
    return out, err


def test_reproduce_experiment_writes_curves_figures_summary_and_db(tmp_path, capsys):
    from acrolearn.provenance import provenance
    from acrolearn.viz.figures import read_png_metadata

    out = tmp_path / "exp"
    db = tmp_path / "r.duckdb"
    stale = tmp_path / ".exp.partial"  # a stage of another command line: refused while not acrolearn's ...
    (stale / "ICO_exp" / "run-000").mkdir(parents=True)
    (stale / "plan.json").write_text("{}")
    (stale / "ICO_exp" / "run-000" / "run.json").write_text("{}")
    argv = ["reproduce", "experiment", "--only", "ICO_exp", "--runs", "1", "--episodes", "2", "--out", str(out)]
    assert main(argv) == 2
    assert "was not written by `acrolearn reproduce experiment`" in capsys.readouterr().err
    assert (stale / "ICO_exp" / "run-000" / "run.json").read_text() == "{}" and not out.exists()
    from acrolearn.outputs import write_manifest

    write_manifest(stale, "reproduce experiment", extra={"stage": True})  # ... replaced, not mixed in, when it is
    code = main(["reproduce", "experiment", "--only", "ICO_exp", "--runs", "1", "--episodes", "2", "--out", str(out),
                 "--workers", "1", "--db", str(db), *SHORT])
    so, se = _read(capsys)
    assert code == 0, se
    assert "[ICO_exp run 1/1] episode 2/2" in se and "ICO_exp" in so
    assert not (tmp_path / ".exp.partial").exists()
    s = json.loads((out / "summary.json").read_text())
    assert s["git_commit"] == provenance()["git_commit"] and s["acrolearn_version"]
    e = s["experiments"]["ICO_exp"]
    assert (e["states"], e["paper_states"], e["runs"], e["episodes"], e["swingup_s"], e["hold_s"]) == \
        (1441, 1441, 1, 2, [0.0, 3.0], [3.0, 6.0])
    assert e["paper"]["swingup"]["at"]["1"] == -19.36 and s["wall_seconds"] > 0
    # the split computed from the log is the runtime's own per-episode split
    run = json.loads((out / "ICO_exp" / "run-000" / "run.json").read_text())
    assert run["swingup_reward"] == pytest.approx(run["runtime_swing_reward"], abs=1e-5)
    assert run["hold_reward"] == pytest.approx(run["runtime_hold_reward"], abs=1e-5)
    recs = curves.read_steps(out / "ICO_exp" / "run-000" / "steps.jsonl.gz")
    assert sum(r["type"] == "step" for r in recs) == 2 * 60
    rows = (out / "ICO_exp" / "episodes.csv").read_text().splitlines()
    assert rows[0].startswith("experiment,run,seed,episode,swingup_reward,hold_reward") and len(rows) == 3
    conf = tomllib.loads((out / "ICO_exp" / "config.toml").read_text())
    assert conf["provenance"]["git_commit"] == s["git_commit"] and conf["learn_config"]["grid"]["dthetad"] == 0.25
    assert conf["rig_settings"]["servo"]["speed_dps"] == 333.0
    for f in ("configurations_swingup", "configurations_hold", "combined_swingup", "combined_hold", "energy_ICO_exp"):
        assert (out / "figures" / f"{f}.svg").stat().st_size > 1000
        md = read_png_metadata(out / "figures" / f"{f}.png")
        assert json.loads(md["Description"])["git_commit"] == s["git_commit"]
    assert len(s["figures"]) == 10
    import duckdb

    con = duckdb.connect(str(db), read_only=True)
    got = con.execute("SELECT experiment, run, episode, swingup_reward, hold_end_s FROM experiments ORDER BY episode"
                      ).fetchall()
    n_cfg = con.execute("SELECT count(*) FROM configurations c JOIN experiments e USING (config_id)").fetchone()[0]
    con.close()
    assert [g[:3] for g in got] == [("ICO_exp", 0, 1), ("ICO_exp", 0, 2)] and got[0][4] == 6.0 and n_cfg == 2
    assert got[0][3] == pytest.approx(run["swingup_reward"][0])
    # a finished run folder is reused as it is (resume): run.json, not run again
    from acrolearn.rig.experiment import jobs_for, plan

    st = load_study()
    p = plan(st, ["ICO_exp"], 1, 2, 0, None, {"learn.set.run.episode_seconds": 6.0,
                                              "learn.set.task.metric_after_s": 3.0})
    (job,) = jobs_for(st, p, out, echo=False)
    (out / "ICO_exp" / "run-000" / "model.npz").unlink()  # running again would start from scratch
    assert run_job(job) == run
    # a second run into a non-empty folder is refused
    code = main(["reproduce", "experiment", "--only", "ICO_exp", "--runs", "1", "--episodes", "1", "--out", str(out)])
    so, se = _read(capsys)
    assert code == 2 and "--out:" in se and "pass --overwrite" in se and se.count("\n") == 1


@pytest.mark.parametrize("argv,msg", [
    (["--only", "ICO_exp,C_huge"], "acrolearn: error: --only: unknown experiment 'C_huge'; allowed: ICO_exp, C_fine, "
                                   "C_coarse, C_idle, C_long, C_mass, C_coarse_long, C_coarse_long_idle"),
    (["--runs", "0"], "--runs: must be an integer in [1, 1000] (limit MAX_EXPERIMENT_RUNS), got 0"),
    (["--episodes", "0"], "--episodes: must be an integer in [1, 1000000]"),
    (["--workers", "0"], "--workers: must be an integer in [1, 4096]"),
    (["--set", "learn.set.grid.dtheta_deg=7"], "grid.dtheta_deg: must divide 360 deg"),
    (["--set", "learn.set.grid.dthetad=0.5"], "experiment ICO_exp: the grid gives 721 states, the paper's table 1441"),
    (["--set", "learn.set.task.metric_after_s=50"], "task.metric_after_s: the swing-up / hold split must lie inside"),
    (["--set", "servo.nope=1"], "servo.nope: unknown setting"),
    (["--config", "/nonexistent/rig.toml"], "--config: cannot read"),
])
def test_bad_input_one_line_exit_2_nothing_written(argv, msg, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = main(["reproduce", "experiment", "--out", "x", "--db", "r.duckdb", *argv])
    so, se = _read(capsys)
    assert code == 2 and msg in se and se.count("\n") == 1 and so == ""
    assert list(tmp_path.iterdir()) == []


def test_figure_functions_check_their_input():
    from acrolearn.viz import rig as F

    with pytest.raises(ValueError, match="phase must be one of"):
        F.phase_curves({"a": ([1], [[1.0]])}, "spin")
    with pytest.raises(ValueError, match="2 episodes but curves have 3 columns"):
        F.energy_band([1, 2], [[1.0, 2.0, 3.0]], 4.4)
    fig = F.phase_curves({"ICO_exp": (np.arange(1, 4), np.ones((2, 3)))}, "hold",
                         reference={"ICO_exp": paper_curve("exp_hold_ico.csv")}, smooth=2)
    assert len(fig.axes[0].lines) == 4  # raw mean, its moving average, the paper's curve, the zero line
