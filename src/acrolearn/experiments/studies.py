"""The paper's simulation studies and a resumable runner that records them in the store.

A study (``presets/studies.toml``) is a list of presets, one per row of a paper table,
each trained for ``runs`` independent runs under one actuator model.  The runner asks the
store which runs are missing, trains only those, on local processes or a Ray cluster
(:mod:`acrolearn.experiments.backends`), and commits each finished run in one transaction,
so a runner stopped at any moment (SIGINT, SIGKILL, a full disk) and started again
finishes only what is missing and ends with the same database as an uninterrupted run.
"""

from __future__ import annotations

import time
import tomllib
from dataclasses import dataclass, field
from importlib import resources

from acrolearn._parallel import resolve_workers
from acrolearn.config.errors import ConfigError
from acrolearn.config.presets import load_preset
from acrolearn.config.schema import Config
from acrolearn.experiments.backends import BackendError
from acrolearn.experiments.backends.local import execute_local, execute_serial
from acrolearn.experiments.backends.ray import execute_ray
from acrolearn.store import Store, config_id

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class Study:
    name: str
    title: str
    configs: tuple[str, ...]
    groups: dict[str, tuple[str, ...]] = field(default_factory=dict)
    paper: bool = True  # one of the paper's tables (run by `reproduce simulation`)


def list_studies(paper_only: bool = False) -> dict[str, Study]:
    """The studies of ``presets/studies.toml``; ``paper_only``: just the paper's tables."""
    data = tomllib.loads((resources.files("acrolearn.config") / "presets" / "studies.toml").read_text())
    out = {}
    for name, t in data.get("study", {}).items():
        out[name] = Study(name=name, title=t["title"], configs=tuple(t["configs"]),
                          groups={k: tuple(v) for k, v in t.get("groups", {}).items()},
                          paper=bool(t.get("paper", True)))
    return {k: v for k, v in out.items() if v.paper or not paper_only}


def get_study(name: str) -> Study:
    studies = list_studies()
    if name not in studies:
        raise ConfigError(f"study: unknown study {name!r}; allowed: {', '.join(studies)}")
    return studies[name]


def study_members(study: Study, actuator: str, runs: int, overrides: dict | None = None) -> list[tuple[str, Config]]:
    """(label, config) of every configuration of a study under ``actuator``."""
    for k, opt in (("actuator.model", "--actuator"), ("run.runs", "--runs")):  # the study is registered by them
        if k in (overrides or {}):
            raise ConfigError(f"--set {k}: a study takes it from {opt}; give {opt} instead")
    ov = {"actuator.model": actuator, "run.runs": runs, **(overrides or {})}
    return [(label, load_preset(label, ov)) for label in study.configs]


# ----------------------------------------------------------------------------- planning
@dataclass
class Task:
    config_id: str
    label: str
    cfg: Config
    runs: list[int]

    @property
    def cost(self) -> float:
        """Rough seconds on one core: agent steps plus episode-end policy iterations."""
        c = self.cfg
        steps = c.run.episodes * c.run.steps_per_episode * len(self.runs)
        pi = c.run.episodes * len(self.runs) * 2e-6 * c.grid.grid_states ** 1.3 * len(c.actuator.actions)
        return steps / 4e6 + pi


@dataclass
class Plan:
    studies: list[tuple[Study, list[tuple[str, str]]]]  # (study, [(label, config_id)])
    configs: dict[str, tuple[str, Config]]  # config_id -> (label, cfg)
    tasks: list[Task]
    runs_total: int
    runs_done: int


