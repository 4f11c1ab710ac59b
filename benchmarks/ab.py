"""A/B speed of two revisions of acrolearn, interleaved on the same machine.

    python benchmarks/ab.py --a 63f237f --b HEAD              # about 3 minutes
    python benchmarks/ab.py --a HEAD~1 --b HEAD --preset ico-physical --rounds 6

Each revision is checked out into a temporary git worktree and trained in its own
subprocess (``PYTHONPATH=<worktree>/src``) through the public API only
(``acrolearn.load_preset`` and ``acrolearn.train`` on one worker), so revisions whose module
paths differ compare fairly.  The rounds alternate A, B, A, B, ... so that a change in the
machine's load hits both alike; each round reports the run's CPU seconds per million agent
steps (CPU time of the subprocess, less sensitive to load than wall time) and the wall time.
The result is the ratio B / A of the median CPU time per step, with a 95 % bootstrap interval
over the rounds' ratios (``scipy.stats.bootstrap``), and the machine's load.

Writes benchmarks/results/ab.json (with acrolearn's version and commit) and prints a table.
The numba cache of each worktree is warmed by one untimed run first.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SNIPPET = r"""
import json, resource, sys, time
import acrolearn
cfg = acrolearn.load_preset(sys.argv[1], json.loads(sys.argv[2]))
t0 = time.perf_counter(); c0 = time.process_time()
res = acrolearn.train(cfg, list(range(cfg.run.runs)), workers=1)
wall = time.perf_counter() - t0; cpu = time.process_time() - c0
print(json.dumps({"wall": wall, "cpu": cpu, "steps": int(sum(r.steps for r in res))}))
"""


def worktree(rev: str, where: Path) -> Path:
    path = where / rev.replace("/", "_")
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(path), rev], check=True)
    return path


def one(tree: Path, preset: str, overrides: dict) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree / "src"))
    out = subprocess.run([sys.executable, "-c", SNIPPET, preset, json.dumps(overrides)], env=env, check=True,
                         capture_output=True, text=True, cwd=tree)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", required=True, help="the base revision (a commit, tag or HEAD~N)")
    ap.add_argument("--b", default="HEAD", help="the revision measured against it (default: HEAD)")
    ap.add_argument("--preset", default="ico", help="the preset trained (default: ico)")
    ap.add_argument("--episodes", type=int, default=60, help="episodes per run (default: 60)")
    ap.add_argument("--runs", type=int, default=2, help="runs per round (default: 2)")
    ap.add_argument("--rounds", type=int, default=8, help="A/B pairs (default: 8)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "ab.json")
    args = ap.parse_args(argv)
    from scipy.stats import bootstrap

    overrides = {"run.episodes": args.episodes, "run.runs": args.runs}
    with tempfile.TemporaryDirectory(prefix="acrolearn-ab-") as tmp:
        trees = {}
        try:
            for k, rev in (("a", args.a), ("b", args.b)):
                trees[k] = worktree(rev, Path(tmp))
                one(trees[k], args.preset, {"run.episodes": 2, "run.runs": 1})  # warm the numba cache
            rows = []
            for i in range(args.rounds):
                order = ("a", "b") if i % 2 == 0 else ("b", "a")
                r = {k: one(trees[k], args.preset, overrides) for k in order}
                rows.append(r)
                us = {k: 1e6 * r[k]["cpu"] / r[k]["steps"] for k in "ab"}
                print(f"round {i + 1}: A {us['a']:.3f} us/step  B {us['b']:.3f} us/step  "
                      f"B/A {us['b'] / us['a']:.3f}", flush=True)
        finally:
            for t in trees.values():
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(t)], check=False)
    cpu = {k: np.array([1e6 * r[k]["cpu"] / r[k]["steps"] for r in rows]) for k in "ab"}
    ratios = cpu["b"] / cpu["a"]
    ci = bootstrap((ratios,), np.median, confidence_level=0.95, method="percentile",
                   random_state=np.random.default_rng(0)).confidence_interval
    same_steps = all(r["a"]["steps"] == r["b"]["steps"] for r in rows)
    sys.path.insert(0, str(ROOT / "src"))
    from acrolearn.provenance import provenance

    result = {
        **provenance(),
        "a": args.a, "b": args.b, "preset": args.preset, "overrides": overrides, "rounds": args.rounds,
        "us_per_step_a": cpu["a"].tolist(), "us_per_step_b": cpu["b"].tolist(),
        "ratio_b_over_a_median": float(np.median(ratios)),
        "ratio_ci95": [float(ci.low), float(ci.high)],
        "same_steps": same_steps,
        "load_average": list(os.getloadavg()),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = args.out.with_suffix(".json.tmp")
    tmp_out.write_text(json.dumps(result, indent=1) + "\n")
    tmp_out.replace(args.out)
    print(f"B/A CPU time per step: median {result['ratio_b_over_a_median']:.3f}, "
          f"95 % CI [{ci.low:.3f}, {ci.high:.3f}] over {args.rounds} rounds; same steps: {same_steps}; "
          f"load {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
