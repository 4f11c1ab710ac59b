"""``acrolearn rig check|calibrate|learn --device twin|pi``.

:func:`add_rig_parser` adds the ``rig`` command to the main parser; :func:`main` runs it
alone (``python -m acrolearn.rig.cli rig check --device twin``).  Exit codes as the main
CLI: 0 done, 2 bad input (one line naming the field and what is allowed: options are checked
at parse time, output folders before any work), 1 a failure at run time (a device not
answering, a refused calibration, a safe stop, a full disk; one line), 130 Ctrl-C and 143
SIGTERM (the servo to neutral first; one line saying what is saved).

Output folders follow :mod:`acrolearn.outputs`: ``rig run`` and ``rig calibrate`` write a
staged folder that appears whole or not at all and replaces only an earlier one of
acrolearn's, with ``--overwrite``; ``rig learn`` writes in place into a new or empty folder,
or resumes one whose manifest names ``rig learn`` with the same settings;
``reproduce experiment`` keeps its resumable stage ``.NAME.partial`` (its manifest marks it
as acrolearn's) and moves it into place under the same rule.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
import threading
from pathlib import Path

import numpy as np

from ..config import ConfigError, RunParams, parse_override
from ..domains import WORKERS as WORKER_DOMAIN
from ..domains import Domain, Limit, arg_type
from ..outputs import OutputError


def _err(msg: str, code: int) -> int:
    print(f"acrolearn: error: {msg}", file=sys.stderr)
    return code


# ----------------------------------------------------------------------------- option types
# Every numeric option is parsed against a declared domain (acrolearn.domains): one line naming
# the option and what is allowed, exit 2, at parse time; 0 is a value, never "not given".
RIG_SEED_MAX = Limit(2**32 - 1, "RIG_SEED_MAX")  # the twin's and the Pi's seeds are uint32
EPISODES = arg_type((RunParams, "episodes"))
SEED = arg_type(Domain("int", lo=0, hi=RIG_SEED_MAX))
EXPERIMENT_SEED = arg_type(Domain("int", lo=0, hi=Limit(RIG_SEED_MAX - 1000, "RIG_SEED_MAX - 1000"),
                                  note="(each run adds its index)"))
RUNS = arg_type(Domain("int", lo=1, hi=Limit(1000, "MAX_EXPERIMENT_RUNS")))
WORKERS = arg_type(WORKER_DOMAIN)
RUN_SECONDS = arg_type(Domain("float", lo=0, lo_open=True, hi=Limit(86_400, "MAX_RUN_SECONDS, a day")))
SWING_SECONDS = arg_type(Domain("float", lo=0, lo_open=True, hi=Limit(3600, "MAX_SWING_SECONDS, an hour")))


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
    ca.add_argument("--seconds", type=SWING_SECONDS, help="free swing to record [s] (default calibration.seconds)")
    ca.add_argument("--out", help="a new folder for swing.csv and calibration.json")
    ca.add_argument("--overwrite", action="store_true", help="replace an earlier `rig calibrate` --out folder")
    ca.set_defaults(func=cmd_calibrate)
    le = rsub.add_parser("learn", help="the paper's ICO_exp: learn energy control on the rig or the twin")
    _common(le)
    le.add_argument("--episodes", type=EPISODES,
                    help="episodes to reach (default run.episodes = 100); resumes a folder")
    le.add_argument("--seed", type=SEED, help="exploration seed")
    le.add_argument("--out", required=True, help="folder: steps.jsonl (every step), model.npz (resumable); a new "
                                                 "or empty folder, or one of `rig learn` with the same settings")
    le.set_defaults(func=cmd_learn)
    rr = rsub.add_parser("run", help="run a learned policy (MODEL.npz) with no exploration and no learning")
    _common(rr)
    rr.add_argument("--policy", required=True, help="MODEL.npz of `rig learn` (or of a training with the rig's "
                                                    "grid, actions and encoder)")
    rr.add_argument("--seconds", type=RUN_SECONDS, default=40.0, help="length of the run [s] (default 40)")
    rr.add_argument("--out", required=True, help="a new folder for steps.jsonl (every step)")
    rr.add_argument("--overwrite", action="store_true", help="replace an earlier --out folder of acrolearn's")
    rr.set_defaults(func=cmd_run)
    rg.set_defaults(func=lambda args: _err("rig: choose check, calibrate, learn or run", 2))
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
    dev = open_devices(rs, args.device, cfg, realtime=args.realtime)
    try:
        rt = RigRuntime(rs, cfg, dev, out=getattr(args, "out", None), seed=getattr(args, "seed", None),
                        echo=lambda m: print(m, file=sys.stderr))
    except BaseException:
        dev.close()
        raise
    return rs, cfg, dev, rt


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where it lands (outside the runtime's own handler): exit 143."""