def plan(store: Store, names: list[str], actuator: str, runs: int, overrides: dict | None = None,
         max_batch: int = 5, workers: int = 1) -> Plan:
    """Register the studies in the store and list the runs still missing, as batched tasks.

    A configuration shared by several studies (the ICO) appears once.  Runs of one
    configuration are batched (stepped together in one process: faster, and a run's
    result does not depend on its batch); tasks are ordered longest first.
    """
    if runs < 1:
        raise ConfigError(f"--runs: must be >= 1, got {runs}")
    studies = []
    configs: dict[str, tuple[str, Config]] = {}
    for name in names:
        st = get_study(name)
        members = study_members(st, actuator, runs, overrides)
        cids = store.register_study(st.name, actuator, st.title, runs, members)
        studies.append((st, [(lab, cid) for (lab, _), cid in zip(members, cids, strict=True)]))
        for (lab, cfg), cid in zip(members, cids, strict=True):
            configs.setdefault(cid, (lab, cfg))
    tasks = []
    total = done = 0
    missing_by: dict[str, list[int]] = {}
    for cid in configs:
        have = store.done_runs(cid)
        missing = [r for r in range(runs) if r not in have]
        total += runs
        done += runs - len(missing)
        if missing:
            missing_by[cid] = missing
    # batches of at most max_batch runs; split further until every worker has a task
    nb = {cid: -(-len(m) // max_batch) for cid, m in missing_by.items()}
    while sum(nb.values()) < workers and any(nb[c] < len(m) for c, m in missing_by.items()):
        c = max((c for c, m in missing_by.items() if nb[c] < len(m)), key=lambda c: len(missing_by[c]) / nb[c])
        nb[c] += 1
    for cid, missing in missing_by.items():
        lab, cfg = configs[cid]
        for i in range(nb[cid]):
            tasks.append(Task(cid, lab, cfg, missing[i::nb[cid]]))
    tasks.sort(key=lambda t: -t.cost)
    return Plan(studies=studies, configs=configs, tasks=tasks, runs_total=total, runs_done=done)


# ----------------------------------------------------------------------------- execution
def execute(store: Store, p: Plan, backend: str = "local", workers: int | None = None,
            address: str | None = None, progress=None, runtime_env: dict | None = None) -> dict:
    """Run the plan's tasks and commit each finished run to the store.

    ``progress(kind, **info)`` is called with kind "episode" (config_id, run, episode; the
    local backend) and "run" (config_id, run).  Returns counts and timings, and with Ray
    ``nodes`` (runs per node id) and ``cluster`` (its nodes and CPUs at the start).
    ``runtime_env``: Ray's runtime environment for the workers (ships acrolearn to them).
    """
    if backend not in BACKENDS:
        raise ConfigError(f"--backend: must be one of {', '.join(BACKENDS)}; got {backend!r}")
    workers = resolve_workers(workers)
    t0 = time.perf_counter()
    stats = {"runs_written": 0, "steps": 0, "write_seconds": 0.0, "kernel_seconds": 0.0,
             "merge_seconds": 0.0, "pi_seconds": 0.0, "nodes": {}}

    def commit(cid, results, where):
        cfg = p.configs[cid][1]
        for res in results:
            tw = time.perf_counter()
            store.write_run(cfg, res, backend=where)
            stats["write_seconds"] += time.perf_counter() - tw
            stats["runs_written"] += 1
            stats["steps"] += res.steps
            stats["kernel_seconds"] += res.kernel_seconds
            stats["merge_seconds"] += res.merge_seconds
            stats["pi_seconds"] += res.pi_seconds
            node = where.removeprefix("ray:")
            if node != where:
                stats["nodes"][node] = stats["nodes"].get(node, 0) + 1
            if progress is not None:
                progress("run", config_id=cid, run=res.run)

    if p.tasks:
        if backend == "ray":
            stats["cluster"] = execute_ray(p, workers, address, commit, progress, runtime_env)
        elif workers == 1:
            execute_serial(p, commit, progress)
        else:
            execute_local(p, workers, commit, progress)
    stats["wall_seconds"] = time.perf_counter() - t0
    return stats


def run_studies(store: Store, names: list[str], actuator: str = "paper", runs: int = 10,
                overrides: dict | None = None, backend: str = "local", workers: int | None = None,
                address: str | None = None, progress=None, max_batch: int = 5,
                runtime_env: dict | None = None) -> tuple[Plan, dict]:
    """Plan and execute: the whole ``study run`` without the command line."""
    workers = resolve_workers(workers)
    pl = plan(store, names, actuator, runs, overrides, max_batch=max_batch, workers=workers)
    stats = execute(store, pl, backend=backend, workers=workers, address=address, progress=progress,
                    runtime_env=runtime_env)
    return pl, stats


__all__ = ["Study", "list_studies", "get_study", "study_members", "plan", "execute", "run_studies", "Task",
           "Plan", "BackendError", "config_id", "BACKENDS"]
