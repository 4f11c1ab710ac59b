"""The twin experiments' learned policies, greedy, on twins with the rig's flaws.

    acrolearn reproduce experiment --only ICO_exp,ICO_exp_general,ICO_exp_robust --runs 10 --out EXP
    python benchmarks/bench_twin_robust.py EXP [--workers 2] [--seeds 2]

Each run's final model (``EXP/NAME/run-XXX/model.npz``) runs as ``rig run`` runs it: no
exploration, no learning; bring-up, brake, one 40 s episode from rest, brake.  The twin is
changed after its devices open (:meth:`acrolearn.rig.twin.Twin.redraw`, the mechanism of the
robust learner's training), at each condition of :data:`CONDITIONS`: factors of m2, d1 and the
servo's speed (rate and acceleration limits), and a delay added to ``twin.latency_s`` (20 ms).
The levels go past ``ICO_exp_robust``'s training ranges (m2 and servo +-20 %, d1 x0.25 ... x2.5,
0 ... 30 ms added), so the table also measures how far a policy generalises.  Each run is
evaluated on ``--seeds`` held-out twin noise seeds (``twin.seed`` + 1000 + run x seeds + j).

Per learner and condition: the mean over runs (each run: its mean over the seeds) of the
swing-up reward [0, 20] s, the hold reward [20, 40] s and the hold-phase energy H~, each with
its BCa interval (:func:`acrolearn.analysis.intervals.mean_interval`), the worst run, and the
runs whose hold-phase H~ reaches 0.9 H~_d; and per condition the differences
ICO_exp_robust - ICO_exp_general and ICO_exp_general - ICO_exp with their intervals.  Writes
benchmarks/results/twin-robust.json (``--out``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

# name -> (m2 factor, d1 factor, servo-speed factor, delay added [s])
CONDITIONS = {
    "nominal": (1.0, 1.0, 1.0, 0.0),
    "delay +10 ms": (1.0, 1.0, 1.0, 0.010),
    "delay +30 ms": (1.0, 1.0, 1.0, 0.030),
    "delay +50 ms": (1.0, 1.0, 1.0, 0.050),
    "servo -25 %": (1.0, 1.0, 0.75, 0.0),
    "servo +25 %": (1.0, 1.0, 1.25, 0.0),
    "m2 -25 %": (0.75, 1.0, 1.0, 0.0),
    "m2 +25 %": (1.25, 1.0, 1.0, 0.0),
    "d1 x3": (1.0, 3.0, 1.0, 0.0),
    "combined": (1.125, 2.0, 0.875, 0.025),
}
LEARNERS = ("ICO_exp", "ICO_exp_general", "ICO_exp_robust")
METRICS = ("swing_reward", "hold_reward", "hold_energy")
SEED_OFFSET = 1000  # the evaluation's twin noise seeds lie apart from the training's (twin.seed + run)


def evaluate(job: dict) -> dict:
    """One greedy 40 s policy run of one model on one perturbed twin."""
    from acrolearn.rig.hal.devices import open_devices
    from acrolearn.rig.runtime import RigRuntime
    from acrolearn.rig.study import experiment_config, experiment_settings, load_study
    from acrolearn.rig.twin import TwinDraw

    exp = load_study().experiments[job["experiment"]]
    rs = experiment_settings(exp)
    rs = experiment_settings(exp, overrides={"twin.seed": rs.twin.seed + SEED_OFFSET + job["eval_seed"]})
    cfg = experiment_config(exp, rs).with_overrides({"learner.epsilon": 0.0})
    dev = open_devices(rs, "twin", cfg)
    t0 = time.process_time()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            rt = RigRuntime(rs, cfg, dev, out=Path(tmp), seed=job["eval_seed"])
            model, _ = rt.load_model(job["model"])
            dev.twin.redraw(TwinDraw(*CONDITIONS[job["condition"]]))
            st = rt.run_policy(model)
    finally:
        dev.close()
    return {**{k: job[k] for k in ("experiment", "run", "condition", "eval_seed")},
            **{k: st[k] for k in METRICS}, "cpu_seconds": time.process_time() - t0, "target": cfg.target_value}


def summarize(rows: list[dict]) -> dict:
    from acrolearn.analysis.intervals import bootstrap_interval, mean_interval

    out: dict = {}
    for cond in CONDITIONS:
        per: dict[str, dict[str, np.ndarray]] = {}
        for name in LEARNERS:
            rr = [r for r in rows if r["experiment"] == name and r["condition"] == cond]
            if not rr:
                continue
            runs = sorted({r["run"] for r in rr})
            per[name] = {m: np.array([np.mean([r[m] for r in rr if r["run"] == k]) for k in runs]) for m in METRICS}
            target = rr[0]["target"]
            o = {m: {**mean_interval(per[name][m]), "worst_run": float(per[name][m].min())} for m in METRICS}
            o["runs"] = len(runs)
            o["runs_holding_0.9_target"] = int((per[name]["hold_energy"] >= 0.9 * target).sum())
            out.setdefault(cond, {})[name] = o
        for a, b in (("ICO_exp_robust", "ICO_exp_general"), ("ICO_exp_general", "ICO_exp")):
            if a in per and b in per and min(per[a]["hold_reward"].size, per[b]["hold_reward"].size) >= 2:
                d = {}
                for m in METRICS:
                    lo, hi = bootstrap_interval([per[a][m], per[b][m]],
                                                lambda x, y, axis=-1: x.mean(axis) - y.mean(axis))
                    d[m] = {"diff": float(per[a][m].mean() - per[b][m].mean()), "low": float(lo), "high": float(hi)}
                out[cond][f"{a} - {b}"] = d
    return out


def dumps(res: dict) -> str:
    """The result as JSON, indented, with each of its rows on one line (the file stays small)."""
    head = json.dumps({k: v for k, v in res.items() if k != "rows"}, indent=1)
    rows = ",\n  ".join(json.dumps(r) for r in res["rows"])
    return head[:-2] + ',\n "rows": [\n  ' + rows + "\n ]\n}\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("exp", type=Path, help="a `reproduce experiment --out` folder")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--seeds", type=int, default=2, help="twin noise seeds per run and condition")
    p.add_argument("--conditions", help="comma-separated subset of: " + ", ".join(CONDITIONS))
    p.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "twin-robust.json")
    a = p.parse_args(argv)
    conds = list(CONDITIONS) if not a.conditions else [c.strip() for c in a.conditions.split(",")]
    bad = [c for c in conds if c not in CONDITIONS]
    if bad:
        p.error(f"--conditions: unknown {bad[0]!r}; allowed: {', '.join(CONDITIONS)}")
    jobs = []
    for name in LEARNERS:
        for model in sorted((a.exp / name).glob("run-*/model.npz")):
            r = int(model.parent.name.split("-")[1])
            for cond in conds:
                for j in range(a.seeds):
                    jobs.append({"experiment": name, "run": r, "condition": cond, "model": str(model),
                                 "eval_seed": r * a.seeds + j})
    if not jobs:
        p.error(f"{a.exp}: no NAME/run-XXX/model.npz of {', '.join(LEARNERS)}")
    from acrolearn.provenance import provenance

    load0 = list(os.getloadavg())
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=a.workers) as ex:
        rows = list(ex.map(evaluate, jobs))
    summary_file = a.exp / "summary.json"
    made_by = ({k: json.loads(summary_file.read_text()).get(k) for k in ("acrolearn_version", "git_commit")}
               if summary_file.exists() else {})
    res = {**provenance(), "command": "python benchmarks/bench_twin_robust.py " + " ".join(argv or sys.argv[1:]),
           "experiment_runs_made_by": made_by,
           "conditions": {c: dict(zip(("m2_scale", "d1_scale", "servo_scale", "delay_added_s"), CONDITIONS[c],
                                      strict=True)) for c in conds},
           "seeds_per_run": a.seeds, "episode_seconds": 40.0, "wall_seconds": round(time.perf_counter() - t0, 1),
           "cpu_seconds": round(sum(r["cpu_seconds"] for r in rows), 1), "workers": a.workers,
           "load_before": load0, "load_after": list(os.getloadavg()), "summary": summarize(rows),
           "rows": [{k: (round(v, 6) if isinstance(v, float) else v) for k, v in r.items()} for r in rows]}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = a.out.with_suffix(".tmp")
    tmp.write_text(dumps(res))
    os.replace(tmp, a.out)
    def num(x):
        return "-" if x is None else f"{x:.2f}"

    for cond, o in res["summary"].items():
        line = "  ".join(f"{n}: hold {num(o[n]['hold_reward']['mean'])} [{num(o[n]['hold_reward']['low'])}, "
                         f"{num(o[n]['hold_reward']['high'])}]" for n in LEARNERS if n in o)
        print(f"{cond:14s} {line}")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
