"""Speed A/B: policy iteration and the end-to-end rate, this tree against another checkout, back to back.

    python benchmarks/bench_speed.py                         # this tree only
    python benchmarks/bench_speed.py --baseline /tmp/base    # A = that checkout's src/, B = this tree
    python benchmarks/bench_speed.py --baseline /tmp/base --rounds 3 --episodes 60

Each side runs in its own process (``PYTHONPATH=<side>/src``), A and B alternating for
``--rounds`` rounds, so that both see the same machine load; the ratios B / A are taken
round by round and their median reported.  Times are CPU seconds of the probe process
(``time.process_time``), much less sensitive than wall time to the other processes on a
shared machine; ``uptime``'s load is recorded before every probe.  Measured per side:

- cold policy iteration (from v = 0, policy = 0) on the model of 20 episodes of case 6
  (7201 states) under the paper and the physical actuator: the median of 7 repetitions;
- a reduced physical-actuator study: ``--configs`` (default ico, case4, case6) trained for
  ``--episodes`` episodes, ``--runs`` runs each, in one process (what one study worker
  does): CPU seconds, and the share of policy iteration in the worker's time;
- the ICO end to end (paper actuator, 2 runs batched, policy iteration included): agent
  steps per CPU second, i.e. per core.

Each side also hashes what its reduced study learned (every episode's reward, energy and
policy-iteration count, and the final policies, per configuration): ``same_results`` says
whether the two sides learned the same, so a speed change that alters a policy shows.

Writes benchmarks/results/speed.json (``--out``: another file).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve()
ROOT = HERE.parents[1]


def _train_batch():
    try:
        from acrolearn.learning.train import train_batch
    except ImportError:  # a checkout from before the training drivers left the kernel
        from acrolearn.learning.train import train_batch
    return train_batch


def probe(configs: list[str], episodes: int, runs: int) -> dict:
    """The measurements of one side, in this process."""
    import numpy as np

    from acrolearn.config.presets import load_preset
    from acrolearn.learning.model import TabularModel

    train_batch = _train_batch()
    out: dict = {"cold_pi_cpu_ms": {}, "study": {}}
    train_batch(load_preset("case8", {"run.episodes": 2, "run.episode_seconds": 5.0,
                                      "actuator.model": "physical"}), [0])  # compile / load the caches
    for actuator in ("paper", "physical"):
        cfg = load_preset("case6", {"run.episodes": 20, "actuator.model": actuator})
        src = train_batch(cfg, [0])[0].model
        arrs = {k: v.copy() for k, v in src.arrays().items()}
        times = []
        for _ in range(7):
            m = TabularModel.from_arrays(src.n_states, src.n_actions, arrs, order=src.order)
            m.v[:] = 0.0
            m.policy[:] = 0
            c0 = time.process_time()
            m.policy_iteration(cfg.learner.gamma, "exact")
            times.append(time.process_time() - c0)
        out["cold_pi_cpu_ms"][f"case6-{actuator}"] = float(np.median(times) * 1e3)
    cpu = pi = busy = 0.0
    for name in configs:
        cfg = load_preset(name, {"run.episodes": episodes, "actuator.model": "physical"})
        c0 = time.process_time()
        res = train_batch(cfg, list(range(runs)))
        c = time.process_time() - c0
        p = sum(r.pi_seconds for r in res)
        b = sum(r.kernel_seconds + r.merge_seconds + r.pi_seconds for r in res)
        out["study"][name] = {"cpu_seconds": c, "pi_share_of_worker_time": p / b, "results_sha256": _learned(res)}
        cpu += c
        pi += p
        busy += b
    out["study_cpu_seconds"] = cpu
    out["study_pi_share_of_worker_time"] = pi / busy
    out["study_pi_seconds"] = pi
    cfg = load_preset("ico", {"run.episodes": max(episodes // 3, 10)})
    c0 = time.process_time()
    res = train_batch(cfg, [0, 1])
    out["ico_steps_per_cpu_second"] = sum(r.steps for r in res) / (time.process_time() - c0)
    return out


def _learned(results) -> str:
    """sha256 of what the runs learned: their curves (no timings) and final policies."""
    import hashlib

    import numpy as np

    h = hashlib.sha256()
    for r in results:
        for k in ("mean_reward", "mean_energy", "pi_iterations"):
            h.update(np.ascontiguousarray(r.episodes[k]).tobytes())
        h.update(np.ascontiguousarray(r.model.policy).tobytes())
    return h.hexdigest()


def _load() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "load: unknown (no uptime)"


def _commit_of(src: Path) -> str:
    """The commit of the checkout that holds ``src`` (a path would name this machine's folders)."""
    p = subprocess.run(["git", "-C", str(src), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    dirty = subprocess.run(["git", "-C", str(src), "status", "--porcelain", "--", "."], capture_output=True,
                           text=True).stdout.strip()
    return (p.stdout.strip() or "unknown") + ("+dirty" if dirty else "")


def _side(src: Path, args) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src)}
    cmd = [sys.executable, str(HERE), "--probe", "--configs", ",".join(args.configs), "--episodes",
           str(args.episodes), "--runs", str(args.runs)]
    load = _load()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"the probe of {src} failed:\n{p.stderr[-2000:]}")
    return {"load_before": load, **json.loads(p.stdout.strip().splitlines()[-1])}


