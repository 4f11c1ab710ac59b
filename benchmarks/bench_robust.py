"""Benchmark: is a learner ever stuck at rest, and how robust is it (the widened robustness sweep).

    python benchmarks/bench_robust.py starts [--random-starts 5 --workers 2] RUN_FOLDER [RUN_FOLDER ...]
    python benchmarks/bench_robust.py sweep --out OUT.json [--seconds 90 --last-seconds 30 --seeds 2
        --perturbation delay ...] LABEL=RUN_FOLDER [LABEL=RUN_FOLDER ...]

``starts``: every trained run of each folder (``acrolearn train --out``) from every fixed start
of the evaluation set (theta0 in {0, +-1, +-3, +-6, +-10, +-20} deg, at rest), greedy: the time
to h >= 0.9 H_d, "--" where it does not swing up within 60 s, and the count of those.
``sweep``: :func:`acrolearn.experiments.robustness.run` for the given learners (every run) and
the energy-pumping law and pumping + sliding mode, at lengths shorter than the CLI's defaults,
printed with the interval, the worst run and the swing-up share; the uptime load is printed.
``--perturbation imu`` runs through the rig's estimator (``acrolearn.rig.observer.TwinImu``).
Each level's difference to the nominal level, paired run by run, is printed and written as
``paired_to_nominal`` (mean and 95 % BCa interval over the trained runs).
``tradeoff``: from sweep results (``sweep --out``), each learner's nominal score against its worst
case (the lowest mean over every level of every perturbation swept, the combination included),
with their intervals, worst runs and the learner options that differ from the base preset's;
written as JSON (benchmarks/results/robust-tradeoff.json) and printed as a Markdown table.

    python benchmarks/bench_robust.py tradeoff --out benchmarks/results/robust-tradeoff.json \
        SWEEP.json [SWEEP.json ...]

``cost``: where the default sweep's time goes (`acrolearn robustness`, `reproduce all`'s
robustness step). The CPU time of one evaluation episode of ``--seconds`` (default the sweep's
600 s) per controller of the default set, at the nominal plant and under ``imu`` at 1x (the
rig's estimator in the loop). It also times the training of each learner at ``--train-episodes``
(default 5; the default sweep trains them at their presets' 300). It writes the counts of the
default sweep's episodes and the estimate they give to ``--out`` (default
benchmarks/results/robust-cost.json).

    python benchmarks/bench_robust.py cost
"""

from __future__ import annotations

import argparse
import json
import os
import time


def _start(job):
    from acrolearn.control.tabular import TabularPolicy
    from acrolearn.experiments.robustness import load_policies
    from acrolearn.experiments.scoring import SWING_UP_WITHIN_S
    from acrolearn.sim.rollout import evaluate

    folder, r, theta0 = job
    pols, cfg = load_policies(folder)
    ev = evaluate(TabularPolicy(pols[r], cfg), cfg, SWING_UP_WITHIN_S, last_seconds=SWING_UP_WITHIN_S, theta0=theta0)
    return ev["swing_up_s"]


def starts(folders, random_starts: int = 5, workers: int = 2):
    """Every run of each folder from every start of the evaluation set (the fixed ones and
    ``random_starts`` held-out random ones), greedy: the time to h >= 0.9 H_d, "--" where it
    does not swing up within 60 s, and the counts."""
    from concurrent.futures import ProcessPoolExecutor

    from acrolearn.experiments.robustness import load_policies
    from acrolearn.experiments.scoring import START_SET_DEG, SWING_UP_WITHIN_S, start_set, swung_up

    for folder in folders:
        pols, cfg = load_policies(folder)
        names, th = zip(*start_set(cfg.task.start_theta_deg, random_starts), strict=True)
        jobs = [(folder, r, t) for r in range(len(pols)) for t in th]
        with ProcessPoolExecutor(workers) as ex:
            up = list(ex.map(_start, jobs, chunksize=4))
        print(f"{folder} ({cfg.name}, angle step {cfg.actuator.angle_step_deg:g} deg); starts " + " ".join(names))
        fails = fixed_fails = stuck_runs = 0
        for r in range(len(pols)):
            row = up[r * len(th):(r + 1) * len(th)]
            bad = [not swung_up(x) for x in row]
            fails += sum(bad)
            fixed_fails += sum(bad[:len(START_SET_DEG)])
            stuck_runs += any(bad)
            print(f"  run {r}: " + " ".join("   --" if b else f"{x:5.1f}" for x, b in zip(row, bad, strict=True)))
        print(f"  (run, start) that do not swing up within {SWING_UP_WITHIN_S:g} s: {fails} of {len(jobs)} "
              f"({fixed_fails} of {len(pols) * len(START_SET_DEG)} from the fixed starts); runs with one: "
              f"{stuck_runs} of {len(pols)}; load {os.getloadavg()[0]:.1f}")


