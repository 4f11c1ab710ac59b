"""The ``acrolearn`` command line: the parser assembled from each command group's
``add_parser(sub)``, the dispatch, and the signal handling.

Exit codes: 0 success; 2 bad input (config, argument, file), with one line naming the
field and what is allowed, and nothing written; 1 a failure at run time (disk full, a
file-size limit, a locked database), with one line (none when the reader of stdout went away:
``| head``); 130 Ctrl-C and 143 SIGTERM, with one line that says what was saved.  Every output
folder goes through :func:`acrolearn.outputs.staged_output`: checked before any work, written to
a staging folder, moved into place when complete; a folder acrolearn did not write is never
replaced.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

from acrolearn.cli import compare, control, export, presets, report, reproduce, rig, study, train
from acrolearn.cli.common import Terminated, UsageError, _err, _Parser, exit_code

#: the command groups, in the order of ``acrolearn --help``
GROUPS = (presets, train, study, control, compare, rig, report, reproduce, export)


def make_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="acrolearn", description="Learning-based energy control of an Acrobot (Dostal et al.)")
    from acrolearn.provenance import __version__

    p.add_argument("--version", action="version", version=f"acrolearn {__version__}")
    sub = p.add_subparsers(dest="cmd", parser_class=_Parser)
    for group in GROUPS:
        group.add_parser(sub)
    return p


def _choose(parser: argparse.ArgumentParser, cmd: str) -> str | None:
    """``study: choose list, run, status or export``: what the group ``cmd`` takes (None: not a group)."""
    group = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[cmd]
    names = [n for a in group._actions if isinstance(a, argparse._SubParsersAction) for n in a.choices]
    if not names:
        return None
    return f"{cmd}: choose {names[0]}" if len(names) == 1 else f"{cmd}: choose {', '.join(names[:-1])} or {names[-1]}"


def _on_sigterm(signum, frame):
    import multiprocessing

    for child in multiprocessing.active_children():  # worker pools: stop now, not after their batch
        child.terminate()
    raise Terminated()


def _unraisable(hook):
    """A ``sys.unraisablehook`` that does not let SIGTERM be lost: where Python can only ignore
    an exception (a ctypes callback of numba's compiler, a ``__del__``), a :class:`Terminated`
    raised there is delivered again a moment later, outside it."""

    def on_unraisable(u):
        if isinstance(u.exc_value, Terminated):
            import threading

            t = threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGTERM))
            t.daemon = True
            t.start()
            on_unraisable.terminated = True
            return
        if on_unraisable.terminated:  # the fallout of that interrupt (a half-built object's __del__)
            return
        hook(u)

    on_unraisable.terminated = False

    return on_unraisable


def main(argv=None) -> int:
    """The command line. Ctrl-C at any moment (parsing, opening a database, printing the summary)
    ends with one line and exit status 130, SIGTERM with one line and 143; a command that
    writes says what it saved, and leaves no staging folder behind."""
    import threading

    old, old_hook = None, sys.unraisablehook
    if threading.current_thread() is threading.main_thread():
        old = signal.signal(signal.SIGTERM, _on_sigterm)  # unwinds like Ctrl-C: staging folders are removed
        sys.unraisablehook = _unraisable(old_hook)
    try:
        parser = make_parser()
        try:
            args = parser.parse_args(argv)
        except UsageError as e:
            print(f"acrolearn: error: {e}", file=sys.stderr)
            return 2
        if not getattr(args, "func", None):
            if args.cmd is not None and (choose := _choose(parser, args.cmd)):  # a group without its command
                return _err(choose, 2)
            parser.print_help()
            return 2
        from acrolearn._extras import check_command  # an extra the command needs is missing: one line, exit 2

        if (missing := check_command(args)) is not None:
            return _err(missing, 2)
        return args.func(args)
    except KeyboardInterrupt:
        return _err("interrupted", 130)
    except Terminated:
        return _err("terminated", 143)
    except SystemError as e:  # Ctrl-C or SIGTERM inside numba's dispatcher, where no command caught it
        if (code := exit_code(e)) in (130, 143):
            return _err("interrupted" if code == 130 else "terminated", code)
        raise
    except BrokenPipeError:  # the reader of stdout went away (`acrolearn study list --json | head -c 100`)
        _stdout_to_devnull()  # nor a traceback from the flush at exit; the reader has what it wanted
        return 1
    except OSError as e:  # printing the result failed (stdout on a full disk); a command's own writes say so
        _stdout_to_devnull()
        return _err(f"{e.filename}: {e.strerror}" if e.filename else f"writing the output failed: {e.strerror or e}",
                    1)
    except Exception as e:  # a database fault found mid-command (a corrupt block read late): one line
        store = sys.modules.get("acrolearn.store")
        if store is not None and isinstance(e, (store.StoreInputError, store.StoreRuntimeError)):
            return _err(str(e), 2 if isinstance(e, store.StoreInputError) else 1)
        raise
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
            sys.unraisablehook = old_hook


def _stdout_to_devnull():
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)
    except (OSError, ValueError):
        pass


def entry() -> None:
    """The ``acrolearn`` console script: `main`, then an exit that a late Ctrl-C cannot turn
    into a traceback (the work is done and saved by then)."""
    rc = main()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if rc in (130, 143):
        # interrupted mid-way (numba compiling, say): objects left half-built by the interrupt may
        # complain from their __del__ as the interpreter exits; the one line said all there is
        sys.unraisablehook = lambda unraisable: None
    sys.exit(rc)
