"""``acrolearn rig excite`` (the excitation routine) and ``acrolearn rig identify`` (fit the twin).

``rig excite --device twin|pi --out DIR``: bring-up, then the safe elbow sequence of
:mod:`acrolearn.rig.excite`, every IMU sample and servo write logged (``DIR/steps.jsonl``,
a staged folder).  ``rig identify --log DIR/steps.jsonl [--log ...] --out DIR``: the fit of
:mod:`acrolearn.rig.identify`; writes ``identified.toml`` (rig settings that ``--config``
loads, each fitted value with its standard error as a comment), ``fit.json``,
``residuals.csv`` and the figures ``fit_motion`` and ``fit_residuals`` (PNG + SVG).  Bad
input (an option, a log that is empty, cut short, of another rig or without excitation):
one line, exit 2, nothing written.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from acrolearn.cli.common import _check_out, _once, _overrides, _staged, json_option, out_options, set_option
from acrolearn.cli.rig_common import SEED, _guard, _neutral, _servo_note, _setup, rig_options
from acrolearn.config.domains import Domain, Limit, arg_type
from acrolearn.config.schema import ConfigError

EXCITE_SECONDS = arg_type(Domain("float", lo=5.0, hi=Limit(3600, "MAX_EXCITE_SECONDS, an hour")))
WINDOW_SECONDS = arg_type(Domain("float", lo=0.2, hi=20.0))
POOR_FIT = 3.0  # a residual rms above this many times the still period's gyro noise is reported


def add_identify_parsers(rsub) -> None:
    """``rig excite`` and ``rig identify`` under the ``rig`` parser's sub-parsers."""
    ex = rsub.add_parser("excite", help="a safe elbow sequence that makes the servo and link 1 identifiable; "
                                        "logs every IMU sample", parents=[
        *rig_options(), out_options(help="a new folder for steps.jsonl (raw records)",
                                    overwrite_help="replace an earlier `rig excite` --out folder")])
    ex.add_argument("--seconds", type=EXCITE_SECONDS, default=100.0, help="length of the sequence [s] (default 100)")
    ex.add_argument("--seed", type=SEED, default=0, help="the sequence's seed (default 0)")
    ex.set_defaults(func=cmd_excite)
    idf = rsub.add_parser("identify", help="fit the twin's servo, latency, d1, gyro bias and link-1 coefficient "
                                           "to logs of `rig excite` / `rig learn --raw-imu` / `rig run --raw-imu`",
                          parents=[set_option("override a starting rig setting"), json_option(
                              "print the result as one JSON object"), out_options(
                              help="a new folder for identified.toml, fit.json, residuals.csv, figures",
                              overwrite_help="replace an earlier `rig identify` --out folder")])
    idf.add_argument("--log", action="append", required=True, help="a steps.jsonl with raw records (repeatable)")
    idf.add_argument("--config", help="the rig's settings TOML the fit starts from (default rig-default.toml)")
    idf.add_argument("--window", type=WINDOW_SECONDS, default=2.0, help="shooting window [s] (default 2)")
    idf.set_defaults(func=cmd_identify)


@_guard
def cmd_excite(args) -> int:
    from acrolearn.rig.excite import excite

    if args.out is None:
        raise ConfigError("--out: give a new folder for the excitation's step log")
    out = Path(args.out)
    _check_out(out, overwrite=args.overwrite)
    args.raw_imu = True
    rs, cfg, dev, rt = _setup(args)
    args._interrupted = lambda: (f"interrupted during the excitation; nothing was written to {out}"
                                 f"{_servo_note(rt.servo_neutral_ok)}")
    args._saved = lambda: f"nothing was written to {out}"
    try:
        with _staged(out, "rig excite", overwrite=args.overwrite,
                     extra={"device": args.device, "seconds": args.seconds, "seed": args.seed}) as stage:
            rt.out = stage
            st = excite(rt, args.seconds, args.seed)
    finally:
        _neutral(dev)
        dev.close()
    args._interrupted = lambda: f"interrupted; {out} was written"
    summary = {"device": args.device, "out": str(out), "seconds": args.seconds, "seed": args.seed, **st}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"excitation, {args.seconds:g} s: {st['servo_writes']} servo writes, segments {st['segments']}, "
              f"brakes {st['brakes']}; log: {out / 'steps.jsonl'}")
    return 0


UNDETERMINED_KEYS = {"speed_dps": ("servo.speed_dps",), "accel_limit": ("servo.accel_limit",),
                     "latency_s": ("twin.latency_s",), "gyro_bias_dps": ("twin.gyro_bias_dps",),
                     "d1": ("learn.set.plant.d1",), "c": ("learn.set.plant.J_SR", "learn.set.task.c_exp")}
_TOML_ORDER = ("servo.speed_dps", "servo.accel_limit", "twin.latency_s", "twin.gyro_bias_dps", "learn.set.plant.d1",
               "learn.set.plant.J_SR", "learn.set.task.c_exp")


