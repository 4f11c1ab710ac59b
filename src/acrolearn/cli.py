"""The ``acrolearn`` command line.

Exit codes: 0 success; 2 bad input (config, argument, file), with one line naming the
field and what is allowed, and nothing written; 1 a failure at run time (disk full,
interrupted), with one line.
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
    store, code = _open_store(args.db, stage)
    if code is not None:
        return code
    workers = args.workers or default_workers()
    total = cfg.run.runs * cfg.run.episodes
    t0 = time.perf_counter()
    try:
        results = _train_with_progress(cfg, workers, total, quiet=args.quiet)
    except KeyboardInterrupt:
        _cleanup(stage)
        if store is not None:
            store.close()
        return _err("interrupted; nothing written", 1)
    except Exception as e:  # pragma: no cover - run-time failure
        _cleanup(stage)
        if store is not None:
            store.close()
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
    if store is not None:
        from .store import StoreRuntimeError

        try:
            with store:
                members = [(cfg.name, cfg)]
                store.register_study("train", cfg.actuator.model, "Single trainings (acrolearn train --db)",
                                     cfg.run.runs, members + _train_members(store, cfg))
                for r in results:
                    summary["config_id"] = store.write_run(cfg, r, backend="local", replace=True)
        except StoreRuntimeError as e:
            _cleanup(stage)
            return _err(str(e), 1)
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


def _open_store(db, stage=None):
    """Open ``--db`` for writing: ``(store, None)``, or ``(None, exit code)`` after one line."""
    from .store import Store, StoreInputError, StoreRuntimeError

    if db is None:
        return None, None
    try:
        return Store(db), None
    except (StoreInputError, StoreRuntimeError) as e:
        _cleanup(stage)
        return None, _err(str(e), 2 if isinstance(e, StoreInputError) else 1)


def _train_members(store, cfg):
    """Earlier trainings recorded under the study 'train' stay listed beside this one."""
    out = []
    for label, cid in store.study_members("train", cfg.actuator.model):
        if label != cfg.name:
            out.append((label, store.config(cid)))
    return out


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
    sp.add_argument("--runs", type=int, default=10, help="runs per configuration (default 10, as the paper)")
    sp.add_argument("--actuator", choices=["paper", "physical"], default="paper")
    sp.add_argument("--db", default="results.duckdb", help="results database (created if missing)")
    sp.add_argument("--backend", choices=["local", "ray"], default="local")
    sp.add_argument("--address", help="Ray cluster address (with --backend ray; default: a local Ray instance)")
    sp.add_argument("--workers", type=int, help="processes (default: all cores)")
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
    except KeyboardInterrupt:
        return _err(f"interrupted; every finished run is saved in {args.db}; run the same command to finish", 130), None
    except StoreRuntimeError as e:
        return _err(f"{e}; every run finished before is saved; run the same command to finish", 1), None
    except BackendError as e:
        return _err(str(e), 1), None
    return 0, summary


def _execute_with_progress(store, pl, args, workers, title):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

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
    import shutil

    from .store import StoreInputError, StoreRuntimeError

    try:
        names = _study_names(args.name)
        out = Path(args.parquet)
        if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not args.overwrite)):
            return _err(f"--parquet: {out} exists and is not an empty folder (pass --overwrite)", 2)
        store = _open_read(args.db)
    except (ConfigError, StoreInputError) as e:
        return _err(str(e), 2)
    except StoreRuntimeError as e:
        return _err(str(e), 1)
    import tempfile

    try:
        out.resolve().parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.resolve().parent))
    except OSError as e:
        store.close()
        return _err(f"--parquet: cannot write to {out} ({e.strerror or e})", 2)
    try:
        with store:
            for n in names:
                if not store.study_members(n, args.actuator):
                    shutil.rmtree(stage, ignore_errors=True)
                    return _err(f"study: {n!r} ({args.actuator}) is not in {args.db}; run `acrolearn study run {n}`", 2)
                store.export_parquet(n, args.actuator, stage / n if len(names) > 1 else stage)
        if out.exists():
            shutil.rmtree(out)
        os.replace(stage, out)
    except StoreRuntimeError as e:
        shutil.rmtree(stage, ignore_errors=True)
        return _err(str(e), 1)
    print(f"wrote {', '.join(sorted(p.name for p in out.rglob('*.parquet')))} to {out}")
    return 0


# ----------------------------------------------------------------------------- report
def cmd_report(args) -> int:
    from .report import ReportInputError, build_db_report, build_run_report
    from .store import StoreInputError, StoreRuntimeError

    if (args.db is None) == (args.run is None):
        return _err("report: give exactly one of --db FILE or --run DIR", 2)
    try:
        if args.run is not None:
            path = build_run_report(Path(args.run), Path(args.out))
        else:
            with _open_read(args.db) as store:
                path = build_db_report(store, Path(args.out), [args.actuator] if args.actuator else None)
    except (ReportInputError, StoreInputError, ConfigError) as e:
        return _err(str(e), 2)
    except StoreRuntimeError as e:
        return _err(str(e), 1)
    except OSError as e:
        return _err(f"writing {args.out} failed: {e.strerror or e}; nothing written", 1)
    print(f"report written to {path}")
    return 0


def cmd_reproduce(args) -> int:
    from .report import ReportInputError, build_db_report
    from .store import StoreInputError, StoreRuntimeError
    from .studies import list_studies

    names = list(list_studies(paper_only=True))
    code, summary = run_studies_cli(names, args, title="simulation study")
    if code:
        return code
    try:
        with _open_read(args.db) as store:
            path = build_db_report(store, Path(args.out), [args.actuator])
    except (ReportInputError, StoreInputError) as e:
        return _err(str(e), 2)
    except (StoreRuntimeError, OSError) as e:
        return _err(f"report: {e}", 1)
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
                          f"bottom, outside the grid's range +-{vmax:g} rad/s (allowed: H_d < {vmax**2 / 2 / a:.3g} alpha)")


def cmd_simulate(args) -> int:
    import numpy as np

    from .artifacts import OutputError, finish_out, prepare_out, write_parquet
    from .compare import load_gains, make_controller
    from .controllers import TabularPolicy, metrics, orbit_period, simulate, target_trajectory

    try:
        ov = _overrides(args.set)
        ov.update({"task.target": args.h_target, "task.target_unit": "alpha"})
        if args.actuator:
            ov["actuator.model"] = args.actuator
        cfg = load_preset(args.preset, ov)
        _check_target(cfg)
        if args.seconds <= 0:
            raise ConfigError(f"--seconds: must be > 0, got {args.seconds}")
        if args.h0 < 0:
            raise ConfigError(f"--h0: must be >= 0 (in units of alpha), got {args.h0}")
        if args.controller == "learned":
            if not args.policy:
                raise ConfigError("--policy: the learned controller needs --policy MODEL.npz")
            ctrl = TabularPolicy.from_file(args.policy, cfg)
        else:
            gains = load_gains(cfg.actuator.model)
            ctrl = make_controller(args.controller, gains[args.controller])
        stage = prepare_out(Path(args.out), overwrite=args.overwrite) if args.out else None
    except (ConfigError, OutputError) as e:
        return _err(str(e), 2)
    a = cfg.energy_coefficient
    rng = np.random.default_rng(args.seed)
    tr = simulate(ctrl, cfg, args.seconds, h0=args.h0 * a, rng=rng)
    m = metrics(tr, cfg.target_value, a, args.seconds / 2)
    summary = {"controller": args.controller, "actuator": cfg.actuator.model, "h_target_over_alpha": args.h_target,
               "h0_over_alpha": args.h0, "seconds": args.seconds, "seed": args.seed, **m}
    if stage is not None:
        from . import plots
        from .artifacts import config_toml_with_provenance
        from .provenance import provenance

        try:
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
            finish_out(stage, Path(args.out))
        except OSError as e:
            _cleanup(stage)
            return _err(f"writing {args.out} failed: {e.strerror or e}; nothing written", 1)
    if args.json:
        print(json.dumps(summary))
    else:
        print(", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in summary.items()))
    return 0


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
    from .artifacts import OutputError, finish_out, prepare_out
    from .provenance import provenance
    from .robustness import PERTURBATIONS, default_controllers, figures, run

    try:
        for p in args.perturbation or []:
            if p not in PERTURBATIONS:
                raise ConfigError(f"--perturbation: unknown perturbation {p!r}; allowed: {', '.join(PERTURBATIONS)}")
        if args.seeds < 1 or args.seconds <= 0:
            raise ConfigError("--seeds: must be >= 1; --seconds: must be > 0")
        ov = {}
        if args.train_episodes:
            ov["run.episodes"] = args.train_episodes
        stage = prepare_out(Path(args.out), overwrite=args.overwrite) if args.out else None
        ctrls = default_controllers(args.paper_policy, args.physical_policy, overrides=ov, workers=args.workers)
    except (ConfigError, OutputError) as e:
        return _err(str(e), 2)
    store, code = _open_store(args.db, stage)
    if code is not None:
        return code
    res = run(ctrls, args.perturbation, seeds=args.seeds, seconds=args.seconds,
              last_seconds=min(args.last_seconds, args.seconds), workers=args.workers)
    summary = {**provenance(), "seeds": args.seeds, "seconds": args.seconds, "last_seconds": res["last_seconds"],
               "scores": res["scores"]}
    try:
        if store is not None:
            with store:
                store.write_robustness(res)
        if stage is not None:
            summary["figures"] = figures(res, stage)
            (stage / "robustness.json").write_text(json.dumps({**summary, "std": res["std"], "rows": res["rows"]},
                                                              indent=1) + "\n")
            finish_out(stage, Path(args.out))
    except Exception as e:  # disk full, database locked
        _cleanup(stage)
        return _err(f"writing results failed: {str(e).splitlines()[0]}", 1)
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
    from .store import StoreRuntimeError

    acts = ["paper", "physical"] if args.actuator == "both" else [args.actuator]
    if args.runs < 1 or args.starts < 1 or args.seconds <= 0:
        return _err("--runs, --starts: must be >= 1; --seconds: must be > 0", 2), None
    stage = None
    if args.out:
        from .artifacts import OutputError, prepare_out

        try:
            stage = prepare_out(Path(args.out), overwrite=args.overwrite)
        except OutputError as e:
            return _err(str(e), 2), None
    store, code = _open_store(args.db, stage)
    if code is not None:
        return code, None
    ov = {}
    if args.episodes:
        ov["run.episodes"] = args.episodes
    if args.episode_seconds:
        ov["run.episode_seconds"] = args.episode_seconds
    out = {}
    try:
        for act in acts:
            t0 = time.perf_counter()
            pols = train_policies(act, runs=args.runs, overrides=ov, workers=args.workers)
            res = run_comparison(act, pols, starts=args.starts, seconds=args.seconds, workers=args.workers)
            res["train_final_lc30"] = {f"{lev:g}": [float(np.mean(p[2][-30:])) for p in ps] for lev, ps in pols.items()}
            res["wall_seconds"] = time.perf_counter() - t0
            if stage is not None:
                res["figures"] = figures(res, stage)
            if store is not None:
                store.write_comparison(res)
            out[act] = res
    except StoreRuntimeError as e:
        _cleanup(stage)
        return _err(str(e), 1), None
    except KeyboardInterrupt:
        _cleanup(stage)
        return _err("interrupted; nothing written", 130), None
    finally:
        if store is not None:
            store.close()
    from .provenance import provenance

    summary = {**provenance(), "actuators": acts,
               **{act: {"gains": r["gains"], "train_final_lc30": r["train_final_lc30"], "metrics": r["metrics"],
                        "wall_seconds": r["wall_seconds"]} for act, r in out.items()}}
    if stage is not None:
        from .artifacts import finish_out

        try:
            (stage / "metrics.json").write_text(json.dumps(summary, indent=1) + "\n")
            finish_out(stage, Path(args.out))
        except OSError as e:
            _cleanup(stage)
            return _err(f"writing {args.out} failed: {e.strerror or e}; nothing written", 1), None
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
    sp.add_argument("--actuator", choices=["paper", "physical", "both"], default="paper")
    sp.add_argument("--runs", type=int, default=3, help="learned policies per level (trained from zero energy)")
    sp.add_argument("--episodes", type=int, help="training episodes (default: the ICO's 300)")
    sp.add_argument("--episode-seconds", type=float, help="training episode length (default 1000 s)")
    sp.add_argument("--starts", type=int, default=5, help="evaluation start phases (seeds 0..N-1)")
    sp.add_argument("--seconds", type=float, default=300.0, help="length of each evaluation run [s]")
    sp.add_argument("--out", help="folder for figures and metrics.json")
    sp.add_argument("--overwrite", action="store_true")
    sp.add_argument("--db", help="also record the comparison in this results database")
    sp.add_argument("--workers", type=int)
    sp.add_argument("--json", action="store_true")


def cmd_reproduce_all(args) -> int:
    """Every reproduce command into one database, then one report."""
    db, out = args.db, Path(args.out)
    parts = out.parent / f"{out.name}-parts"  # each command's own figures; the report replaces `out` whole
    steps = [
        ["reproduce", "simulation", "--db", db, "--out", str(parts / "simulation-paper"), "--runs", str(args.runs),
         "--quiet"],
        ["reproduce", "simulation", "--actuator", "physical", "--db", db, "--out", str(parts / "simulation-physical"),
         "--runs", str(args.runs), "--quiet"],
        ["study", "run", "general", "--actuator", "paper", "--db", db, "--runs", str(args.runs), "--quiet"],
        ["study", "run", "general", "--actuator", "physical", "--db", db, "--runs", str(args.runs), "--quiet"],
        ["reproduce", "smc", "--db", db, "--out", str(parts / "smc"), "--overwrite"],
        ["reproduce", "rotation", "--db", db, "--out", str(parts / "rotation"), "--overwrite", "--runs",
         str(args.runs)],
        ["robustness", "--db", db, "--out", str(parts / "robustness"), "--overwrite"],
        ["reproduce", "experiment", "--db", db, "--out", str(parts / "experiment"), "--overwrite", "--runs", str(args.runs)],
        ["report", "--db", db, "--out", str(out)],
    ]
    for st in steps:
        if args.workers:
            st = st + ["--workers", str(args.workers)] if st[0] != "report" else st
        print("acrolearn " + " ".join(st), file=sys.stderr)
        code = main(st)
        if code:
            return code
    return 0


def cmd_reproduce_rotation(args) -> int:
    from .artifacts import OutputError, finish_out, prepare_out
    from .provenance import provenance
    from .rotation import figures, run_rotation, summary

    if args.runs < 1:
        return _err(f"--runs: must be >= 1, got {args.runs}", 2)
    try:
        stage = prepare_out(Path(args.out), overwrite=args.overwrite) if args.out else None
        ov = _overrides(args.set)
    except (OutputError, ConfigError) as e:
        return _err(str(e), 2)
    store, code = _open_store(args.db, stage)
    if code is not None:
        return code
    try:
        res = run_rotation(args.runs, args.actuator, ov, args.workers)
    except ConfigError as e:
        _cleanup(stage)
        return _err(str(e), 2)
    s = {**provenance(), "actuator": args.actuator, **summary(res)}
    try:
        if store is not None:
            with store:
                cfg = res["config"]
                store.register_study("rotation", cfg.actuator.model, "Rotation control (simulation)", cfg.run.runs,
                                     [(cfg.name, cfg)])
                for r in res["results"]:
                    store.write_run(cfg, r, replace=True)
        if stage is not None:
            s["figures"] = figures(res, stage)
            (stage / "summary.json").write_text(json.dumps(s, indent=1) + "\n")
            finish_out(stage, Path(args.out))
    except Exception as e:  # disk full, database locked
        _cleanup(stage)
        return _err(f"writing results failed: {str(e).splitlines()[0]}", 1)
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
    except ConfigError as e:
        return _err(str(e), 2)
    except OSError as e:
        return _err(f"--c: writing {args.c} failed ({e.strerror or e}); nothing was written", 1)
    print(f"wrote {info['out']}: {info['n_states']} states, {info['n_actions']} actions, {info['bytes']} bytes")
    return 0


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
    sm.add_argument("--h-target", type=float, default=1.3, help="H_d in units of alpha (default 1.3)")
    sm.add_argument("--h0", type=float, default=0.02, help="start energy in units of alpha")
    sm.add_argument("--seconds", type=float, default=300.0)
    sm.add_argument("--seed", type=int, default=0, help="start phase seed")
    sm.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE")
    sm.add_argument("--out", help="folder: trajectory.parquet, energy/phase figures, metrics.json")
    sm.add_argument("--overwrite", action="store_true")
    sm.add_argument("--json", action="store_true")
    sm.set_defaults(func=cmd_simulate)

    ev = sub.add_parser("evaluate", help="greedy evaluation of a learned policy (no exploration)")
    ev.add_argument("--policy", required=True, help="MODEL.npz of a training")
    ev.add_argument("--seconds", type=float, default=1000.0)
    ev.add_argument("--last-seconds", type=float, default=300.0, help="the scored window at the end [s]")
    ev.add_argument("--runs", type=int, default=3, help="start seeds 0..N-1 (theta from the start distribution)")
    ev.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE", help="evaluate on a changed plant")
    ev.add_argument("--json", action="store_true")
    ev.set_defaults(func=cmd_evaluate)

    rb = sub.add_parser("robustness", help="every controller under plant changes it was not trained for")
    rb.add_argument("--perturbation", action="append", help="only these (m2, d1, noise, delay, servo)")
    rb.add_argument("--paper-policy", help="MODEL.npz of the paper's learner (default: train one)")
    rb.add_argument("--physical-policy", help="MODEL.npz of the new learner (default: train one)")
    rb.add_argument("--train-episodes", type=int, help="episodes when a learner is trained here")
    rb.add_argument("--seeds", type=int, default=3)
    rb.add_argument("--seconds", type=float, default=600.0)
    rb.add_argument("--last-seconds", type=float, default=300.0)
    rb.add_argument("--out")
    rb.add_argument("--overwrite", action="store_true")
    rb.add_argument("--db")
    rb.add_argument("--workers", type=int)
    rb.add_argument("--json", action="store_true")
    rb.set_defaults(func=cmd_robustness)

    tu = sub.add_parser("tune", help="grid-search the gains of a classical controller (presets/controllers.toml)")
    tu.add_argument("--controller", required=True, choices=["smc", "pumping"])
    tu.add_argument("--actuator", choices=["paper", "physical"], default="paper")
    tu.add_argument("--levels", help="H_d / alpha values to tune for, comma-separated (default 0.75,1.0,1.2, "
                                     "the comparison's; 1.3 is the ICO's target, used by `robustness`)")
    tu.add_argument("--workers", type=int)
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
    rp.add_argument("--actuator", choices=["paper", "physical"], help="only this actuator's studies")
    rp.set_defaults(func=cmd_report)

    rr = sub.add_parser("reproduce", help="run the paper's studies and write the report")
    rsub = rr.add_subparsers(dest="what", parser_class=_Parser)
    rs = rsub.add_parser("simulation", help="all four simulation studies, then the report")
    _study_run_args(rs)
    rs.add_argument("--out", default="report", help="report folder (default: report/)")
    rs.set_defaults(func=cmd_reproduce)
    rsm = rsub.add_parser("smc", help="the sliding-mode comparison, whole (both actuators), into --db and --out")
    _compare_args(rsm)
    rsm.set_defaults(func=cmd_compare, actuator="both")
    rall = rsub.add_parser("all", help="every reproduce command (both actuators), one database, one report")
    rall.add_argument("--db", default="results.duckdb")
    rall.add_argument("--out", default="report")
    rall.add_argument("--runs", type=int, default=10)
    rall.add_argument("--workers", type=int)
    rall.set_defaults(func=cmd_reproduce_all)
    rro = rsub.add_parser("rotation", help="train rotation control and evaluate it")
    rro.add_argument("--runs", type=int, default=10)
    rro.add_argument("--actuator", choices=["paper", "physical"], default="paper")
    rro.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE")
    rro.add_argument("--out", help="folder for figures and summary.json")
    rro.add_argument("--overwrite", action="store_true")
    rro.add_argument("--db")
    rro.add_argument("--workers", type=int)
    rro.add_argument("--json", action="store_true")
    rro.set_defaults(func=cmd_reproduce_rotation)

    ex = sub.add_parser("export", help="write a learned policy for use without Python (a C header)")
    ex.add_argument("model", metavar="MODEL.npz", help="a model file of `acrolearn train --out` or `rig learn`")
    fmt = ex.add_mutually_exclusive_group(required=True)
    fmt.add_argument("--c", metavar="PATH", help="write a C99 header (tables, lookup, controller)")
    ex.add_argument("--prefix", default="acrolearn_", help="prefix of every C name (default: acrolearn_)")
    ex.add_argument("--overwrite", action="store_true", help="replace an existing header")
    ex.set_defaults(func=cmd_export)
    from .rig.cli import add_experiment_parser

    add_experiment_parser(rsub)  # reproduce experiment: the experimental study on the twin
    return p


def main(argv=None) -> int:
    """The command line. Ctrl-C at any moment (parsing, opening a database, printing the summary)
    ends with one line and exit status 130; the commands that write save what they finished."""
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
        return _err("interrupted; every finished run is saved; run the same command to finish", 130)


def entry() -> None:
    """The ``acrolearn`` console script: `main`, then an exit that a late Ctrl-C cannot turn
    into a traceback (the work is done and saved by then)."""
    rc = main()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(rc)


if __name__ == "__main__":  # pragma: no cover
    entry()