@contextlib.contextmanager
def _sigterm_raises():
    """SIGTERM becomes an exception (the same cleanup as Ctrl-C) while a command runs."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise _Terminated()

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _signal_code(e: BaseException) -> int:
    """130 for SIGINT (Ctrl-C), 143 for SIGTERM."""
    from .runtime import RigInterrupted

    if isinstance(e, _Terminated) or (isinstance(e, RigInterrupted) and e.signal == "SIGTERM"):
        return 143
    return 130


def _oserror(e: OSError) -> str:
    what = e.strerror or str(e)
    return f"cannot write {e.filename}: {what}" if e.filename else f"writing failed: {what}"


def _guard(fn):
    """Exit codes: 2 bad input, 1 a run-time failure, 130 / 143 a signal; one line each.

    A command may set ``args._saved`` (a function: what is saved, appended to a failure's
    line) and ``args._interrupted`` (a function: the line for Ctrl-C / SIGTERM).
    """
    def run(args):
        from .calibration import CalibrationError
        from .devices import DEVICE_ERRORS
        from .runtime import RigInterrupted, RigStop

        def saved(line):
            note = getattr(args, "_saved", None)
            return f"{line}; {note()}" if note else line

        try:
            with _sigterm_raises():
                return fn(args)
        except (ConfigError, OutputError) as e:
            return _err(str(e), 2)
        except (KeyboardInterrupt, RigInterrupted) as e:
            line = getattr(args, "_interrupted", None)
            return _err(line() if line else "interrupted; nothing was written", _signal_code(e))
        except (CalibrationError, RigStop) as e:
            return _err(saved(str(e)), 1)
        except DEVICE_ERRORS as e:
            return _err(saved(str(e)), 1)
        except OSError as e:  # a full disk, a file-size limit
            return _err(saved(_oserror(e)), 1)

    run.__name__ = fn.__name__
    return run


def _neutral(dev) -> bool:
    """Servo to neutral if it still answers; whether it did."""
    try:
        dev.servo.neutral()
        return True
    except Exception:
        return False


def _servo_note(ok: bool | None) -> str:
    return {True: " (servo at neutral)", False: " (the servo did not answer the move to neutral: check it)"}.get(ok, "")


# ----------------------------------------------------------------------------- commands
@_guard
def cmd_check(args) -> int:
    from .check import items_json, run_check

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


@_guard
def cmd_calibrate(args) -> int:
    from ..outputs import check_target, staged_output
    from .calibration import c_exp_from_swing, model_c, record_free_swing

    out_dir = Path(args.out) if args.out is not None else None
    if out_dir is not None:  # before the swing: an earlier result or a foreign folder is refused now
        check_target(out_dir, overwrite=args.overwrite)
    rs, cfg, dev, rt = _setup(args)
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
            print(f"hold link 1 still at about {rs.calibration.start_deg:g} deg ...", file=sys.stderr)
        still = rt.bring_up()
        print(f"release link 1 now (recording {seconds:g} s)", file=sys.stderr)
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
        with staged_output(out_dir, "rig calibrate", overwrite=args.overwrite, checked=True,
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
              f"H~_theta0 = theta_d,cal^2/2 = {res.H_theta0:.3f} (Eq. Calibration)")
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
    from ..outputs import MANIFEST, read_manifest
    from .runtime import MODEL_NAME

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
        from .runtime import LOG_NAME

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
    from ..outputs import claim_folder

    learn_over = {}
    if args.episodes is not None:
        learn_over["run.episodes"] = args.episodes
    rs, cfg, dev, rt = _setup(args, learn_over)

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
    from ..outputs import check_target, staged_output

    if not Path(args.policy).is_file():
        raise ConfigError(f"--policy: {args.policy} is not a file")
    out = Path(args.out)
    protect = [args.policy]
    check_target(out, overwrite=args.overwrite, protect=protect)
    rs, cfg, dev, rt = _setup(args, {"learner.epsilon": 0.0, "run.episode_seconds": float(args.seconds)})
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
        with staged_output(out, "rig run", overwrite=args.overwrite, protect=protect, checked=True,
                           config_toml=cfg.to_toml(), extra={"device": args.device, "policy": str(args.policy),
                                                             "seconds": args.seconds}) as stage:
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


# ----------------------------------------------------------------------------- reproduce experiment
def add_experiment_parser(subparsers):
    """``reproduce experiment``: the paper's experimental study on the twin (under ``reproduce``)."""
    ex = subparsers.add_parser("experiment", help="the paper's experimental study (ICO_exp, C_fine, ...) on the "
                                                  "digital twin: curves, figures, summary")
    ex.add_argument("--out", default="experiment", help="output folder (default: experiment/)")
    ex.add_argument("--overwrite", action="store_true", help="replace an earlier --out folder of acrolearn's")
    ex.add_argument("--runs", type=RUNS, help="runs per experiment (default 2, as in the paper)")
    ex.add_argument("--episodes", type=EPISODES, help="episodes per run (default: the experiment's, 100)")
    ex.add_argument("--only", metavar="NAME,...", help="only these experiments (default: all)")
    ex.add_argument("--seed", type=EXPERIMENT_SEED, default=0,
                    help="run r uses exploration seed SEED + r, twin seed twin.seed + r")
    ex.add_argument("--config", help="rig settings TOML under every experiment (see docs/rig.md)")
    ex.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                    help="rig setting for every experiment, over the experiment's own (learn.set.X.Y: training)")
    ex.add_argument("--workers", type=WORKERS, help="processes, one run each (default: all cores)")
    ex.add_argument("--db", help="also record the per-episode results in this results database (DuckDB)")
    ex.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    ex.set_defaults(func=cmd_reproduce_experiment)
    return ex


