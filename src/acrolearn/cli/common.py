"""What every command of the command line shares.

- the parser class (:class:`_Parser`: a usage error is one line, exit 2) and the one-line error
  (:func:`_err`);
- the one exception-to-exit-code mapping: :func:`exit_code` (Ctrl-C 130, SIGTERM 143, bad input
  2, run-time fault 1), what a command catches (:func:`command_errors`) and its one line
  (:func:`_fail`); :class:`_Saved` + :func:`_fault` for a writing command (interrupt, changed
  target, database fault, failed write: each line says what was saved);
- the one staged-output context manager (:func:`_staged`, over
  :func:`acrolearn.outputs.staged_output`) and its check before any work (:func:`_check_out`);
- opening the results database (:func:`_open_store`, :func:`_open_read`), ``--set`` items
  (:func:`_overrides`), the rich progress bar (:func:`progress_bar`);
- the parent parsers (argparse ``parents=``) of the options repeated across commands.
"""

from __future__ import annotations

import argparse
import contextlib
import sys

from acrolearn.config.overrides import parse_override

ACTUATORS = ("paper", "physical")


class UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        raise UsageError(f"{self.prog}: {message}")


def _err(msg: str, code: int) -> int:
    print(f"acrolearn: error: {msg}", file=sys.stderr)
    return code


class Terminated(SystemExit):
    """Raised in the main thread by SIGTERM (see :func:`acrolearn.cli.app.main`): like Ctrl-C it unwinds every
    ``with`` block, so staging folders are removed; ``except Exception`` does not catch it."""

    def __init__(self):
        super().__init__(143)


STOPPED = (KeyboardInterrupt, Terminated)


def _stopped(e: BaseException, saved: str) -> int:
    """One line for Ctrl-C (exit 130) or SIGTERM (exit 143), saying what was saved."""
    if isinstance(e, Terminated):
        return _err(f"terminated; {saved}", 143)
    return _err(f"interrupted; {saved}", 130)


# The exception classes of bad input (exit 2) and of run-time faults (exit 1), by module and
# name: an exception of a class can only exist once its module is imported, so the mapping looks
# the classes up in sys.modules and imports nothing (not the database, not the report).
BAD_INPUT = (("acrolearn.config.errors", "ConfigError"), ("acrolearn.outputs", "OutputError"),
             ("acrolearn.store.errors", "StoreInputError"), ("acrolearn.report.data", "ReportInputError"))
FAULTS = (("acrolearn.store.errors", "StoreRuntimeError"),)  # and OSError: disk full, file-size limit


def _loaded(names) -> tuple:
    return tuple(getattr(sys.modules[m], n) for m, n in names if m in sys.modules)


def _unwrapped(e: BaseException) -> BaseException:
    """A Ctrl-C or SIGTERM that arrived inside a C extension's callback (numba's dispatcher unpickling a
    compiled function's globals) comes back as a SystemError caused by it: that interrupt; else ``e``."""
    if isinstance(e, SystemError) and isinstance(e.__cause__, STOPPED):
        return e.__cause__
    return e


def exit_code(e: BaseException) -> int | None:
    """The command line's one exception-to-exit-code mapping: 130 for Ctrl-C, 143 for SIGTERM,
    2 for bad input (a config, argument, file or output target that cannot be used: ``ConfigError``,
    ``OutputError``, ``StoreInputError``, ``ReportInputError``), 1 for a run-time fault (a database
    fault, ``StoreRuntimeError``; a failed write, ``OSError``); None for anything else (a bug)."""
    e = _unwrapped(e)
    if isinstance(e, Terminated):
        return 143
    if isinstance(e, KeyboardInterrupt):
        return 130
    if isinstance(e, _loaded(BAD_INPUT)):
        return 2
    if isinstance(e, (*_loaded(FAULTS), OSError)):
        return 1
    return None


def command_errors() -> tuple:
    """The exceptions :func:`exit_code` maps, for a command's one ``except``:
    ``except command_errors() as e: return _fail(e, ...)`` (evaluated when an exception arrives); a
    SystemError too, for an interrupt that numba's dispatcher wrapped (:func:`_unwrapped`)."""
    return (*STOPPED, *_loaded(BAD_INPUT), *_loaded(FAULTS), OSError, SystemError)


