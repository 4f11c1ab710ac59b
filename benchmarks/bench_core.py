"""Core speed benchmark: agent steps per second, policy iteration, profile.

    python benchmarks/bench_core.py            # about 2 minutes on the 2-core dev machine
    python benchmarks/bench_core.py --full     # adds the 10-run ICO at full length (CLI)
    python benchmarks/bench_core.py --pi-physical 300   # only: policy iteration under the physical actuator

Wall-clock rates depend on what else runs on the machine; ``steps_per_cpu_second``
(CPU time of the benchmark's own processes) does much less.

Writes benchmarks/results/core.json and prints a table.  Numbers are machine-specific;
the README quotes the ones measured on the project's 2-core reference machine.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def bench_engine(episodes: int, batch: int) -> dict:
    from acrolearn.config.presets import load_preset
    from acrolearn.learning.train import train_batch

    warm = load_preset("ico", {"run.episodes": 2, "run.episode_seconds": 5.0})
    train_batch(warm, list(range(batch)))  # compile / load the cache
    cfg = load_preset("ico", {"run.episodes": episodes})
    c0 = time.process_time()
    t0 = time.perf_counter()
    res = train_batch(cfg, list(range(batch)))
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    steps = sum(r.steps for r in res)
    kern = res[0].kernel_seconds * batch
    merge = sum(r.merge_seconds for r in res)
    pi = sum(r.pi_seconds for r in res)
    return {
        "runs_batched": batch,
        "episodes": episodes,
        "steps": steps,
        "wall_seconds": wall,
        "steps_per_second_per_core": steps / wall,
        "steps_per_cpu_second": steps / cpu,  # insensitive to other processes on the machine
        "kernel_steps_per_second": steps / kern,
        "share_kernel": kern / wall,
        "share_model_update": merge / wall,
        "share_policy_iteration": pi / wall,
        "pi_ms_per_episode_end": pi / (episodes * batch) * 1e3,
    }


def bench_cold_pi(repeats: int = 15) -> dict:
    """Policy iteration from v = 0, policy = 0 on the model of 20 ICO / case-6 episodes.

    Every repetition starts from a fresh copy of the counts (no factorisation kept from
    the one before); the machine is shared, so the median and the minimum are reported.
    """
    from acrolearn.config.presets import load_preset
    from acrolearn.learning.model import TabularModel
    from acrolearn.learning.train import train_run

    out = {}
    for name in ("ico", "case6"):
        cfg = load_preset(name, {"run.episodes": 20})
        src = train_run(cfg, 0).model
        arrs = {k: v.copy() for k, v in src.arrays().items()}

        def fresh(src=src, arrs=arrs):
            m = TabularModel.from_arrays(src.n_states, src.n_actions, arrs, order=src.order)
            m.v[:] = 0.0
            m.policy[:] = 0
            return m

        times, cpu, iters, one = [], [], [], []
        for _ in range(repeats):
            m = fresh()
            c0 = time.process_time()
            t0 = time.perf_counter()
            info = m.policy_iteration(cfg.learner.gamma, "exact")
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            iters.append(info["iterations"])
            m = fresh()
            t0 = time.perf_counter()
            m.evaluate(cfg.learner.gamma, "exact")
            one.append(time.perf_counter() - t0)
        out[name] = {"n_states": cfg.grid.grid_states, "cold_pi_ms_median": float(np.median(times) * 1e3),
                     "cold_pi_ms_min": float(np.min(times) * 1e3),
                     "cold_pi_cpu_ms_median": float(np.median(cpu) * 1e3), "iterations": int(np.median(iters)),
                     "one_exact_evaluation_ms": float(np.median(one) * 1e3)}
    return out


def bench_pi_physical(episodes: int, repeats: int = 7) -> dict:
    """Where policy iteration's time goes under the physical actuator at 7201 states (case 6).

    One run of ``episodes`` episodes (the SuperLU factorisations and certified rounds it
    needed, policy iteration's share of its time), then on its final model: the band the
    band LU would need (in the solver's order and after reverse Cuthill-McKee), and SuperLU's
    factorisation with COLAMD, with COLAMD's ordering given again (the factors are the same,
    the ordering's own cost spared) and in the natural order, against one solve; the same in
    single precision, a solve with several right-hand sides at once, and UMFPACK's
    factorisation where kvxopt is installed (not a dependency of acrolearn).  CPU medians.

    ``evaluation_floor_ms``: what an episode's first round (the old policy on the new
    counts) costs at least, the cheaper of a factorisation with the ordering given and the
    run's mean GMRES steps per certified round times one solve; ``pi_share_floor`` sets it
    against the run's episode loop and model update per episode.
    """
    from scipy.sparse.csgraph import reverse_cuthill_mckee
    from scipy.sparse.linalg import splu

    from acrolearn.config.presets import load_preset
    from acrolearn.learning.banded import band_extent
    from acrolearn.learning.sparse import system
    from acrolearn.learning.train import train_batch

    cfg = load_preset("case6", {"run.episodes": episodes, "actuator.model": "physical"})
    r = train_batch(cfg, [0])[0]
    m = r.model
    slu = m._slu
    busy = r.kernel_seconds + r.merge_seconds + r.pi_seconds
    at, b = system(m, cfg.learner.gamma, m.policy)

    def cpu_ms(f):
        ts = []
        for _ in range(repeats):
            c0 = time.process_time()
            out = f()
            ts.append(time.process_time() - c0)
        return float(np.median(ts) * 1e3), out

    colamd_ms, lu = cpu_ms(lambda: splu(at, permc_spec="COLAMD"))
    rows = np.argsort(lu.perm_c)
    given_ms, lu2 = cpu_ms(lambda: splu(at[:, rows], permc_spec="NATURAL"))
    natural_ms, lu3 = cpu_ms(lambda: splu(at, permc_spec="NATURAL"))
    solve_ms, _ = cpu_ms(lambda: lu.solve(b, trans="T"))
    kl, ku = band_extent(m.succ, m.nk, m.nsa, m.policy, m.n_actions, m.order, m.border)
    sym = (at + at.T).tocsr()
    p = reverse_cuthill_mckee(sym, symmetric_mode=True)
    coo = sym[p][:, p].tocoo()
    rcm = int(np.abs(coo.row - coo.col).max())
    tried = int(np.count_nonzero(m.nsa[np.arange(m.n_states) * m.n_actions + m.policy]))
    f32_ms, _ = cpu_ms(lambda: splu(at[:, rows].astype(np.float32), permc_spec="NATURAL"))
    multi = {}
    for k in (1, 16, 64):
        rhs = np.asfortranarray(np.random.default_rng(k).standard_normal((m.n_states, k)))
        multi[str(k)] = cpu_ms(lambda rhs=rhs: lu.solve(rhs, trans="T"))[0] / k
    try:
        from kvxopt import spmatrix, umfpack

        a = at.T.tocoo()
        ka = spmatrix(a.data.tolist(), a.row.tolist(), a.col.tolist(), size=a.shape)
        sym_ms, fs = cpu_ms(lambda: umfpack.symbolic(ka))
        umf = {"symbolic_ms": sym_ms, "numeric_ms": cpu_ms(lambda: umfpack.numeric(ka, fs))[0]}
    except ImportError:
        umf = "kvxopt not installed"
    steps = slu.steps / max(slu.certified + slu.failed, 1)
    floor = min(given_ms, steps * solve_ms)
    loop = (r.kernel_seconds + r.merge_seconds) / episodes * 1e3
    return {"episodes": episodes, "n_states": m.n_states, "states_with_tried_policy_action": tried,
            "nnz_A": int(at.nnz), "superlu_factorisations_per_episode": slu.factorisations / episodes,
            "certified_rounds_per_episode": slu.certified / episodes,
            "pi_iterations_per_episode": float(np.mean(r.episodes["pi_iterations"])),
            "pi_share_of_worker_time": r.pi_seconds / busy,
            "band_kl_ku_solver_order": [int(kl), int(ku)], "band_rcm_half_width": rcm,
            "superlu_colamd_ms": colamd_ms, "superlu_given_colamd_order_ms": given_ms,
            "superlu_natural_ms": natural_ms, "solve_ms": solve_ms,
            "factor_nnz_colamd": int(lu.nnz), "factor_nnz_given_order": int(lu2.nnz),
            "factor_nnz_natural": int(lu3.nnz), "superlu_given_order_float32_ms": f32_ms,
            "solve_ms_per_rhs": multi, "umfpack": umf,
            "carried_rounds_per_episode": slu.carried / episodes, "failed_rounds_per_episode": slu.failed / episodes,
            "gmres_steps_per_round": steps, "loop_and_update_ms_per_episode": loop,
            "evaluation_floor_ms": floor, "pi_share_floor": floor / (floor + loop)}


def bench_gymnasium(n: int = 200_000) -> dict:
    try:
        import gymnasium as gym
    except ImportError:
        return {"available": False}
    env = gym.make("Acrobot-v1")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = rng.integers(0, 3, n)
    t0 = time.perf_counter()
    for a in acts:
        _, _, term, trunc, _ = env.step(int(a))
        if term or trunc:
            env.reset()
    wall = time.perf_counter() - t0
    return {"available": True, "steps_per_second": n / wall}


def bench_full_ico() -> dict:
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    p = subprocess.run([sys.executable, "-m", "acrolearn.cli", "train", "--preset", "ico", "--runs", "10",
                        "--json", "--quiet"], capture_output=True, text=True, check=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = json.loads(p.stdout)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    out["cpu_seconds_all_processes"] = cpu
    out["steps_per_cpu_second"] = out["steps"] / cpu  # per core, start-up and the parent included
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--batch", type=int, default=5)
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--pi-physical", type=int, metavar="EPISODES",
                    help="only where policy iteration's time goes under the physical actuator (case 6, this many "
                         "episodes): benchmarks/results/pi-physical.json")
    args = ap.parse_args()
    from acrolearn.provenance import provenance

    if args.pi_physical:
        load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
        res = {**provenance(), "load_before": load, **bench_pi_physical(args.pi_physical)}
        out = Path(__file__).parent / "results" / "pi-physical.json"
        out.write_text(json.dumps(res, indent=2) + "\n")
        print(json.dumps(res, indent=2))
        return

    res = {**provenance(), "engine": bench_engine(args.episodes, args.batch), "cold_pi": bench_cold_pi(),
           "gymnasium_acrobot_v1": bench_gymnasium()}
    g = res["gymnasium_acrobot_v1"]
    if g.get("available"):
        res["ratio_vs_gymnasium_step"] = res["engine"]["steps_per_second_per_core"] / g["steps_per_second"]
    if args.full:
        res["ico_10_runs"] = bench_full_ico()
    out = Path(__file__).parent / "results" / "core.json"
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