STAGE_COMMAND = "reproduce experiment"
PLAN_FILE = "plan.json"


def _own_stage(stage: Path, study) -> bool:
    """Whether ``stage`` is a staging folder of `reproduce experiment`: its manifest says so and it
    holds nothing but what the command writes there (the plan, one folder per experiment, ...)."""
    from ..outputs import MANIFEST, read_manifest

    m = read_manifest(stage)
    if m is None or m.get("command") != STAGE_COMMAND or m.get("stage") is not True:
        return False
    known = {MANIFEST, PLAN_FILE, "summary.json", "figures", *study.experiments}
    return all(p.name in known or (p.name.startswith(".") and p.name.endswith(".tmp")) for p in stage.iterdir())


def _check_out(out: Path, overwrite: bool, db, study) -> Path:
    """The staging folder for ``out`` (``.NAME.partial`` beside it, kept to resume), checked before any work:
    ``out`` must be new, empty or an earlier output of acrolearn's (with ``--overwrite``), the stage one of
    acrolearn's, and neither may hold ``--db``."""
    from ..outputs import check_target

    target = check_target(out, overwrite=overwrite, protect=[db])
    parent = target.parent
    stage = parent / f".{target.name}.partial"
    if stage.is_symlink() or (stage.exists() and not stage.is_dir()):
        raise OutputError(f"--out: {stage} exists and is not a staging folder of acrolearn's; move it away")
    if stage.exists() and not _own_stage(stage, study):
        raise OutputError(f"--out: {stage} exists and was not written by `acrolearn {STAGE_COMMAND}` (or holds "
                          f"other files); move it away")
    if db is not None and (stage == Path(db).resolve() or stage in Path(db).resolve().parents):
        raise OutputError(f"--db: {db} lies inside the staging folder {stage}; choose another place")
    probe = parent
    while not probe.exists():
        probe = probe.parent
    if not os.access(probe, os.W_OK):
        raise OutputError(f"--out: cannot write to {probe}")
    return stage