def _fail(e: BaseException, stopped: str | None, *, write=None, bad=str, fault=str) -> int:
    """One line and the exit code of :func:`exit_code` for ``e``: ``interrupted; STOPPED`` (or
    ``terminated; ...``; ``interrupted`` alone where ``stopped`` is None), ``bad(e)`` for bad
    input, ``write(first line of e)`` for a failed write (an OSError; ``fault(e)`` where ``write``
    is not given) and ``fault(e)`` for a database fault.  ``stopped`` says what was saved."""
    e = _unwrapped(e)
    code = exit_code(e)
    if code in (130, 143):
        return _stopped(e, stopped) if stopped is not None else _err(
            "terminated" if code == 143 else "interrupted", code)
    if code == 2:
        return _err(bad(e), 2)
    if code == 1:
        return _err(write(_first_line(e)) if write is not None and isinstance(e, OSError) else fault(e), 1)
    raise e


def _first_line(e: BaseException) -> str:
    if isinstance(e, OSError) and e.strerror:
        return e.strerror
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def _staged(out, command: str, *, overwrite: bool = False, option: str = "--out", protect=(),
            config_toml: str | None = None, extra: dict | None = None, state: dict | None = None):
    """:func:`acrolearn.outputs.staged_output` for ``out`` (checked before, with
    :func:`_check_out`), or a context that yields None when ``out`` is not given."""
    from acrolearn.outputs import staged_output

    if out is None:
        return contextlib.nullcontext(None)
    return staged_output(out, command, overwrite=overwrite, option=option, protect=protect, config_toml=config_toml,
                         extra=extra, checked=True, state=state)


class _Saved:
    """What a writing command has saved so far, for the one line of an interrupt or fault.

    ``db_text(items)`` words what reached ``--db`` (``items``: what the command appended
    to :attr:`items` after each database write); :attr:`state` is handed to
    :func:`acrolearn.outputs.staged_output`, which sets ``state["written"]`` once ``--out``
    is in place.  The text never claims more than what is on disk.
    """

    def __init__(self, out, db_text):
        self.out, self.db_text = out, db_text
        self.items: list = []
        self.state: dict = {}

    def __str__(self) -> str:
        written = self.state.get("written", False)
        parts = [self.db_text(self.items)] if self.items else []
        if self.out is not None:
            parts.append(f"{self.out} written" if written else f"--out {self.out} not written")
        return ", ".join(parts) if self.items or written else "nothing written"


def _fault(e: BaseException, saved: _Saved) -> int:
    """:func:`_fail` for a writing command: an interrupt (130/143), a changed target (2), other
    bad input (2), a database fault (1) or a failed write (1), each saying what was saved."""
    from acrolearn.outputs import OutputError

    return _fail(e, str(saved), write=lambda first: f"writing {saved.out} failed: {first}; {saved}",
                 bad=lambda e: f"{e} ({saved})" if isinstance(e, OutputError) else str(e),  # the target changed
                 fault=lambda e: f"{e}; {saved}")


def _once(option: str, values) -> None:
    """ConfigError where a repeatable option names a value twice (it would be run twice, its rows doubled)."""
    from acrolearn.config.errors import ConfigError

    seen = set()
    for v in values or ():
        if v in seen:
            raise ConfigError(f"{option}: {v} is given twice; give each value once")
        seen.add(v)


def _check_step(dt: float, **seconds) -> None:
    """ConfigError where a closed-loop run or its scored window (``seconds_opt=value``, e.g.
    ``last_seconds=...``; None: not given) is shorter than one control step ``dt``: it holds no
    step, and its score is NaN (or the run a traceback)."""
    from acrolearn.config.errors import ConfigError

    for name, v in seconds.items():
        if v is not None and v < dt:
            raise ConfigError(f"--{name.replace('_', '-')}: must be at least run.dt = {dt:g} s (one control step), "
                              f"got {v:g}")