def sweep(args):
    from acrolearn.config.presets import load_preset
    from acrolearn.experiments.comparison import load_gains
    from acrolearn.experiments.robustness import load_policies, run

    ctrls = {}
    options = {}
    for spec in args.learners:
        label, path = spec.split("=", 1)
        pols, cfg = load_policies(path)
        ctrls[label] = ("learned", pols, cfg)
        options[label] = cfg.to_dict()["learner"]
    if not args.no_classical:
        phys = load_preset("ico", {"actuator.model": "physical"})
        g = load_gains("physical", target="ico")
        ctrls["energy pumping"] = ("pumping", g["pumping"], phys)
        ctrls["pumping + sliding mode"] = ("pumping+smc", {"pumping": g["pumping"], "smc": g["smc"], "band": 0.1},
                                           phys)
    observer = None
    if "imu" in (args.perturbation or []):  # the rig's sensing (the twin's IMU through the rig's estimator)
        from acrolearn.rig.observer import TwinImu

        observer = TwinImu()
    t0 = time.perf_counter()
    res = run(ctrls, args.perturbation, random_starts=args.seeds, seconds=args.seconds,
              last_seconds=args.last_seconds, workers=args.workers, observer=observer)
    wall = time.perf_counter() - t0
    res["paired_to_nominal"] = paired_to_nominal(res["rows"])
    for label, per in res["summary"].items():
        print(label)
        for p, levels in per.items():
            print(f"  {p:8s} " + "  ".join(f"{k}: {s['mean']:.3f} [{s['ci_low']:.3f}, {s['ci_high']:.3f}] worst "
                                           f"{s['worst_run']:.3f} up {s['swing_up']:.0%}" for k, s in levels.items()))
            print("           level - nominal, paired over runs: " + "  ".join(
                f"{k}: {d['mean']:+.3f} [{d['ci_low']:+.3f}, {d['ci_high']:+.3f}]"
                for k, d in res["paired_to_nominal"][label][p].items()))
    print(f"wall {wall:.0f} s, load {os.getloadavg()}")
    if args.out:
        from acrolearn.provenance import provenance

        res.pop("rows")
        with open(args.out, "w") as f:
            json.dump({**provenance(), **res, "learner_options": options, "wall_seconds": wall,
                       "load": os.getloadavg()}, f, indent=1)


def paired_to_nominal(rows) -> dict:
    """Per controller, perturbation and level: each trained run's mean score over the starts at that
    level minus the same run's at the nominal level, with the mean of these differences and its 95 %
    BCa interval over the runs (a run's starts are not independent draws; with one run, over the
    starts, paired start by start)."""
    from acrolearn.experiments.scoring import summarize

    out: dict = {}
    keys = sorted({(r["controller"], r["perturbation"]) for r in rows}, key=str)
    for label, p in keys:
        mine = [r for r in rows if r["controller"] == label and r["perturbation"] == p]
        runs = sorted({r["run"] for r in mine})
        starts = sorted({r["start"] for r in mine})
        score = {(r["level_name"], r["run"], r["start"]): r["score"] for r in mine}
        for name in dict.fromkeys(r["level_name"] for r in mine):
            if name == "nominal":
                continue
            diff = [[score[(name, k, j)] - score[("nominal", k, j)] for j in starts] for k in runs]
            sm = summarize(diff)
            out.setdefault(label, {}).setdefault(p, {})[name] = {
                k: sm[k] for k in ("mean", "ci_low", "ci_high", "runs", "starts")}
    return out


