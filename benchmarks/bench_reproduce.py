"""Benchmark: `acrolearn reproduce all`, end to end, each part timed against its budget.

    nice python benchmarks/bench_reproduce.py                 # the full run (10 runs per configuration)
    nice python benchmarks/bench_reproduce.py --reduced       # a reduced run (see below), minutes
    python benchmarks/bench_reproduce.py --runs 2 --parts smc,report   # some parts only

It runs the steps of `reproduce all` in-process, in order, through the same step list the
command uses (``acrolearn.cli.reproduce._all_steps``: each step is a command function
called with the namespace its command line parses to), into a fresh database and report
folder, and times each one.  It writes benchmarks/results/reproduce.json (the full run) or
reproduce-reduced.json (anything else; ``--out`` elsewhere): per part its wall time, its budget and the ratio,
the total, the acrolearn version and commit, the machine and its load (the 1-minute load
average before and after each part).

Budgets (full run, 2 cores): the goal of `reproduce all` is <= 60 min, and the parts'
budgets below sum to 56 min.  They follow the goals of the simulation studies (<= 4.5 min
under the paper's actuator, <= 7 min under the physical one) and give the twin experiments
20 min: about 55 min before the twin's own work (fake IMU, plant step) was compiled, about
25 min estimated since (0.43-0.47x the CPU time per run, ``benchmarks/bench_twin.py``); the rig
runtime, plain Python on purpose, is the larger part of a twin run now.

``--reduced`` is ``--runs 1`` plus shorter fixed-size parts: the sliding-mode comparison
with 1 run and 1 start of 60 s, the robustness study with 1 seed of 120 s, the twin
experiments with 20 episodes per run (of 100).  A reduced part's budget is the full budget
scaled by the part's share of the full work (runs x starts x seconds; runs x episodes for
the twin experiments); fixed costs (compiling, starting processes, the figures, the report)
are not scaled, so a reduced run spends a larger share on them than the full run does.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

# full-run budgets in seconds, per part (sum 3365 s = 56 min; goal of the whole <= 3600 s)
BUDGETS = {"simulation-paper": 270, "simulation-physical": 420, "general-paper": 385, "general-physical": 370,
           "smc": 300, "rotation": 120, "robustness": 240, "experiment": 1200, "report": 60}
FULL_RUNS = 10
# the fixed-size parts in full (the defaults `reproduce all` uses) and in --reduced
SMC_FULL = {"runs": 3, "starts": 5, "seconds": 300.0}
SMC_REDUCED = {"runs": 1, "starts": 1, "seconds": 60.0}
ROBUSTNESS_REDUCED = {"seeds": 1, "seconds": 120.0}
EXPERIMENT_EPISODES = 100  # episodes per twin run, every preset of the experimental study
EXPERIMENT_REDUCED = {"episodes": 20}


def part_name(argv: list[str], ns) -> str:
    """simulation-paper, general-physical, smc, rotation, robustness, experiment, report."""
    if argv[0] == "reproduce":
        name = argv[1]
    elif argv[0] == "study":
        name = argv[2]
    else:
        name = argv[0]
    if name in ("simulation", "general"):
        name += f"-{ns.actuator}"
    return name


def _robustness_full() -> dict:
    """The robustness sweep in full: `acrolearn robustness`'s default, read from the command, so that a
    full run's share is 1 (a grown default shows against the budget instead of scaling it)."""
    from acrolearn.cli.control import SWEEP_DEFAULTS

    return {"seeds": SWEEP_DEFAULTS["seeds"], "seconds": SWEEP_DEFAULTS["seconds"]}


