"""Signals and worker processes: Ctrl-C reaches the parent only, and stops the workers at once.

A terminal's Ctrl-C (and ``timeout -s INT``) signals the whole process group.  A spawned
worker that is still importing numpy would die of it with a traceback of its own, and a pool
whose workers died while starting can leave the parent waiting for them at exit.  So the
workers are started with SIGINT blocked (the mask is inherited through fork and exec), the
parent alone turns Ctrl-C into ``KeyboardInterrupt``, and on the way out it stops its
workers instead of waiting for their batch.
"""

from __future__ import annotations

import contextlib
import signal
import threading


@contextlib.contextmanager
def sigint_ignored():
    """Ctrl-C deferred while worker processes are started here.

    SIGINT is blocked in this thread, and a child inherits the blocked mask through fork and
    exec, so a worker never sees Ctrl-C (its pending SIGINT stays pending until the parent
    stops it).  Another thread of this process may still receive the signal; Python's handler
    is therefore replaced by one that only records it, so that no ``KeyboardInterrupt`` can
    fall between a worker's start and the hand-over of its work (the worker would then die
    of an empty pipe, with a traceback).  A Ctrl-C recorded here is raised when the block
    ends: it is deferred, never lost.  Outside the main thread this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got = []
    old_handler = signal.signal(signal.SIGINT, lambda signum, frame: got.append(signum))
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        signal.signal(signal.SIGINT, old_handler)
    if got and callable(old_handler):
        old_handler(signal.SIGINT, None)  # the default handler raises KeyboardInterrupt


def stop_children() -> None:
    """Terminate every live child process of this process (worker pools, a multiprocessing
    manager) and reap them: used when the parent is interrupted, so it never waits on them."""
    import multiprocessing

    children = multiprocessing.active_children()
    for p in children:
        p.kill()  # SIGKILL: a worker still starting would print a traceback on SIGTERM
    for p in children:
        p.join(timeout=5)