def cmd_reproduce_experiment(args) -> int:
    """``acrolearn reproduce experiment``: check everything, then the runs, then the outputs (docs/rig.md)."""
    import time

    from ..provenance import provenance
    from .experiment import load_study, parse_only, plan

    t0 = time.perf_counter()
    provenance()  # read (and cached) now: the summary records the code that ran, not a later checkout
    try:
        study = load_study()
        names = parse_only(study, args.only)
        runs = study.runs if args.runs is None else args.runs
        over = {}
        for item in args.set or []:
            k, v = parse_override(item)
            over[k] = v
        from .settings import load_settings

        base = load_settings(args.config)
        the_plan = plan(study, names, runs, args.episodes, args.seed, base, over)
        out = Path(args.out)
        stage = _check_out(out, args.overwrite, args.db, study)
    except (ConfigError, OutputError) as e:
        return _err(str(e), 2)
    store = None
    try:
        with _sigterm_raises():
            if args.db:
                from ..store import Store, StoreInputError, StoreRuntimeError

                try:
                    store = Store(args.db)
                except (StoreInputError, StoreRuntimeError) as e:
                    return _err(str(e), 2 if isinstance(e, StoreInputError) else 1)
            return _run_experiment(args, study, names, the_plan, out, stage, store, t0)
    except KeyboardInterrupt as e:  # Ctrl-C or SIGTERM: the finished runs stay in the stage
        kept = (f"the finished runs are kept in {stage}; rerun the same command to resume" if stage.exists()
                else "nothing was written")
        return _err(f"interrupted; {kept}", _signal_code(e))
    finally:
        if store is not None:
            store.close()


def _start_stage(stage: Path, text: str):
    """Create the stage (its manifest says whose it is, ``plan.json`` what it holds), or keep it to
    resume when it holds the same plan; a stage of another plan (checked to be acrolearn's) is replaced."""
    import shutil

    from ..outputs import write_file_atomic, write_manifest

    plan_file = stage / PLAN_FILE
    if stage.exists():
        try:
            same = plan_file.read_text() == text
        except OSError:
            same = False
        if same:
            print(f"resuming from {stage} (runs finished there are kept)", file=sys.stderr)
            return
        shutil.rmtree(stage)  # checked by _check_out: acrolearn's, holding only what it writes
    stage.mkdir(parents=True)
    write_manifest(stage, STAGE_COMMAND, extra={"stage": True})
    write_file_atomic(plan_file, text)