def _check_out(out, *, overwrite: bool = False, option: str = "--out", protect=()):
    """Check ``out`` before any work (:func:`acrolearn.outputs.check_target`); OutputError if unusable."""
    from acrolearn.outputs import check_target

    if out is not None:
        check_target(out, option=option, overwrite=overwrite, protect=protect)


def _open_store(db):
    """Open ``--db`` for writing: ``(store, None)``, or ``(None, exit code)`` after one line."""
    from acrolearn.store import Store, StoreInputError, StoreRuntimeError

    if db is None:
        return None, None
    try:
        _check_new_db(db)
    except command_errors() as e:
        return None, _err(str(e), exit_code(e))
    try:
        return Store(db), None
    except (StoreInputError, StoreRuntimeError) as e:
        return None, _err(str(e), exit_code(e))


def _check_new_db(db):
    """A new ``--db`` in a place that cannot be written (a read-only folder or file system, /proc) is
    refused like an ``--out`` there (OutputError, exit 2), before any work."""
    from pathlib import Path

    from acrolearn.outputs import check_writable

    p = Path(db)
    if p.exists() or p.is_symlink():
        return
    parent = next((q for q in p.absolute().parents if q.exists()), None)
    if parent is not None and parent.is_dir():
        check_writable(parent, "--db")


def _open_read(db):
    from acrolearn.store import Store

    return Store(db, read_only=True)


def _overrides(items):
    out = {}
    for item in items or []:
        k, v = parse_override(item)
        out[k] = v
    return out


def resolve_config(preset: str, set_items, options: dict):
    """The preset with ``--set`` applied, then the command's own options (``--episodes``, ...).

    The ``--set`` values are checked as given, before an option of the same field replaces
    them: ``--set run.episodes=1.5 --episodes 3`` is refused, not silently hidden."""
    from acrolearn.config.presets import load_preset

    cfg = load_preset(preset, _overrides(set_items))
    return cfg.with_overrides(options) if options else cfg


def progress_bar():
    """The rich progress bar of a long command (on stderr, shown only on a terminal): each task
    names its unit in the field ``unit`` (``prog.add_task(..., unit="episodes")``)."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    console = Console(stderr=True)
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TextColumn("{task.fields[unit]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                    transient=False, console=console, disable=not console.is_terminal)


# ----------------------------------------------------------------------------- parent parsers
# Each call makes a new parent parser (argparse copies a parent's actions by reference: one
# parser per command keeps one command's default or help from leaking into another's).
def _parent() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(add_help=False)


def db_option(default: str | None = None, help: str | None = None) -> argparse.ArgumentParser:
    """``--db FILE``: the results database."""
    p = _parent()
    p.add_argument("--db", default=default, help=help)
    return p


def workers_option(help: str | None = None) -> argparse.ArgumentParser:
    """``--workers N``: processes, checked against the declared domain at parse time."""
    from acrolearn.config.domains import WORKERS, arg_type

    p = _parent()
    p.add_argument("--workers", type=arg_type(WORKERS), help=help)
    return p


def json_option(help: str | None = None) -> argparse.ArgumentParser:
    """``--json``: print the result as one JSON object."""
    p = _parent()
    p.add_argument("--json", action="store_true", help=help)
    return p


def quiet_option() -> argparse.ArgumentParser:
    """``--quiet``: no progress bar."""
    p = _parent()
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def set_option(help: str | None = None) -> argparse.ArgumentParser:
    """``--set SECTION.FIELD=VALUE`` (repeatable): override a parameter."""
    p = _parent()
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE", help=help)
    return p


def out_options(default: str | None = None, help: str | None = None,
                overwrite_help: str | None = None) -> argparse.ArgumentParser:
    """``--out DIR`` and ``--overwrite`` (replace only an earlier output of acrolearn's)."""
    p = _parent()
    p.add_argument("--out", default=default, help=help)
    p.add_argument("--overwrite", action="store_true", help=overwrite_help)
    return p


def actuator_option(default: str | None = None, both: bool = False) -> argparse.ArgumentParser:
    """``--actuator paper|physical`` (or ``both``)."""
    p = _parent()
    p.add_argument("--actuator", choices=[*ACTUATORS, "both"] if both else list(ACTUATORS), default=default)
    return p