def _share(part: str, runs: int, ns) -> float:
    """The part's work as a share of the full run's (1.0 for the report)."""
    if part == "smc":
        return (ns.runs * ns.starts * ns.seconds) / (SMC_FULL["runs"] * SMC_FULL["starts"] * SMC_FULL["seconds"])
    if part == "robustness":
        full = _robustness_full()
        return (ns.seeds * ns.seconds) / (full["seeds"] * full["seconds"])
    if part == "report":
        return 1.0
    if part == "experiment":
        return runs * (ns.episodes or EXPERIMENT_EPISODES) / (FULL_RUNS * EXPERIMENT_EPISODES)
    return runs / FULL_RUNS


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, help=f"runs per configuration (default {FULL_RUNS}; 1 with --reduced)")
    ap.add_argument("--reduced", action="store_true", help="--runs 1 and shorter smc and robustness parts")
    ap.add_argument("--parts", help="only these parts, comma-separated (default: all; names as in the JSON)")
    ap.add_argument("--workers", type=int)
    ap.add_argument("--keep", metavar="DIR", help="keep the database and the report in DIR (default: removed)")
    ap.add_argument("--out", metavar="FILE", help="write the times here (default: benchmarks/results/reproduce.json "
                                                   "for the full run, reproduce-reduced.json otherwise)")
    args = ap.parse_args()
    runs = args.runs or (1 if args.reduced else FULL_RUNS)
    if runs < 1:
        ap.error("--runs: must be >= 1")

    from acrolearn.cli.reproduce import _all_steps
    from acrolearn.provenance import provenance

    tmp = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="acrolearn-bench-reproduce-"))
    tmp.mkdir(parents=True, exist_ok=True)
    ns_all = argparse.Namespace(db=str(tmp / "results.duckdb"), out=str(tmp / "report"), overwrite=False,
                                workers=args.workers, runs=runs)
    steps = [(part_name(argv, ns), argv, ns) for argv, ns in _all_steps(ns_all)]
    unknown = set(args.parts.split(",")) - {p for p, _, _ in steps} if args.parts else set()
    if unknown:
        ap.error(f"--parts: unknown {', '.join(sorted(unknown))}; allowed: {', '.join(p for p, _, _ in steps)}")
    if args.reduced:
        for part, _argv, ns in steps:
            if part == "smc":
                vars(ns).update(SMC_REDUCED)
            elif part == "robustness":
                vars(ns).update(ROBUSTNESS_REDUCED)
            elif part == "experiment":
                vars(ns).update(EXPERIMENT_REDUCED)
    full = runs == FULL_RUNS and not args.reduced and not args.parts
    out = {**provenance(), "mode": "full" if full else "reduced", "runs_per_configuration": runs,
           "reduced_parts": {"smc": SMC_REDUCED, "robustness": ROBUSTNESS_REDUCED, "experiment": EXPERIMENT_REDUCED}
           if args.reduced else None,
           "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "node": platform.node(),
                       "processor": platform.processor() or platform.machine(), "workers": args.workers},
           "load_before": _load(), "parts": {}}
    dest = Path(args.out) if args.out else Path(__file__).parent / "results" / (
        "reproduce.json" if full else "reproduce-reduced.json")
    t_all = time.perf_counter()

    def write():  # after every part: a run stopped part-way keeps the parts it finished
        total = time.perf_counter() - t_all
        budgets = [p["budget_seconds"] for p in out["parts"].values() if p["budget_seconds"] is not None]
        out.update(wall_seconds_total=round(total, 2), budget_seconds_total=round(sum(budgets), 2),
                   ratio_to_budget_total=round(total / sum(budgets), 3) if budgets else None,
                   load_after=_load(), complete=len(out["parts"]) == len(steps) and
                   all(p["exit_code"] == 0 for p in out["parts"].values()))
        dest.parent.mkdir(exist_ok=True)
        dest.write_text(json.dumps(out, indent=2) + "\n")
        return total, sum(budgets)

    try:
        for part, argv, ns in steps:
            if args.parts and part not in args.parts.split(","):
                continue
            print(f"[{part}] acrolearn {' '.join(argv)}", file=sys.stderr, flush=True)
            load0, t0 = _load(), time.perf_counter()
            code = ns.func(ns)
            wall = time.perf_counter() - t0
            budget = BUDGETS.get(part)
            scaled = None if budget is None else budget * _share(part, runs, ns)
            out["parts"][part] = {"command": "acrolearn " + " ".join(argv), "exit_code": code,
                                  "wall_seconds": round(wall, 2), "budget_seconds_full": budget,
                                  "budget_seconds": None if scaled is None else round(scaled, 2),
                                  "ratio_to_budget": None if scaled is None else round(wall / scaled, 3),
                                  "load_before": load0, "load_after": _load()}
            write()
            print(f"[{part}] {wall:.1f} s (budget {scaled:.0f} s), exit {code}" if scaled is not None else
                  f"[{part}] {wall:.1f} s, exit {code}", file=sys.stderr, flush=True)
            if code:
                break
    finally:
        total, budget = write()
        print(f"total {total:.1f} s (budget {budget:.0f} s); written to {dest}", file=sys.stderr)
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)

if __name__ == "__main__":
    main()