def tradeoff(args):
    """Nominal score against the worst level's, per learner of the sweep results ``args.sweeps``."""
    from acrolearn.config.learner import LearnerParams
    from acrolearn.provenance import provenance

    base = LearnerParams().__dict__
    merged: dict = {}  # label -> what its sweep files say (a sweep run one perturbation at a time merges)
    for path in args.sweeps:
        with open(path) as f:
            res = json.load(f)
        for label, per in res["summary"].items():
            m = merged.setdefault(label, {"per": {}, "sweeps": [], "wall_seconds": 0.0, "load": [],
                                          "options": res.get("learner_options", {}).get(label, {}),
                                          "lengths": (res["seconds"], res["last_seconds"], res["random_starts"])})
            if m["lengths"] != (res["seconds"], res["last_seconds"], res["random_starts"]):
                raise SystemExit(f"{path}: {label} was swept at other lengths than in {m['sweeps'][0]}")
            m["per"].update(per)
            m["sweeps"].append(os.path.basename(path))
            m["wall_seconds"] += res.get("wall_seconds") or 0.0
            m["load"].append(res.get("load"))
    rows = []
    for label, m in merged.items():
        levels = [(p, k, s) for p, lv in m["per"].items() for k, s in lv.items()]
        nominal = next(s for p, k, s in levels if k == "nominal")
        p, k, worst = min(levels, key=lambda x: x[2]["mean"])
        seconds, last, seeds = m["lengths"]
        rows.append({"learner": label, "sweeps": m["sweeps"],
                     "options": {o: v for o, v in m["options"].items() if base.get(o) != v},
                     "nominal": nominal, "worst_case": {"perturbation": p, "level": k, **worst},
                     "levels": {f"{p} {k}": s for p, k, s in levels},
                     "seconds": seconds, "last_seconds": last, "random_starts": seeds,
                     "wall_seconds": m["wall_seconds"], "load": m["load"]})
    print("| learner | nominal [95 %], worst run | worst level | its score [95 %], worst run |")
    print("|---|---|---|---|")
    for r in rows:
        n, w = r["nominal"], r["worst_case"]
        print(f"| {r['learner']} | {n['mean']:.2f} [{n['ci_low']:.2f}, {n['ci_high']:.2f}], {n['worst_run']:.2f} "
              f"| {w['perturbation']} {w['level']} | {w['mean']:.2f} [{w['ci_low']:.2f}, {w['ci_high']:.2f}], "
              f"{w['worst_run']:.2f} |")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({**provenance(), "rows": rows}, f, indent=1)


