"""Benchmark: the paper's four simulation studies, full length, one actuator model.

    python benchmarks/bench_study.py [--actuator paper] [--runs 10] [--db PATH] [--keep]

Runs `acrolearn reproduce simulation` in-process (the same code path: study runner,
database writes, report) into a fresh database and writes
benchmarks/results/study-<actuator>.json: wall time, agent steps per second, the share of
each part (episode loop, model update, policy iteration, database writes, report) and the
final LC30 per configuration.  Goal: <= 10 minutes wall on the 2-core machine, aim 5.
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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--actuator", default="paper", choices=["paper", "physical"])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--db", help="database path (default: a temporary file)")
    ap.add_argument("--report", help="report folder (default: a temporary folder)")
    ap.add_argument("--workers", type=int)
    ap.add_argument("--set", action="append", default=[], help="override (for a quick trial)")
    args = ap.parse_args()

    from acrolearn._parallel import default_workers
    from acrolearn.cli import _overrides
    from acrolearn.experiments.studies import execute, list_studies, plan
    from acrolearn.provenance import provenance
    from acrolearn.report import build_db_report
    from acrolearn.store import Store

    tmp = Path(tempfile.mkdtemp(prefix="acrolearn-bench-"))
    db = Path(args.db) if args.db else tmp / "study.duckdb"
    report = Path(args.report) if args.report else tmp / "report"
    workers = args.workers or default_workers()
    names = list(list_studies(paper_only=True))
    load_before = [round(x, 2) for x in os.getloadavg()]
    t0 = time.perf_counter()
    with Store(db) as store:
        pl = plan(store, names, args.actuator, args.runs, _overrides(args.set), workers=workers)
        done_before = pl.runs_done
        t_plan = time.perf_counter()
        n = {"runs": 0}

        def progress(kind, config_id, run, episode=None):
            if kind == "run":
                n["runs"] += 1
                el = time.perf_counter() - t0
                print(f"\r{n['runs']}/{pl.runs_total - done_before} runs, {el:.0f} s", end="", file=sys.stderr)

        stats = execute(store, pl, workers=workers, progress=progress)
        print(file=sys.stderr)
        t_runs = time.perf_counter()
        status = {s: store.study_status(s, args.actuator) for s in names}
        build_db_report(store, report, [args.actuator])
        t_rep = time.perf_counter()
    wall = t_rep - t0
    busy = stats["kernel_seconds"] + stats["merge_seconds"] + stats["pi_seconds"]
    out = {
        **provenance(),
        "machine": {"cpus": os.cpu_count(), "workers": workers, "python": platform.python_version(),
                    "processor": platform.processor() or platform.machine()},
        "load_average_before": load_before, "load_average_after": [round(x, 2) for x in os.getloadavg()],
        "actuator": args.actuator, "runs_per_configuration": args.runs, "overrides": args.set,
        "configurations": len(pl.configs), "runs_trained": stats["runs_written"], "runs_done_before": done_before,
        "agent_steps": stats["steps"],
        "wall_seconds_total": wall,
        "wall_seconds_training_and_writes": t_runs - t_plan,
        "wall_seconds_report": t_rep - t_runs,
        "agent_steps_per_second": stats["steps"] / (t_runs - t_plan) if stats["steps"] else None,
        "agent_steps_per_second_per_core": stats["steps"] / (t_runs - t_plan) / workers if stats["steps"] else None,
        "cpu_seconds": {"episode_loop": stats["kernel_seconds"], "model_update": stats["merge_seconds"],
                        "policy_iteration": stats["pi_seconds"], "database_writes": stats["write_seconds"]},
        "shares_of_worker_time": {"episode_loop": stats["kernel_seconds"] / busy, "model_update":
                                  stats["merge_seconds"] / busy, "policy_iteration": stats["pi_seconds"] / busy}
        if busy else None,
        "database_write_share_of_wall": stats["write_seconds"] / wall,
        "report_share_of_wall": (t_rep - t_runs) / wall,
        "final_lc30": {s: {r["label"]: [r["final_lc30_mean"], r["final_lc30_std"], r["runs_done"]] for r in rows}
                       for s, rows in status.items()},
        "database_bytes": db.stat().st_size,
    }
    dest = Path(__file__).parent / "results" / f"study-{args.actuator}.json"
    if args.set or args.runs != 10:
        dest = dest.with_name(f"study-{args.actuator}-trial.json")
    dest.parent.mkdir(exist_ok=True)
    dest.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps({k: out[k] for k in ("wall_seconds_total", "agent_steps_per_second",
                                          "agent_steps_per_second_per_core", "shares_of_worker_time")}, indent=1))
    print(f"written to {dest}; database {db}, report {report / 'index.html'}")
    if not args.db and not args.report:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
