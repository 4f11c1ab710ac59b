"""``acrolearn study run|status|export|list``: the paper's simulation studies on a results database."""

from __future__ import annotations

import json
import time
from pathlib import Path

from acrolearn.cli.common import (
    STOPPED,
    _check_out,
    _err,
    _first_line,
    _open_read,
    _open_store,
    _overrides,
    _staged,
    _stopped,
    actuator_option,
    db_option,
    json_option,
    progress_bar,
    quiet_option,
    set_option,
    workers_option,
)
from acrolearn.config.errors import ConfigError


def _study_run_args(sp):
    """The options `study run` shares with `reproduce simulation` besides :func:`study_run_parents`."""
    from acrolearn.config.domains import arg_type
    from acrolearn.config.schema import RunParams

    sp.add_argument("--runs", type=arg_type((RunParams, "runs")), default=10,
                    help="runs per configuration (default 10, as the paper)")
    sp.add_argument("--backend", choices=["local", "ray"], default="local")
    sp.add_argument("--address", help="Ray cluster address (with --backend ray; default: a local Ray instance)")
    sp.add_argument("--runtime-env", metavar="JSON", help="Ray runtime environment that ships acrolearn to the workers "
                    "(with --backend ray): a JSON object or a .json file, e.g. '{\"py_modules\": [\"src/acrolearn\"]}' "
                    "(docs/studies.md)")


def _runtime_env(args) -> dict | None:
    """``--runtime-env`` as a dict, checked by Ray's own ``RuntimeEnv`` (ConfigError: exit 2)."""
    text = getattr(args, "runtime_env", None)
    if text is None:
        return None
    if args.backend != "ray":
        raise ConfigError("--runtime-env: only with --backend ray")
    if not text.lstrip().startswith("{"):
        try:
            text = Path(text).read_text()
        except OSError as e:
            raise ConfigError(f"--runtime-env: expected a JSON object or a .json file, cannot read {text!r} "
                              f"({e.strerror or type(e).__name__})") from None
        except UnicodeDecodeError:
            raise ConfigError(f"--runtime-env: {text!r} is not valid JSON (not UTF-8 text)") from None
    try:
        env = json.loads(text)
    except ValueError as e:
        raise ConfigError(f"--runtime-env: not valid JSON ({e})") from None
    if not isinstance(env, dict):
        raise ConfigError(f"--runtime-env: expected a JSON object, got {type(env).__name__}")
    try:
        from ray.runtime_env import RuntimeEnv
    except ImportError:
        return env  # execute() says that Ray is missing
    try:
        RuntimeEnv(**env)
    except Exception as e:
        raise ConfigError(f"--runtime-env: {_first_line(e)}") from None
    return env


def cmd_study_list(args) -> int:
    from acrolearn.experiments.studies import list_studies

    studies = list_studies()
    if args.json:
        print(json.dumps({k: {"title": v.title, "configs": list(v.configs), "paper": v.paper}
                          for k, v in studies.items()}, indent=2))
        return 0
    for k, v in studies.items():
        print(f"{k}: {v.title}\n    {', '.join(v.configs)}")
    return 0


def _study_names(name):
    from acrolearn.experiments.studies import get_study, list_studies

    if name == "all":  # the paper's four tables
        return list(list_studies(paper_only=True))
    get_study(name)
    return [name]


def run_studies_cli(names, args, title=None) -> tuple[int, dict | None]:
    """Shared by `study run` and `reproduce simulation`: (exit code, summary)."""
    from acrolearn.experiments.studies import BackendError, execute, plan
    from acrolearn.store import StoreRuntimeError

    if args.workers is not None and args.workers < 1:
        return _err(f"--workers: must be >= 1, got {args.workers}", 2), None
    if args.address and args.backend != "ray":
        return _err("--address: only with --backend ray", 2), None
    try:
        overrides = _overrides(args.set)
        runtime_env = _runtime_env(args)
        if args.address:
            from acrolearn.experiments.backends.ray import check_address

            check_address(args.address)
        # validate every configuration before touching the database
        from acrolearn.experiments.studies import get_study, study_members

        for n in names:
            study_members(get_study(n), args.actuator, args.runs or 1, overrides)
    except ConfigError as e:
        return _err(str(e), 2), None
    from acrolearn._parallel import default_workers

    workers = args.workers or default_workers()
    store, code = _open_store(args.db)
    if code is not None:
        return code, None
    t0 = time.perf_counter()
    discarded = False
    try:
        with store:
            try:
                pl = plan(store, names, args.actuator, args.runs, overrides, workers=workers)
            except ConfigError as e:
                return _err(str(e), 2), None
            missing = pl.runs_total - pl.runs_done
            try:
                if args.quiet or not missing:
                    stats = execute(store, pl, backend=args.backend, workers=workers, address=args.address,
                                    runtime_env=runtime_env)
                else:
                    stats = _execute_with_progress(store, pl, args, workers, title or ", ".join(names), runtime_env)
            except BaseException:
                discarded = _discard_if_no_run(store, pl)
                raise
            summary = _study_summary(store, names, args.actuator, pl, stats, time.perf_counter() - t0, workers)
    except STOPPED as e:
        return _stopped(e, "nothing written" if discarded else
                        f"every finished run is saved in {args.db}; run the same command to finish"), None
    except StoreRuntimeError as e:
        return _err(f"{e}; nothing written" if discarded else
                    f"{e}; every run finished before is saved; run the same command to finish", 1), None
    except BackendError as e:
        return _err(f"{e}; nothing written" if discarded else
                    f"{e}; every run finished before is saved in {args.db}; run the same command to finish", 1), None
    return 0, summary


