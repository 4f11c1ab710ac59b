"""The ``acrolearn`` command line.

Exit codes: 0 success; 2 bad input (config, argument, file), with one line naming the
field and what is allowed, and nothing written; 1 a failure at run time (disk full,
interrupted), with one line.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from .config import ConfigError, list_presets, load_preset, parse_override


class UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        raise UsageError(f"{self.prog}: {message}")


def _err(msg: str, code: int) -> int:
    print(f"acrolearn: error: {msg}", file=sys.stderr)
    return code


# ----------------------------------------------------------------------------- presets
def cmd_presets(args) -> int:
    from rich.console import Console
    from rich.table import Table

    presets = list_presets()
    if args.json:
        print(json.dumps(presets, indent=2))
        return 0
    t = Table(title="acrolearn presets", show_lines=False)
    t.add_column("name", style="bold")
    t.add_column("description")
    for k, v in presets.items():
        t.add_row(k, v)
    Console().print(t)
    return 0


# ----------------------------------------------------------------------------- train
def build_config(args):
    overrides = {}
    for item in args.set or []:
        k, v = parse_override(item)
        overrides[k] = v
    if args.actuator is not None:
        overrides["actuator.model"] = args.actuator
    if args.episodes is not None:
        overrides["run.episodes"] = args.episodes
    if args.episode_seconds is not None:
        overrides["run.episode_seconds"] = args.episode_seconds
    if args.seed is not None:
        overrides["run.seed"] = args.seed
    if args.runs is not None:
        overrides["run.runs"] = args.runs
    if getattr(args, "angle_step", None) is not None:
        overrides["actuator.angle_step_deg"] = args.angle_step
    return load_preset(args.preset, overrides)


def cmd_train(args) -> int:
    from .analysis import summarize
    from .artifacts import OutputError, finish_out, prepare_out, write_run_dir
    from .engine import default_workers

    try:
        cfg = build_config(args)
    except ConfigError as e:
        return _err(str(e), 2)
    if args.workers is not None and args.workers < 1:
        return _err(f"--workers: must be >= 1, got {args.workers}", 2)
    stage = None
    if args.out is not None:
        try:
            stage = prepare_out(Path(args.out), overwrite=args.overwrite)
        except OutputError as e:
            return _err(str(e), 2)
    workers = args.workers or default_workers()
    total = cfg.run.runs * cfg.run.episodes
    t0 = time.perf_counter()
    try:
        results = _train_with_progress(cfg, workers, total, quiet=args.quiet)
    except KeyboardInterrupt:
        _cleanup(stage)
        return _err("interrupted; nothing written", 1)
    except Exception as e:  # pragma: no cover - run-time failure
        _cleanup(stage)
        return _err(f"training failed: {e}", 1)
    wall = time.perf_counter() - t0
    import numpy as np

    lcs = np.array([r.episodes["mean_reward"] for r in results])
    steps = sum(r.steps for r in results)
    pi = sum(r.pi_seconds for r in results)
    kern = sum(r.kernel_seconds for r in results)
    merge = sum(r.merge_seconds for r in results)
    busy = kern + merge + pi
    summary = {
        "preset": cfg.name,
        "actuator": cfg.actuator.model,
        "runs": cfg.run.runs,
        "episodes": cfg.run.episodes,
        "steps_per_episode": cfg.run.steps_per_episode,
        "n_states": cfg.grid.n_states,
        **summarize(lcs),
        "wall_seconds": wall,
        "workers": workers,
        "steps": steps,
        "steps_per_second": steps / wall,
        "steps_per_second_per_worker": steps / wall / workers,
        "share_episodes": kern / busy if busy else float("nan"),
        "share_model_update": merge / busy if busy else float("nan"),
        "share_policy_iteration": pi / busy if busy else float("nan"),
        "out": str(args.out) if args.out else None,
    }
    if stage is not None:
        try:
            write_run_dir(stage, cfg, results, summary)
            finish_out(stage, Path(args.out))
        except OSError as e:
            _cleanup(stage)
            return _err(f"writing {args.out} failed: {e.strerror or e}; nothing written", 1)
    if args.json:
        print(json.dumps(summary))
    else:
        _print_summary(summary)
    return 0


def _cleanup(stage):
    import shutil

    if stage is not None:
        shutil.rmtree(stage, ignore_errors=True)


def _train_with_progress(cfg, workers, total, quiet=False):
    from .engine import train

    if quiet:
        return train(cfg, workers=workers)
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    done = {}
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("episodes"), TimeElapsedColumn(), TimeRemainingColumn(),
                  transient=False, console=_stderr_console()) as prog:
        task = prog.add_task(f"{cfg.name} ({cfg.actuator.model}, {cfg.run.runs} runs)", total=total)

        def cb(run, ep):
            done[run] = ep
            prog.update(task, completed=sum(done.values()))

        return train(cfg, workers=workers, progress=cb)


def _stderr_console():
    from rich.console import Console

    return Console(stderr=True)


def _print_summary(s):
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"{s['preset']} — {s['actuator']} actuator, {s['runs']} runs x {s['episodes']} episodes")
    t.add_column("metric")
    t.add_column("value", justify="right")
    t.add_row("final LC30 (mean ± σ over runs)", f"{s['final_lc30_mean']:.3f} ± {s['final_lc30_std']:.3f}")
    t.add_row("LC of episode 1 (mean ± σ)", f"{s['first_episode_lc_mean']:.2f} ± {s['first_episode_lc_std']:.2f}")
    t.add_row("wall time", f"{s['wall_seconds']:.1f} s")
    t.add_row("agent steps per second", f"{s['steps_per_second'] / 1e6:.2f} M ({s['workers']} workers)")
    t.add_row("time share: episodes / model update / policy iteration",
              f"{s['share_episodes']:.0%} / {s['share_model_update']:.0%} / {s['share_policy_iteration']:.0%}")
    if s.get("out"):
        t.add_row("written to", s["out"])
    Console().print(t)


# ----------------------------------------------------------------------------- main
def make_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="acrolearn", description="Learning-based energy control of an Acrobot (Dostal et al.)")
    from . import __version__

    p.add_argument("--version", action="version", version=f"acrolearn {__version__}")
    sub = p.add_subparsers(dest="cmd", parser_class=_Parser)
    sp = sub.add_parser("presets", help="list the presets")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_presets)

    tr = sub.add_parser("train", help="train the paper's learner on a preset")
    tr.add_argument("--preset", default="ico", help="preset name (see `acrolearn presets`)")
    tr.add_argument("--runs", type=int, help="independent runs (seeds seed .. seed+runs-1)")
    tr.add_argument("--out", help="output folder (config.toml, metrics.parquet, models/*.npz)")
    tr.add_argument("--overwrite", action="store_true", help="replace a non-empty --out")
    tr.add_argument("--actuator", choices=["paper", "physical"])
    tr.add_argument("--episodes", type=int)
    tr.add_argument("--episode-seconds", type=float)
    tr.add_argument("--seed", type=int)
    tr.add_argument("--angle-step", type=float, help="elbow angle step per control step [deg]")
    tr.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE", help="override any parameter")
    tr.add_argument("--workers", type=int, help="processes (default: all cores)")
    tr.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
    tr.set_defaults(func=cmd_train)
    return p


def main(argv=None) -> int:
    parser = make_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as e:
        print(f"acrolearn: error: {e}", file=sys.stderr)
        return 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
