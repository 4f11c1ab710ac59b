"""``acrolearn compare smc`` (and ``reproduce smc``): learned vs sliding mode vs energy pumping."""

from __future__ import annotations

import json
import time

from acrolearn.cli.common import (
    _check_out,
    _check_step,
    _err,
    _fault,
    _open_store,
    _Saved,
    _staged,
    actuator_option,
    command_errors,
    db_option,
    json_option,
    out_options,
    workers_option,
)


def compare_cli(args) -> tuple[int, dict | None]:
    """`compare smc` (also the body of `reproduce smc`)."""
    import numpy as np

    from acrolearn.config.errors import ConfigError
    from acrolearn.config.presets import load_preset
    from acrolearn.experiments.comparison import figures, metrics_table, run_comparison, train_policies
    from acrolearn.outputs import OutputError
    from acrolearn.provenance import provenance

    acts = ["paper", "physical"] if args.actuator == "both" else [args.actuator]
    if args.runs < 1 or args.starts < 1 or args.seconds <= 0:
        return _err("--runs, --starts: must be >= 1; --seconds: must be > 0", 2), None
    command = "reproduce smc" if args.cmd == "reproduce" else "compare smc"
    try:
        _check_step(load_preset("ico").run.dt, seconds=args.seconds)  # the comparison's plant (level_config)
        _check_out(args.out, overwrite=args.overwrite, protect=[args.db])  # before training
    except (ConfigError, OutputError) as e:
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
    except command_errors() as e:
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
    """The options `compare smc` shares with `reproduce smc` besides :func:`compare_parents`."""
    from acrolearn.config.domains import SIM_SECONDS, arg_type
    from acrolearn.config.schema import RunParams

    sp.add_argument("--runs", type=arg_type((RunParams, "runs")), default=3,
                    help="learned policies per level (trained from zero energy)")
    sp.add_argument("--episodes", type=arg_type((RunParams, "episodes")),
                    help="training episodes (default: the ICO's 300)")
    sp.add_argument("--episode-seconds", type=arg_type((RunParams, "episode_seconds")),
                    help="training episode length (default 1000 s)")
    sp.add_argument("--starts", type=arg_type((RunParams, "runs")), default=5,
                    help="evaluation start phases (seeds 0..N-1)")
    sp.add_argument("--seconds", type=arg_type(SIM_SECONDS), default=300.0, help="length of each evaluation run [s]")


def compare_parents() -> list:
    """The options `compare smc` shares with `reproduce smc` (besides :func:`_compare_args`)."""
    return [actuator_option("paper", both=True), out_options(help="folder for figures and metrics.json"),
            db_option(help="also record the comparison in this results database"), workers_option(), json_option()]


def add_parser(sub) -> None:
    from acrolearn.cli.common import _Parser

    cp = sub.add_parser("compare", help="compare controllers")
    csub = cp.add_subparsers(dest="what", parser_class=_Parser)
    cs = csub.add_parser("smc", help="the paper's comparison: learned vs sliding mode vs energy pumping",
                         parents=compare_parents())
    _compare_args(cs)
    cs.set_defaults(func=cmd_compare)