def cost(args):
    """The CPU time of one evaluation episode per controller and sensing, and of each training."""
    from acrolearn.cli.control import SWEEP_DEFAULTS
    from acrolearn.config.presets import load_preset
    from acrolearn.experiments.robustness import LEARNERS, OBSERVED, PERTURBATIONS, _job, _policies, default_controllers
    from acrolearn.experiments.scoring import START_SET_DEG
    from acrolearn.learning.train import train
    from acrolearn.provenance import provenance
    from acrolearn.rig.observer import TwinImu

    load0 = [round(x, 2) for x in os.getloadavg()]
    training = {}
    for label, preset in LEARNERS:
        cfg = load_preset(preset, {"run.runs": 1, "run.episodes": args.train_episodes})
        t = time.process_time()
        train(cfg, workers=1)
        training[label] = {"episodes": args.train_episodes, "cpu_seconds": round(time.process_time() - t, 2)}
    ctrls = default_controllers(train_runs=1, overrides={"run.episodes": args.train_episodes}, workers=1)
    starts = len(START_SET_DEG) + SWEEP_DEFAULTS["seeds"]
    levels = {p: len(v[2]) for p, v in PERTURBATIONS.items()}
    observed = sum(1 for p in OBSERVED for lev in PERTURBATIONS[p][2] if lev != 0.0)
    per = {}
    for label, (kind, params, cfg) in ctrls.items():
        par = _policies(kind, params)[0]
        row = {}
        for name, pert, lev, obs in (("nominal", "m2", 0.0, None), ("imu 1x", "imu", 1.0, TwinImu())):
            t = time.process_time()
            _job((kind, par, cfg.to_toml(), pert, lev, 0, 0.1, args.seconds, args.seconds / 2, obs))
            row[name] = round(time.process_time() - t, 3)
        per[label] = row
        print(f"{label:45s} nominal {row['nominal']:.3f} s  imu 1x {row['imu 1x']:.3f} s CPU per {args.seconds:g} s")
    n_plain = (sum(levels.values()) - observed) * starts
    est = sum(n_plain * r["nominal"] + observed * starts * r["imu 1x"] for r in per.values())
    out = {**provenance(), "command": "python benchmarks/bench_robust.py cost", "seconds": args.seconds,
           "load_before": load0, "load_after": [round(x, 2) for x in os.getloadavg()],
           "training_cpu_seconds": training, "episode_cpu_seconds": per,
           "default_sweep": {"controllers": len(ctrls), "starts": starts, "levels": levels,
                             "episodes": len(ctrls) * starts * sum(levels.values()),
                             "episodes_through_the_estimator": len(ctrls) * starts * observed,
                             "evaluation_cpu_seconds_estimate": round(est, 1)}}
    print(json.dumps(out["default_sweep"]))
    with open(args.out, "w") as fh:
        json.dump(out, fh, indent=1)
        fh.write("\n")


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    st = sub.add_parser("starts")
    st.add_argument("folders", nargs="+")
    st.add_argument("--random-starts", type=int, default=5, help="held-out random starts (besides the fixed ones)")
    st.add_argument("--workers", type=int, default=2)
    sw = sub.add_parser("sweep")
    sw.add_argument("learners", nargs="+", help="LABEL=RUN_FOLDER")
    sw.add_argument("--out")
    sw.add_argument("--seconds", type=float, default=90.0)
    sw.add_argument("--last-seconds", type=float, default=30.0)
    sw.add_argument("--seeds", type=int, default=2)
    sw.add_argument("--perturbation", action="append")
    sw.add_argument("--workers", type=int, default=2)
    sw.add_argument("--no-classical", action="store_true", help="the learners only")
    tr = sub.add_parser("tradeoff")
    tr.add_argument("sweeps", nargs="+", help="SWEEP.json written by sweep --out")
    tr.add_argument("--out")
    co = sub.add_parser("cost")
    co.add_argument("--seconds", type=float, default=600.0)
    co.add_argument("--train-episodes", type=int, default=5)
    co.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "robust-cost.json"))
    args = ap.parse_args()
    if args.cmd == "sweep":
        for spec in args.learners:
            label, eq, path = spec.partition("=")
            if not (label and eq and path):
                ap.error(f"sweep: a learner is LABEL=RUN_FOLDER, got {spec!r}")
    from acrolearn.config.errors import ConfigError

    print(f"load {os.getloadavg()}")
    try:
        if args.cmd == "cost":
            cost(args)
        elif args.cmd == "starts":
            starts(args.folders, args.random_starts, args.workers)
        elif args.cmd == "tradeoff":
            tradeoff(args)
        else:
            sweep(args)
    except ConfigError as e:  # a bad folder, perturbation or option: its line, exit 2 (the CLI's convention)
        ap.exit(2, f"{ap.prog}: error: {e}\n")


if __name__ == "__main__":
    main()
