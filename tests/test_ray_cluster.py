"""The Ray backend on a real two-node cluster on this machine (never Ray's local mode).

One cluster for the module: a head and a worker node, one CPU each, each node's processes a
process group of their own (``acrolearn.experiments.backends.ray_local``).  The tests run in
order: the study spreads over both nodes; Ctrl-C; the worker node killed while its runs are
in flight; the head killed.  Each compares the database with a local run's (timing columns
aside, ``store.TIMING_COLUMNS``: ``runs.backend``, which records the node, is one of them).
The cluster's processes are killed at the end, also when a test fails.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from acrolearn.store import Store

try:
    import ray  # noqa: F401
except ImportError:  # pragma: no cover - the test extra installs it
    pytest.skip("Ray is not installed (pip install 'acrolearn[ray]'): the cluster tests need it",
                allow_module_level=True)

from acrolearn.experiments.backends.ray_local import LocalCluster  # noqa: E402

# 5 configurations x 2 runs of 4 short episodes, one run per task (--workers 10): tasks short
# enough for a test, enough of them for both nodes to be busy when one is killed
TINY = ["--runs", "2", "--set", "run.episodes=4", "--set", "run.episode_seconds=8", "--workers", "10"]
# the driver gives up on a lost head after this many seconds (Ray's default: 60)
ENV = {"RAY_gcs_rpc_server_reconnect_timeout_s": "5"}


def cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "acrolearn", *args], capture_output=True, text=True,
                          env={**os.environ, **ENV}, timeout=timeout)


@contextlib.contextmanager
def study(db, *extra):
    """`study run mass` on the cluster, in the background; killed on leaving if still running."""
    proc = subprocess.Popen([sys.executable, "-m", "acrolearn", "study", "run", "mass", "--db", str(db), "--quiet",
                             "--backend", "ray", *extra, *TINY], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, **ENV})
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def one_line(proc, err: str, code: int) -> str:
    """The runner's single stderr line, after it exited with ``code``."""
    assert proc.returncode == code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def contents(path):
    with Store(path, read_only=True) as s:
        return {t: s.table_rows(t) for t in ("configurations", "study_configs", "runs", "episodes", "trajectories",
                                             "value_functions")}


def backends(path):
    with Store(path, read_only=True) as s:
        return [r[0] for r in s.con.execute("SELECT backend FROM runs").fetchall()]


def wait_for(cond, proc, timeout=180.0, step=0.05):
    t_end = time.monotonic() + timeout
    while not cond():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the study ended (exit {proc.returncode}) before the moment of the test: {err[-800:]}")
        if time.monotonic() > t_end:
            proc.kill()
            pytest.fail("timed out waiting for the moment of the test")
        time.sleep(step)


def db_bytes(db):
    return sum(p.stat().st_size for p in (db, db.with_name(db.name + ".wal")) if p.exists())


@pytest.fixture(scope="module")
def cluster():
    c = LocalCluster(nodes=2, cpus=1, env=ENV)
    try:
        c.start()
        nodes = c.alive_nodes()
        c.head_id = next(n["NodeID"] for n in nodes if n["head"])
        c.worker_id = next(n["NodeID"] for n in nodes if not n["head"])
        yield c
    finally:
        c.stop()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    db = tmp_path_factory.mktemp("ref") / "local.duckdb"
    r = cli("study", "run", "mass", "--db", str(db), "--quiet", *TINY)
    assert r.returncode == 0, r.stderr
    return db


def test_study_spreads_over_both_nodes(cluster, reference, tmp_path):
    db = tmp_path / "ray.duckdb"
    r = cli("study", "run", "mass", "--db", str(db), "--quiet", "--json", "--backend", "ray",
            "--address", cluster.address, *TINY)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["ray_cluster"] == {"nodes": 2, "cpus": 2.0}
    assert set(summary["ray_nodes"]) == {cluster.head_id, cluster.worker_id}, summary["ray_nodes"]
    assert sum(summary["ray_nodes"].values()) == 10
    # the node of every run is in the store
    assert sorted(set(backends(db))) == sorted(f"ray:{n}" for n in (cluster.head_id, cluster.worker_id))
    assert contents(db) == contents(reference)


def test_ctrl_c_exit_130_keeps_finished_runs(cluster, reference, tmp_path):
    db = tmp_path / "c.duckdb"
    with study(db, "--address", cluster.address) as proc:
        wait_for(lambda: cluster.task_running(0) or cluster.task_running(1), proc, step=0.02)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    line = one_line(proc, err, 130)
    if "nothing written" in line:  # stopped before its first run: the new database is removed, as train does
        assert "interrupted" in line and not db.exists(), err
        return
    assert "interrupted" in line and "saved" in line, err
    assert set(contents(db)["runs"]) <= set(contents(reference)["runs"])  # whole runs only


def _driver_started(pid: int) -> bool:
    """Whether the runner ``pid`` has started its Ray driver (a spawned child process)."""
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            children = [int(x) for x in f.read().split()]
    except OSError:
        return False
    for c in children:
        try:
            with open(f"/proc/{c}/cmdline", "rb") as f:
                if b"spawn_main" in f.read():
                    return True
        except OSError:
            pass
    return False


def test_worker_node_killed_in_flight_study_completes(cluster, reference, tmp_path):
    db = tmp_path / "k.duckdb"
    with study(db, "--json", "--address", cluster.address) as proc:
        wait_for(lambda: cluster.task_running(1), proc, step=0.02)
        cluster.kill_node(1)  # the worker node, with its task in flight
        out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    summary = json.loads(out)
    # the killed task ran again on the head: every run is there, and the head trained most of them
    assert sum(summary["ray_nodes"].values()) == 10
    assert summary["ray_nodes"].get(cluster.head_id, 0) >= 5, summary["ray_nodes"]
    assert contents(db) == contents(reference)
    r = cli("study", "run", "mass", "--db", str(db), "--quiet", "--json", "--backend", "ray", "--address",
            cluster.address, *TINY)
    assert r.returncode == 0 and json.loads(r.stdout)["runs_written"] == 0, r.stderr


def test_head_killed_exit_1_one_line_finished_runs_saved(cluster, reference, tmp_path):
    db = tmp_path / "h.duckdb"
    with study(db, "--address", cluster.address) as proc:
        wait_for(lambda: _driver_started(proc.pid), proc, step=0.02)
        registered = db_bytes(db)  # the study is registered before the runner starts its Ray driver
        wait_for(lambda: db_bytes(db) > registered, proc, step=0.01)  # a run committed
        cluster.kill_node(0)  # the head: GCS, raylet and its workers
        out, err = proc.communicate(timeout=120)
    line = one_line(proc, err, 1)
    assert "--backend ray" in line and "saved" in line, err
    # what was committed is whole runs of the reference; the local backend finishes the rest
    saved = contents(db)["runs"]
    assert saved and set(saved) <= set(contents(reference)["runs"])
    r = cli("study", "run", "mass", "--db", str(db), "--quiet", *TINY)
    assert r.returncode == 0, r.stderr
    assert contents(db) == contents(reference)
