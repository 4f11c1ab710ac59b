"""Training: runs of many episodes, many runs in parallel, on the compiled episode kernel.

:func:`train_batch` drives runs stepped together in one process: the episodes
(:func:`acrolearn.learning.kernel.run_steps`, in pieces of ``CHUNK`` steps), the model
update and the learner's episode-end policy iteration; :func:`train` runs many independent
runs on all cores.  A run depends only on its configuration and its seed
(``run.seed + run index``): its learning curve is bit-identical whatever is batched beside
it and however many workers run.
"""

from __future__ import annotations

import contextlib
import copy
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from acrolearn._parallel import default_workers  # the one worker count (also imported from here)
from acrolearn.config.schema import Config
from acrolearn.dynamics.actuators import USTART
from acrolearn.learning.domain import DRAW_COLUMNS, Domains
from acrolearn.learning.forgetting import forget_factor
from acrolearn.learning.kernel import (
    CHUNK,
    REC_FIELDS,
    ST_EXITS,
    ST_EXPLORED,
    ST_MAX_E,
    ST_SUM_ABS_OM,
    ST_SUM_E,
    ST_SUM_E_AFTER,
    ST_SUM_R,
    ST_SUM_R_AFTER,
    ST_SUM_R_BEFORE,
    ST_TRAVEL,
    STATE_SIZE,
    STATS_SIZE,
    Compiled,
    run_steps,
)
from acrolearn.learning.model import TabularModel
from acrolearn.mdp.grid import solver_order, wrap_angle
from acrolearn.mdp.rewards import ABSORBING, AFTER_STEP, START_TH, TERM_MODEL

EPISODE_COLUMNS = (
    "episode", "mean_reward", "mean_energy", "grid_exits", "mean_reward_after", "mean_reward_before",
    "mean_energy_after", "mean_abs_thetad", "max_energy", "elbow_travel", "explored",
    "pi_iterations", "pi_seconds", "episode_seconds_wall",
)


@dataclass
class RunResult:
    """What one run produced: per-episode metrics, the final model, recordings, timings."""

    run: int
    seed: int
    episodes: dict[str, np.ndarray]
    model: TabularModel
    recordings: dict[int, np.ndarray] = field(default_factory=dict)
    wall_seconds: float = 0.0
    kernel_seconds: float = 0.0
    merge_seconds: float = 0.0
    pi_seconds: float = 0.0
    steps: int = 0
    rng_state: dict | None = None  # the run's generator after its last episode (training goes on from it)

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.wall_seconds if self.wall_seconds > 0 else float("nan")


def _recorded(cfg: Config) -> set[int]:
    n = cfg.run.episodes
    out = set()
    for e in cfg.run.record_episodes:
        k = e if e > 0 else n + 1 + e
        if 1 <= k <= n:
            out.add(k)
    return out


