"""Ctrl-C from a terminal signals the whole process group, worker processes included.

The workers of a training pool start with SIGINT ignored, so that only the parent turns it
into one line and exit 130; the parent then stops its workers instead of waiting for their
batch.  The signal goes to the process group (as a terminal's Ctrl-C and ``timeout -s INT``
do), at moments chosen by what has started, not by sleeps: while the workers are still
starting (importing numpy), and once they are training.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

SRC = str(Path(__file__).resolve().parents[1] / "src")
TRAIN = ["train", "--episodes", "100000", "--episode-seconds", "1000", "--runs", "2", "--workers", "2",
         "--no-greedy", "--quiet"]


def _ctrl_c_as_in_a_terminal():
    """A command started from a terminal has SIGINT at its default; a background job of a
    non-interactive shell (which may be running this test) has it ignored, and Python then
    never installs its handler."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        pytest.skip("needs /proc/PID/task/PID/children (Linux)")
    return [int(x) for x in text.split()]


@pytest.mark.parametrize("when", ["workers starting", "workers training"])
def test_ctrl_c_to_the_process_group_is_one_line_and_exit_130(tmp_path, when):
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    p = subprocess.Popen([sys.executable, "-m", "acrolearn", *TRAIN, "--out", str(tmp_path / "o")], cwd=tmp_path,
                         env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                         preexec_fn=_ctrl_c_as_in_a_terminal)
    try:
        deadline = time.monotonic() + 120
        while True:
            assert p.poll() is None, p.communicate()
            assert time.monotonic() < deadline, f"never reached: {when}"
            kids = [k for k in _children(p.pid) if _is_worker(k)]
            # the pool's two workers (spawned interpreters) exist; "training": they have run long
            # enough to import numpy and compile, i.e. the first progress of a batch can be seen
            if len(kids) >= 2 and (when == "workers starting" or _all_busy(kids)):
                break
            time.sleep(0.01)
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert p.returncode == 130, err
    assert lines == ["acrolearn: error: interrupted; nothing written"], err
    assert list(tmp_path.iterdir()) == []  # no staging folder, no output


def _is_worker(pid: int) -> bool:
    """A pool worker (a spawned interpreter), not multiprocessing's resource tracker."""
    try:
        return b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


def _all_busy(kids: list[int]) -> bool:
    """Every child has spent over a second of CPU (numpy imported, numba compiling or training)."""
    tick = os.sysconf("SC_CLK_TCK")
    try:
        return all(sum(int(x) for x in Path(f"/proc/{k}/stat").read_text().rsplit(")", 1)[1].split()[11:13]) > tick
                   for k in kids)
    except OSError:
        return False
