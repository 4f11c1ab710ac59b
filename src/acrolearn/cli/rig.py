"""``acrolearn rig check|calibrate|learn|run --device twin|pi``.

:func:`add_rig_parser` adds the ``rig`` command to a parser; :func:`main` runs the rig's
commands (and ``reproduce experiment``) alone, without the main CLI's dispatch.  Exit codes:
see :mod:`acrolearn.cli.rig_common`.

Output folders follow :mod:`acrolearn.outputs`: ``rig run`` and ``rig calibrate`` write a
staged folder that appears whole or not at all and replaces only an earlier one of
acrolearn's, with ``--overwrite``; ``rig learn`` writes in place into a new or empty folder,
or resumes one whose manifest names ``rig learn`` with the same settings.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from acrolearn.cli.common import UsageError, _check_out, _check_step, _err, _Parser, _staged, out_options
from acrolearn.cli.rig_common import (
    EPISODES,
    RUN_SECONDS,
    SEED,
    SWING_SECONDS,
    _guard,
    _neutral,
    _servo_note,
    _setup,
    rig_options,
)
from acrolearn.config.errors import ConfigError, require_name
from acrolearn.outputs import OutputError


def add_rig_parser(subparsers, parser_class=argparse.ArgumentParser):
    """Add ``rig check|calibrate|learn|run`` to ``subparsers`` (sub-parsers made with ``parser_class``)."""
    rg = subparsers.add_parser("rig", help="the physical rig (Raspberry Pi + MPU-6050 + servo) or its digital twin")
    rsub = rg.add_subparsers(dest="rig_cmd", parser_class=parser_class)
    ck = rsub.add_parser("check", help="bring-up: IMU, gyro bias and noise, sample rate, servo sweep, IMU axes",
                         parents=rig_options())
    ck.set_defaults(func=cmd_check)
    ca = rsub.add_parser("calibrate", help="c_exp from a free swing (Eq. (10))", parents=[
        *rig_options(), out_options(help="a new folder for swing.csv and calibration.json",
                                    overwrite_help="replace an earlier `rig calibrate` --out folder")])
    ca.add_argument("--seconds", type=SWING_SECONDS, help="free swing to record [s] (default calibration.seconds)")
    ca.set_defaults(func=cmd_calibrate)
    le = rsub.add_parser("learn", help="the paper's ICO_exp: learn energy control on the rig or the twin",
                         parents=rig_options())
    le.add_argument("--episodes", type=EPISODES,
                    help="episodes to reach (default run.episodes = 100); resumes a folder")
    le.add_argument("--seed", type=SEED, help="exploration seed")
    le.add_argument("--out", required=True, help="folder: steps.jsonl (every step), model.npz (resumable); a new "
                                                 "or empty folder, or one of `rig learn` with the same settings")
    le.set_defaults(func=cmd_learn)
    rr = rsub.add_parser("run", help="run a learned policy (MODEL.npz) with no exploration and no learning",
                         parents=rig_options())
    rr.add_argument("--policy", required=True, help="MODEL.npz of `rig learn` (or of a training with the rig's "
                                                    "grid, actions and encoder)")
    rr.add_argument("--seconds", type=RUN_SECONDS, default=40.0, help="length of the run [s] (default 40)")
    rr.add_argument("--out", required=True, help="a new folder for steps.jsonl (every step)")
    rr.add_argument("--overwrite", action="store_true", help="replace an earlier --out folder of acrolearn's")
    rr.set_defaults(func=cmd_run)
    for p in (le, rr):
        p.add_argument("--raw-imu", action="store_true", help="log every IMU sample and servo write too "
                                                              "(for `rig identify`)")
    from acrolearn.cli.rig_identify import add_identify_parsers

    add_identify_parsers(rsub)
    rg.set_defaults(func=lambda args: _err("rig: choose check, calibrate, learn, run, excite or identify", 2))
    return rg


@_guard
def cmd_check(args) -> int:
    from acrolearn.rig.check import items_json, run_check

    rs, cfg, dev, rt = _setup(args)
    try:
        items = run_check(rt)
    finally:
        _neutral(dev)
        dev.close()
    ok = all(i.ok for i in items) and len(items) >= 7
    if args.json:
        print(json.dumps({"device": args.device, "ok": ok, "items": items_json(items)}, indent=2))
    else:
        for i in items:
            print(f"[{'PASS' if i.ok else 'FAIL'}] {i.name}: {i.value}" + (f"\n       fix: {i.fix}" if i.fix else ""))
        print("all checks passed" if ok else "some checks failed")
    return 0 if ok else 1


def _prompt(dev, text: str):
    """An instruction to the person at the rig (stderr): on the Pi, or on a terminal; a twin run
    without a terminal (a script, a test) prints only its result or its one error line."""
    if dev.twin is None or sys.stderr.isatty():
        print(text, file=sys.stderr)


def _check_swing_seconds(rs, seconds):
    """ConfigError where the swing to record holds fewer IMU samples than the calibration needs
    (checked before anything is recorded)."""
    from acrolearn.rig.calibration import MIN_SAMPLES

    option, v = ("--seconds", seconds) if seconds is not None else ("calibration.seconds", rs.calibration.seconds)
    if round(v / rs.imu.period) < MIN_SAMPLES:
        raise ConfigError(f"{option}: must be at least {MIN_SAMPLES * rs.imu.period:g} s ({MIN_SAMPLES} IMU samples "
                          f"at imu.sample_rate_hz = {rs.imu.sample_rate_hz:g}), got {v:g}")


@_guard
def cmd_calibrate(args) -> int:
    from acrolearn.rig.calibration import c_exp_from_swing, model_c, record_free_swing

    out_dir = Path(args.out) if args.out is not None else None
    if out_dir is not None:  # before the swing: an earlier result or a foreign folder is refused now
        _check_out(out_dir, overwrite=args.overwrite)
    rs, cfg, dev, rt = _setup(args, check=lambda rs: _check_swing_seconds(rs, args.seconds))
    seconds = args.seconds if args.seconds is not None else rs.calibration.seconds
    servo = {"neutral": None}
    args._interrupted = lambda: ("interrupted during the calibration; nothing was written"
                                 + _servo_note(servo["neutral"]))
    th0 = math.radians(rs.calibration.start_deg)
    try:
        if dev.twin is not None:
            dev.twin.reset(th0)
            dev.twin.held = True  # a hand holds link 1 at the start angle during the still period
        else:
            _prompt(dev, f"hold link 1 still at about {rs.calibration.start_deg:g} deg ...")
        still = rt.bring_up()
        _prompt(dev, f"release link 1 now (recording {seconds:g} s)")
        if dev.twin is not None:
            dev.twin.held = False
        t, th, om, tth, tom = record_free_swing(rt, seconds)
    finally:
        servo["neutral"] = _neutral(dev)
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
    if out_dir is not None:
        args._saved = lambda: f"nothing was written to {out_dir}"
        # staged: both files appear together or not at all (a full disk leaves nothing behind)
        with _staged(out_dir, "rig calibrate", overwrite=args.overwrite,
                     extra={"device": args.device, "c_exp": res.c_exp}) as stage:
            name = "swing.csv"
            try:
                with open(stage / name, "w") as f:
                    f.write("t,theta,theta_d" + (",true_theta,true_theta_d" if tth else "") + "\n")
                    for i in range(len(t)):
                        row = [t[i], th[i], om[i]] + ([tth[i], tom[i]] if tth else [])
                        f.write(",".join(f"{x:.6f}" for x in row) + "\n")
                name = "calibration.json"
                (stage / name).write_text(json.dumps(out, indent=2) + "\n")
            except OSError as e:
                raise OSError(e.errno, e.strerror, str(out_dir / name)) from None
        args._saved = None
        args._interrupted = lambda: f"interrupted; {out_dir} was written"
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"c_exp = {res.c_exp:.3f} 1/s^2 (median of {res.pairs} half swings, +-{res.c_spread:.3f}); "
              f"paper: 7.06")
        print(f"theta_meas = {res.theta_meas_deg:.1f} deg, theta_d,meas = {res.thetad_meas:.3f} rad/s, "
              f"H~_theta0 = theta_d,cal^2/2 = {res.H_theta0:.3f} (Eq. (11))")
        if dev.twin is not None:
            print(f"twin: from the true state c = {out['c_exp_true_state']:.3f}; the rig model's "
                  f"K/M11(pi) = {out['c_model_small_swing']:.3f}")
        print(f"to use it: --set learn.set.task.c_exp={res.c_exp:.3f} (or [learn.set] \"task.c_exp\" in --config)")
    return 0


def _learn_settings(args, rs, cfg, rt) -> dict:
    """What a folder of `rig learn` must have been started with to be resumed: the device, the
    seed, the rig settings and the training config (the episode count aside: it may grow)."""
    d = rs.to_dict()
    d["learn"]["set"].pop("run.episodes", None)
    c = cfg.to_dict()
    c["run"].pop("episodes", None)
    return json.loads(json.dumps({"device": args.device, "seed": rt.seed, "rig_settings": d, "learn_config": c}))


def _drop_own_temporaries(out: Path):
    """A kill during an atomic write leaves its temporary file (``.model.npz.XXXX.tmp``) in a
    folder of `rig learn`; such files of acrolearn's are removed before the folder is resumed."""
    from acrolearn.outputs import MANIFEST, read_manifest
    from acrolearn.rig.modelfile import MODEL_NAME

    if not out.is_dir() or (read_manifest(out) or {}).get("command") != "rig learn":
        return
    for p in out.iterdir():
        if p.name.startswith((f".{MODEL_NAME}.", f".{MANIFEST}.")) and p.name.endswith(".tmp") and p.is_file() \
                and not p.is_symlink():
            p.unlink()


