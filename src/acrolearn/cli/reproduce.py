"""``acrolearn reproduce simulation|smc|rotation|all|experiment``: the paper's studies, end to end.

``reproduce all`` runs every other reproduce command (and the general learner's study, the
robustness study and the report) by calling their command functions directly, one step each.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from acrolearn.cli.common import (
    STOPPED,
    _check_new_db,
    _check_out,
    _err,
    _fault,
    _first_line,
    _open_read,
    _open_store,
    _overrides,
    _Saved,
    _staged,
    _stopped,
    actuator_option,
    db_option,
    json_option,
    out_options,
    set_option,
    workers_option,
)
from acrolearn.cli.study import _print_status, run_studies_cli
from acrolearn.config.errors import ConfigError
from acrolearn.config.presets import load_preset


def cmd_reproduce(args) -> int:
    """``reproduce simulation``: the paper's four simulation studies, then the report."""
    from acrolearn.analysis.claims import MIN_RUNS
    from acrolearn.cli.decide import check_results, decide_and_record, results_folder
    from acrolearn.experiments.studies import list_studies
    from acrolearn.outputs import OutputError
    from acrolearn.report import ReportInputError, build_db_report
    from acrolearn.store import StoreInputError, StoreRuntimeError

    if args.max_runs is not None and not args.decide:
        return _err("--max-runs: only with --decide", 2)
    args.max_runs = 100 if args.max_runs is None else args.max_runs
    if args.decide and args.runs < MIN_RUNS:  # Stein's design reads each check's pilot interval
        return _err(f"--runs: must be >= {MIN_RUNS} (MIN_RUNS) with --decide: a pilot of fewer runs gives the "
                    f"checks no interval to size the design from, got {args.runs}", 2)
    if args.decide and args.max_runs < args.runs:
        return _err(f"--max-runs: must be >= --runs ({args.runs}), got {args.max_runs}", 2)
    try:
        _check_out(args.out, overwrite=args.overwrite, protect=[args.db])  # before the studies
        check_results(args, results_folder(args), args.out)
    except OutputError as e:
        return _err(str(e), 2)
    names = list(list_studies(paper_only=True))
    code, summary = run_studies_cli(names, args, title="simulation study")
    if code:
        return code
    if args.decide or args.results is not None:
        code, decided = decide_and_record(args, names, summary)
        if code:
            return code
        summary["claims"] = decided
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
        _print_claims(summary.get("claims"))
    return 0


def _print_claims(d: dict | None) -> None:
    """The verdict counts after the pilot (and after --decide: the runs it took per configuration)."""
    if not d:
        return
    print("claims after the pilot: " + ", ".join(f"{v} {k}" for k, v in d["pilot"].items()))
    if "decided" in d:
        runs = ", ".join(f"{lab} {n}" for lab, n in d["runs_per_configuration"].items())
        print(f"--decide: {d['runs_written']} more runs in {d['wall_seconds_stage2']:.1f} s; runs per configuration: "
              f"{runs}")
        print("claims after --decide: " + ", ".join(f"{v} {k}" for k, v in d["decided"].items()))
    if "results" in d:
        print(f"results: {d['results']}")


def cmd_reproduce_all(args) -> int:
    """Every reproduce command into one database, then one report.

    Each command writes its own folder under ``OUT-parts/``; every one of them, and the
    report, is checked first (the rules of :func:`acrolearn.outputs.check_target`), so a
    second run into the same places needs ``--overwrite`` and replaces only acrolearn's
    own earlier outputs.
    """
    from acrolearn.outputs import OutputError
    from acrolearn.store import StoreInputError, StoreRuntimeError

    steps = _all_steps(args)
    try:  # every output place, before hours of work
        _check_new_db(args.db)
        if Path(args.db).exists():  # not DuckDB's, not acrolearn's, a newer schema: before the first step
            _open_read(args.db).close()
        for _, ns in steps:
            if getattr(ns, "out", None) is not None:
                _check_out(ns.out, overwrite=args.overwrite, protect=[args.db])
    except (OutputError, StoreInputError, StoreRuntimeError) as e:
        return _err(str(e), 1 if isinstance(e, StoreRuntimeError) else 2)
    for argv, ns in steps:
        print("acrolearn " + " ".join(argv), file=sys.stderr)
        code = ns.func(ns)
        if code:
            return code
    return 0


def _all_steps(args) -> list[tuple[list[str], argparse.Namespace]]:
    """The steps of `reproduce all`: for each, the command line it stands for (echoed on stderr)
    and the namespace its command function is called with (what that line parses to)."""
    out = Path(args.out)
    parts = out.parent / f"{out.name}-parts"  # each command's own figures; the report replaces `out` whole
    return [_simulation_step(args, "paper", parts), _simulation_step(args, "physical", parts),
            _general_step(args, "paper"), _general_step(args, "physical"), _smc_step(args, parts),
            _rotation_step(args, parts), _robustness_step(args, parts), _experiment_step(args, parts),
            _report_step(args)]


