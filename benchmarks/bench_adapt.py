"""Benchmark: adaptation after a change of the plant, the recovery time K of each learner.

    nice -n 10 python benchmarks/bench_adapt.py [--runs 10] [--at 300] [--after 40] [--ref-runs 5]
        [--part FILE --learner LABEL ...]
    python benchmarks/bench_adapt.py --merge FILE ...

For each learner (:data:`LEARNERS`: the paper's learner ``ico``, the general learner
``ico-physical``, the adaptive ``ico-adaptive`` and its variants of the forgetting time constant),
:func:`acrolearn.experiments.adaptation.run`: ``--runs`` runs trained ``--at`` episodes on the
nominal plant, then ``--after`` episodes on the changed plant (m2 -25 %, servo 25 % slower), and
the reference from scratch on each changed plant (``--ref-runs`` runs); K with its bootstrap
interval over runs.

``--part FILE`` writes the learners given by ``--learner`` to FILE (so that learners can run
in separate processes); ``--merge`` joins such parts into benchmarks/results/adapt.json.  Without
either, every learner runs here and adapt.json is written.  Each part records its command,
the 1-min load average before and after (``os.getloadavg``, as ``uptime`` shows it), the wall
time, and acrolearn's version and commit.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "adapt.json"

# label -> (preset, overrides)
LEARNERS = {
    "ico": ("ico", {}),
    "ico-physical": ("ico-physical", {}),
    "ico-adaptive": ("ico-adaptive", {}),  # forget_episodes = 10
    "ico-adaptive-tau30": ("ico-adaptive", {"learner.forget_episodes": 30.0}),
    "ico-adaptive-tau3": ("ico-adaptive", {"learner.forget_episodes": 3.0}),
}


def run_part(labels, runs: int, at: int, after: int, changes, workers: int, ref_runs: int, part=None,
             mode: str = "all") -> dict:
    """mode: ``all`` (adaptation and references), ``adapt`` (no references), ``reference`` (only they)."""
    from acrolearn.config.presets import load_preset
    from acrolearn.experiments.adaptation import k_text, reference, run
    from acrolearn.outputs import write_file_atomic
    from acrolearn.provenance import provenance

    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    learners = {}
    prov = provenance()  # the code that runs: the commit at the start

    def doc(learners):
        return _doc(learners, runs, at, after, workers, ref_runs, load0, t0, prov)

    for label in labels:
        preset, ov = LEARNERS[label]
        cfg = load_preset(preset, {"run.runs": runs, **ov})
        t = time.perf_counter()

        def stage(name, label=label, t=t):
            print(f"{label}: {name} done at {time.perf_counter() - t:.0f} s (load {os.getloadavg()[0]:.1f})",
                  flush=True)

        if mode == "reference":
            res = {"references": {p: reference(cfg, p, at, ref_runs, workers) for p in changes},
                   "wall_seconds": time.perf_counter() - t}
            learners[label] = res
            print(f"{label}: references {res['references']}", flush=True)
            if part:
                write_file_atomic(part, json.dumps(doc(learners), indent=1) + "\n")
            continue
        res = run(cfg, changes, at=at, after=after, workers=workers, reference_runs=ref_runs, on_stage=stage,
                  references={} if mode == "adapt" else None)
        res.update(preset=preset, overrides=ov, forget_episodes=cfg.learner.forget_episodes,
                   wall_seconds=time.perf_counter() - t, config=cfg.to_toml())
        learners[label] = res
        print(f"{label}: nominal final LC30 {res['nominal_final_lc30']['mean']:.3f}  "
              + "  ".join(f"{p}: K {k_text(c['recovery'])} ref {c['recovery']['reference']:.3f}"
                          for p, c in res["changes"].items() if "recovery" in c), flush=True)
        if part:  # what is done so far, after each learner
            write_file_atomic(part, json.dumps(doc(learners), indent=1) + "\n")
    return doc(learners)


def _doc(learners, runs, at, after, workers, ref_runs, load0, t0, prov):
    # a path outside the checkout is named by its file name only (the record names no machine's folders)
    args = [Path(a).name if Path(a).is_absolute() else a for a in sys.argv]
    return {**prov, "command": " ".join([Path(sys.executable).name, *args]),
            "machine": platform.machine(), "cpus": os.cpu_count(), "runs": runs, "reference_runs": ref_runs,
            "at": at, "after": after,
            "workers": workers, "load_average_1min_before": round(load0, 2),
            "load_average_1min_after": round(os.getloadavg()[0], 2),
            "wall_seconds": round(time.perf_counter() - t0, 1), "learners": learners}


def merge(parts) -> dict:
    """Join parts: the learners' adaptation runs, with K from references computed in other parts."""
    from acrolearn.experiments.adaptation import with_recovery

    docs = [json.loads(Path(p).read_text()) for p in parts]
    learners, refs = {}, {}
    for d in docs:
        for label, r in d["learners"].items():
            if "references" in r:
                refs.setdefault(label, {}).update(r["references"])
            else:
                learners[label] = r
    for label, r in learners.items():
        for p, c in r["changes"].items():
            if "recovery" not in c and p in refs.get(label, {}):
                with_recovery(c, refs[label][p])
    learners = {k: {**v, "changes": {p: c for p, c in v["changes"].items() if "recovery" in c}}
                for k, v in learners.items()}
    table = {label: {"nominal_final_lc30": r["nominal_final_lc30"]["mean"], "forget_episodes": r["forget_episodes"],
                     **{p: {k: c["recovery"][k] for k in ("K", "ci_low", "ci_high", "reference", "horizon")}
                        | {"final_lc30_after": c["final_lc30_after"]["mean"]} for p, c in r["changes"].items()}}
             for label, r in learners.items()}
    return {"parts": [{k: v for k, v in d.items() if k != "learners"} for d in docs], "table": table,
            "learners": learners}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--at", type=int, default=300)
    ap.add_argument("--after", type=int, default=40)
    ap.add_argument("--ref-runs", type=int, default=5, help="runs of each reference from scratch (default 5)")
    ap.add_argument("--change", action="append", help="perturbations (default m2, servo)")
    ap.add_argument("--learner", action="append", choices=list(LEARNERS))
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--part", help="write these learners' results to this file")
    ap.add_argument("--merge", nargs="+", help="join parts into benchmarks/results/adapt.json")
    ap.add_argument("--mode", choices=["all", "adapt", "reference"], default="all",
                    help="adapt: the adaptation runs only; reference: the references from scratch only (for --part)")
    args = ap.parse_args()
    from acrolearn.outputs import write_file_atomic

    if args.merge:
        doc = merge(args.merge)
    else:
        doc = run_part(args.learner or list(LEARNERS), args.runs, args.at, args.after, args.change or ["m2", "servo"],
                       args.workers, args.ref_runs, args.part, args.mode)
        if args.part:
            return
        doc = merge_doc(doc)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    write_file_atomic(OUT, json.dumps(doc, indent=1) + "\n")
    print(json.dumps(doc["table"], indent=1))


def merge_doc(doc: dict) -> dict:
    """One part as the merged document."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "part.json"
        p.write_text(json.dumps(doc))
        return merge([p])


if __name__ == "__main__":
    main()
