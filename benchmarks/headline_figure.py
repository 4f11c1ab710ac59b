"""The README's headline figure: the paper's learner on the ICO, and the general learner on the
physical actuator, each trained here, beside the band [-2, -1] of the paper's study section.

    python benchmarks/headline_figure.py [--runs 10] [--episodes 300] [--episode-seconds 1000]
                                         [--out docs/assets/headline.png]

Trains the presets ``ico`` (the paper's learner and actuator) and ``ico-physical`` (the general
learner on the momentum-consistent actuator; docs/general-learner.md) with the same code path as
``acrolearn train`` on all cores, and draws each preset's LC30 as mean +- sigma over its runs
(:func:`acrolearn.viz.figures.lc_bands`) beside the band [-2, -1] in which the paper's study
section sees a good curve's mean end (case 3, Section V-A; of the ICO the paper says "close to a
desired energy level").  The legend gives each preset's final LC30 with a 95 % bootstrap
interval of the mean over runs (scipy.stats.bootstrap).  Writes the PNG (provenance in its
metadata) and, beside it, a JSON file of the numbers drawn, the wall time and the load average
before and after.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
PAPER_ICO_INTERVAL = (-2.0, -1.0)  # Section V-A, of case 3: "the curve of the corresponding mean moves into [-2, -1]"
PRESETS = (("ico", "paper's learner, ICO, paper actuator"),
           ("ico-physical", "general learner, physical actuator"))


def _interval(finals):
    """95 % bootstrap interval of the mean over runs (None with fewer than 3 runs)."""
    import numpy as np
    from scipy.stats import bootstrap

    if len(finals) < 3 or np.ptp(finals) == 0:
        return None
    res = bootstrap((np.asarray(finals),), np.mean, confidence_level=0.95, n_resamples=9999,
                    method="percentile", random_state=0)
    return [float(res.confidence_interval.low), float(res.confidence_interval.high)]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--episode-seconds", type=float, default=None, help="default: the presets' 1000 s")
    ap.add_argument("--workers", type=int)
    ap.add_argument("--out", default=str(HERE.parent / "docs" / "assets" / "headline.png"))
    args = ap.parse_args(argv)
    if args.runs < 1 or args.episodes < 1:
        ap.error("--runs and --episodes must be >= 1")

    import numpy as np

    from acrolearn.analysis.curves import final_lc30
    from acrolearn.config.presets import load_preset
    from acrolearn.learning.train import train
    from acrolearn.outputs import write_file_atomic
    from acrolearn.provenance import provenance
    from acrolearn.viz.figures import lc_bands, save_figure

    out = Path(args.out)
    if out.suffix.lower() != ".png":
        ap.error("--out must name a .png file")
    out.parent.mkdir(parents=True, exist_ok=True)
    load_before, prov = os.getloadavg()[0], provenance()  # the code that trains, before anything changes
    t0 = time.perf_counter()
    curves, record = {}, {}
    for name, what in PRESETS:
        overrides = {"run.runs": args.runs, "run.episodes": args.episodes}
        if args.episode_seconds is not None:
            overrides["run.episode_seconds"] = args.episode_seconds
        cfg = load_preset(name, overrides)
        t1 = time.perf_counter()
        results = train(cfg, workers=args.workers)
        lc = np.array([r.episodes["mean_reward"] for r in results])
        finals = [final_lc30(x) for x in lc]
        ci = _interval(finals)
        mean, std = float(np.mean(finals)), float(np.std(finals))
        label = f"{what}: final LC30 {mean:.2f}" + (f", 95 % CI [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else "")
        curves[label] = lc
        record[name] = {"description": what, "actuator": cfg.actuator.model, "runs": args.runs,
                        "episodes": args.episodes, "episode_seconds": cfg.run.episode_seconds,
                        "final_lc30_mean": mean, "final_lc30_std": std, "final_lc30_ci95_of_mean": ci,
                        "final_lc30_per_run": [float(x) for x in finals],
                        "wall_seconds": round(time.perf_counter() - t1, 1)}
    fig = lc_bands(curves, f"{args.runs} runs each, {args.episodes} episodes of "
                           f"{record['ico']['episode_seconds']:g} s")
    ax = fig.axes[0]
    ax.axhspan(*PAPER_ICO_INTERVAL, color="tab:green", alpha=0.12, lw=0,
               label="paper: a good curve's mean ends in [-2, -1] (Section V-A)")
    ax.legend(loc="lower right", fontsize="small")
    ax.set_ylim(bottom=max(ax.get_ylim()[0], -12.0))
    meta = {"title": "acrolearn: LC30 of the paper's learner and the general learner", "source": "trained by "
            "benchmarks/headline_figure.py", "runs": args.runs, "episodes": args.episodes}
    with tempfile.TemporaryDirectory() as tmp:
        png, = save_figure(fig, Path(tmp) / "figure", meta, dpi=110, formats=("png",))
        write_file_atomic(out, png.read_bytes())
    summary = {**prov, "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
               "machine": {"cpus": os.cpu_count(), "processor": platform.machine(),
                           "python": platform.python_version()},
               "load_average_1min_before": round(load_before, 2),
               "load_average_1min_after": round(os.getloadavg()[0], 2),
               "wall_seconds": round(time.perf_counter() - t0, 1),
               "paper_ico_interval": list(PAPER_ICO_INTERVAL), "presets": record}
    write_file_atomic(out.with_suffix(".json"), json.dumps(summary, indent=1) + "\n")
    for name, r in record.items():
        ci = r["final_lc30_ci95_of_mean"]
        print(f"{name}: final LC30 {r['final_lc30_mean']:.3f} +- {r['final_lc30_std']:.3f} over {r['runs']} runs"
              + (f", 95 % CI of the mean [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else "") + f", {r['wall_seconds']} s")
    print(f"wrote {out} and {out.with_suffix('.json')}")


if __name__ == "__main__":
    main()