def _flags(args, overwrite: bool = True, workers: bool = True) -> list[str]:
    """``--overwrite`` and ``--workers N`` of `reproduce all`, passed on to a step's command line."""
    return (["--overwrite"] if overwrite and args.overwrite else []) + (
        ["--workers", str(args.workers)] if workers and args.workers else [])


def _simulation_step(args, actuator, parts):
    out = str(parts / f"simulation-{actuator}")
    argv = ["reproduce", "simulation", *(["--actuator", actuator] if actuator != "paper" else []), "--db", args.db,
            "--out", out, "--runs", str(args.runs), "--quiet", *_flags(args)]
    return argv, argparse.Namespace(
        cmd="reproduce", what="simulation", runs=args.runs, actuator=actuator, db=args.db, backend="local",
        address=None, runtime_env=None, workers=args.workers, set=None, json=False, quiet=True, out=out,
        overwrite=args.overwrite, decide=False, max_runs=None, results=None, func=cmd_reproduce)


def _general_step(args, actuator):
    from acrolearn.cli.study import cmd_study_run

    argv = ["study", "run", "general", "--actuator", actuator, "--db", args.db, "--runs", str(args.runs), "--quiet",
            *_flags(args, overwrite=False)]
    return argv, argparse.Namespace(
        cmd="study", study_cmd="run", name="general", runs=args.runs, actuator=actuator, db=args.db, backend="local",
        address=None, runtime_env=None, workers=args.workers, set=None, json=False, quiet=True, func=cmd_study_run)


def _smc_step(args, parts):
    from acrolearn.cli.compare import cmd_compare

    out = str(parts / "smc")
    return ["reproduce", "smc", "--db", args.db, "--out", out, *_flags(args)], argparse.Namespace(
        cmd="reproduce", what="smc", actuator="both", runs=3, episodes=None, episode_seconds=None, starts=5,
        seconds=300.0, out=out, overwrite=args.overwrite, db=args.db, workers=args.workers, json=False,
        func=cmd_compare)


def _rotation_step(args, parts):
    out = str(parts / "rotation")
    argv = ["reproduce", "rotation", "--db", args.db, "--out", out, "--runs", str(args.runs), *_flags(args)]
    return argv, argparse.Namespace(
        cmd="reproduce", what="rotation", runs=args.runs, actuator="paper", set=None, out=out, results=None,
        overwrite=args.overwrite, db=args.db, workers=args.workers, json=False, func=cmd_reproduce_rotation)


def _robustness_step(args, parts):
    from acrolearn.cli.control import cmd_robustness

    out = str(parts / "robustness")
    return ["robustness", "--db", args.db, "--out", out, *_flags(args)], argparse.Namespace(
        cmd="robustness", perturbation=None, paper_policy=None, physical_policy=None, robust_policy=None,
        train_episodes=None, train_runs=None, seeds=None, start_set=None, adapt=None, adapt_episodes=None,
        learner=None, seconds=None, last_seconds=None, out=out, overwrite=args.overwrite, db=args.db,
        workers=args.workers, json=False, func=cmd_robustness)


def _experiment_step(args, parts):
    from acrolearn.cli.experiment import cmd_reproduce_experiment

    out = str(parts / "experiment")
    argv = ["reproduce", "experiment", "--db", args.db, "--out", out, "--runs", str(args.runs), *_flags(args)]
    return argv, argparse.Namespace(
        cmd="reproduce", what="experiment", out=out, overwrite=args.overwrite, runs=args.runs, episodes=None,
        only=None, seed=0, config=None, set=None, workers=args.workers, db=args.db, json=False, results=None,
        func=cmd_reproduce_experiment)


def _report_step(args):
    from acrolearn.cli.report import cmd_report

    argv = ["report", "--db", args.db, "--out", str(Path(args.out)), *_flags(args, workers=False)]
    return argv, argparse.Namespace(cmd="report", db=args.db, run=None, out=str(Path(args.out)),
                                    overwrite=args.overwrite, actuator=None, func=cmd_report)