def settings_toml(rs, fit, logs) -> str:
    """The full rig settings with the fitted values, each with its standard error as a comment."""
    import tomli_w

    from acrolearn.provenance import provenance

    d = rs.to_dict()
    for k, v in fit.settings.items():
        parts = k.split(".")
        if parts[0] == "learn":
            d["learn"]["set"][".".join(parts[2:])] = v
        else:
            d[parts[0]][parts[1]] = v
    note = {}
    for k in _TOML_ORDER:
        parts = k.split(".")
        key = (parts[0], ".".join(parts[2:])) if parts[0] == "learn" else (parts[0], parts[1])
        note[key] = f"  # identified: +- {fit.se[k]:.3g} (1 standard error, autocorrelation-corrected)"
    for name, keys in UNDETERMINED_KEYS.items():
        if name in fit.undetermined:
            for k in keys:
                parts = k.split(".")
                key = (parts[0], ".".join(parts[2:])) if parts[0] == "learn" else (parts[0], parts[1])
                note[key] = "  # NOT determined by these logs: the starting value"
    prov = provenance()
    lines = [f"# acrolearn rig identify (acrolearn {prov['acrolearn_version']}, git {prov['git_commit']})",
             f"# from: {', '.join(str(p) for p in logs)}",
             f"# residual rms {fit.residual_rms_dps:.4f} deg/s over {fit.samples} samples, {fit.windows} windows",
             "# load with --config; the identified values carry their standard errors as comments", ""]
    for section in ("imu", "servo", "estimation", "twin", "runtime", "calibration"):
        lines.append(f"[{section}]")
        for k, v in d[section].items():
            lines.append(tomli_w.dumps({k: v}).strip() + note.get((section, k), ""))
        lines.append("")
    lines += ["[learn]", tomli_w.dumps({"preset": d["learn"]["preset"]}).strip(), "", "[learn.set]"]
    for k, v in d["learn"]["set"].items():
        lines.append(tomli_w.dumps({k: v}).strip() + note.get(("learn", k), ""))
    return "\n".join(lines) + "\n"


@_guard
def cmd_identify(args) -> int:
    from acrolearn.config.rig import learn_config, load_settings
    from acrolearn.provenance import provenance
    from acrolearn.rig.identify import fit
    from acrolearn.rig.identify_logs import read_logs

    if args.out is None:
        raise ConfigError("--out: give a new folder for the identified settings")
    out = Path(args.out)
    _once("--log", [str(Path(p).resolve()) for p in args.log])  # its samples would weigh twice in the fit
    _check_out(out, overwrite=args.overwrite, protect=list(args.log))
    rs = load_settings(args.config, _overrides(args.set))
    cfg = learn_config(rs)
    sessions = read_logs(args.log, rs, cfg)  # every refusal before anything is written
    t0 = time.perf_counter()
    f = fit(sessions, rs, cfg, window_s=args.window)
    text = settings_toml(rs, f, args.log)
    doc = {"provenance": provenance(), "command": "acrolearn rig identify", "logs": [str(p) for p in args.log],
           "window_s": args.window, "params": f.params, "settings": f.settings, "standard_errors": f.se,
           "undetermined": f.undetermined, "residual_rms_dps": f.residual_rms_dps, "samples": f.samples,
           "seconds": f.seconds,
           "windows": f.windows, "nfev": f.nfev, "fit_seconds": round(time.perf_counter() - t0, 3)}
    noise = [s.noise_dps for s in sessions if s.noise_dps is not None]
    doc["still_noise_dps"] = float(sorted(noise)[len(noise) // 2]) if noise else None
    # the residual of a good fit is about the gyro's noise; much more: the model misses something
    doc["poor_fit"] = bool(noise and f.residual_rms_dps > POOR_FIT * doc["still_noise_dps"])
    args._saved = lambda: f"nothing was written to {out}"
    with _staged(out, "rig identify", overwrite=args.overwrite, protect=list(args.log),
                 extra={"logs": [str(p) for p in args.log]}) as stage:
        name = "identified.toml"
        try:
            (stage / name).write_text(text)
            load_settings(stage / name)  # it must load as --config (a failure here is a bug, not bad input)
            name = "residuals.csv"
            s = f.series
            with open(stage / name, "w") as fh:
                fh.write("t,measured_rad_s,simulated_rad_s,residual_rad_s,elbow_rad\n")
                for i in range(s["t"].size):
                    fh.write(f"{s['t'][i]:.6f},{s['measured'][i]:.6f},{s['simulated'][i]:.6f},"
                             f"{s['simulated'][i] - s['measured'][i]:.6f},{s['elbow'][i]:.6f}\n")
            from acrolearn.rig.identify_figures import fit_figures

            name = "fit_motion.png"
            doc["figures"] = [p.name for p in fit_figures(f, stage, {"source": ", ".join(doc["logs"])})]
            name = "fit.json"
            (stage / name).write_text(json.dumps(doc, indent=2, default=float) + "\n")
        except OSError as e:
            raise OSError(e.errno, e.strerror, str(out / name)) from None
    args._saved = None
    if args.json:
        keys = ("params", "settings", "standard_errors", "undetermined", "residual_rms_dps", "still_noise_dps",
                "poor_fit", "samples", "windows", "fit_seconds")
        print(json.dumps({k: doc[k] for k in keys}, default=float))
    else:
        for k, p in f.params.items():
            kept = "; NOT DETERMINED by these logs: kept at the start" if k in f.undetermined else ""
            print(f"{k:14s} {p['value']:11.5g} +- {p['se']:.2g} {p['unit']}  (start {p['start']:.5g}{kept})")
        if doc["poor_fit"]:
            ratio = f.residual_rms_dps / doc["still_noise_dps"]
            print(f"warning: the residual is {ratio:.1f}x the gyro's still-period noise: the model misses part of "
                  f"this rig's motion (see fit_residuals.png)")
        print(f"residual rms {f.residual_rms_dps:.4f} deg/s, {f.samples} samples in {f.windows} windows, "
              f"{doc['fit_seconds']:.1f} s; settings: {out / 'identified.toml'} (use with --config)")
    return 0

