"""``acrolearn rig check|calibrate|learn --device twin|pi``.

:func:`add_rig_parser` adds the ``rig`` command to the main parser; :func:`main` runs it
alone (``python -m acrolearn.rig.cli rig check --device twin``).  Exit codes as the main
CLI: 0 done, 2 bad input (one line naming the field and what is allowed), 1 a failure at
run time (a device not answering, a refused calibration, a safe stop; one line).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from ..config import ConfigError, parse_override


def _err(msg: str, code: int) -> int:
    print(f"acrolearn: error: {msg}", file=sys.stderr)
    return code


def _common(p):
    p.add_argument("--device", choices=["twin", "pi"], default="twin", help="the digital twin or the Raspberry Pi rig")
    p.add_argument("--config", help="rig settings TOML (overrides rig-default.toml; see docs/rig.md)")
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                   help="override a rig setting (learn.set.SECTION.FIELD for the training config)")
    p.add_argument("--realtime", action="store_true", help="twin: run in real time (default: as fast as possible)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")


def add_rig_parser(subparsers, parser_class=argparse.ArgumentParser):
    """Add ``rig check|calibrate|learn`` to ``subparsers`` (sub-parsers made with ``parser_class``)."""
    rg = subparsers.add_parser("rig", help="the physical rig (Raspberry Pi + MPU-6050 + servo) or its digital twin")
    rsub = rg.add_subparsers(dest="rig_cmd", parser_class=parser_class)
    ck = rsub.add_parser("check", help="bring-up: IMU, gyro bias and noise, sample rate, servo sweep, IMU axes")
    _common(ck)
    ck.set_defaults(func=cmd_check)
    ca = rsub.add_parser("calibrate", help="c_exp from a free swing (Eq. expFactor)")
    _common(ca)
    ca.add_argument("--seconds", type=float, help="free swing to record [s] (default calibration.seconds)")
    ca.add_argument("--out", help="folder for swing.csv and calibration.json")
    ca.set_defaults(func=cmd_calibrate)
    le = rsub.add_parser("learn", help="the paper's ICO_exp: learn energy control on the rig or the twin")
    _common(le)
    le.add_argument("--episodes", type=int, help="episodes to reach (default run.episodes = 100); resumes a folder")
    le.add_argument("--seed", type=int, help="exploration seed")
    le.add_argument("--out", required=True, help="folder: steps.jsonl (every step), model.npz (resumable)")
    le.set_defaults(func=cmd_learn)
    rg.set_defaults(func=lambda args: _err("rig: choose check, calibrate or learn", 2))
    return rg


# ----------------------------------------------------------------------------- setup
def _setup(args, learn_over=None):
    from .devices import open_devices
    from .runtime import RigRuntime
    from .settings import learn_config, load_settings

    over = {}
    for item in args.set or []:
        k, v = parse_override(item)
        over[k] = v
    rs = load_settings(args.config, over)
    cfg = learn_config(rs, learn_over)
    if args.realtime and args.device != "twin":
        raise ConfigError("--realtime: only for --device twin (the rig always runs in real time)")
    out = getattr(args, "out", None)
    if out is not None and Path(out).exists() and not Path(out).is_dir():
        raise ConfigError(f"--out: {out} exists and is not a directory")
    dev = open_devices(rs, args.device, cfg, realtime=args.realtime)
    rt = RigRuntime(rs, cfg, dev, out=out, seed=getattr(args, "seed", None),
                    echo=lambda m: print(m, file=sys.stderr))
    return rs, cfg, dev, rt


def _guard(fn):
    def run(args):
        from .calibration import CalibrationError
        from .devices import DEVICE_ERRORS
        from .runtime import RigStop

        try:
            return fn(args)
        except ConfigError as e:
            return _err(str(e), 2)
        except (CalibrationError, RigStop) as e:
            return _err(str(e), 1)
        except DEVICE_ERRORS as e:
            return _err(str(e), 1)
        except KeyboardInterrupt:
            return _err("interrupted", 1)

    run.__name__ = fn.__name__
    return run


# ----------------------------------------------------------------------------- commands
@_guard
def cmd_check(args) -> int:
    from .check import items_json, run_check

    rs, cfg, dev, rt = _setup(args)
    try:
        items = run_check(rt)
        try:
            dev.servo.neutral()
        except Exception:
            pass
    finally:
        dev.close()
    ok = all(i.ok for i in items) and len(items) >= 7
    if args.json:
        print(json.dumps({"device": args.device, "ok": ok, "items": items_json(items)}, indent=2))
    else:
        for i in items:
            print(f"[{'PASS' if i.ok else 'FAIL'}] {i.name}: {i.value}" + (f"\n       fix: {i.fix}" if i.fix else ""))
        print("all checks passed" if ok else "some checks failed")
    return 0 if ok else 1


@_guard
def cmd_calibrate(args) -> int:
    from .calibration import c_exp_from_swing, model_c, record_free_swing

    rs, cfg, dev, rt = _setup(args)
    seconds = args.seconds if args.seconds is not None else rs.calibration.seconds
    if not seconds > 0:
        raise ConfigError(f"--seconds: must be > 0, got {seconds}")
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
    th0 = math.radians(rs.calibration.start_deg)
    try:
        if dev.twin is not None:
            dev.twin.reset(th0)
            dev.twin.held = True  # a hand holds link 1 at the start angle during the still period
        else:
            print(f"hold link 1 still at about {rs.calibration.start_deg:g} deg ...", file=sys.stderr)
        still = rt.bring_up()
        print(f"release link 1 now (recording {seconds:g} s)", file=sys.stderr)
        if dev.twin is not None:
            dev.twin.held = False
        t, th, om, tth, tom = record_free_swing(rt, seconds)
        dev.servo.neutral()
    finally:
        dev.close()
    res = c_exp_from_swing(t, th, om, rs.calibration, gyro_full_scale=dev.imu.gyro_full_scale)
    out = {"device": args.device, "c_exp": res.c_exp, "c_spread": res.c_spread, "half_swings": res.pairs,
           "theta_meas_deg": res.theta_meas_deg, "thetad_meas": res.thetad_meas, "H_theta0": res.H_theta0,
           "paper_c_exp": 7.06, "start_angle_deg": math.degrees(still.theta0 if still.theta0 < math.pi
                                                                else still.theta0 - 2 * math.pi)}
    if dev.twin is not None:
        truth = c_exp_from_swing(t, tth, tom, rs.calibration)
        out["c_exp_true_state"] = truth.c_exp
        out["c_model_small_swing"] = model_c(cfg.plant_params)
    if args.out:
        with open(Path(args.out) / "swing.csv", "w") as f:
            f.write("t,theta,theta_d" + (",true_theta,true_theta_d" if tth else "") + "\n")
            for i in range(len(t)):
                row = [t[i], th[i], om[i]] + ([tth[i], tom[i]] if tth else [])
                f.write(",".join(f"{x:.6f}" for x in row) + "\n")
        (Path(args.out) / "calibration.json").write_text(json.dumps(out, indent=2) + "\n")
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"c_exp = {res.c_exp:.3f} 1/s^2 (median of {res.pairs} half swings, +-{res.c_spread:.3f}); "
              f"paper: 7.06")
        print(f"theta_meas = {res.theta_meas_deg:.1f} deg, theta_d,meas = {res.thetad_meas:.3f} rad/s, "
              f"H~_theta0 = theta_d,cal^2/2 = {res.H_theta0:.3f} (Eq. Calibration)")
        if dev.twin is not None:
            print(f"twin: from the true state c = {out['c_exp_true_state']:.3f}; the rig model's "
                  f"K/M11(pi) = {out['c_model_small_swing']:.3f}")
        print(f"to use it: --set learn.set.task.c_exp={res.c_exp:.3f} (or [learn.set] \"task.c_exp\" in --config)")
    return 0


@_guard
def cmd_learn(args) -> int:
    learn_over = {}
    if args.episodes is not None:
        if args.episodes < 1:
            raise ConfigError(f"--episodes: must be an integer >= 1, got {args.episodes}")
        learn_over["run.episodes"] = args.episodes
    rs, cfg, dev, rt = _setup(args, learn_over)

    def line(st):
        if args.json:
            return
        print(f"episode {st['episode']:3d}: swing-up [0,{cfg.task.metric_after_s:g}] s {st['swing_reward']:8.3f}  "
              f"hold {st['hold_reward']:8.3f}  mean H~ {st['mean_energy']:5.2f}  exits {st['grid_exits']}  "
              f"PI {st['pi_iterations']} it {st['pi_seconds'] * 1e3:.0f} ms  overruns {st['overruns']}  "
              f"late p99 {st['late_p99_ms']:.2f} ms", flush=True)

    try:
        results = rt.learn(cfg.run.episodes, on_episode=line)
    finally:
        dev.close()
    eps = [{k: v for k, v in st.items()} for st in results]
    summary = {"device": args.device, "out": str(args.out), "episodes_run": len(eps),
               "episodes_total": cfg.run.episodes, "target": cfg.target_value, "c_exp": cfg.task.c_exp,
               "angle_step_deg": cfg.actuator.angle_step_deg}
    if eps:
        last = eps[-min(10, len(eps)):]
        summary.update({
            "last10_swing_reward": sum(e["swing_reward"] for e in last) / len(last),
            "last10_hold_reward": sum(e["hold_reward"] for e in last) / len(last),
            "last10_mean_energy": sum(e["mean_energy"] for e in last) / len(last),
            "last10_hold_energy": sum(e["hold_energy"] for e in last) / len(last)})
    if args.json:
        print(json.dumps({**summary, "episodes": eps}, indent=2))
    elif eps:
        print(f"last {len(last)} episodes: swing-up {summary['last10_swing_reward']:.3f}, hold "
              f"{summary['last10_hold_reward']:.3f}, mean H~ {summary['last10_mean_energy']:.2f} "
              f"(hold {summary['last10_hold_energy']:.2f}; target {cfg.target_value:g})")
    else:
        print(f"nothing to do: {args.out} already holds {cfg.run.episodes} episodes")
    return 0


# ----------------------------------------------------------------------------- standalone
class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise _Usage(f"{self.prog}: {message}")


class _Usage(Exception):
    pass


def main(argv=None) -> int:
    p = _Parser(prog="acrolearn")
    sub = p.add_subparsers(dest="cmd", parser_class=_Parser)
    add_rig_parser(sub, _Parser)
    try:
        args = p.parse_args(argv)
    except _Usage as e:
        return _err(str(e), 2)
    if not getattr(args, "func", None):
        p.print_help()
        return 2
    return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