def cmd_reproduce_rotation(args) -> int:
    import time

    from acrolearn.cli.decide import apart_folder, check_results, write_apart
    from acrolearn.experiments.rotation import figures, run_rotation, summary
    from acrolearn.outputs import OutputError
    from acrolearn.provenance import provenance
    from acrolearn.store import StoreRuntimeError

    if args.runs < 1:
        return _err(f"--runs: must be >= 1, got {args.runs}", 2)
    provenance()  # read (and cached) now: the outputs record the code that ran, not a later checkout
    try:
        ov = _overrides(args.set)
        for k, opt in (("actuator.model", "--actuator"), ("run.runs", "--runs")):  # they label the outputs
            if k in ov:
                raise ConfigError(f"--set {k}: reproduce rotation takes it from {opt}; give {opt} instead")
        # the configuration run_rotation trains (checked here, recorded in the manifest)
        rcfg = load_preset("rotation", {"run.runs": args.runs, "actuator.model": args.actuator, **ov})
        _check_out(args.out, overwrite=args.overwrite, protect=[args.db])  # before training
        check_results(args, apart_folder(args, f"rotation-{args.actuator}"), args.out)
    except (OutputError, ConfigError) as e:
        return _err(str(e), 2)
    store, code = _open_store(args.db)
    if code is not None:
        return code
    saved = _Saved(args.out, lambda items: f"{len(items)} of {args.runs} runs saved in {args.db}")

    try:
        with _staged(args.out, "reproduce rotation", overwrite=args.overwrite, protect=[args.db],
                     config_toml=rcfg.to_toml(), state=saved.state) as stage:
            t0 = time.perf_counter()
            res = run_rotation(args.runs, args.actuator, ov, args.workers)
            wall = time.perf_counter() - t0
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
    if getattr(args, "results", None) is not None:
        from acrolearn.report.results import rotation_files

        files = rotation_files(res, args.actuator, wall)
        code = write_apart(args, f"rotation-{args.actuator}", lambda: files, "reproduce rotation")
        if code:
            return code
        s["claims"] = json.loads(files["claims-pilot.json"])["counts"]
        s["results"] = str(apart_folder(args, f"rotation-{args.actuator}"))
    if args.json:
        print(json.dumps(s))
    else:
        if "claims" in s:
            print("rotation claims: " + ", ".join(f"{v} {k}" for k, v in s["claims"].items()) + f"; results: "
                  f"{s['results']}")
        print(f"rotation ({args.actuator}): sustained rotation in {s['sustained_runs']}/{s['runs']} runs; "
              f"mean |theta_d| over the last 100 s = {s['mean_abs_thetad']:.2f} ± {s['mean_abs_thetad_std']:.2f} "
              f"rad/s (target {s['target_rad_s']:.2f})")
    return 0


def add_parser(sub) -> None:
    from acrolearn.cli.common import _Parser
    from acrolearn.cli.compare import _compare_args, cmd_compare, compare_parents
    from acrolearn.cli.experiment import add_experiment_parser
    from acrolearn.cli.study import _study_run_args, study_run_parents
    from acrolearn.config.domains import arg_type
    from acrolearn.config.schema import RunParams

    runs = arg_type((RunParams, "runs"))
    rr = sub.add_parser("reproduce", help="run the paper's studies and write the report")
    rsub = rr.add_subparsers(dest="what", parser_class=_Parser)
    rs = rsub.add_parser("simulation", help="all four simulation studies, then the report", parents=[
        *study_run_parents(), out_options("report", "report folder (default: report/)",
                                          "replace an earlier report (a folder acrolearn wrote)")])
    _study_run_args(rs)
    rs.add_argument("--decide", action="store_true",
                    help="after the pilot (--runs), run as many runs per configuration as Stein's two-stage design "
                         "needs to decide the claims (new seeds), and decide them again")
    rs.add_argument("--max-runs", type=runs, default=None, help="with --decide: at most this many runs per "
                    "configuration (default 100)")
    rs.add_argument("--results", help="write the runs, final LC30 intervals and claim verdicts as JSON/CSV to "
                    "RESULTS/simulation-ACTUATOR/ (replaced with --overwrite when acrolearn wrote it)")
    rs.set_defaults(func=cmd_reproduce)
    rsm = rsub.add_parser("smc", help="the sliding-mode comparison, whole (both actuators), into --db and --out",
                          parents=compare_parents())
    _compare_args(rsm)
    rsm.set_defaults(func=cmd_compare, actuator="both")
    rall = rsub.add_parser("all", help="every reproduce command (both actuators), one database, one report",
                           parents=[db_option("results.duckdb"), out_options(
                               "report", overwrite_help="replace the earlier outputs of a previous run (only "
                                                        "folders acrolearn wrote)"), workers_option()])
    rall.add_argument("--runs", type=runs, default=10)
    rall.set_defaults(func=cmd_reproduce_all)
    rro = rsub.add_parser("rotation", help="train rotation control and evaluate it", parents=[
        actuator_option("paper"), set_option(), out_options(help="folder for figures and summary.json"),
        db_option(), workers_option(), json_option()])
    rro.add_argument("--runs", type=runs, default=10)
    rro.add_argument("--results", help="write the rotation claims' verdicts as JSON/CSV to RESULTS/rotation-ACTUATOR/ "
                     "(replaced with --overwrite when acrolearn wrote it)")
    rro.set_defaults(func=cmd_reproduce_rotation)
    add_experiment_parser(rsub)  # reproduce experiment: the experimental study on the twin
