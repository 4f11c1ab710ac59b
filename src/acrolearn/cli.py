"""The ``acrolearn`` command line.

Exit codes: 0 success; 2 bad input (config, argument, file), with one line naming the
field and what is allowed, and nothing written; 1 a failure at run time (disk full, a
file-size limit, a locked database), with one line; 130 Ctrl-C and 143 SIGTERM, with one
line that says what was saved.  Every output folder goes through
:func:`acrolearn.outputs.staged_output`: checked before any work, written to a staging
folder, moved into place when complete; a folder acrolearn did not write is never replaced.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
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


class Terminated(SystemExit):
    """Raised in the main thread by SIGTERM (see :func:`main`): like Ctrl-C it unwinds every
    ``with`` block, so staging folders are removed; ``except Exception`` does not catch it."""

    def __init__(self):
        super().__init__(143)


STOPPED = (KeyboardInterrupt, Terminated)


def _stopped(e: BaseException, saved: str) -> int:
    """One line for Ctrl-C (exit 130) or SIGTERM (exit 143), saying what was saved."""
    if isinstance(e, Terminated):
        return _err(f"terminated; {saved}", 143)
    return _err(f"interrupted; {saved}", 130)


def _first_line(e: BaseException) -> str:
    if isinstance(e, OSError) and e.strerror:
        return e.strerror
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def _staged(out, command: str, *, overwrite: bool = False, option: str = "--out", protect=(),
            config_toml: str | None = None, extra: dict | None = None, state: dict | None = None):
    """:func:`acrolearn.outputs.staged_output` for ``out`` (checked before, with
    :func:`_check_out`), or a context that yields None when ``out`` is not given."""
    import contextlib

    from .outputs import staged_output

    if out is None:
        return contextlib.nullcontext(None)
    return staged_output(out, command, overwrite=overwrite, option=option, protect=protect, config_toml=config_toml,
                         extra=extra, checked=True, state=state)


class _Saved:
    """What a writing command has saved so far, for the one line of an interrupt or fault.

    ``db_text(items)`` words what reached ``--db`` (``items``: what the command appended
    to :attr:`items` after each database write); :attr:`state` is handed to
    :func:`acrolearn.outputs.staged_output`, which sets ``state["written"]`` once ``--out``
    is in place.  The text never claims more than what is on disk.
    """

    def __init__(self, out, db_text):
        self.out, self.db_text = out, db_text
        self.items: list = []
        self.state: dict = {}

    def __str__(self) -> str:
        written = self.state.get("written", False)
        parts = [self.db_text(self.items)] if self.items else []
        if self.out is not None:
            parts.append(f"{self.out} written" if written else f"--out {self.out} not written")
        return ", ".join(parts) if self.items or written else "nothing written"


def _fault(e: BaseException, saved: _Saved) -> int:
    """Exit code and one line for an interrupt (130/143), a changed target (2), a database
    fault (1) or a failed write (1), each saying what was saved."""
    from .outputs import OutputError

    if isinstance(e, STOPPED):
        return _stopped(e, str(saved))
    if isinstance(e, OutputError):  # the target changed while the command ran
        return _err(f"{e} ({saved})", 2)
    if isinstance(e, OSError):  # disk full, file-size limit
        return _err(f"writing {saved.out} failed: {_first_line(e)}; {saved}", 1)
    return _err(f"{e}; {saved}", 1)  # StoreRuntimeError


def _check_out(out, *, overwrite: bool = False, option: str = "--out", protect=()):
    """Check ``out`` before any work (:func:`acrolearn.outputs.check_target`); OutputError if unusable."""
    from .outputs import check_target

    if out is not None:
        check_target(Path(out), option=option, overwrite=overwrite, protect=protect)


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
    from .encoder import n_states as encoded_states
    from .engine import default_workers
    from .outputs import OutputError
    from .store import StoreRuntimeError

    try:
        cfg = build_config(args)
    except ConfigError as e:
        return _err(str(e), 2)
    if args.workers is not None and args.workers < 1:
        return _err(f"--workers: must be >= 1, got {args.workers}", 2)
    protect = [args.db]
    try:
        _check_out(args.out, overwrite=args.overwrite, protect=protect)  # before training
    except OutputError as e:
        return _err(str(e), 2)
    store, code = _open_store(args.db)
    if code is not None:
        return code
    workers = args.workers or default_workers()
    total = cfg.run.runs * cfg.run.episodes
    saved = _Saved(args.out, lambda items: f"{len(items)} of {cfg.run.runs} runs saved in {args.db}")

    try:
        with _staged(args.out, "train", overwrite=args.overwrite, protect=protect, config_toml=cfg.to_toml(),
                     state=saved.state) as stage:
            t0 = time.perf_counter()
            results = _train_with_progress(cfg, workers, total, quiet=args.quiet)
            summary = _train_summary(args, cfg, results, time.perf_counter() - t0, workers, encoded_states, summarize)
            if store is not None:
                with store:
                    members = [(cfg.name, cfg)]
                    store.register_study("train", cfg.actuator.model, "Single trainings (acrolearn train --db)",
                                         cfg.run.runs, members + _train_members(store, cfg))
                    for r in results:
                        summary["config_id"] = store.write_run(cfg, r, backend="local", replace=True)
                        saved.items.append(r.run)
            if stage is not None:
                from .artifacts import write_run_dir

                write_run_dir(stage, cfg, results, summary)
    except (*STOPPED, OutputError, StoreRuntimeError, OSError) as e:
        return _fault(e, saved)
    finally:
        if store is not None:
            store.close()
    if args.json:
        print(json.dumps(summary))
    else:
        _print_summary(summary)
    return 0


def _train_summary(args, cfg, results, wall, workers, encoded_states, summarize) -> dict:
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
        "n_states": encoded_states(cfg),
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
        "db": str(args.db) if args.db else None,
    }
    if not args.no_greedy:
        from .controllers import greedy_scores

        # 600 s from the start distribution, scored over the last 300 s (shorter for short test episodes)
        g_sec = min(600.0, max(2.0 * cfg.run.episode_seconds, 20.0))
        g = greedy_scores(cfg, [r.model.policy for r in results], seconds=g_sec, last_seconds=g_sec / 2,
                          workers=workers)
        summary["greedy_score_per_run"] = [x["score"] for x in g]
        summary["greedy_score_mean"] = float(np.mean(summary["greedy_score_per_run"]))
        summary["greedy_score_std"] = float(np.std(summary["greedy_score_per_run"]))
        summary["greedy_rms_mean"] = float(np.mean([x["rms"] for x in g]))
        summary["greedy_window_s"] = [g_sec / 2, g_sec]
    return summary


def _open_store(db):
    """Open ``--db`` for writing: ``(store, None)``, or ``(None, exit code)`` after one line."""
    from .store import Store, StoreInputError, StoreRuntimeError

    if db is None:
        return None, None
    try:
        return Store(db), None
    except (StoreInputError, StoreRuntimeError) as e:
        return None, _err(str(e), 2 if isinstance(e, StoreInputError) else 1)


def _train_members(store, cfg):
    """Earlier trainings recorded under the study 'train' stay listed beside this one."""
    out = []
    for label, cid in store.study_members("train", cfg.actuator.model):
        if label != cfg.name:
            out.append((label, store.config(cid)))
    return out


def _train_with_progress(cfg, workers, total, quiet=False):
    from .engine import train

    if quiet:
        return train(cfg, workers=workers)
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    done = {}
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("episodes"), TimeElapsedColumn(), TimeRemainingColumn(),
                  transient=False, console=_stderr_console(), disable=not _stderr_console().is_terminal) as prog:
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
    if "greedy_score_mean" in s:
        t.add_row("greedy score of the final policies (mean ± σ)",
                  f"{s['greedy_score_mean']:.3f} ± {s['greedy_score_std']:.3f}")
    t.add_row("wall time", f"{s['wall_seconds']:.1f} s")
    t.add_row("agent steps per second", f"{s['steps_per_second'] / 1e6:.2f} M ({s['workers']} workers)")
    t.add_row("time share: episodes / model update / policy iteration",
              f"{s['share_episodes']:.0%} / {s['share_model_update']:.0%} / {s['share_policy_iteration']:.0%}")
    if s.get("out"):
        t.add_row("written to", s["out"])
    Console().print(t)


# ----------------------------------------------------------------------------- study
def _study_run_args(sp):
    from .config import RunParams
    from .domains import WORKERS, arg_type

    sp.add_argument("--runs", type=arg_type((RunParams, "runs")), default=10,
                    help="runs per configuration (default 10, as the paper)")
    sp.add_argument("--actuator", choices=["paper", "physical"], default="paper")
    sp.add_argument("--db", default="results.duckdb", help="results database (created if missing)")
    sp.add_argument("--backend", choices=["local", "ray"], default="local")
    sp.add_argument("--address", help="Ray cluster address (with --backend ray; default: a local Ray instance)")
    sp.add_argument("--workers", type=arg_type(WORKERS), help="processes (default: all cores)")
    sp.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                    help="override a parameter in every configuration (a new configuration)")
    sp.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")


def _overrides(items):
    out = {}
    for item in items or []:
        k, v = parse_override(item)
        out[k] = v
    return out


def cmd_study_list(args) -> int:
    from .studies import list_studies

    studies = list_studies()
    if args.json:
        print(json.dumps({k: {"title": v.title, "configs": list(v.configs), "paper": v.paper}
                          for k, v in studies.items()}, indent=2))
        return 0
    for k, v in studies.items():
        print(f"{k}: {v.title}\n    {', '.join(v.configs)}")
    return 0


def _study_names(name):
    from .studies import get_study, list_studies

    if name == "all":  # the paper's four tables
        return list(list_studies(paper_only=True))
    get_study(name)
    return [name]


def run_studies_cli(names, args, title=None) -> tuple[int, dict | None]:
    """Shared by `study run` and `reproduce simulation`: (exit code, summary)."""
    from .store import Store, StoreInputError, StoreRuntimeError
    from .studies import BackendError, execute, plan

    if args.workers is not None and args.workers < 1:
        return _err(f"--workers: must be >= 1, got {args.workers}", 2), None
    if args.address and args.backend != "ray":
        return _err("--address: only with --backend ray", 2), None
    try:
        overrides = _overrides(args.set)
        # validate every configuration before touching the database
        from .studies import get_study, study_members

        for n in names:
            study_members(get_study(n), args.actuator, args.runs or 1, overrides)
    except ConfigError as e:
        return _err(str(e), 2), None
    from .engine import default_workers

    workers = args.workers or default_workers()
    try:
        store = Store(args.db)
    except StoreInputError as e:
        return _err(str(e), 2), None
    except StoreRuntimeError as e:
        return _err(str(e), 1), None
    t0 = time.perf_counter()
    try:
        with store:
            try:
                pl = plan(store, names, args.actuator, args.runs, overrides, workers=workers)
            except ConfigError as e:
                return _err(str(e), 2), None
            missing = pl.runs_total - pl.runs_done
            if args.quiet or not missing:
                stats = execute(store, pl, backend=args.backend, workers=workers, address=args.address)
            else:
                stats = _execute_with_progress(store, pl, args, workers, title or ", ".join(names))
            summary = _study_summary(store, names, args.actuator, pl, stats, time.perf_counter() - t0, workers)
    except STOPPED as e:
        return _stopped(e, f"every finished run is saved in {args.db}; run the same command to finish"), None
    except StoreRuntimeError as e:
        return _err(f"{e}; every run finished before is saved; run the same command to finish", 1), None
    except BackendError as e:
        return _err(str(e), 1), None
    return 0, summary


def _execute_with_progress(store, pl, args, workers, title):
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from .studies import execute

    ep_total = sum(t.cfg.run.episodes * len(t.runs) for t in pl.tasks)
    eps = {}
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[unit]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                  console=_stderr_console(), disable=not _stderr_console().is_terminal) as prog:
        runs_bar = prog.add_task(f"{title} ({args.actuator})", total=pl.runs_total, completed=pl.runs_done,
                                 unit="runs")
        ep_bar = prog.add_task("episodes", total=ep_total, unit="episodes")

        def cb(kind, config_id, run, episode=None):
            if kind == "episode":
                eps[(config_id, run)] = episode
                prog.update(ep_bar, completed=sum(eps.values()))
            else:
                prog.advance(runs_bar)

        return execute(store, pl, backend=args.backend, workers=workers, address=args.address, progress=cb)


def _study_summary(store, names, actuator, pl, stats, wall, workers):
    from .provenance import provenance

    out = {"studies": names, "actuator": actuator, "db": str(store.path), **provenance(),
           "runs_total": pl.runs_total, "runs_done_before": pl.runs_done, "runs_written": stats["runs_written"],
           "wall_seconds": wall, "workers": workers, "steps": stats["steps"],
           "steps_per_second": stats["steps"] / wall if wall and stats["steps"] else None}
    busy = stats["kernel_seconds"] + stats["merge_seconds"] + stats["pi_seconds"]
    if busy:
        out.update(share_episodes=stats["kernel_seconds"] / busy, share_model_update=stats["merge_seconds"] / busy,
                   share_policy_iteration=stats["pi_seconds"] / busy,
                   database_write_seconds=stats["write_seconds"])
    out["configurations"] = {n: store.study_status(n, actuator) for n in names}
    return out


def cmd_study_run(args) -> int:
    try:
        names = _study_names(args.name)
    except ConfigError as e:
        return _err(str(e), 2)
    if args.runs is not None and args.runs < 1:
        return _err(f"--runs: must be >= 1, got {args.runs}", 2)
    code, summary = run_studies_cli(names, args)
    if code:
        return code
    if args.json:
        print(json.dumps(summary))
    else:
        for n in names:
            _print_status(n, args.actuator, summary["configurations"][n])
        print(f"{summary['runs_written']} runs written in {summary['wall_seconds']:.1f} s to {args.db}")
    return 0


def _open_read(db):
    from .store import Store

    return Store(db, read_only=True)


def cmd_study_status(args) -> int:
    from .store import StoreInputError, StoreRuntimeError

    try:
        names = _study_names(args.name)
        store = _open_read(args.db)
    except (ConfigError, StoreInputError) as e:
        return _err(str(e), 2)
    except StoreRuntimeError as e:
        return _err(str(e), 1)
    with store:
        status = {n: store.study_status(n, args.actuator) for n in names}
    if args.json:
        obj = {n: {"actuator": args.actuator,
                   "configurations": {c["label"]: {k: c[k] for k in ("config_id", "runs_done", "runs_planned",
                                                                      "final_lc30_mean", "final_lc30_std")}
                                      for c in st}} for n, st in status.items()}
        print(json.dumps(obj if len(names) > 1 else obj[names[0]]))
        return 0
    for n in names:
        _print_status(n, args.actuator, status[n])
    return 0


def _print_status(name, actuator, rows):
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"study {name} ({actuator} actuator)")
    for c in ("configuration", "runs done", "final LC30 (mean ± σ)"):
        t.add_column(c, justify="right" if c != "configuration" else "left")
    if not rows:
        Console().print(f"study {name} ({actuator}): nothing recorded yet")
        return
    for r in rows:
        lc = "—" if r["final_lc30_mean"] is None else f"{r['final_lc30_mean']:.3f} ± {r['final_lc30_std']:.3f}"
        t.add_row(r["label"], f"{r['runs_done']}/{r['runs_planned']}", lc)
    Console().print(t)


def cmd_study_export(args) -> int:
    from .outputs import OutputError
    from .store import StoreInputError, StoreRuntimeError

    try:
        names = _study_names(args.name)
        _check_out(args.parquet, overwrite=args.overwrite, option="--parquet", protect=[args.db])
        store = _open_read(args.db)
    except (ConfigError, StoreInputError, OutputError) as e:
        return _err(str(e), 2)
    except StoreRuntimeError as e:
        return _err(str(e), 1)
    out = Path(args.parquet)
    try:
        with store:
            for n in names:
                if not store.study_members(n, args.actuator):
                    return _err(f"study: {n!r} ({args.actuator}) is not in {args.db}; run `acrolearn study run {n}`", 2)
            with _staged(out, "study export", overwrite=args.overwrite, option="--parquet", protect=[args.db],
                         extra={"study": args.name, "actuator": args.actuator, "db": str(args.db)}) as stage:
                for n in names:
                    store.export_parquet(n, args.actuator, stage / n if len(names) > 1 else stage)
    except STOPPED as e:
        return _stopped(e, f"--parquet {out} not written")
    except OutputError as e:
        return _err(str(e), 2)
    except StoreRuntimeError as e:
        return _err(f"{e}; --parquet {out} not written", 1)
    except OSError as e:
        return _err(f"--parquet: writing {out} failed: {_first_line(e)}; nothing written", 1)
    print(f"wrote {', '.join(sorted(p.name for p in out.rglob('*.parquet')))} to {out}")
    return 0


# ----------------------------------------------------------------------------- report
def cmd_report(args) -> int:
    from .outputs import OutputError
    from .report import ReportInputError, build_db_report, build_run_report
    from .store import StoreInputError, StoreRuntimeError

    if (args.db is None) == (args.run is None):
        return _err("report: give exactly one of --db FILE or --run DIR", 2)
    try:
        _check_out(args.out, overwrite=args.overwrite, protect=[args.db, args.run])
        if args.run is not None:
            path = build_run_report(Path(args.run), Path(args.out), overwrite=args.overwrite)
        else:
            with _open_read(args.db) as store:
                path = build_db_report(store, Path(args.out), [args.actuator] if args.actuator else None,
                                       overwrite=args.overwrite)
    except STOPPED as e:
        return _stopped(e, f"the report was not written ({args.out} is as it was)")
    except (ReportInputError, StoreInputError, ConfigError, OutputError) as e:
        return _err(str(e), 2)
    except StoreRuntimeError as e:
        return _err(str(e), 1)
    except OSError as e:
        return _err(f"writing {args.out} failed: {_first_line(e)}; nothing written", 1)
    print(f"report written to {path}")
    return 0


def cmd_reproduce(args) -> int:
    from .outputs import OutputError
    from .report import ReportInputError, build_db_report
    from .store import StoreInputError, StoreRuntimeError
    from .studies import list_studies

    try:
        _check_out(args.out, overwrite=args.overwrite, protect=[args.db])  # before the studies
    except OutputError as e:
        return _err(str(e), 2)
    names = list(list_studies(paper_only=True))
    code, summary = run_studies_cli(names, args, title="simulation study")
    if code:
        return code
    try:
        with _open_read(args.db) as store:
            path = build_db_report(store, Path(args.out), [args.actuator], overwrite=args.overwrite,
                                   command="reproduce simulation")
    except STOPPED as e:
        return _stopped(e, f"every run is saved in {args.db}; the report was not written "
                           f"(`acrolearn report --db {args.db}` writes it)")
    except (ReportInputError, StoreInputError, OutputError) as e:
        return _err(str(e), 2)
    except (StoreRuntimeError, OSError) as e:
        return _err(f"report: {_first_line(e)}; every run is saved in {args.db}, the report was not written", 1)
    summary["report"] = str(path)
    if args.json:
        print(json.dumps(summary))
    else:
        for n in names:
            _print_status(n, args.actuator, summary["configurations"][n])
        print(f"{summary['runs_written']} runs written in {summary['wall_seconds']:.1f} s to {args.db}; "
              f"report: {path}")
    return 0


# ----------------------------------------------------------------------------- controllers
def _check_target(cfg, what="--h-target"):
    """An energy target the grid can hold: the speed at the bottom must stay inside it."""
    if cfg.task.kind != "energy":
        return
    h = cfg.target_value
    vmax = cfg.grid.thetad_max
    if math.sqrt(2 * h) >= vmax:
        a = cfg.energy_coefficient
        raise ConfigError(f"{what}: H_d = {h / a:.3g} alpha needs theta_d = {math.sqrt(2 * h):.2f} rad/s at the "
                          f"bottom, outside the grid's range +-{vmax:g} rad/s "
                          f"(allowed: H_d < {vmax**2 / 2 / a:.3g} alpha)")


def _check_steps(seconds, cfg, what="--seconds"):
    """A closed-loop run of ``seconds`` records every step: at most MAX_STEPS_PER_EPISODE of them."""
    from .config import MAX_STEPS_PER_EPISODE

    if seconds / cfg.run.dt > MAX_STEPS_PER_EPISODE:
        raise ConfigError(f"{what}: {seconds:g} s at run.dt = {cfg.run.dt:g} s is {seconds / cfg.run.dt:.4g} steps; "
                          f"allowed at most {MAX_STEPS_PER_EPISODE:,} (MAX_STEPS_PER_EPISODE)")


def cmd_simulate(args) -> int:
    import numpy as np

    from .compare import load_gains, make_controller
    from .controllers import TabularPolicy, metrics, simulate
    from .outputs import OutputError

    try:
        ov = _overrides(args.set)
        ov.update({"task.target": args.h_target, "task.target_unit": "alpha"})
        if args.actuator:
            ov["actuator.model"] = args.actuator
        cfg = load_preset(args.preset, ov)
        _check_target(cfg)
        if args.seconds <= 0:
            raise ConfigError(f"--seconds: must be > 0, got {args.seconds}")
        _check_steps(args.seconds, cfg)
        if args.h0 < 0:
            raise ConfigError(f"--h0: must be >= 0 (in units of alpha), got {args.h0}")
        if args.controller == "learned":
            if not args.policy:
                raise ConfigError("--policy: the learned controller needs --policy MODEL.npz")
            ctrl = TabularPolicy.from_file(args.policy, cfg)
        else:
            gains = load_gains(cfg.actuator.model)
            ctrl = make_controller(args.controller, gains[args.controller])
        _check_out(args.out, overwrite=args.overwrite, protect=[args.policy])
    except (ConfigError, OutputError) as e:
        return _err(str(e), 2)
    a = cfg.energy_coefficient
    saved = _Saved(args.out, None)  # no database: "written" or "nothing written"
    try:
        with _staged(args.out, "simulate", overwrite=args.overwrite, protect=[args.policy],
                     config_toml=cfg.to_toml(), state=saved.state) as stage:
            rng = np.random.default_rng(args.seed)
            tr = simulate(ctrl, cfg, args.seconds, h0=args.h0 * a, rng=rng)
            m = metrics(tr, cfg.target_value, a, args.seconds / 2)
            summary = {"controller": args.controller, "actuator": cfg.actuator.model,
                       "h_target_over_alpha": args.h_target, "h0_over_alpha": args.h0, "seconds": args.seconds,
                       "seed": args.seed, **m}
            if stage is not None:
                _write_simulation(stage, args, cfg, tr, summary)
    except (*STOPPED, OutputError, OSError) as e:
        return _fault(e, saved)
    if args.json:
        print(json.dumps(summary))
    else:
        print(", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in summary.items()))
    return 0


def _write_simulation(stage, args, cfg, tr, summary):
    """config.toml, trajectory.parquet, energy and phase figures, metrics.json of `simulate --out`."""
    import numpy as np

    from . import plots
    from .artifacts import config_toml_with_provenance, write_parquet
    from .controllers import orbit_period, target_trajectory
    from .provenance import provenance

    a = cfg.energy_coefficient
    (stage / "config.toml").write_text(config_toml_with_provenance(cfg))
    write_parquet(stage / "trajectory.parquet", tr, cfg)
    meta = {"config_toml": cfg.to_toml(), "controller": args.controller}
    plots.save_figure(plots.controller_energy({args.controller: tr}, cfg.target_value, a,
                                              title=f"{args.controller}: H_d = {args.h_target} α"),
                      stage / "energy", meta)
    T = orbit_period(cfg.target_value, a)
    orbit = target_trajectory(np.linspace(0, T, 400), cfg.target_value, a)
    plots.save_figure(plots.phase_portrait({args.controller: tr}, orbit, last_seconds=min(50, args.seconds)),
                      stage / "phase", meta)
    (stage / "metrics.json").write_text(json.dumps({**provenance(), **summary}, indent=2) + "\n")


def cmd_evaluate(args) -> int:
    import numpy as np

    from .controllers import TabularPolicy, evaluate

    if args.seconds <= 0 or args.runs < 1:
        return _err("--seconds: must be > 0; --runs: must be >= 1", 2)
    try:
        pol = TabularPolicy.from_file(args.policy)
        cfg = pol.cfg
        if args.set:
            cfg = cfg.with_overrides(_overrides(args.set))
            pol = TabularPolicy(pol.policy, cfg)
        _check_steps(args.seconds, cfg)
    except ConfigError as e:
        return _err(str(e), 2)
    rows = [evaluate(pol, cfg, args.seconds, np.random.default_rng(s), last_seconds=args.last_seconds)
            for s in range(args.runs)]
    out = {"policy": str(args.policy), "config": cfg.name, "actuator": cfg.actuator.model, "runs": args.runs,
           "seconds": args.seconds, "last_seconds": rows[0]["last_seconds"]}
    for k in ("score", "rms", "grid_exits"):
        vals = np.array([r[k] for r in rows], dtype=float)
        out[k] = float(vals.mean())
        out[k + "_std"] = float(vals.std())
    out["per_start"] = rows
    if args.json:
        print(json.dumps(out))
    else:
        print(f"greedy score (mean reward per step, last {out['last_seconds']:g} s): {out['score']:.4f} ± "
              f"{out['score_std']:.4f}; RMS {out['rms']:.4f}; grid exits {out['grid_exits']:.1f} "
              f"({args.runs} starts)")
    return 0


def cmd_robustness(args) -> int:
    from .outputs import OutputError
    from .provenance import provenance
    from .robustness import PERTURBATIONS, default_controllers, figures, run
    from .store import StoreRuntimeError

    protect = [args.db, args.paper_policy, args.physical_policy]
    try:
        for p in args.perturbation or []:
            if p not in PERTURBATIONS:
                raise ConfigError(f"--perturbation: unknown perturbation {p!r}; allowed: {', '.join(PERTURBATIONS)}")
        if args.seeds < 1 or args.seconds <= 0:
            raise ConfigError("--seeds: must be >= 1; --seconds: must be > 0")
        ov = {}
        if args.train_episodes is not None:
            ov["run.episodes"] = args.train_episodes
        _check_out(args.out, overwrite=args.overwrite, protect=protect)  # before training the learners
    except (ConfigError, OutputError) as e:
        return _err(str(e), 2)
    saved = _Saved(args.out, lambda items: f"the robustness rows are saved in {args.db}")

    store = None
    try:
        ctrls = default_controllers(args.paper_policy, args.physical_policy, overrides=ov, workers=args.workers)
        store, code = _open_store(args.db)
        if code is not None:
            return code
        with _staged(args.out, "robustness", overwrite=args.overwrite, protect=protect, state=saved.state) as stage:
            res = run(ctrls, args.perturbation, seeds=args.seeds, seconds=args.seconds,
                      last_seconds=min(args.last_seconds, args.seconds), workers=args.workers)
            summary = {**provenance(), "seeds": args.seeds, "seconds": args.seconds,
                       "last_seconds": res["last_seconds"], "scores": res["scores"]}
            if store is not None:
                with store:
                    store.write_robustness(res)
                    saved.items.append(True)
            if stage is not None:
                summary["figures"] = figures(res, stage)
                (stage / "robustness.json").write_text(json.dumps({**summary, "std": res["std"], "rows": res["rows"]},
                                                                  indent=1) + "\n")
    except ConfigError as e:
        return _err(str(e), 2)
    except (*STOPPED, OutputError, StoreRuntimeError, OSError) as e:
        return _fault(e, saved)
    finally:
        if store is not None:
            store.close()
    if args.json:
        print(json.dumps(res["scores"]))
    else:
        for label, per in res["scores"].items():
            print(label)
            for p, levels in per.items():
                print(f"  {p:6s} " + "  ".join(f"{k}: {v:.3f}" for k, v in levels.items()))
    return 0


def _levels(text: str) -> tuple[float, ...]:
    """``--levels 0.75,1.0``: energy targets H_d / alpha, each in (0, 2)."""
    try:
        out = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise ConfigError(f"--levels: a comma-separated list of H_d / alpha values in (0, 2); got {text!r}") from None
    if not out or any(not (0.0 < x < 2.0) for x in out):
        raise ConfigError(f"--levels: each H_d / alpha must lie in (0, 2); got {text!r}")
    return out


def cmd_tune(args) -> int:
    from .compare import tune

    try:
        levels = _levels(args.levels) if args.levels else None
        res = tune(args.controller, args.actuator, workers=args.workers, **({"levels": levels} if levels else {}))
    except ConfigError as e:
        return _err(str(e), 2)
    if args.json:
        print(json.dumps(res))
        return 0
    block = args.controller if not args.levels else f"{args.controller}-ico"
    print(f"[{block}.{args.actuator}]  # acrolearn tune --controller {args.controller} "
          f"--actuator {args.actuator}" + (f" --levels {args.levels}" if args.levels else ""))
    for k, v in res["best"].items():
        print(f"{k} = {v}")
    print(f"score = {res['best_score']:.4f}\nworst = {res['table'][0]['worst']:.4f}")
    return 0


def compare_cli(args) -> tuple[int, dict | None]:
    """`compare smc` (also the body of `reproduce smc`)."""
    import numpy as np

    from .compare import figures, metrics_table, run_comparison, train_policies
    from .outputs import OutputError
    from .provenance import provenance
    from .store import StoreRuntimeError

    acts = ["paper", "physical"] if args.actuator == "both" else [args.actuator]
    if args.runs < 1 or args.starts < 1 or args.seconds <= 0:
        return _err("--runs, --starts: must be >= 1; --seconds: must be > 0", 2), None
    command = "reproduce smc" if args.cmd == "reproduce" else "compare smc"
    try:
        _check_out(args.out, overwrite=args.overwrite, protect=[args.db])  # before training
    except OutputError as e:
        return _err(str(e), 2), None
    store, code = _open_store(args.db)
    if code is not None:
        return code, None
    ov = {}
    if args.episodes is not None:
        ov["run.episodes"] = args.episodes
    if args.episode_seconds is not None:
        ov["run.episode_seconds"] = args.episode_seconds
    out = {}
    saved = _Saved(args.out, lambda items: f"the comparison of the {' and '.join(items)} actuator saved in {args.db}")

    try:
        with _staged(args.out, command, overwrite=args.overwrite, protect=[args.db], state=saved.state,
                     extra={"actuators": acts}) as stage:
            for act in acts:
                t0 = time.perf_counter()
                pols = train_policies(act, runs=args.runs, overrides=ov, workers=args.workers)
                res = run_comparison(act, pols, starts=args.starts, seconds=args.seconds, workers=args.workers)
                res["train_final_lc30"] = {f"{lev:g}": [float(np.mean(p[2][-30:])) for p in ps]
                                           for lev, ps in pols.items()}
                res["wall_seconds"] = time.perf_counter() - t0
                if stage is not None:
                    res["figures"] = figures(res, stage)
                if store is not None:
                    store.write_comparison(res)
                    saved.items.append(act)
                out[act] = res
            summary = {**provenance(), "actuators": acts,
                       **{act: {"gains": r["gains"], "train_final_lc30": r["train_final_lc30"],
                                "metrics": r["metrics"], "wall_seconds": r["wall_seconds"]} for act, r in out.items()}}
            if stage is not None:
                (stage / "metrics.json").write_text(json.dumps(summary, indent=1) + "\n")
    except (*STOPPED, OutputError, StoreRuntimeError, OSError) as e:
        return _fault(e, saved), None
    finally:
        if store is not None:
            store.close()
    return 0, {"summary": summary, "results": out, "tables": {a: metrics_table(r) for a, r in out.items()}}


def cmd_compare(args) -> int:
    code, res = compare_cli(args)
    if code:
        return code
    if args.json:
        print(json.dumps({a: t for a, t in res["tables"].items()}))
        return 0
    _print_compare(res["tables"])
    return 0


def _print_compare(tables):
    from rich.console import Console
    from rich.table import Table

    for act, rows in tables.items():
        t = Table(title=f"controller comparison ({act} actuator; mean over start phases)")
        for c in ("H_d/α", "controller", "RMS (h-H_d)/α", "max dev", "settled", "settling [s]", "travel [°/s]",
                  "rotations", "|P| [W]"):
            t.add_column(c, justify="right")
        for r in rows:
            st = "—" if r["settling_s"] is None else f"{r['settling_s']:.0f}"
            t.add_row(f"{r['level']:.2f}", r["controller"], f"{r['rms']:.3f}±{r['rms_std']:.3f}",
                      f"{r['max_dev']:.3f}", f"{r['settled_share']:.0%}", st, f"{r['travel_deg_s']:.0f}",
                      f"{r['rotations']:.1f}", f"{r['abs_power_w']:.2f}")
        Console().print(t)


def _compare_args(sp):
    from .config import RunParams
    from .domains import SIM_SECONDS, WORKERS, arg_type

    sp.add_argument("--actuator", choices=["paper", "physical", "both"], default="paper")
    sp.add_argument("--runs", type=arg_type((RunParams, "runs")), default=3,
                    help="learned policies per level (trained from zero energy)")
    sp.add_argument("--episodes", type=arg_type((RunParams, "episodes")),
                    help="training episodes (default: the ICO's 300)")
    sp.add_argument("--episode-seconds", type=arg_type((RunParams, "episode_seconds")),
                    help="training episode length (default 1000 s)")
    sp.add_argument("--starts", type=arg_type((RunParams, "runs")), default=5,
                    help="evaluation start phases (seeds 0..N-1)")
    sp.add_argument("--seconds", type=arg_type(SIM_SECONDS), default=300.0, help="length of each evaluation run [s]")
    sp.add_argument("--out", help="folder for figures and metrics.json")
    sp.add_argument("--overwrite", action="store_true")
    sp.add_argument("--db", help="also record the comparison in this results database")
    sp.add_argument("--workers", type=arg_type(WORKERS))
    sp.add_argument("--json", action="store_true")


def cmd_reproduce_all(args) -> int:
    """Every reproduce command into one database, then one report.

    Each command writes its own folder under ``OUT-parts/``; every one of them, and the
    report, is checked first (the rules of :func:`acrolearn.outputs.check_target`), so a
    second run into the same places needs ``--overwrite`` and replaces only acrolearn's
    own earlier outputs.
    """
    from .outputs import OutputError

    db, out = args.db, Path(args.out)
    parts = out.parent / f"{out.name}-parts"  # each command's own figures; the report replaces `out` whole
    ow = ["--overwrite"] if args.overwrite else []
    steps = [
        ["reproduce", "simulation", "--db", db, "--out", str(parts / "simulation-paper"), "--runs", str(args.runs),
         "--quiet", *ow],
        ["reproduce", "simulation", "--actuator", "physical", "--db", db, "--out", str(parts / "simulation-physical"),
         "--runs", str(args.runs), "--quiet", *ow],
        ["study", "run", "general", "--actuator", "paper", "--db", db, "--runs", str(args.runs), "--quiet"],
        ["study", "run", "general", "--actuator", "physical", "--db", db, "--runs", str(args.runs), "--quiet"],
        ["reproduce", "smc", "--db", db, "--out", str(parts / "smc"), *ow],
        ["reproduce", "rotation", "--db", db, "--out", str(parts / "rotation"), "--runs", str(args.runs), *ow],
        ["robustness", "--db", db, "--out", str(parts / "robustness"), *ow],
        ["reproduce", "experiment", "--db", db, "--out", str(parts / "experiment"), "--runs", str(args.runs), *ow],
        ["report", "--db", db, "--out", str(out), *ow],
    ]
    try:  # every output place, before hours of work
        for st in steps:
            if "--out" in st:
                _check_out(st[st.index("--out") + 1], overwrite=args.overwrite, protect=[db])
    except OutputError as e:
        return _err(str(e), 2)
    for st in steps:
        if args.workers:
            st = st + ["--workers", str(args.workers)] if st[0] != "report" else st
        print("acrolearn " + " ".join(st), file=sys.stderr)
        code = main(st)
        if code:
            return code
    return 0


def cmd_reproduce_rotation(args) -> int:
    from .outputs import OutputError
    from .provenance import provenance
    from .rotation import figures, run_rotation, summary
    from .store import StoreRuntimeError

    if args.runs < 1:
        return _err(f"--runs: must be >= 1, got {args.runs}", 2)
    try:
        ov = _overrides(args.set)
        # the configuration run_rotation trains (checked here, recorded in the manifest)
        rcfg = load_preset("rotation", {"run.runs": args.runs, "actuator.model": args.actuator, **ov})
        _check_out(args.out, overwrite=args.overwrite, protect=[args.db])  # before training
    except (OutputError, ConfigError) as e:
        return _err(str(e), 2)
    store, code = _open_store(args.db)
    if code is not None:
        return code
    saved = _Saved(args.out, lambda items: f"{len(items)} of {args.runs} runs saved in {args.db}")

    try:
        with _staged(args.out, "reproduce rotation", overwrite=args.overwrite, protect=[args.db],
                     config_toml=rcfg.to_toml(), state=saved.state) as stage:
            res = run_rotation(args.runs, args.actuator, ov, args.workers)
            cfg = res["config"]
            s = {**provenance(), "actuator": args.actuator, **summary(res)}
            if store is not None:
                with store:
                    store.register_study("rotation", cfg.actuator.model, "Rotation control (simulation)",
                                         cfg.run.runs, [(cfg.name, cfg)])
                    for r in res["results"]:
                        store.write_run(cfg, r, replace=True)
                        saved.items.append(r.run)
            if stage is not None:
                s["figures"] = figures(res, stage)
                (stage / "summary.json").write_text(json.dumps(s, indent=1) + "\n")
    except ConfigError as e:
        return _err(str(e), 2)
    except (*STOPPED, OutputError, StoreRuntimeError, OSError) as e:
        return _fault(e, saved)
    finally:
        if store is not None:
            store.close()
    if args.json:
        print(json.dumps(s))
    else:
        print(f"rotation ({args.actuator}): sustained rotation in {s['sustained_runs']}/{s['runs']} runs; "
              f"mean |theta_d| over the last 100 s = {s['mean_abs_thetad']:.2f} ± {s['mean_abs_thetad_std']:.2f} "
              f"rad/s (target {s['target_rad_s']:.2f})")
    return 0


# ----------------------------------------------------------------------------- export
def cmd_export(args) -> int:
    from .export_c import export_c

    try:
        info = export_c(args.model, args.c, prefix=args.prefix, overwrite=args.overwrite)
    except STOPPED as e:
        return _stopped(e, f"{args.c} not written")
    except ConfigError as e:
        return _err(str(e), 2)
    except OSError as e:
        return _err(f"--c: writing {args.c} failed ({_first_line(e)}); nothing was written", 1)
    print(f"wrote {info['out']}: {info['n_states']} states, {info['n_actions']} actions, {info['bytes']} bytes")
    return 0


# ----------------------------------------------------------------------------- main
def make_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="acrolearn", description="Learning-based energy control of an Acrobot (Dostal et al.)")
    from . import __version__
    from .config import ActuatorParams, RunParams, TaskParams
    from .domains import H0, SIM_SECONDS, WINDOW_SECONDS, WORKERS, arg_type

    runs, episodes, seed = (arg_type((RunParams, k)) for k in ("runs", "episodes", "seed"))
    workers = arg_type(WORKERS)

    p.add_argument("--version", action="version", version=f"acrolearn {__version__}")
    sub = p.add_subparsers(dest="cmd", parser_class=_Parser)
    sp = sub.add_parser("presets", help="list the presets")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_presets)

    tr = sub.add_parser("train", help="train the paper's learner on a preset")
    tr.add_argument("--preset", default="ico", help="preset name (see `acrolearn presets`)")
    tr.add_argument("--runs", type=runs, help="independent runs (seeds seed .. seed+runs-1)")
    tr.add_argument("--out", help="output folder (config.toml, metrics.parquet, models/*.npz)")
    tr.add_argument("--overwrite", action="store_true",
                    help="replace an earlier --out that acrolearn wrote (never a folder with other files)")
    tr.add_argument("--actuator", choices=["paper", "physical"])
    tr.add_argument("--episodes", type=episodes)
    tr.add_argument("--episode-seconds", type=arg_type((RunParams, "episode_seconds")))
    tr.add_argument("--seed", type=seed)
    tr.add_argument("--angle-step", type=arg_type((ActuatorParams, "angle_step_deg")),
                    help="elbow angle step per control step [deg]")
    tr.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE", help="override any parameter")
    tr.add_argument("--workers", type=workers, help="processes (default: all cores)")
    tr.add_argument("--db", help="also record the runs in this results database (DuckDB)")
    tr.add_argument("--no-greedy", action="store_true",
                    help="skip the greedy evaluation of each run's final policy (600 s, no exploration)")
    tr.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
    tr.set_defaults(func=cmd_train)

    st = sub.add_parser("study", help="the paper's simulation studies, on a results database")
    ssub = st.add_subparsers(dest="study_cmd", parser_class=_Parser)
    sl = ssub.add_parser("list", help="list the studies and their configurations")
    sl.add_argument("--json", action="store_true")
    sl.set_defaults(func=cmd_study_list)
    sr = ssub.add_parser("run", help="run (or finish) every configuration of a study")
    sr.add_argument("name", help="study name (see `acrolearn study list`), or 'all' (the paper's four)")
    _study_run_args(sr)
    sr.set_defaults(func=cmd_study_run)
    ss = ssub.add_parser("status", help="what is done")
    ss.add_argument("name")
    ss.add_argument("--actuator", choices=["paper", "physical"], default="paper")
    ss.add_argument("--db", default="results.duckdb")
    ss.add_argument("--json", action="store_true")
    ss.set_defaults(func=cmd_study_status)
    se = ssub.add_parser("export", help="write a study's tables as Parquet")
    se.add_argument("name")
    se.add_argument("--actuator", choices=["paper", "physical"], default="paper")
    se.add_argument("--db", default="results.duckdb")
    se.add_argument("--parquet", required=True, metavar="DIR", help="output folder")
    se.add_argument("--overwrite", action="store_true")
    se.set_defaults(func=cmd_study_export)

    sm = sub.add_parser("simulate", help="run one controller in closed loop and record the trajectory")
    sm.add_argument("--controller", required=True, choices=["learned", "smc", "pumping"])
    sm.add_argument("--policy", help="MODEL.npz of a training (for --controller learned)")
    sm.add_argument("--preset", default="ico")
    sm.add_argument("--actuator", choices=["paper", "physical"])
    sm.add_argument("--h-target", type=arg_type((TaskParams, "target")), default=1.3,
                    help="H_d in units of alpha (default 1.3)")
    sm.add_argument("--h0", type=arg_type(H0), default=0.02, help="start energy in units of alpha")
    sm.add_argument("--seconds", type=arg_type(SIM_SECONDS), default=300.0)
    sm.add_argument("--seed", type=seed, default=0, help="start phase seed")
    sm.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE")
    sm.add_argument("--out", help="folder: trajectory.parquet, energy/phase figures, metrics.json")
    sm.add_argument("--overwrite", action="store_true")
    sm.add_argument("--json", action="store_true")
    sm.set_defaults(func=cmd_simulate)

    ev = sub.add_parser("evaluate", help="greedy evaluation of a learned policy (no exploration)")
    ev.add_argument("--policy", required=True, help="MODEL.npz of a training")
    ev.add_argument("--seconds", type=arg_type(SIM_SECONDS), default=1000.0)
    ev.add_argument("--last-seconds", type=arg_type(WINDOW_SECONDS), default=300.0,
                    help="the scored window at the end [s]")
    ev.add_argument("--runs", type=runs, default=3, help="start seeds 0..N-1 (theta from the start distribution)")
    ev.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE", help="evaluate on a changed plant")
    ev.add_argument("--json", action="store_true")
    ev.set_defaults(func=cmd_evaluate)

    rb = sub.add_parser("robustness", help="every controller under plant changes it was not trained for")
    rb.add_argument("--perturbation", action="append", help="only these (m2, d1, noise, delay, servo)")
    rb.add_argument("--paper-policy", help="MODEL.npz of the paper's learner (default: train one)")
    rb.add_argument("--physical-policy", help="MODEL.npz of the new learner (default: train one)")
    rb.add_argument("--train-episodes", type=episodes, help="episodes when a learner is trained here")
    rb.add_argument("--seeds", type=runs, default=3)
    rb.add_argument("--seconds", type=arg_type(SIM_SECONDS), default=600.0)
    rb.add_argument("--last-seconds", type=arg_type(WINDOW_SECONDS), default=300.0)
    rb.add_argument("--out")
    rb.add_argument("--overwrite", action="store_true")
    rb.add_argument("--db")
    rb.add_argument("--workers", type=workers)
    rb.add_argument("--json", action="store_true")
    rb.set_defaults(func=cmd_robustness)

    tu = sub.add_parser("tune", help="grid-search the gains of a classical controller (presets/controllers.toml)")
    tu.add_argument("--controller", required=True, choices=["smc", "pumping"])
    tu.add_argument("--actuator", choices=["paper", "physical"], default="paper")
    tu.add_argument("--levels", help="H_d / alpha values to tune for, comma-separated (default 0.75,1.0,1.2, "
                                     "the comparison's; 1.3 is the ICO's target, used by `robustness`)")
    tu.add_argument("--workers", type=workers)
    tu.add_argument("--json", action="store_true")
    tu.set_defaults(func=cmd_tune)

    cp = sub.add_parser("compare", help="compare controllers")
    csub = cp.add_subparsers(dest="what", parser_class=_Parser)
    cs = csub.add_parser("smc", help="the paper's comparison: learned vs sliding mode vs energy pumping")
    _compare_args(cs)
    cs.set_defaults(func=cmd_compare)

    from .rig.cli import add_rig_parser

    add_rig_parser(sub, _Parser)

    rp = sub.add_parser("report", help="write a static HTML report (figures, tables, claims)")
    rp.add_argument("--db", help="results database")
    rp.add_argument("--run", help="one `acrolearn train --out` folder")
    rp.add_argument("--out", default="report", help="output folder (default: report/)")
    rp.add_argument("--overwrite", action="store_true", help="replace an earlier report (a folder acrolearn wrote)")
    rp.add_argument("--actuator", choices=["paper", "physical"], help="only this actuator's studies")
    rp.set_defaults(func=cmd_report)

    rr = sub.add_parser("reproduce", help="run the paper's studies and write the report")
    rsub = rr.add_subparsers(dest="what", parser_class=_Parser)
    rs = rsub.add_parser("simulation", help="all four simulation studies, then the report")
    _study_run_args(rs)
    rs.add_argument("--out", default="report", help="report folder (default: report/)")
    rs.add_argument("--overwrite", action="store_true", help="replace an earlier report (a folder acrolearn wrote)")
    rs.set_defaults(func=cmd_reproduce)
    rsm = rsub.add_parser("smc", help="the sliding-mode comparison, whole (both actuators), into --db and --out")
    _compare_args(rsm)
    rsm.set_defaults(func=cmd_compare, actuator="both")
    rall = rsub.add_parser("all", help="every reproduce command (both actuators), one database, one report")
    rall.add_argument("--db", default="results.duckdb")
    rall.add_argument("--out", default="report")
    rall.add_argument("--runs", type=runs, default=10)
    rall.add_argument("--workers", type=workers)
    rall.add_argument("--overwrite", action="store_true",
                      help="replace the earlier outputs of a previous run (only folders acrolearn wrote)")
    rall.set_defaults(func=cmd_reproduce_all)
    rro = rsub.add_parser("rotation", help="train rotation control and evaluate it")
    rro.add_argument("--runs", type=runs, default=10)
    rro.add_argument("--actuator", choices=["paper", "physical"], default="paper")
    rro.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE")
    rro.add_argument("--out", help="folder for figures and summary.json")
    rro.add_argument("--overwrite", action="store_true")
    rro.add_argument("--db")
    rro.add_argument("--workers", type=workers)
    rro.add_argument("--json", action="store_true")
    rro.set_defaults(func=cmd_reproduce_rotation)

    ex = sub.add_parser("export", help="write a learned policy for use without Python (a C header)")
    ex.add_argument("model", metavar="MODEL.npz", help="a model file of `acrolearn train --out` or `rig learn`")
    fmt = ex.add_mutually_exclusive_group(required=True)
    fmt.add_argument("--c", metavar="PATH", help="write a C99 header (tables, lookup, controller)")
    ex.add_argument("--prefix", default="acrolearn_", help="prefix of every C name (default: acrolearn_)")
    ex.add_argument("--overwrite", action="store_true", help="replace a header that `export --c` wrote earlier")
    ex.set_defaults(func=cmd_export)
    from .rig.cli import add_experiment_parser

    add_experiment_parser(rsub)  # reproduce experiment: the experimental study on the twin
    return p


def _on_sigterm(signum, frame):
    import multiprocessing

    for child in multiprocessing.active_children():  # worker pools: stop now, not after their batch
        child.terminate()
    raise Terminated()


def _unraisable(hook):
    """A ``sys.unraisablehook`` that does not let SIGTERM be lost: where Python can only ignore
    an exception (a ctypes callback of numba's compiler, a ``__del__``), a :class:`Terminated`
    raised there is delivered again a moment later, outside it."""

    def on_unraisable(u):
        if isinstance(u.exc_value, Terminated):
            import threading

            t = threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGTERM))
            t.daemon = True
            t.start()
            return
        hook(u)

    return on_unraisable


def main(argv=None) -> int:
    """The command line. Ctrl-C at any moment (parsing, opening a database, printing the summary)
    ends with one line and exit status 130, SIGTERM with one line and 143; a command that
    writes says what it saved, and leaves no staging folder behind."""
    import threading

    old, old_hook = None, sys.unraisablehook
    if threading.current_thread() is threading.main_thread():
        old = signal.signal(signal.SIGTERM, _on_sigterm)  # unwinds like Ctrl-C: staging folders are removed
        sys.unraisablehook = _unraisable(old_hook)
    try:
        parser = make_parser()
        try:
            args = parser.parse_args(argv)
        except UsageError as e:
            print(f"acrolearn: error: {e}", file=sys.stderr)
            return 2
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        from ._extras import check_command  # an extra the command needs is missing: one line, exit 2

        if (missing := check_command(args)) is not None:
            return _err(missing, 2)
        return args.func(args)
    except KeyboardInterrupt:
        return _err("interrupted", 130)
    except Terminated:
        return _err("terminated", 143)
    except Exception as e:  # a database fault found mid-command (a corrupt block read late): one line
        store = sys.modules.get("acrolearn.store")
        if store is not None and isinstance(e, (store.StoreInputError, store.StoreRuntimeError)):
            return _err(str(e), 2 if isinstance(e, store.StoreInputError) else 1)
        raise
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
            sys.unraisablehook = old_hook


def entry() -> None:
    """The ``acrolearn`` console script: `main`, then an exit that a late Ctrl-C cannot turn
    into a traceback (the work is done and saved by then)."""
    rc = main()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(rc)


if __name__ == "__main__":  # pragma: no cover
    entry()
