"""The paper's comparison with sliding-mode control, plus the energy-pumping baseline.

``acrolearn compare smc`` (Section "Comparison with sliding mode control"): for
H_d in {0.75, 1.00, 1.20} alpha on the ICO plant, the SMC starts at H0 = 0.7 alpha, the
learned controller (trained for each H_d from zero energy, as the paper does) and the
pumping baseline near zero energy; the failure case is the SMC for H_d = 0.75 alpha from
H0 = 0.25 alpha.  Every controller runs on the same plant (:mod:`acrolearn.sim.closedloop`)
under the chosen actuator model.

Gains of the SMC and of the pumping law are not hand-picked: :func:`tune` runs the
documented grid search (``GRIDS``) on tuning starts (seeds 1000+), separate from the
evaluation starts (seeds 0+), and the chosen gains live in ``presets/controllers.toml``.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from acrolearn._parallel import parallel_map, resolve_workers
from acrolearn.config.errors import ConfigError
from acrolearn.config.presets import load_preset
from acrolearn.config.schema import Config
from acrolearn.control.factory import load_gains, make_controller
from acrolearn.sim.metrics import metrics
from acrolearn.sim.rollout import simulate

LEVELS = (0.75, 1.00, 1.20)  # H_d / alpha
SMC_H0 = 0.70  # H0 / alpha of the SMC (the paper)
LOW_H0 = 0.02  # "near zero": the learned controller and the pumping law
FAIL_CASE = (0.75, 0.25)  # (H_d, H0) / alpha: the SMC's failure case

GRIDS = {
    "smc": {"lam": (0.5, 1.0, 2.0), "q": (0.5, 2.0), "eta": (0.2, 1.0), "phi": (0.1, 0.5)},
    "pumping": {"phase": tuple(round(-math.pi + i * math.pi / 8, 4) for i in range(16)), "band": (0.02, 0.05)},
}
TUNE_SEEDS = (1000, 1001)
TUNE_SECONDS = 150.0


def level_config(level: float, actuator: str, base: str = "ico", overrides: dict | None = None) -> Config:
    """The ICO plant with H_d = level * alpha under ``actuator``."""
    return load_preset(base, {"task.target": float(level), "task.target_unit": "alpha",
                              "actuator.model": actuator, **(overrides or {})})


def _job(spec):
    kind, params, cfg_toml, h0, seed, seconds, steady, policy = spec
    cfg = Config.from_toml(cfg_toml)
    ctrl = make_controller(kind, params, policy, cfg)
    rng = np.random.default_rng(seed)
    tr = simulate(ctrl, cfg, seconds, h0=h0 * cfg.energy_coefficient, rng=rng)
    m = metrics(tr, cfg.target_value, cfg.energy_coefficient, steady)
    return m, tr


# ----------------------------------------------------------------------------- tuning
def tune(kind: str, actuator: str, levels=LEVELS, seeds=TUNE_SEEDS, seconds: float = TUNE_SECONDS,
         grid: dict | None = None, workers: int | None = None, overrides: dict | None = None) -> dict:
    """Grid search of a controller's gains: the mean over levels and tuning starts of the
    RMS of (h - H_d)/alpha over the second half of each run (lower is better)."""
    if kind not in GRIDS:
        raise ConfigError(f"--controller: can tune {', '.join(GRIDS)}; got {kind!r}")
    grid = grid or GRIDS[kind]
    names = list(grid)
    combos = [dict(zip(names, vals, strict=True)) for vals in itertools.product(*(grid[n] for n in names))]
    h0 = SMC_H0 if kind == "smc" else LOW_H0
    specs = []
    for p in combos:
        for lev in levels:
            cfg = level_config(lev, actuator, overrides=overrides).to_toml()
            for s in seeds:
                specs.append((kind, p, cfg, h0, s, seconds, seconds / 2, None))
    res = parallel_map(_job_metrics, specs, workers)
    per = len(levels) * len(seeds)
    table = []
    for i, p in enumerate(combos):
        rms = [r["rms"] for r in res[i * per:(i + 1) * per]]
        table.append({**p, "score": float(np.mean(rms)), "worst": float(np.max(rms))})
    table.sort(key=lambda r: r["score"])
    best = {k: table[0][k] for k in names}
    return {"controller": kind, "actuator": actuator, "levels": list(levels), "seeds": list(seeds),
            "seconds": seconds, "h0_over_alpha": h0, "grid": {k: list(v) for k, v in grid.items()},
            "best": best, "best_score": table[0]["score"], "table": table}


def _job_metrics(spec):
    return _job(spec)[0]


# ----------------------------------------------------------------------------- learned
def train_policies(actuator: str, levels=LEVELS, runs: int = 3, overrides: dict | None = None,
                   workers: int | None = None) -> dict[float, list[tuple[np.ndarray, Config]]]:
    """Train the paper's learner for each H_d from zero energy (the ICO's start distribution)."""
    from acrolearn.learning.train import train

    out = {}
    for lev in levels:
        cfg = level_config(lev, actuator, overrides={"run.runs": runs, **(overrides or {})})
        res = train(cfg, workers=resolve_workers(workers))
        out[lev] = [(r.model.policy.copy(), cfg, r.episodes["mean_reward"]) for r in res]
    return out


# ----------------------------------------------------------------------------- comparison
def run_comparison(actuator: str, policies: dict, gains: dict | None = None, levels=LEVELS, starts: int = 5,
                   seconds: float = 300.0, workers: int | None = None) -> dict:
    """Every controller at every level from its start energy, ``starts`` start phases each."""
    gains = gains or load_gains(actuator)
    steady = seconds / 2
    specs, keys = [], []
    for lev in levels:
        cfg = level_config(lev, actuator)
        text = cfg.to_toml()
        for s in range(starts):
            specs.append(("smc", gains["smc"], text, SMC_H0, s, seconds, steady, None))
            keys.append(("smc", lev, SMC_H0, s))
            specs.append(("pumping", gains["pumping"], text, LOW_H0, s, seconds, steady, None))
            keys.append(("pumping", lev, LOW_H0, s))
            for j, (pol, pcfg, _) in enumerate(policies.get(lev, [])):
                specs.append(("learned", {}, pcfg.to_toml(), LOW_H0, s, seconds, steady, pol))
                keys.append((f"learned#{j}", lev, LOW_H0, s))
    lev, h0 = FAIL_CASE
    cfg = level_config(lev, actuator)
    for s in range(starts):
        specs.append(("smc", gains["smc"], cfg.to_toml(), h0, s, seconds, steady, None))
        keys.append(("smc-from-0.25", lev, h0, s))
    res = parallel_map(_job, specs, workers, chunksize=1)  # one episode per task: they differ in cost by controller
    rows = []
    trajs = {}
    for (name, lev, h0, s), (m, tr) in zip(keys, res, strict=True):
        lev = float(lev)
        ctrl = "learned" if name.startswith("learned#") else name
        rows.append({"controller": ctrl, "policy_run": int(name.split("#")[1]) if "#" in name else None,
                     "level": lev, "h0_over_alpha": h0, "start_seed": s, **m})
        if s == 0 and name in ("smc", "pumping", "learned#0", "smc-from-0.25"):
            trajs[(ctrl, lev)] = tr
    return {"actuator": actuator, "levels": [float(x) for x in levels], "starts": starts, "seconds": seconds,
            "gains": gains, "rows": rows, "metrics": aggregate(rows), "trajectories": trajs}


def aggregate(rows: list[dict]) -> dict:
    """Mean and sigma over start phases (and policy runs) per "controller@level"."""
    summary = {}
    for r in rows:
        summary.setdefault(f"{r['controller']}@{float(r['level']):g}", []).append(r)
    agg = {}
    for key, rs in summary.items():
        d = {}
        for m in ("rms", "max_dev", "mean_h_over_alpha", "settling_s", "travel_deg_s", "rotations", "power_w",
                  "abs_power_w", "reward_per_step"):
            vals = [r[m] for r in rs if r[m] is not None]
            d[m] = float(np.mean(vals)) if vals else None
            d[m + "_std"] = float(np.std(vals)) if vals else None
        d["settled_share"] = float(np.mean([r["settling_s"] is not None for r in rs]))
        d["n"] = len(rs)
        agg[key] = d
    return agg


# ----------------------------------------------------------------------------- output
METRIC_COLUMNS = ("rms", "max_dev", "mean_h_over_alpha", "settling_s", "travel_deg_s", "rotations", "power_w",
                  "abs_power_w", "reward_per_step")


def figures(result: dict, out_dir, source: str = "acrolearn compare smc") -> list[str]:
    """Energy time series per level and phase portraits with the target orbit; returns PNG names."""
    from pathlib import Path

    from acrolearn.control.orbit import orbit_period, target_trajectory
    from acrolearn.viz import figures as plots

    out_dir = Path(out_dir)
    act = result["actuator"]
    names = []
    trajs = result["trajectories"]
    for lev in result["levels"]:
        cfg = level_config(lev, act)
        a = cfg.energy_coefficient
        group = {c: tr for (c, lv), tr in trajs.items() if lv == lev and c in ("learned", "smc", "pumping")}
        if not group:
            continue
        labels = {"learned": "RL (learned, H0 ≈ 0)", "smc": f"SMC (H0 = {SMC_H0} α)",
                  "pumping": "energy pumping (H0 ≈ 0)"}
        g = {labels[c]: tr for c, tr in group.items()}
        meta = {"actuator": act, "level": lev, "source": source, "gains": result["gains"]}
        fig = plots.controller_energy(g, cfg.target_value, a, title=f"H_d = {lev:.2f} α ({act} actuator)")
        base = out_dir / f"{act}-energy-Hd{round(lev * 100):03d}"
        plots.save_figure(fig, base, {"title": f"Energy time series, H_d = {lev:.2f} alpha", **meta})
        names.append(base.name + ".png")
        T = orbit_period(cfg.target_value, a)
        tt = np.linspace(0, T, 400)
        orbit = target_trajectory(tt, cfg.target_value, a)
        fig = plots.phase_portrait(g, orbit, title=f"Phase portrait, H_d = {lev:.2f} α ({act}), last 50 s",
                                   last_seconds=50.0)
        base = out_dir / f"{act}-phase-Hd{round(lev * 100):03d}"
        plots.save_figure(fig, base, {"title": f"Phase portrait, H_d = {lev:.2f} alpha", **meta})
        names.append(base.name + ".png")
    lev, h0 = FAIL_CASE
    tr = trajs.get(("smc-from-0.25", lev))
    if tr is not None:
        cfg = level_config(lev, act)
        fig = plots.controller_energy({f"SMC from H0 = {h0} α": tr}, cfg.target_value, cfg.energy_coefficient,
                                      title=f"SMC failure case: H_d = {lev} α from H0 = {h0} α ({act})")
        base = out_dir / f"{act}-smc-failure"
        plots.save_figure(fig, base, {"title": "SMC from low energy", "actuator": act, "source": source})
        names.append(base.name + ".png")
    return names


def metrics_table(result: dict) -> list[dict]:
    """One row per controller and level: mean (and sigma) over the start phases."""
    rows = []
    for key, d in result["metrics"].items():
        ctrl, lev = key.split("@")
        rows.append({"controller": ctrl, "level": float(lev), **d})
    order = {"learned": 0, "smc": 1, "pumping": 2, "smc-from-0.25": 3}
    rows.sort(key=lambda r: (r["level"], order.get(r["controller"], 9)))
    return rows