def _ratio(b: dict, a: dict, key: str) -> float:
    return b[key] / a[key]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", type=Path, help="the checkout to compare with (its src/ is imported)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--configs", type=lambda s: s.split(","), default=["ico", "case4", "case6"])
    ap.add_argument("--episodes", type=int, default=60)
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=HERE.parent / "results" / "speed.json", help="the result file")
    ap.add_argument("--probe", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.probe:
        print(json.dumps(probe(args.configs, args.episodes, args.runs)))
        return 0
    sides = {"B": ROOT / "src"}
    if args.baseline is not None:
        sides = {"A": args.baseline.resolve() / "src", **sides}
    rounds = []
    for r in range(args.rounds):
        got = {}
        for name, src in sides.items():
            got[name] = _side(src, args)
            print(f"round {r + 1} {name}: {json.dumps(got[name])}", file=sys.stderr)
        rounds.append(got)
    from acrolearn.provenance import provenance

    res: dict = {**provenance(), "command": "python benchmarks/bench_speed.py " + " ".join(argv or sys.argv[1:]),
                 "settings": {"configs": args.configs, "episodes": args.episodes, "runs": args.runs,
                              "rounds": args.rounds, "cpus": os.cpu_count()},
                 "sides": {k: _commit_of(v) for k, v in sides.items()}, "rounds": rounds}
    if "A" in sides:
        keys = {"cold_pi_case6_paper": ("cold_pi_cpu_ms", "case6-paper"),
                "cold_pi_case6_physical": ("cold_pi_cpu_ms", "case6-physical"),
                "study_cpu_seconds": ("study_cpu_seconds", None),
                "study_pi_seconds": ("study_pi_seconds", None),
                "ico_steps_per_cpu_second": ("ico_steps_per_cpu_second", None)}
        med = {}
        for label, (k, sub) in keys.items():
            vals = [(g["B"][k][sub] / g["A"][k][sub]) if sub else _ratio(g["B"], g["A"], k) for g in rounds]
            med[label] = statistics.median(vals)
        res["ratio_B_over_A_median"] = med
        res["same_results"] = all(g[side]["study"][c]["results_sha256"] == rounds[0]["A"]["study"][c]["results_sha256"]
                                  for g in rounds for side in sides for c in args.configs)
    dest = args.out
    dest.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res.get("ratio_B_over_A_median", rounds[-1]["B"]), indent=1))
    print(f"written to {dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
