"""The Ray backend: a study's tasks as Ray tasks on a cluster (``--address``) or a local Ray instance.

The Ray driver (``ray.init``, the task submissions, ``ray.wait``) runs in a child process
(``spawn``, SIGINT ignored, dying with this one); it sends every finished task's runs back
over a pipe, and this process commits them to the store as they come.  The child exists
because a driver whose head node goes away does not get an exception: after
``gcs_rpc_server_reconnect_timeout_s`` (60 s; environment variable
``RAY_gcs_rpc_server_reconnect_timeout_s``) Ray's core worker ends the process with a log
line of its own.  Here only the child ends; this process says so in one line (exit code 1
in the CLI), with every run committed before kept.  Ray's own output goes to a log file
(named in that line; removed after a successful study).

Faults on the cluster: a task whose worker process or node dies (a worker node killed, a
spot instance reclaimed) is retried by Ray up to :data:`RETRIES` times on the nodes left, the
head included; the runs of a task are deterministic (seeded by configuration and run), so a
retried task gives the same results.  The runs committed are never trained again: a rerun of
the same command trains only the missing ones.

Every task also returns the node it ran on (recorded in ``runs.backend`` as
``ray:<node id>``, a column left out of database comparisons) and the acrolearn version and
commit of the worker: a worker running other code than this runner is refused (exit 1),
because its results would be recorded under this runner's provenance.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import sys
import tempfile
from importlib.util import find_spec

from acrolearn._parallel import _worker_init, context, sigint_ignored
from acrolearn.config.errors import ConfigError
from acrolearn.experiments.backends import BackendError
from acrolearn.experiments.backends.local import run_task
from acrolearn.provenance import provenance

#: Ray's retries of a task whose worker process or node died (system failures only: an
#: exception raised by the training itself is not retried, it would fail again)
RETRIES = 3
_RAY_LOG_LINE = re.compile(r"^\[[^\]]* [EFC] \d+ \d+\] [\w.]+:\d+: (.+)$")


def _code() -> tuple[str, str]:
    """The acrolearn version and commit of the code that runs here (what the store records)."""
    prov = provenance()
    return prov["acrolearn_version"], prov["git_commit"]


def _ray_task(cfg_toml: str, cid: str, runs: list[int]):  # pragma: no cover - runs on a Ray worker
    import ray

    cid, results = run_task(cfg_toml, cid, runs)
    return cid, results, ray.get_runtime_context().get_node_id(), _code()


def check_address(address: str) -> tuple[str, int] | None:
    """``(host, port)`` of a Ray address (None for ``auto`` and ``local``); ConfigError if it is
    not HOST:PORT or ray://HOST:PORT (checked before the database is opened)."""
    if address in ("auto", "local"):
        return None
    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"--address: expected HOST:PORT or ray://HOST:PORT (PORT 1 to 65535), got {address!r}")
    return host, int(port)


def probe(address: str, timeout: float = 5.0):
    """Fail fast when nothing answers at a Ray address (ray.init would retry for minutes)."""
    if (hp := check_address(address)) is None:
        return
    host, port = hp
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except OSError as e:
        raise BackendError(f"--address: the Ray cluster at {address} does not answer "
                           f"({e.strerror or type(e).__name__})") from None


def _first_line(e: BaseException, n: int = 160) -> str:
    s = str(e).strip()
    return s.splitlines()[0][:n] if s else type(e).__name__