def _learn_saved(rt, out) -> str:
    n = rt.saved_episodes
    servo = "" if rt.servo_neutral_ok is not False else _servo_note(False)
    if n is None:
        return f"nothing was appended to {out}{servo}"
    if n == 0:
        from acrolearn.rig.steplog import LOG_NAME

        log = f" (the step log so far is in {out})" if (Path(out) / LOG_NAME).exists() else ""
        return f"no episode is saved yet{log}; rerun the same command to start{servo}"
    eps = "episode 1" if n == 1 else f"episodes 1-{n}"
    return (f"the step log and the model of {eps} are in {out}; rerun the same command to resume"
            f"{servo}")


def _learn_interrupted(rt, out) -> str:
    k, n = rt.current_episode, rt.saved_episodes
    where = (f"in episode {k}" if k is not None else f"after episode {n}" if n else
             "before learning started" if n is None else "before episode 1")
    return f"interrupted {where}; {_learn_saved(rt, out)}"


@_guard
def cmd_learn(args) -> int:
    from acrolearn.outputs import claim_folder

    learn_over = {}
    if args.episodes is not None:
        learn_over["run.episodes"] = args.episodes
    rs, cfg, dev, rt = _setup(args, learn_over, learns=True)

    def line(st):
        if args.json:
            return
        print(f"episode {st['episode']:3d}: swing-up [0,{cfg.task.metric_after_s:g}] s {_num(st['swing_reward'])}  "
              f"hold {_num(st['hold_reward'])}  mean H~ {st['mean_energy']:5.2f}  exits {st['grid_exits']}  "
              f"PI {st['pi_iterations']} it {st['pi_seconds'] * 1e3:.0f} ms  overruns {st['overruns']}  "
              f"late p99 {st['late_p99_ms']:.2f} ms", flush=True)

    try:
        out = Path(args.out)
        _drop_own_temporaries(out)
        try:
            claim_folder(out, "rig learn", _learn_settings(args, rs, cfg, rt))
        except OSError as e:
            raise OutputError(f"--out: cannot write {out} ({e.strerror or e})") from None
        args._saved = lambda: _learn_saved(rt, args.out)
        args._interrupted = lambda: _learn_interrupted(rt, args.out)
        results = rt.learn(cfg.run.episodes, on_episode=line)
    finally:
        dev.close()
    args._interrupted = lambda: f"interrupted; {_learn_saved(rt, args.out)}"
    eps = [{k: v for k, v in st.items()} for st in results]
    summary = {"device": args.device, "out": str(args.out), "episodes_run": len(eps),
               "episodes_total": cfg.run.episodes, "target": cfg.target_value, "c_exp": cfg.task.c_exp,
               "angle_step_deg": cfg.actuator.angle_step_deg}
    if eps:
        last = eps[-min(10, len(eps)):]

        def mean(key):
            vals = [e[key] for e in last if e[key] is not None]
            return sum(vals) / len(vals) if vals else None

        summary.update({"last10_swing_reward": mean("swing_reward"), "last10_hold_reward": mean("hold_reward"),
                        "last10_mean_energy": mean("mean_energy"), "last10_hold_energy": mean("hold_energy")})
    if args.json:
        print(json.dumps({**summary, "episodes": eps}, indent=2))
    elif eps:
        he = summary["last10_hold_energy"]
        print(f"last {len(last)} episodes: swing-up {_num(summary['last10_swing_reward']).strip()}, hold "
              f"{_num(summary['last10_hold_reward']).strip()}, mean H~ {summary['last10_mean_energy']:.2f} "
              f"(hold {'—' if he is None else f'{he:.2f}'}; target {cfg.target_value:g})")
    else:
        print(f"nothing to do: {args.out} already holds {cfg.run.episodes} episodes")
    return 0


