"""``acrolearn report``: a static HTML report of a results database or of one training folder."""

from __future__ import annotations

from pathlib import Path

from acrolearn.cli.common import _check_out, _err, _fail, _open_read, command_errors, db_option, out_options


def cmd_report(args) -> int:
    from acrolearn.report import build_db_report, build_run_report

    if (args.db is None) == (args.run is None):
        return _err("report: give exactly one of --db FILE or --run DIR", 2)
    if args.run == "":  # Path("") is the working directory
        return _err("--run: must be a folder name (an `acrolearn train --out` folder), got an empty string", 2)
    if args.actuator is not None and args.run is not None:  # a training folder has one actuator, its own
        return _err("--actuator: only with --db (a --run folder is reported under its own actuator)", 2)
    try:
        _check_out(args.out, overwrite=args.overwrite, protect=[args.db, args.run])
        if args.run is not None:
            path = build_run_report(Path(args.run), Path(args.out), overwrite=args.overwrite)
        else:
            with _open_read(args.db) as store:
                path = build_db_report(store, Path(args.out), [args.actuator] if args.actuator else None,
                                       overwrite=args.overwrite)
    except command_errors() as e:
        return _fail(e, f"the report was not written ({args.out} is as it was)",
                     write=lambda first: f"writing {args.out} failed: {first}; nothing written")
    print(f"report written to {path}")
    return 0


def add_parser(sub) -> None:
    rp = sub.add_parser("report", help="write a static HTML report (figures, tables, claims)",
                        parents=[db_option(help="results database"),
                                 out_options("report", "output folder (default: report/)",
                                             "replace an earlier report (a folder acrolearn wrote)")])
    rp.add_argument("--run", help="one `acrolearn train --out` folder")
    rp.add_argument("--actuator", choices=["paper", "physical"], help="only this actuator's studies")
    rp.set_defaults(func=cmd_report)
