"""Controllers in one loop: the target orbit, the SMC, the pumping law, the learned policy,
the comparison and rotation commands (short runs)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.special import ellipk

from acrolearn.config.errors import ConfigError
from acrolearn.config.presets import load_preset
from acrolearn.control import (
    EnergyPumping,
    SlidingMode,
    Switch,
    TabularPolicy,
    load_gains,
    metrics,
    orbit_period,
    orbit_time,
    simulate,
    target_trajectory,
)
from acrolearn.control.orbit import wrap_pi
from acrolearn.control.smc import best_setpoint
from acrolearn.sim.closedloop import Plant

ALPHA = 9.81 / 4.0


def cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "acrolearn", *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("level", [0.25, 0.75, 1.0, 1.2, 1.9])
def test_target_orbit_keeps_its_energy_and_period(level):
    H = level * ALPHA
    T = orbit_period(H, ALPHA)
    k2 = H / (2 * ALPHA)
    assert T == pytest.approx(4 * ellipk(k2) / math.sqrt(ALPHA), rel=1e-14)
    t = np.linspace(0, 10 * T, 20001)
    th, om = target_trajectory(t, H, ALPHA)
    h = 0.5 * om**2 + 2 * ALPHA * np.sin(th / 2) ** 2
    assert np.max(np.abs(h - H)) < 1e-9
    # periodic with exactly that period, and not with a shorter one
    th2, om2 = target_trajectory(t + T, H, ALPHA)
    assert np.max(np.abs(th2 - th)) < 1e-9 and np.max(np.abs(om2 - om)) < 1e-9
    th3, _ = target_trajectory(t[:2000] + T / 2, H, ALPHA)
    assert np.max(np.abs(th3 + th[:2000])) < 1e-9  # half a period later: the mirror image


def test_rotating_branch_above_the_separatrix():
    H = 3.0 * ALPHA
    T = orbit_period(H, ALPHA)
    t = np.linspace(0, 10 * T, 5001)
    th, om = target_trajectory(t, H, ALPHA)
    h = 0.5 * om**2 + 2 * ALPHA * np.sin(th / 2) ** 2
    assert np.max(np.abs(h - H)) < 1e-9
    assert th[-1] - th[0] == pytest.approx(10 * 2 * math.pi, rel=1e-9)  # one revolution per period
    assert np.all(om > 0)


@pytest.mark.parametrize("tq", [0.1, 0.3, 0.6, 0.9])
def test_orbit_time_finds_the_phase(tq):
    H = 1.0 * ALPHA
    T = orbit_period(H, ALPHA)
    th, om = target_trajectory(tq * T, H, ALPHA)
    t0 = orbit_time(float(th), float(om), H, ALPHA)
    th1, om1 = target_trajectory(t0, H, ALPHA)
    assert float(th1) == pytest.approx(float(th), abs=1e-9) and float(om1) == pytest.approx(float(om), abs=1e-9)


@pytest.mark.parametrize("actuator", ["paper", "physical"])
def test_tuned_smc_holds_the_level_from_close_by(actuator):
    cfg = load_preset("ico", {"task.target": 1.0, "actuator.model": actuator})
    g = load_gains(actuator)["smc"]
    tr = simulate(SlidingMode(**g), cfg, 80.0, h0=0.7 * ALPHA, rng=np.random.default_rng(0))
    m = metrics(tr, cfg.target_value, ALPHA, 40.0)
    assert m["rms"] < 0.15 and m["rotations"] == 0


def test_tuned_pumping_swings_up_from_near_zero():
    cfg = load_preset("ico", {"task.target": 1.0})
    tr = simulate(EnergyPumping(**load_gains("paper")["pumping"]), cfg, 150.0, h0=0.02 * ALPHA,
                  rng=np.random.default_rng(0))
    m = metrics(tr, cfg.target_value, ALPHA, 100.0)
    assert m["rms"] < 0.2 and m["mean_h_over_alpha"] == pytest.approx(1.0, abs=0.15)
    # and an untuned phase does not: the tuning matters
    bad = simulate(EnergyPumping(phase=0.0, band=0.05), cfg, 150.0, h0=0.02 * ALPHA, rng=np.random.default_rng(0))
    assert metrics(bad, cfg.target_value, ALPHA, 100.0)["rms"] > 2 * m["rms"]


def test_switch_hands_over_and_simulate_records_everything():
    cfg = load_preset("ico", {"task.target": 1.0})
    g = load_gains("paper")
    sw = Switch(EnergyPumping(**g["pumping"]), SlidingMode(**g["smc"]), band=0.1)
    tr = simulate(sw, cfg, 120.0, h0=0.02 * ALPHA, rng=np.random.default_rng(1))
    assert sw.active is sw.second
    for k in ("t", "theta", "theta_d", "u", "u_d", "energy", "command", "torque", "power"):
        assert tr[k].shape == (12001,) and np.all(np.isfinite(tr[k]))
    assert np.all((tr["u"] >= math.pi / 2 - 1e-12) & (tr["u"] <= 1.5 * math.pi + 1e-12))


def test_metrics_on_a_constructed_trajectory():
    t = np.arange(0, 100.01, 0.01)
    h = np.where(t < 30, 0.5, 1.0) * ALPHA
    tr = {"t": t, "energy": h, "theta": np.where(t < 50, 0.0, 0.5 * t), "u": np.zeros_like(t),
          "power": np.ones_like(t)}
    m = metrics(tr, ALPHA, ALPHA, 50.0)
    assert m["rms"] == 0.0 and m["settling_s"] == pytest.approx(30.0, abs=2.0)
    assert m["rotations"] == pytest.approx((0.5 * 100 - 25 + math.pi) // (2 * math.pi) + 1, abs=1)
    assert m["power_w"] == 1.0


def test_learned_policy_checks_its_grid(tmp_path):
    r = cli("train", "--preset", "ico", "--runs", "1", "--episodes", "2", "--episode-seconds", "5", "--out",
            str(tmp_path / "t"), "--quiet")
    assert r.returncode == 0, r.stderr
    model = tmp_path / "t" / "models" / "run-000.npz"
    ctrl = TabularPolicy.from_file(model, load_preset("ico"))
    tr = simulate(ctrl, load_preset("ico"), 5.0, h0=0.02 * ALPHA, rng=np.random.default_rng(0))
    assert len(tr["t"]) == 501
    with pytest.raises(ConfigError, match="was learned with"):
        TabularPolicy.from_file(model, load_preset("case12"))
    # CLI: a policy from another grid, an H_d above the grid's range, an unknown controller
    for args, field in ((["--controller", "learned", "--policy", str(model), "--preset", "case12"], "policy"),
                        (["--controller", "smc", "--h-target", "6"], "--h-target"),
                        (["--controller", "lqr"], "--controller"),
                        (["--controller", "learned"], "--policy")):
        r = cli("simulate", *args, "--seconds", "2")
        assert r.returncode == 2, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and field in r.stderr
    r = cli("simulate", "--controller", "learned", "--policy", str(model), "--seconds", "3", "--json",
            "--out", str(tmp_path / "sim"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "sim" / "energy.png").is_file() and (tmp_path / "sim" / "trajectory.parquet").is_file()
    assert json.loads(r.stdout)["controller"] == "learned"


def test_compare_smc_end_to_end_into_the_database(tmp_path):
    db = tmp_path / "c.duckdb"
    r = cli("compare", "smc", "--runs", "1", "--episodes", "3", "--episode-seconds", "20", "--starts", "1",
            "--seconds", "30", "--db", str(db), "--out", str(tmp_path / "cmp"), "--json", "--workers", "1")
    assert r.returncode == 0, r.stderr
    table = json.loads(r.stdout)["paper"]
    ctrls = {(row["controller"], row["level"]) for row in table}
    assert {("learned", 0.75), ("smc", 1.2), ("pumping", 1.0), ("smc-from-0.25", 0.75)} <= ctrls
    assert (tmp_path / "cmp" / "paper-phase-Hd120.png").is_file()
    from acrolearn.store import Store

    with Store(db, read_only=True) as s:
        res = s.comparison("paper")
    assert len(res["rows"]) == 3 * 3 + 1 and ("smc", 1.0) in res["trajectories"]


def test_reproduce_rotation_sustains_rotation(tmp_path):
    r = cli("reproduce", "rotation", "--runs", "2", "--json", "--out", str(tmp_path / "rot"), "--results",
            str(tmp_path / "res"))
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["sustained_runs"] >= 1
    assert s["mean_abs_thetad"] == pytest.approx(s["target_rad_s"], rel=0.3)
    assert (tmp_path / "rot" / "rotation-phase-last-episode.png").is_file()
    # the rotation claims, decided on these runs: rot-rotates from the greedy evaluations
    doc = json.loads((tmp_path / "res" / "rotation-paper" / "claims-pilot.json").read_text())
    assert sum(doc["counts"].values()) == 2 == sum(s["claims"].values())
    rot = next(c for c in doc["claims"] if c["id"] == "rot-rotates")["checks"][0]
    assert rot["estimate"] == pytest.approx(s["sustained_runs"] / 2)


def test_plant_start_on_an_energy_level():
    cfg = load_preset("ico")
    p = Plant(cfg)
    for ph in (0.0, 1.0, 2.5, 4.0):
        p.reset_to_energy(0.8 * ALPHA, phase=ph)
        assert p.energy == pytest.approx(0.8 * ALPHA, rel=1e-12)


def test_pumping_tuned_at_the_ico_target_swings_up_to_it():
    """The gains the robustness comparison uses: tuned at H_d = 1.3 alpha on the physical actuator."""
    cfg = load_preset("ico", {"actuator.model": "physical"})
    g = load_gains("physical", target="ico")
    assert set(g) == {"smc", "pumping"} and g["pumping"] != load_gains("physical")["pumping"]
    held = 0
    for seed in range(4):  # not every start phase: from one of these four it overshoots to 2.9 alpha
        tr = simulate(EnergyPumping(**g["pumping"]), cfg, 150.0, h0=0.02 * ALPHA, rng=np.random.default_rng(seed))
        m = metrics(tr, cfg.target_value, ALPHA, 75.0)
        held += m["rms"] < 0.25 and abs(m["mean_h_over_alpha"] - 1.3) < 0.15
    assert held >= 3
    with pytest.raises(ConfigError, match="at the ICO target"):
        load_gains("paper", target="ico")


def test_tune_levels_bad_input_is_one_line_exit_2(capsys):
    from acrolearn.cli import main

    for bad in ("3", "a,b", "0", "2", "-0.5", "1,nan", "1,,1"):
        assert main(["tune", "--controller", "pumping", "--levels", bad]) == 2, bad
        out, err = capsys.readouterr()
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("acrolearn: error: --levels"), err
        assert out == "" and "Traceback" not in err
    # values inside the domain (0, 2) are accepted, as given (a full tune takes too long for here)
    from acrolearn.cli import _levels

    assert _levels("1.0") == (1.0,) and _levels("0.75,1.2") == (0.75, 1.2)
    assert _levels("1e-9,1.999") == (1e-9, 1.999)


def _smc_command_on_numpy_scalars(ctrl, obs):
    """The SMC's step as it was first written (a loop in Python over numpy-scalar candidates, the
    orbit points computed afresh, one ``actuator_step`` call per candidate): the reference for the
    compiled candidate search."""
    from acrolearn.control.orbit import wrap_pi
    from acrolearn.dynamics.actuators import actuator_step

    th_d, om_d = target_trajectory(np.asarray(obs.t + ctrl.t0), ctrl.H, ctrl.alpha)  # not the cached orbit point
    s = (obs.theta_d - float(om_d)) + ctrl.lam * wrap_pi(obs.theta - float(th_d))
    sat = max(-1.0, min(1.0, s / ctrl.phi))
    want = s - ctrl.dt * (ctrl.q * s + ctrl.eta * sat)
    th_d1, om_d1 = target_trajectory(np.asarray(obs.t + ctrl.dt + ctrl.t0), ctrl.H, ctrl.alpha)
    best, best_c = math.inf, obs.u
    for f in np.linspace(-1.0, 1.0, max(int(ctrl.n_candidates), 2)):
        c = obs.u + f * ctrl.step
        th, om, u, w, st, ct = actuator_step(obs.theta, obs.theta_d, obs.u, obs.u_d, c, ctrl.plant.P, ctrl.plant.A)
        s1 = (om - float(om_d1)) + ctrl.lam * wrap_pi(th - float(th_d1))
        err = abs(s1 - want)
        if err < best - 1e-15:
            best, best_c = err, c
    return best_c


@pytest.mark.parametrize("actuator", ["paper", "physical"])
def test_smc_compiled_candidate_search_picks_the_same_setpoint_bit_for_bit(actuator):
    """The compiled candidate search (one call per step), its plain-Python path and the loop over
    numpy scalars it replaced give the same setpoint along a closed loop, in every bit."""
    cfg = load_preset("ico", {"actuator.model": actuator})
    ctrl = SlidingMode(**load_gains(actuator)["smc"])
    plant = Plant(cfg)
    plant.reset(0.3, 0.0)
    ctrl.reset(plant)
    rng = np.random.default_rng(7)
    hits = 0
    for _ in range(300):  # along a closed loop, with a random setpoint now and then to leave the orbit
        obs = plant.observe()
        cached = ctrl._orbit_at[0] == obs.t + ctrl.t0  # the last step's prediction target is this surface point
        hits += cached
        c = ctrl.command(obs)
        assert c == _smc_command_on_numpy_scalars(ctrl, obs)
        th_d, om_d = target_trajectory(obs.t + ctrl.t0, ctrl.H, ctrl.alpha)
        s = (obs.theta_d - float(om_d)) + ctrl.lam * wrap_pi(obs.theta - float(th_d))
        want = s - ctrl.dt * (ctrl.q * s + ctrl.eta * max(-1.0, min(1.0, s / ctrl.phi)))
        th_d1, om_d1 = target_trajectory(obs.t + ctrl.dt + ctrl.t0, ctrl.H, ctrl.alpha)
        args = (obs.theta, obs.theta_d, obs.u, obs.u_d, ctrl.step, ctrl.frac, float(th_d1), float(om_d1), want,
                ctrl.lam, plant.P, plant.A)
        assert best_setpoint.py_func(*args) == c == best_setpoint(*args)
        plant.step(c if rng.random() > 0.2 else obs.u + rng.uniform(-1, 1) * ctrl.step)
    assert hits == 299  # every step after the first took its surface point from the cache