def _num(x) -> str:
    """A reward for the progress line; None (an episode shorter than the swing-up phase) as a dash."""
    return f"{x:8.3f}" if x is not None else "       —"


@_guard
def cmd_run(args) -> int:
    from acrolearn.config.rig import learn_config

    require_name(args.policy, "--policy", "a file name (MODEL.npz)")
    if not Path(args.policy).is_file():
        raise ConfigError(f"--policy: {args.policy} is not a file")
    out = Path(args.out)
    protect = [args.policy]
    _check_out(out, overwrite=args.overwrite, protect=protect)
    rs, cfg, dev, rt = _setup(args, {"learner.epsilon": 0.0, "run.episode_seconds": float(args.seconds)},
                              check=lambda rs: _check_step(learn_config(rs).run.dt, seconds=args.seconds))
    args._interrupted = lambda: (f"interrupted during the policy run; nothing was written to {out}, a run is "
                                 f"saved only when it finishes{_servo_note(rt.servo_neutral_ok)}")
    args._saved = lambda: f"nothing was written to {out}"
    try:
        try:
            model, _ = rt.load_model(args.policy)
        except ConfigError as e:
            msg = str(e).removeprefix("policy: ")
            raise ConfigError(f"--policy: {msg if str(args.policy) in msg else f'{args.policy}: {msg}'}") from None
        except Exception as e:  # a corrupt, truncated or inconsistent file
            raise ConfigError(f"--policy: {args.policy} is not a readable acrolearn model file "
                              f"({type(e).__name__})") from None
        with _staged(out, "rig run", overwrite=args.overwrite, protect=protect, config_toml=cfg.to_toml(),
                     extra={"device": args.device, "policy": str(args.policy), "seconds": args.seconds}) as stage:
            rt.out = stage
            st = rt.run_policy(model)
    finally:
        dev.close()
    args._interrupted = lambda: f"interrupted; {out} was written"
    summary = {"device": args.device, "out": str(args.out), "policy": str(args.policy), "seconds": args.seconds,
               **{k: st[k] for k in ("mean_reward", "swing_reward", "hold_reward", "mean_energy", "hold_energy",
                                     "grid_exits", "overruns")}, "target": cfg.target_value}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"policy run, {args.seconds:g} s: mean reward {st['mean_reward']:.3f} (swing-up "
              f"{_num(st['swing_reward']).strip()}, hold {_num(st['hold_reward']).strip()}), "
              f"mean H~ {st['mean_energy']:.2f} "
              f"(target {cfg.target_value:g}), grid exits {st['grid_exits']}")
    return 0


def add_parser(sub) -> None:
    add_rig_parser(sub, _Parser)


def main(argv=None) -> int:
    """The rig's commands and ``reproduce experiment`` alone (``main(["rig", "check"])``):
    no check of the simulation's extras, no SIGTERM handler but the commands' own."""
    from acrolearn.cli.experiment import add_experiment_parser

    p = _Parser(prog="acrolearn")
    sub = p.add_subparsers(dest="cmd", parser_class=_Parser)
    add_rig_parser(sub, _Parser)
    rp = sub.add_parser("reproduce", help="the paper's experimental study on the twin")
    add_experiment_parser(rp.add_subparsers(dest="what", parser_class=_Parser))
    try:
        args = p.parse_args(argv)
    except UsageError as e:
        return _err(str(e), 2)
    if not getattr(args, "func", None):
        p.print_help()
        return 2
    return args.func(args)