def train_batch(cfg: Config, runs: list[int], progress=None, resume: list[RunResult] | None = None
                ) -> list[RunResult]:
    """Train the runs ``runs`` of ``cfg`` from scratch, stepped together in one process.

    Run r uses the generator ``np.random.default_rng(cfg.run.seed + r)`` and nothing else
    random, so its results do not depend on which runs share the batch.

    ``resume``: one earlier result per run (all after the same number of episodes, E0): training
    goes on from a copy of its model and generator on ``cfg`` (which may be another plant),
    for ``cfg.run.episodes`` more episodes numbered E0 + 1 ...; the exploration schedule goes on
    from episode E0.  Without a change, E0 + E episodes in two parts equal E0 + E in one.
    """
    t_start = time.perf_counter()
    runs = list(runs)
    B = len(runs)
    c = Compiled.from_config(cfg)
    n_actions = len(c.actions)
    n_steps = c.n_steps
    rngs = [np.random.default_rng(cfg.run.seed + r) for r in runs]
    le = cfg.learner
    # the exact solver's band ordering is the grid's; an encoded state space has no such band
    order = solver_order(cfg.grid.n_theta, cfg.grid.n_thetad) if c.n_states == cfg.grid.grid_states else None
    forget = forget_factor(le.forget_episodes)  # counts that forget (learner.forget_episodes; 1: never)
    e0 = 0
    if resume is None:
        models = [TabularModel(c.n_states, n_actions, le.successor_slots, order, weighted=forget < 1.0)
                  for _ in runs]
    else:
        models, e0 = _resumed(resume, runs, rngs, c.n_states, n_actions, forget < 1.0)
    gamma_decision = le.gamma ** le.hold_steps  # one transition = hold_steps control steps
    ntr = [np.zeros(B, dtype=np.int64) for _ in range(2)]
    policies = np.zeros((B, c.n_states), dtype=np.int64)
    for b, model in enumerate(models):  # the greedy policy of a resumed model (zeros from scratch)
        policies[b] = model.policy
    # an episode runs in pieces of CHUNK steps, each merged into the counts after the next
    # one has run (two log buffers), so that the logs stay in the cache
    C = min(CHUNK, n_steps)
    logs = [(np.empty((B, C), dtype=np.int64), np.empty((B, C), dtype=np.int64),
             np.empty((B, C), dtype=np.int64), np.empty((B, C), dtype=np.float64)) for _ in range(2)]
    raw = np.empty((B, (C + 1) // 2), dtype=np.uint64)
    rec_every = cfg.run.record_every
    rec_buf = np.empty((B, n_steps // rec_every + 1, len(REC_FIELDS)))
    empty_rec = np.empty((B, 0, len(REC_FIELDS)))
    stats = np.zeros((B, STATS_SIZE))
    states = np.zeros((B, STATE_SIZE))
    record = _recorded(cfg)
    restart = bool(c.T[TERM_MODEL] != ABSORBING)
    terminal = c.n_states - 1  # the encoded terminal state (the grid's for the paper learner)
    E = cfg.run.episodes
    cols = [{k: np.zeros(E) for k in EPISODE_COLUMNS} for _ in runs]
    recordings: list[dict[int, np.ndarray]] = [{} for _ in runs]
    kern = 0.0
    merge_t = np.zeros(B)
    pi_t = np.zeros(B)
    n_after = max(n_steps - int(c.T[AFTER_STEP]), 0)
    dom = Domains(cfg, runs, e0)  # domain randomisation (off: the nominal plant, one kernel call per piece)
    if dom.on:
        for col in cols:
            col.update({k: np.zeros(E) for k in DRAW_COLUMNS})
    nb = n_steps - n_after

    def merge_piece(logs_k, n, nxt):
        """Merge a piece of n[b] transitions into every run's counts; nxt: the states logged next."""
        ls, la, ls2, lr = logs_k
        out = np.empty(B)
        for b, model in enumerate(models):
            ta = time.perf_counter()
            model.merge(ls[b], la[b], ls2[b], lr[b], int(n[b]), terminal, restart, -1 if nxt is None else int(nxt[b]))
            out[b] = time.perf_counter() - ta
        return out

    for ep in range(E):
        for b, rng in enumerate(rngs):
            th0 = (2.0 * rng.random() - 1.0) * c.T[START_TH]
            states[b] = 0.0
            states[b, :5] = (wrap_angle(th0), 0.0, c.A[USTART], 0.0, c.A[USTART])
            states[b, 10] = 1.0
        if dom.on:
            for b, d in enumerate(dom.start_episode(states)):
                for k, v in zip(DRAW_COLUMNS, (d.m2, d.d1, d.servo_speed, d.delay_steps), strict=True):
                    cols[b][k][ep] = v
        stats[:] = 0.0
        stats[:, ST_MAX_E] = -1e300
        rec_on = (ep + 1) in record
        eps = le.epsilon_at(e0 + ep)
        nrec = 0
        ep_kern = 0.0
        ep_merge = np.zeros(B)
        pending = None  # (log buffers, length) of the piece waiting to be merged
        for k, p0 in enumerate(range(0, n_steps, C)):
            p1 = min(p0 + C, n_steps)
            tk = time.perf_counter()
            nr = (p1 - p0 + 1) // 2
            for b, rng in enumerate(rngs):
                raw[b, :nr] = rng.bit_generator.random_raw(nr)
            cur = logs[k % 2]
            n_cur = ntr[k % 2]
            if dom.on:
                nrec = dom.run_steps(c, policies, eps, states, raw, p0, p1, cur, rec_every if rec_on else 0,
                                     rec_buf if rec_on else empty_rec, nrec, stats, le.gamma, n_steps, n_cur)
            else:
                nrec = run_steps(c.P, c.A, c.G, c.T, c.actions, policies, eps, states, raw, p0, p1,
                                 *cur, rec_every if rec_on else 0, rec_buf if rec_on else empty_rec, nrec, stats,
                                 c.E, le.gamma, n_steps, n_cur)
            ep_kern += time.perf_counter() - tk
            if pending is not None:
                ep_merge += merge_piece(pending[0], pending[1], cur[0][:, 0])
            pending = (cur, n_cur)
        ep_merge += merge_piece(pending[0], pending[1], None)
        kern += ep_kern
        for b, model in enumerate(models):
            ta = time.perf_counter()
            if rec_on:
                recordings[b][ep + 1] = rec_buf[b, :nrec].copy()
            if forget < 1.0:
                model.forget(forget)
            tb = time.perf_counter()
            pi = model.policy_iteration(gamma_decision, le.evaluation, le.tol, le.max_policy_iterations,
                                        exact_at_end=ep == E - 1)  # the values are kept after the last
            policies[b] = model.policy
            tc = time.perf_counter()
            merge_t[b] += ep_merge[b] + (tb - ta)
            pi_t[b] += tc - tb
            st = stats[b]
            col = cols[b]
            col["episode"][ep] = e0 + ep + 1
            col["mean_reward"][ep] = st[ST_SUM_R] / n_steps
            col["mean_energy"][ep] = st[ST_SUM_E] / n_steps
            col["grid_exits"][ep] = st[ST_EXITS]
            col["mean_reward_after"][ep] = st[ST_SUM_R_AFTER] / n_after if n_after else math.nan
            col["mean_reward_before"][ep] = st[ST_SUM_R_BEFORE] / nb if nb else math.nan
            col["mean_energy_after"][ep] = st[ST_SUM_E_AFTER] / n_after if n_after else math.nan
            col["mean_abs_thetad"][ep] = st[ST_SUM_ABS_OM] / n_steps
            col["max_energy"][ep] = st[ST_MAX_E]
            col["elbow_travel"][ep] = st[ST_TRAVEL]
            col["explored"][ep] = st[ST_EXPLORED]
            col["pi_iterations"][ep] = pi["iterations"]
            col["pi_seconds"][ep] = pi["seconds"]
            col["episode_seconds_wall"][ep] = ep_kern / B + ep_merge[b] + (tc - ta)
        if progress is not None:
            for r in runs:
                progress(r, ep + 1)
    wall = time.perf_counter() - t_start
    out = []
    for b, r in enumerate(runs):
        out.append(RunResult(run=r, seed=cfg.run.seed + r, episodes=cols[b], model=models[b],
                             recordings=recordings[b], wall_seconds=wall / B, kernel_seconds=kern / B,
                             merge_seconds=float(merge_t[b]), pi_seconds=float(pi_t[b]), steps=E * n_steps,
                             rng_state=rngs[b].bit_generator.state))
    return out


def _resumed(resume, runs, rngs, n_states, n_actions, weighted):
    """The models (copies) and generators of ``resume`` for ``runs``, and the episodes they have done."""
    if len(resume) != len(runs) or any(r.run != k for r, k in zip(resume, runs, strict=True)):
        raise ValueError("resume: one earlier result per run, in the order of runs")
    done = {len(r.episodes["episode"]) for r in resume}
    if len(done) != 1 or any(r.rng_state is None for r in resume):
        raise ValueError("resume: every run must have done the same number of episodes and carry its generator")
    models = []
    for res, rng in zip(resume, rngs, strict=True):
        m = res.model
        if (m.n_states, m.n_actions, m.weighted) != (n_states, n_actions, weighted):
            raise ValueError(f"resume: a model of {m.n_states} x {m.n_actions} states x actions "
                             f"({'forgetting' if m.weighted else 'integer'} counts) does not fit this config")
        models.append(copy.deepcopy(m))
        rng.bit_generator.state = res.rng_state
    return models, done.pop()


def train_run(cfg: Config, run: int = 0, progress=None) -> RunResult:
    """Train run ``run`` of ``cfg`` alone (seed = run.seed + run)."""
    return train_batch(cfg, [run], progress)[0]


# ----------------------------------------------------------------------------- parallel
_QUEUE = None


def _worker_init(queue):
    global _QUEUE
    _QUEUE = queue


def _worker_run(cfg_toml: str, runs: list[int], resume=None) -> list[RunResult]:
    cfg = Config.from_toml(cfg_toml)

    def report(r, ep):
        if _QUEUE is not None:
            _QUEUE.put((r, ep))

    return train_batch(cfg, runs, progress=report, resume=resume)


def batches(runs: list[int], workers: int, max_batch: int = 8) -> list[list[int]]:
    """Split runs into at least ``workers`` batches of at most ``max_batch`` runs."""
    n = max(workers, -(-len(runs) // max_batch))
    n = min(n, len(runs)) or 1
    return [runs[i::n] for i in range(n)]


def train(cfg: Config, runs: list[int] | None = None, workers: int | None = None, progress=None,
          max_batch: int = 8, resume: list[RunResult] | None = None) -> list[RunResult]:
    """Train the runs ``runs`` (default ``range(cfg.run.runs)``) of ``cfg`` on ``workers`` processes.

    Runs are stepped together in batches of up to ``max_batch`` per process (a run's
    results do not depend on its batch).  ``progress(run, episodes_done)`` is called in
    this process as episodes finish.  Results come back ordered by run index.  ``resume``:
    the earlier results of these runs to go on from (see :func:`train_batch`).
    """
    runs = list(range(cfg.run.runs)) if runs is None else list(runs)
    workers = min(default_workers() if workers is None else workers, len(runs)) or 1
    groups = batches(runs, workers, max_batch)
    earlier = {} if resume is None else {r.run: r for r in resume}
    if resume is not None and set(earlier) != set(runs):
        raise ValueError("resume: one earlier result per run")

    def part(g):  # the earlier results of the runs of group g
        return None if resume is None else [earlier[r] for r in g]

    if workers == 1:
        results = {}
        for g in groups:
            for res in train_batch(cfg, g, progress=progress, resume=part(g)):
                results[res.run] = res
        return [results[r] for r in runs]
    from acrolearn._parallel import context, pool, sigint_ignored

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")
    with sigint_ignored():  # the manager and the workers start with Ctrl-C deferred: it reaches this process
        manager = context().Manager() if progress is not None else None
    q = manager.Queue() if manager is not None else None
    text = cfg.to_toml()
    results: dict[int, RunResult] = {}
    try:
        with pool(workers, _worker_init, (q,)) as ex:  # an interrupt kills the workers at once
            with sigint_ignored():
                pending = {ex.submit(_worker_run, text, g, part(g)) for g in groups}
            _wait_all(pending, results, q, progress)
    finally:
        if manager is not None:
            with contextlib.suppress(Exception):
                manager.shutdown()
    return [results[r] for r in runs]


def _wait_all(pending, results, q, progress):
    """Collect the batches' results as they finish, forwarding the workers' progress."""
    import queue as _q
    from concurrent.futures import FIRST_COMPLETED, wait

    while pending:
        done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
        for f in done:
            for res in f.result():
                results[res.run] = res
        if q is not None:
            while True:
                try:
                    r, ep = q.get_nowait()
                except _q.Empty:
                    break
                progress(r, ep)