def _run_experiment(args, study, names, the_plan, out, stage, store, t0) -> int:
    import time

    from .._parallel import resolve_workers
    from .devices import DEVICE_ERRORS
    from .experiment import collect, db_rows, episodes_csv, experiment_config, jobs_for, run_jobs, summarize
    from .runtime import RigInterrupted, RigStop
    from .settings import from_dict

    plan_file = stage / PLAN_FILE
    text = json.dumps(the_plan, sort_keys=True)
    try:
        _start_stage(stage, text)
    except OSError as e:
        return _err(f"--out: cannot write {stage} ({e.strerror or e})", 1)
    jobs = jobs_for(study, the_plan, stage)
    workers = resolve_workers(args.workers)
    print(f"reproduce experiment: {', '.join(names)}; {the_plan['runs']} run(s) each, {len(jobs)} runs on the twin "
          f"(simulated clock), {min(workers, len(jobs))} worker(s); staging in {stage}", file=sys.stderr)
    kept = f"finished runs are kept in {stage}; run the same command to resume"
    try:
        results = run_jobs(jobs, workers)
    except RigInterrupted as e:
        return _err(f"interrupted; the {kept}", _signal_code(e))
    except (RigStop, *DEVICE_ERRORS) as e:
        return _err(f"{e} ({kept})", 1)
    except OSError as e:
        return _err(f"{_oserror(e)} ({kept})", 1)
    except (ConfigError, RuntimeError) as e:
        return _err(f"{str(e).splitlines()[0]} ({kept})", 1)
    run_wall = time.perf_counter() - t0
    grouped = collect(results)
    summ = summarize(study, the_plan, grouped)
    from ..provenance import provenance

    summary = {**provenance(), "command": "acrolearn reproduce experiment", "device": "twin", "clock": "simulated",
               "runs": the_plan["runs"], "episodes": the_plan["episodes"], "seed": the_plan["seed"],
               "set": dict(parse_override(i) for i in args.set or []), "config_file": args.config,
               "workers": min(workers, len(jobs)), "wall_seconds": None, "experiments": summ}
    try:
        import tomli_w

        from . import figures as F
        from .experiment import paper_curve, split_times

        for n in names:
            exp = study.experiments[n]
            p = the_plan["experiments"][n]
            d = stage / n
            d.mkdir(exist_ok=True)
            cfg = experiment_config(exp, from_dict(p["rig_settings"]), the_plan["episodes"])
            doc = {"provenance": provenance(),
                   "experiment": {"name": n, "title": exp.title, "description": exp.description,
                                  "paper_states": exp.states, "set": exp.set, "runs": the_plan["runs"],
                                  "seeds": [the_plan["seed"] + r for r in range(the_plan["runs"])],
                                  "swingup_s": [0.0, split_times(p["config"])[0]],
                                  "hold_s": list(split_times(p["config"]))},
                   "rig_settings": p["rig_settings"], "learn_config": p["config"]}
            (d / "config.toml").write_text(tomli_w.dumps(_toml_safe(doc)))
            (d / "episodes.csv").write_text(episodes_csv(n, grouped[n]))
        figs = _figures(F, study, names, grouped, the_plan, stage / "figures", paper_curve)
        summary["figures"] = figs
        if store is not None:
            for n in names:
                exp = study.experiments[n]
                p = the_plan["experiments"][n]
                cfg = experiment_config(exp, from_dict(p["rig_settings"]), the_plan["episodes"])
                from ..store import config_id

                store.write_experiment(cfg, db_rows(n, config_id(cfg), grouped[n], exp, p["config"]))
            summary["db"] = str(args.db)
        summary["wall_seconds"] = round(time.perf_counter() - t0, 1)
        summary["run_wall_seconds"] = round(run_wall, 1)
        (stage / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n")
        from ..outputs import commit_stage

        try:
            plan_file.unlink()
            commit_stage(stage, out, STAGE_COMMAND, overwrite=args.overwrite, protect=[args.db],
                         extra={"runs": the_plan["runs"], "episodes": the_plan["episodes"],
                                "seed": the_plan["seed"], "experiments": names})
        except BaseException:
            # still a stage of acrolearn's that the next start resumes
            from ..outputs import write_file_atomic, write_manifest

            with contextlib.suppress(OSError):
                write_manifest(stage, STAGE_COMMAND, extra={"stage": True})
                write_file_atomic(plan_file, text)
            raise
    except OutputError as e:  # --out changed meanwhile (a file appeared in it)
        return _err(f"{e} (the results are kept in {stage}; run the same command to write them)", 2)
    except Exception as e:  # disk full, a locked database
        return _err(f"writing results failed: {str(e).splitlines()[0]} (the runs are kept in {stage}; run the "
                    f"same command to write them)", 1)
    if args.json:
        print(json.dumps(summary))
        return 0
    for n in names:
        s = summ[n]
        l10 = s["last10"]
        print(f"{n:20s} {s['runs']} x {s['episodes']} episodes of {s['episode_seconds']:g} s, {s['states']} states: "
              f"last 10 swing-up {l10['swingup_reward']['mean']:7.2f}, hold {l10['hold_reward']['mean']:7.2f}, "
              f"hold H~ {l10['hold_energy']['mean']:.2f} "
              f"(target {the_plan['experiments'][n]['config']['task']['target']:g})")
    print(f"wrote {out}/ (summary.json, figures/, one folder per experiment) in {summary['wall_seconds']:.0f} s")
    return 0


def _toml_safe(v):
    if isinstance(v, dict):
        return {str(k): _toml_safe(x) for k, x in v.items() if x is not None}
    if isinstance(v, (list, tuple)):
        return [_toml_safe(x) for x in v]
    return v


def _figures(F, study, names, grouped, the_plan, fig_dir, paper_curve) -> list[str]:
    """The comparison figures of the configurations that ran, and the energy figure of each."""
    from .experiment import split_times

    written = []
    smooth = study.smooth_episodes
    titles = {n: e.title for n, e in study.experiments.items()}
    for fname, spec in study.figures.items():
        members = [m for m in spec.get("members", []) if m in grouped]
        if not members or ("only_with" in spec and not any(m in grouped for m in spec["only_with"])):
            continue
        for phase, field in (("swingup", "swingup_reward"), ("hold", "hold_reward")):
            curves = {m: (grouped[m]["episodes"], grouped[m][field]) for m in members}
            ref = {m: paper_curve(study.experiments[m].paper[phase]) for m in spec.get("members", [])
                   if phase in study.experiments[m].paper}
            wins = {}
            for m in members:
                ts, te = split_times(the_plan["experiments"][m]["config"])
                wins[m] = (0.0, ts) if phase == "swingup" else (ts, te)
            name = "swing-up" if phase == "swingup" else "hold"
            fig = F.phase_curves(curves, phase, windows=wins, reference=ref, titles=titles, smooth=smooth,
                                 title=f"{spec.get('caption', fname)}: mean reward in the {name} phase")
            base = fig_dir / f"{fname}_{phase}"
            F.save_figure(fig, base, {"title": f"{spec.get('caption', fname)}, {name} phase", "source": "twin",
                                      "experiments": members, "runs": the_plan["runs"],
                                      "paper_data": sorted(study.experiments[m].paper[phase] for m in ref)})
            written += [f"figures/{base.name}.png", f"figures/{base.name}.svg"]
    ico = study.experiments.get("ICO_exp")
    for n in names:
        g = grouped[n]
        tgt = float(the_plan["experiments"][n]["config"]["task"]["target"])
        pm = pb = None
        if ico is not None and "energy_mean" in ico.paper:
            pm = paper_curve(ico.paper["energy_mean"])
            pb = paper_curve(ico.paper["energy_band"])
        fig = F.energy_band(g["episodes"], g["hold_energy"], tgt, label="twin, hold-phase mean", paper_mean=pm,
                            paper_band=pb,
                            other={"twin, mean over the whole episode": (g["episodes"],
                                                                         np.nanmean(g["mean_energy"], axis=0))},
                            title=f"{study.experiments[n].title}: scaled energy per episode "
                                  f"(paper: 10 rig runs, c_exp = 7.06)")
        base = fig_dir / f"energy_{n}"
        F.save_figure(fig, base, {"title": f"{n}: scaled energy over runs", "source": "twin", "experiment": n,
                                  "runs": the_plan["runs"], "paper_data": "exp_energy_mean_10runs.csv, "
                                                                          "exp_energy_band_10runs.csv"})
        written += [f"figures/{base.name}.png", f"figures/{base.name}.svg"]
    return written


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
    rp = sub.add_parser("reproduce", help="the paper's experimental study on the twin")
    add_experiment_parser(rp.add_subparsers(dest="what", parser_class=_Parser))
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
