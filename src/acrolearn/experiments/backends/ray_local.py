"""A Ray cluster of several nodes on this machine, to try the Ray backend, test it and time it.

Each node is started by ``ray start`` (the head with ``--head``, the others with
``--address``) in a session of its own, so that a node's daemons (raylet and agents; the
GCS too on the head) form one process group; the raylet's worker processes, in sessions of
their own, are its descendants.  :meth:`kill_node` kills one node's processes the way a lost
machine goes, :meth:`stop` kills them all.  Each node has its
own temporary folder (short, under the system's: Ray's socket paths must stay under 108
bytes) and the ports are picked free.  This is a real cluster, never Ray's local mode::

    with LocalCluster(nodes=2, cpus=1) as c:
        ...  # acrolearn study run mass --backend ray --address c.address
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalCluster:
    """``nodes`` Ray nodes of ``cpus`` CPUs each on this machine (see the module's docstring)."""

    def __init__(self, nodes: int = 2, cpus: int = 1, env: dict | None = None, start_timeout: float = 120.0):
        self.n, self.cpus, self.start_timeout = nodes, cpus, start_timeout
        self.env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", **(env or {})}
        self.root = Path(tempfile.mkdtemp(prefix="arl-ray-", dir="/tmp" if os.path.isdir("/tmp") else None))
        self.port = _free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.pgids: list[int] = []
        self._ray = str(Path(sys.executable).with_name("ray"))
        if not os.path.exists(self._ray):
            self._ray = "ray"

    def _start_node(self, i: int):
        common = ["--num-cpus", str(self.cpus), "--temp-dir", str(self.root / f"n{i}"), "--disable-usage-stats",
                  "--dashboard-agent-listen-port", str(_free_port()), "--metrics-export-port", str(_free_port())]
        if i == 0:
            args = ["--head", "--port", str(self.port), "--include-dashboard", "false",
                    "--dashboard-port", str(_free_port()), *common]
        else:
            args = ["--address", self.address, *common]
        log = open(self.root / f"start-n{i}.log", "w")
        with log:
            proc = subprocess.Popen([self._ray, "start", *args], env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True)
            self.pgids.append(proc.pid)  # its own session: pid = process group of every process of the node
            try:
                code = proc.wait(self.start_timeout)
            except subprocess.TimeoutExpired:
                code = None
        if code != 0:
            raise RuntimeError(f"ray start of node {i} failed ({'timed out' if code is None else f'exit {code}'}): "
                               + (self.root / f"start-n{i}.log").read_text()[-600:])

    def start(self) -> LocalCluster:
        try:
            for i in range(self.n):
                self._start_node(i)
            self.wait_for_nodes(self.n)
        except BaseException:
            self.stop()
            raise
        return self

    def alive_nodes(self) -> list[dict]:
        """The alive nodes, as ``ray.nodes()`` gives them (from a short-lived driver in a child process)."""
        import json

        code = (f"import json, ray; ray.init(address={self.address!r}, include_dashboard=False, "
                "log_to_driver=False, configure_logging=False); print(json.dumps([{'NodeID': n['NodeID'], 'head': "
                "'node:__internal_head__' in n['Resources']} for n in ray.nodes() if n['Alive']]))")
        r = subprocess.run([sys.executable, "-c", code], env=self.env, capture_output=True, text=True, timeout=120)
        if r.returncode:
            raise RuntimeError(f"cannot ask the cluster at {self.address} for its nodes: {r.stderr[-400:]}")
        return json.loads(r.stdout.strip().splitlines()[-1])

    def wait_for_nodes(self, n: int, timeout: float = 60.0) -> list[dict]:
        t_end = time.monotonic() + timeout
        while True:
            nodes = self.alive_nodes()
            if len(nodes) >= n:
                return nodes
            if time.monotonic() > t_end:
                raise RuntimeError(f"{len(nodes)} of {n} Ray nodes alive at {self.address} after {timeout:g} s")
            time.sleep(1.0)

    def node_pids(self, i: int) -> list[int]:
        """The processes of node ``i``: its process group and their descendants (the raylet starts its
        worker processes in sessions of their own)."""
        parent, group = {}, {}
        for d in os.listdir("/proc"):
            if d.isdigit():
                with contextlib.suppress(OSError, ValueError, IndexError):
                    with open(f"/proc/{d}/stat") as f:
                        fields = f.read().rsplit(")", 1)[1].split()
                    parent[int(d)], group[int(d)] = int(fields[1]), int(fields[2])
        out = {pid for pid, g in group.items() if g == self.pgids[i]}
        grown = True
        while grown:
            more = {pid for pid, pp in parent.items() if pp in out and pid not in out}
            out |= more
            grown = bool(more)
        return sorted(out)

    def task_running(self, i: int) -> bool:
        """Whether a worker process of node ``i`` is executing a task (its title is ``ray::_ray_task``)."""
        for pid in self.node_pids(i):
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    if f.read().startswith(b"ray::_ray_task"):
                        return True
            except OSError:
                pass
        return False

    def kill_node(self, i: int):
        """SIGKILL every process of node ``i`` (0: the head, with the GCS), the way a lost machine goes."""
        pids = self.node_pids(i)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.pgids[i], signal.SIGKILL)
        for pid in pids:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)

    def stop(self):
        """Kill every node and remove the temporary folders."""
        for i in range(len(self.pgids)):
            self.kill_node(i)
        t_end = time.monotonic() + 10
        while any(self.node_pids(i) for i in range(len(self.pgids))) and time.monotonic() < t_end:
            time.sleep(0.1)
        shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> LocalCluster:
        return self.start()

    def __exit__(self, *exc):
        self.stop()


__all__ = ["LocalCluster"]
