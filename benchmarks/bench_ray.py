"""Benchmark: the same small study on a one-node and on a two-node Ray cluster on this machine.

    nice python benchmarks/bench_ray.py [--runs 2] [--episodes 10] [--study mass]

For each cluster size (one CPU per node; real clusters started with `ray start`, see
``acrolearn.experiments.backends.ray_local``) it runs `acrolearn study run STUDY --backend
ray --address ...` twice into fresh databases, "cold" and "warm" (the second job on the same
cluster: Ray starts worker processes per job, so each job's workers import acrolearn and
load numba's cache again; the second job gains only the operating system's file cache).  It
writes benchmarks/results/ray.json: the cluster start time, both study times, the runs per
node, the two-node/one-node ratios, the acrolearn version and commit, the machine and its
load (1-minute load average before and after each study).

Then, on the two-node cluster, ``node_kill``: the same study once more, its worker node's
processes killed (SIGKILL, as a lost machine goes) while a task runs there; recorded: the exit
code, the wall time, the runs written and per node, whether the database holds what the
two-node cold study's does (timing columns aside, ``Store.table_rows``), and the runs a rerun
writes (0: nothing was lost or left half-done).

On a machine of few cores shared with other work, two nodes of one CPU each cannot run
faster than its free cores allow: the numbers then mostly show Ray's overhead (node start,
worker start, task and result transfer) beside the training, not a cluster's speed-up.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _study(address: str, db: Path, args) -> dict:
    cmd = [sys.executable, "-m", "acrolearn", "study", "run", args.study, "--db", str(db), "--quiet", "--json",
           "--backend", "ray", "--address", address, "--runs", str(args.runs), "--workers", str(args.tasks),
           "--set", f"run.episodes={args.episodes}"]
    load0, t0 = _load(), time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode:
        raise SystemExit(f"bench_ray: the study failed (exit {r.returncode}): {r.stderr.strip()[-400:]}")
    s = json.loads(r.stdout)
    return {"wall_seconds": round(wall, 2), "runner_wall_seconds": round(s["wall_seconds"], 2),
            "runs_written": s["runs_written"], "runs_per_node": sorted(s["ray_nodes"].values(), reverse=True),
            "load_before": load0, "load_after": _load()}


def _contents(path: Path) -> dict:
    from acrolearn.store import Store

    with Store(path, read_only=True) as s:
        return {t: s.table_rows(t) for t in ("configurations", "study_configs", "runs", "episodes", "trajectories",
                                             "value_functions")}


def _node_kill(cluster, db: Path, reference: Path, args) -> dict:
    """The study with the worker node (node 1) killed while one of its tasks is in flight."""
    cmd = [sys.executable, "-m", "acrolearn", "study", "run", args.study, "--db", str(db), "--quiet", "--json",
           "--backend", "ray", "--address", cluster.address, "--runs", str(args.runs), "--workers", str(args.tasks),
           "--set", f"run.episodes={args.episodes}"]
    load0, t0 = _load(), time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        while not cluster.task_running(1):
            if proc.poll() is not None or time.perf_counter() - t0 > 600:
                raise SystemExit("bench_ray: no task ran on the worker node to kill")
            time.sleep(0.02)
        killed_at = time.perf_counter() - t0
        cluster.kill_node(1)
        out, err = proc.communicate(timeout=900)
    finally:
        if proc.poll() is None:
            proc.kill()
    wall = time.perf_counter() - t0
    res = {"exit_code": proc.returncode, "killed_at_seconds": round(killed_at, 2), "wall_seconds": round(wall, 2),
           "load_before": load0, "load_after": _load()}
    if proc.returncode != 0:
        return {**res, "stderr": err.strip()[-400:]}
    s = json.loads(out)
    res.update(runs_written=s["runs_written"], runs_per_node=sorted(s["ray_nodes"].values(), reverse=True),
               same_content_as_two_node_cold=_contents(db) == _contents(reference))
    again = subprocess.run(cmd, capture_output=True, text=True)  # the head alone now: every run is there
    res["rerun_exit_code"] = again.returncode
    res["rerun_runs_written"] = json.loads(again.stdout)["runs_written"] if again.returncode == 0 else None
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--study", default="mass")
    ap.add_argument("--runs", type=int, default=2, help="runs per configuration (default 2)")
    ap.add_argument("--episodes", type=int, default=10, help="episodes per run (default 10)")
    ap.add_argument("--tasks", type=int, default=10, help="split the runs into at least this many tasks (--workers)")
    args = ap.parse_args()

    from acrolearn.experiments.backends.ray_local import LocalCluster
    from acrolearn.provenance import provenance

    out = {**provenance(), "study": args.study, "runs_per_configuration": args.runs, "episodes": args.episodes,
           "tasks": args.tasks,
           "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "node": platform.node(),
                       "processor": platform.processor() or platform.machine()},
           "clusters": {}}
    with tempfile.TemporaryDirectory(prefix="acrolearn-bench-ray-") as tmp:
        for nodes in (1, 2):
            t0 = time.perf_counter()
            with LocalCluster(nodes=nodes, cpus=1) as c:
                res = {"start_seconds": round(time.perf_counter() - t0, 2)}
                for phase in ("cold", "warm"):
                    res[phase] = _study(c.address, Path(tmp) / f"n{nodes}-{phase}.duckdb", args)
                    print(f"{nodes} node(s), {phase}: {res[phase]['wall_seconds']:.1f} s "
                          f"(runs per node {res[phase]['runs_per_node']}, load {res[phase]['load_after'][0]})",
                          file=sys.stderr, flush=True)
                if nodes == 2:
                    res["node_kill"] = _node_kill(c, Path(tmp) / "n2-kill.duckdb", Path(tmp) / "n2-cold.duckdb", args)
                    print(f"2 nodes, worker killed: {json.dumps(res['node_kill'])}", file=sys.stderr, flush=True)
            out["clusters"][f"{nodes}-node"] = res
    one, two = out["clusters"]["1-node"], out["clusters"]["2-node"]
    out["ratio_two_to_one"] = {p: round(two[p]["wall_seconds"] / one[p]["wall_seconds"], 3) for p in ("cold", "warm")}
    dest = Path(__file__).parent / "results" / "ray.json"
    dest.parent.mkdir(exist_ok=True)
    dest.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out["ratio_two_to_one"]), f"written to {dest}", file=sys.stderr)


if __name__ == "__main__":
    main()
