"""The identified twin's ``reproduce experiment`` against the true and the default twin.

    nice -n 10 python benchmarks/bench_identify_experiment.py --batches 2 --runs 2

One seeded "rig": a twin with drawn non-default parameters
(:func:`acrolearn.rig.identify_twin.draw`), written as a rig settings TOML (``true.toml``).
Its ``rig excite`` log (100 s, IMU noise on, stripped of the truth) goes through
``acrolearn rig identify``; then ``acrolearn reproduce experiment --only ICO_exp`` runs on
(a) the true settings, (b) ``identified.toml``, (c) the default settings, in batches of
``--runs`` runs (batch b: seeds b*runs..., folder ``{twin}-s{b*runs}``), interleaved so
that each twin has as many runs as the others whenever the script is stopped;
``--batches 0`` collects the finished folders (e.g. of single-run invocations started side
by side).  Per run: the last 10 episodes' swing-up and hold reward and hold energy H~, and
the first episode whose swing-up energy reaches the target.  Reported: per twin the mean over
runs with its BCa interval, and the differences identified - true and default - true with
theirs (:func:`acrolearn.analysis.intervals.bootstrap_interval`).  Writes
benchmarks/results/identify-experiment.json after every batch; ``--work`` keeps the runs (a
second start resumes).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

METRICS = ("swingup_reward", "hold_reward", "hold_energy", "episodes_to_target")


def _cli(*args: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
    p = subprocess.run([sys.executable, "-m", "acrolearn", *args, "--json"], capture_output=True, text=True, env=env)
    if p.returncode != 0:
        raise SystemExit(f"acrolearn {' '.join(args)}: exit {p.returncode}: {p.stderr.strip()[-400:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def _per_run(out: Path, target: float) -> list[dict]:
    s = json.loads((out / "summary.json").read_text())["experiments"]["ICO_exp"]
    rows: dict[int, list[dict]] = {}
    with open(out / "ICO_exp" / "episodes.csv") as fh:
        for r in csv.DictReader(fh):
            rows.setdefault(int(r["run"]), []).append(r)
    runs = []
    for i, run in enumerate(sorted(rows)):
        e = [float(r["swingup_energy"]) for r in rows[run]]
        hit = next((k + 1 for k, v in enumerate(e) if v >= target), len(e) + 1)
        runs.append({"seed": int(rows[run][0]["seed"]), "episodes_to_target": hit,
                     **{k: s["last10"][k]["per_run"][i] for k in METRICS[:3]}})
    return runs


def _intervals(res: dict) -> dict:
    from acrolearn.analysis.intervals import bootstrap_interval, mean_interval

    out = {}
    for m in METRICS:
        x = {k: np.array([r[m] for r in v], float) for k, v in res.items()}
        o = {k: mean_interval(v) for k, v in x.items()}
        for k in ("identified", "default"):
            if min(x[k].size, x["true"].size) >= 2:
                lo, hi = bootstrap_interval([x[k], x["true"]], lambda a, b, axis=-1: a.mean(axis) - b.mean(axis))
                o[f"{k}_minus_true"] = {"diff": float(x[k].mean() - x["true"].mean()), "low": float(lo),
                                        "high": float(hi)}
        out[m] = o
    return out


def _write(work: Path, configs: dict, over: dict, ident: dict, target: float, dest: str) -> None:
    """Every finished ``{twin}-s{seed}`` folder's runs (the first of each seed), with intervals."""
    from acrolearn.provenance import provenance

    res: dict[str, list] = {}
    made_by: dict[str, set] = {}  # the acrolearn commit of each twin's runs (each folder's summary.json)
    wall: dict[str, float] = {}
    for name in configs:
        seen: dict[int, dict] = {}
        for out in sorted(work.glob(f"{name}-s*")):
            if (out / "summary.json").exists():
                summ = json.loads((out / "summary.json").read_text())
                made_by.setdefault(name, set()).add(summ.get("git_commit", "unknown"))
                wall[name] = wall.get(name, 0.0) + float(summ.get("wall_seconds", 0.0))
                for r in _per_run(out, target):
                    seen.setdefault(r["seed"], r)
        res[name] = [seen[k] for k in sorted(seen)]
    ok = all(len(v) >= 2 for v in res.values())
    args = [Path(a).name if Path(a).is_absolute() else a for a in sys.argv[1:]]  # no machine's folders
    doc = {**provenance(), "command": "python benchmarks/bench_identify_experiment.py " + " ".join(args),
           "runs_made_by_commit": {k: sorted(v) for k, v in made_by.items()},
           "wall_seconds_of_runs": wall, "load_average": [round(x, 2) for x in os.getloadavg()],
           "drawn": over, "identified": ident.get("params", ident), "target": target, "runs": res,
           "intervals": _intervals(res) if ok else None}
    Path(dest).write_text(json.dumps(doc, indent=1, default=float) + "\n")
    print(json.dumps({"runs_per_twin": {k: len(v) for k, v in res.items()}}), flush=True)


def main(argv=None) -> int:
    import tomli_w

    from acrolearn.config.rig import learn_config, load_settings
    from acrolearn.rig.identify_twin import draw, record

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=2027)
    ap.add_argument("--batches", type=int, default=2, help="0: only collect the finished runs in --work")
    ap.add_argument("--runs", type=int, default=2, help="runs per batch and twin")
    ap.add_argument("--episodes", type=int, help="episodes per run (default: the experiment's, 100)")
    ap.add_argument("--work", default="/tmp/acrolearn-bench-identify-experiment")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "identify-experiment.json"))
    args = ap.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    rs = load_settings()
    over = draw(np.random.default_rng([args.seed, 0]), rs)
    true_toml = work / "true.toml"
    true_toml.write_text(tomli_w.dumps(load_settings(None, over).to_dict()))
    if not (work / "excite" / "steps.jsonl").exists():
        record(work / "excite", over, seconds=100.0, seed=args.seed)
    if not (work / "ident" / "identified.toml").exists():
        ident = _cli("rig", "identify", "--log", str(work / "excite" / "steps.jsonl"), "--out", str(work / "ident"))
        (work / "ident.json").write_text(json.dumps(ident))
    ident = json.loads((work / "ident.json").read_text())
    target = learn_config(rs).task.target
    configs = {"true": str(true_toml), "identified": str(work / "ident" / "identified.toml"), "default": None}
    for b in range(args.batches):
        for name, conf in configs.items():
            seed = b * args.runs
            out = work / f"{name}-s{seed}"
            if not (out / "summary.json").exists():
                _cli("reproduce", "experiment", "--only", "ICO_exp", "--runs", str(args.runs), "--seed", str(seed),
                     "--workers", "1", "--out", str(out), *(["--config", conf] if conf else []),
                     *(["--episodes", str(args.episodes)] if args.episodes else []))
        _write(work, configs, over, ident, target, args.out)
    if args.batches == 0:
        _write(work, configs, over, ident, target, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
