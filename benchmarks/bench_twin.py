"""A/B speed of the twin experiment: one ICO_exp run on the twin, two checkouts, interleaved.

    nice python benchmarks/bench_twin.py --a-tree /path/to/base/checkout            # about 5 minutes
    nice python benchmarks/bench_twin.py --a-tree ../base --episodes 100 --rounds 2

Each round runs one ICO_exp run of ``--episodes`` episodes (the run `acrolearn reproduce
experiment --only ICO_exp --runs 1` makes: :func:`acrolearn.rig.experiment.run_job`, the rig
runtime on the twin under the simulated clock) in a subprocess of checkout A, then of B
(``PYTHONPATH=<tree>/src``), A, B, ... so that a change of the machine's load hits both alike.
Per run: wall and CPU seconds of the run alone.  The result is B / A of the median CPU and wall
times, with the machine's load (``os.getloadavg``) before and after.  The step logs of A and B
are compared record by record (wall-clock fields aside: ``time_unix``, ``wall_s``,
``pi_seconds``, version and commit) and the learned models array by array: ``identical`` says
whether B computes exactly what A does.

Writes benchmarks/results/twin-ab.json.  Each tree's numba cache is warmed by one untimed run
of one episode first.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SNIPPET = r"""
import json, sys, time
from acrolearn.rig.experiment import jobs_for, plan, run_job
from acrolearn.provenance import provenance
from acrolearn.rig.study import load_study
study = load_study()
job = jobs_for(study, plan(study, ["ICO_exp"], 1, int(sys.argv[1]), 0, None, {}), sys.argv[2], echo=False)[0]
t0 = time.perf_counter(); c0 = time.process_time()
run_job(job)
print(json.dumps({"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0, "dir": job["dir"],
                  "provenance": provenance()}))
"""
WALL_CLOCK_FIELDS = {"time_unix", "acrolearn_version", "git_commit", "wall_s", "pi_seconds"}


def one(tree: Path, episodes: int, out: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree / "src"))
    res = subprocess.run([sys.executable, "-c", SNIPPET, str(episodes), str(out)], env=env, check=True,
                         capture_output=True, text=True, cwd=tree)
    return json.loads(res.stdout.strip().splitlines()[-1])


def _records(run_dir: Path) -> list[dict]:
    with gzip.open(run_dir / "steps.jsonl.gz", "rt") as f:
        return [{k: v for k, v in json.loads(line).items() if k not in WALL_CLOCK_FIELDS} for line in f]


def same_run(a: Path, b: Path) -> tuple[bool, str]:
    """Whether two run folders hold the same step log (wall-clock fields aside) and model arrays."""
    ra, rb = _records(a), _records(b)
    if len(ra) != len(rb):
        return False, f"step logs of {len(ra)} and {len(rb)} records"
    for i, (x, y) in enumerate(zip(ra, rb, strict=True)):
        if x != y:
            return False, f"step log record {i} differs"
    ma, mb = np.load(a / "model.npz"), np.load(b / "model.npz")
    for k in ma.files:
        if ma[k].dtype.kind != "U" and not np.array_equal(ma[k], mb[k]):
            return False, f"model array {k} differs"
    return True, f"{len(ra)} step-log records and {len(ma.files)} model entries equal"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a-tree", required=True, help="checkout of the base revision (a git worktree)")
    ap.add_argument("--b-tree", default=str(ROOT), help="checkout measured against it (default: this one)")
    ap.add_argument("--episodes", type=int, default=30, help="episodes of the run (default 30; 100 in the study)")
    ap.add_argument("--rounds", type=int, default=3, help="A, B pairs (default 3)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "twin-ab.json"))
    args = ap.parse_args(argv)
    trees = {"a": Path(args.a_tree).resolve(), "b": Path(args.b_tree).resolve()}
    load_before = list(os.getloadavg())
    times: dict[str, list[dict]] = {"a": [], "b": []}
    with tempfile.TemporaryDirectory(prefix="acrolearn-bench-twin-") as tmp:
        prov = {k: one(t, 1, Path(tmp) / f"warm-{k}")["provenance"] for k, t in trees.items()}  # warms numba's cache
        rev = {k: (v.get("git_commit") or "?")[:7] for k, v in prov.items()}
        for r in range(args.rounds):
            for k, t in trees.items():
                res = one(t, args.episodes, Path(tmp) / f"{k}{r}")
                res["load"] = round(os.getloadavg()[0], 2)
                times[k].append(res)
                print(f"round {r + 1} {k} ({rev[k]}): {res['wall']:.1f} s wall, {res['cpu']:.1f} s CPU, "
                      f"load {res['load']}", file=sys.stderr, flush=True)
        identical, why = same_run(Path(times["a"][0]["dir"]), Path(times["b"][0]["dir"]))
    med = {k: {m: statistics.median(x[m] for x in v) for m in ("wall", "cpu")} for k, v in times.items()}
    out = {"benchmark": "twin experiment, one ICO_exp run on the twin (simulated clock), A/B interleaved",
           "episodes": args.episodes, "rounds": args.rounds, **prov["b"],
           "a": prov["a"], "b": prov["b"],  # the checkouts by their version and commit (not their paths)
           "runs": {k: [{m: round(x[m], 3) for m in ("wall", "cpu")} | {"load": x["load"]} for x in v]
                    for k, v in times.items()},
           "median_seconds": {k: {m: round(x, 3) for m, x in v.items()} for k, v in med.items()},
           "ratio_b_over_a": {m: round(med["b"][m] / med["a"][m], 3) for m in ("wall", "cpu")},
           "identical": identical, "identical_detail": why,
           "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "node": platform.node()},
           "load_before": [round(x, 2) for x in load_before], "load_after": [round(x, 2) for x in os.getloadavg()]}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out["ratio_b_over_a"]), "identical:", identical, f"({why})", file=sys.stderr)
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