def _discard_if_no_run(store, pl) -> bool:
    """A database this command created is removed again when the command fails before its first
    run (as ``train`` does): no new database with the study registered and no runs.  A file that
    existed before is never removed.  True where it was removed."""
    try:
        if any(store.done_runs(cid) for cid in pl.configs):
            return False
    except Exception:  # the database cannot say: keep it
        return False
    store.discard_if_new()
    return not store.path.exists()


def _execute_with_progress(store, pl, args, workers, title, runtime_env=None):
    from acrolearn.experiments.studies import execute

    ep_total = sum(t.cfg.run.episodes * len(t.runs) for t in pl.tasks)
    eps = {}
    with progress_bar() as prog:
        runs_bar = prog.add_task(f"{title} ({args.actuator})", total=pl.runs_total, completed=pl.runs_done,
                                 unit="runs")
        ep_bar = prog.add_task("episodes", total=ep_total, unit="episodes")

        def cb(kind, config_id, run, episode=None):
            if kind == "episode":
                eps[(config_id, run)] = episode
                prog.update(ep_bar, completed=sum(eps.values()))
            else:
                prog.advance(runs_bar)

        return execute(store, pl, backend=args.backend, workers=workers, address=args.address, progress=cb,
                       runtime_env=runtime_env)


def _study_summary(store, names, actuator, pl, stats, wall, workers):
    from acrolearn.provenance import provenance

    out = {"studies": names, "actuator": actuator, "db": str(store.path), **provenance(),
           "runs_total": pl.runs_total, "runs_done_before": pl.runs_done, "runs_written": stats["runs_written"],
           "wall_seconds": wall, "workers": workers, "steps": stats["steps"],
           "steps_per_second": stats["steps"] / wall if wall and stats["steps"] else None}
    busy = stats["kernel_seconds"] + stats["merge_seconds"] + stats["pi_seconds"]
    if busy:
        out.update(share_episodes=stats["kernel_seconds"] / busy, share_model_update=stats["merge_seconds"] / busy,
                   share_policy_iteration=stats["pi_seconds"] / busy,
                   database_write_seconds=stats["write_seconds"])
    if stats.get("cluster"):  # Ray: the cluster at the start, and the runs each node trained
        out.update(ray_cluster=stats["cluster"], ray_nodes=stats["nodes"])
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


def cmd_study_status(args) -> int:
    from acrolearn.store import StoreInputError, StoreRuntimeError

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
    from acrolearn.outputs import OutputError
    from acrolearn.store import StoreInputError, StoreRuntimeError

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


def study_run_parents() -> list:
    """The options `study run` shares with `reproduce simulation` (besides :func:`_study_run_args`)."""
    return [actuator_option("paper"), db_option("results.duckdb", "results database (created if missing)"),
            workers_option("processes (default: all cores)"),
            set_option("override a parameter in every configuration (a new configuration)"),
            json_option("print the summary as one JSON object"), quiet_option()]


def add_parser(sub) -> None:
    from acrolearn.cli.common import _Parser

    st = sub.add_parser("study", help="the paper's simulation studies, on a results database")
    ssub = st.add_subparsers(dest="study_cmd", parser_class=_Parser)
    sl = ssub.add_parser("list", help="list the studies and their configurations", parents=[json_option()])
    sl.set_defaults(func=cmd_study_list)
    sr = ssub.add_parser("run", help="run (or finish) every configuration of a study", parents=study_run_parents())
    sr.add_argument("name", help="study name (see `acrolearn study list`), or 'all' (the paper's four)")
    _study_run_args(sr)
    sr.set_defaults(func=cmd_study_run)
    ss = ssub.add_parser("status", help="what is done",
                         parents=[actuator_option("paper"), db_option("results.duckdb"), json_option()])
    ss.add_argument("name")
    ss.set_defaults(func=cmd_study_status)
    se = ssub.add_parser("export", help="write a study's tables as Parquet",
                         parents=[actuator_option("paper"), db_option("results.duckdb")])
    se.add_argument("name")
    se.add_argument("--parquet", required=True, metavar="DIR", help="output folder")
    se.add_argument("--overwrite", action="store_true")
    se.set_defaults(func=cmd_study_export)
