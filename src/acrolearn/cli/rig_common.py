"""What the rig's commands (``rig ...``, ``reproduce experiment``) share: option types from the
declared domains, the rig's parent options, the device set-up, SIGTERM as an exception while a
command runs, and the rig's exception-to-exit-code mapping (:func:`_guard`).

Exit codes as the main CLI: 0 done, 2 bad input (one line naming the field and what is allowed:
options are checked at parse time, output folders before any work), 1 a failure at run time (a
device not answering, a refused calibration, a safe stop, a full disk; one line), 130 Ctrl-C and
143 SIGTERM (the servo to neutral first; one line saying what is saved).
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading

from acrolearn.cli.common import _err, _overrides, json_option, set_option
from acrolearn.config.domains import WORKERS as WORKER_DOMAIN
from acrolearn.config.domains import Domain, Limit, arg_type
from acrolearn.config.errors import ConfigError, require_name
from acrolearn.config.schema import RunParams
from acrolearn.outputs import OutputError

# ----------------------------------------------------------------------------- option types
# Every numeric option is parsed against a declared domain (acrolearn.config.domains): one line naming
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


def rig_options() -> list:
    """The parent parsers of every ``rig`` command."""
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--device", choices=["twin", "pi"], default="twin", help="the digital twin or the Raspberry Pi rig")
    p.add_argument("--config", help="rig settings TOML (overrides rig-default.toml; see docs/rig.md)")
    rt = argparse.ArgumentParser(add_help=False)
    rt.add_argument("--realtime", action="store_true", help="twin: run in real time (default: as fast as possible)")
    return [p, set_option("override a rig setting (learn.set.SECTION.FIELD for the training config)"), rt,
            json_option("print the result as one JSON object")]


# ----------------------------------------------------------------------------- setup
def _setup(args, learn_over=None, check=None, learns=False):
    """Settings, training config, devices and runtime of a rig command; ``check(rs)`` refuses bad
    options that depend on the settings before the devices are opened, ``learns``: a training
    the device cannot run (:func:`acrolearn.rig.runtime.check_learnable`) too."""
    from acrolearn.config.rig import learn_config, load_settings
    from acrolearn.rig.hal.devices import open_devices
    from acrolearn.rig.runtime import RigRuntime, check_learnable

    rs = load_settings(args.config, _overrides(args.set))
    if check is not None:
        check(rs)
    cfg = learn_config(rs, learn_over)
    if args.realtime and args.device != "twin":
        raise ConfigError("--realtime: only for --device twin (the rig always runs in real time)")
    if learns:
        check_learnable(cfg, twin=args.device == "twin")
    dev = open_devices(rs, args.device, cfg, realtime=args.realtime)
    try:
        rt = RigRuntime(rs, cfg, dev, out=getattr(args, "out", None), seed=getattr(args, "seed", None),
                        echo=lambda m: print(m, file=sys.stderr), raw=getattr(args, "raw_imu", False))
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
    from acrolearn.rig.safestop import RigInterrupted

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
        from acrolearn.rig.calibration import CalibrationError
        from acrolearn.rig.hal.devices import DEVICE_ERRORS
        from acrolearn.rig.safestop import RigInterrupted, RigStop

        def saved(line):
            note = getattr(args, "_saved", None)
            return f"{line}; {note()}" if note else line

        try:
            require_name(getattr(args, "out", None), "--out", "a folder name", OutputError)  # as `train --out ""`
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