def _driver(conn, parent_pid, address, workers, tasks, log_path, runtime_env):  # pragma: no cover - the child
    """The Ray driver, in the child: connect, submit every task, send each result as it is ready."""
    _worker_init(parent_pid, None, ())  # SIGINT ignored, dies with the parent
    fd = os.open(log_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # unwinds to ray.shutdown()
    import ray

    kw = dict(include_dashboard=False, log_to_driver=False, configure_logging=False, runtime_env=runtime_env)
    try:
        if address:
            ray.init(address=address, **kw)
        else:
            ray.init(num_cpus=workers, **kw)
    except Exception as e:
        conn.send(("failed", f"--address: cannot connect to the Ray cluster at {address or 'a local Ray instance'} "
                             f"({_first_line(e)})"))
        return
    try:
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        conn.send(("started", {"nodes": len(nodes), "cpus": sum(n["Resources"].get("CPU", 0) for n in nodes)}))
        remote = ray.remote(num_cpus=1, max_retries=RETRIES)(_ray_task)
        refs = [remote.remote(*t) for t in tasks]
        while refs:
            ready, refs = ray.wait(refs, num_returns=1, timeout=1.0)
            for ref in ready:
                try:
                    msg = ("result", *ray.get(ref))
                except Exception as e:
                    conn.send(("failed", f"--backend ray: a task failed ({_first_line(e, 200)})"))
                    return
                conn.send(msg)
        conn.send(("done",))
    finally:
        with contextlib.suppress(Exception):
            ray.shutdown()


def _reason(log_path: str, exitcode) -> str:
    """Ray's last error line in the driver's log (its first sentence), or the child's exit code."""
    last = None
    with contextlib.suppress(OSError), open(log_path, errors="replace") as f:
        for line in f:
            m = _RAY_LOG_LINE.match(line.strip())
            if m:
                last = m.group(1)
    if last:
        return last.split(". ")[0].rstrip(".")[:200]
    return f"the Ray driver ended with exit code {exitcode}"


def _stop(proc, done: bool, grace: float = 10.0):
    """End the driver child: after "done" it shuts Ray down and exits by itself; otherwise SIGTERM
    (it shuts Ray down, the cluster drops its tasks); SIGKILL when it does not end in ``grace`` s."""
    if done:
        proc.join(grace)
    if proc.is_alive():
        proc.terminate()
        proc.join(grace)
    if proc.is_alive():
        proc.kill()
        proc.join(5)


def execute_ray(p, workers: int, address: str | None, commit, progress, runtime_env: dict | None = None) -> dict:
    """The plan's tasks on Ray; each finished task's runs go to ``commit`` as they arrive.

    Returns what the cluster told: ``nodes`` and ``cpus`` at the start.  Raises
    :class:`BackendError` when Ray is missing, the cluster does not answer or goes away, a task
    fails after its retries, or a worker runs other acrolearn code than this process.
    """
    if find_spec("ray") is None:
        raise BackendError("--backend ray: Ray is not installed (pip install 'acrolearn[ray]')")
    if address:
        probe(address)
    ctx = context()
    recv, send = ctx.Pipe(duplex=False)
    fd, log_path = tempfile.mkstemp(prefix="acrolearn-ray-", suffix=".log")
    os.close(fd)
    tasks = [(t.cfg.to_toml(), t.config_id, t.runs) for t in p.tasks]
    proc = ctx.Process(target=_driver, args=(send, os.getpid(), address, workers, tasks, log_path, runtime_env),
                       daemon=True, name="acrolearn-ray-driver")
    with sigint_ignored():
        proc.start()
    send.close()
    mine = _code()
    info: dict = {}
    where = address or "a local Ray instance"
    ok = False
    try:
        while True:
            if not recv.poll(0.25):
                if proc.is_alive() or recv.poll(0):
                    continue
                break
            try:
                msg = recv.recv()
            except EOFError:
                break
            if msg[0] == "result":
                _, cid, results, node, theirs = msg
                if tuple(theirs) != tuple(mine):
                    raise BackendError(f"--backend ray: a worker on node {node[:12]} runs acrolearn {theirs[0]} "
                                       f"({theirs[1]}), this runner {mine[0]} ({mine[1]}); ship this version to the "
                                       "workers with --runtime-env (docs/studies.md)")
                commit(cid, results, f"ray:{node}")
            elif msg[0] == "started":
                info.update(msg[1])
            elif msg[0] == "failed":
                raise BackendError(msg[1])
            elif msg[0] == "done":
                ok = True
                break
        if not ok:
            proc.join(2)
            raise BackendError(f"--backend ray: lost the Ray cluster at {where} "
                               f"({_reason(log_path, proc.exitcode)}; Ray's log: {log_path})")
    finally:
        _stop(proc, ok)
        recv.close()
        if ok or not os.path.getsize(log_path):
            with contextlib.suppress(OSError):
                os.unlink(log_path)
    return info


__all__ = ["execute_ray", "probe", "RETRIES"]
