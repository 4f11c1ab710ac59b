"""Policy iteration against brute-force value iteration; the sparse model's bookkeeping."""

import numpy as np
import pytest

from acrolearn._jit import JIT_ENABLED, py_func
from acrolearn.learning.model import TabularModel


def random_model(rng, n_states=30, n_actions=3, untried=0.1):
    m = TabularModel(n_states, n_actions, slots=2)  # small width: forces row growth
    n = 5000
    s = rng.integers(0, n_states, n)
    a = rng.integers(0, n_actions, n)
    s2 = (s + rng.integers(-2, 3, n)) % n_states
    r = -rng.uniform(0, 5, n) - 0.2 * s
    keep = rng.uniform(size=n) > untried
    m.merge(s[keep], a[keep], s2[keep], r[keep], int(keep.sum()), terminal=n_states - 1, restart=False)
    return m


def brute_force(m, gamma, sweeps=200_000):
    v = np.zeros(m.n_states)
    P = np.zeros((m.n_states, m.n_actions, m.n_states))
    R = np.zeros((m.n_states, m.n_actions))
    tried = np.zeros((m.n_states, m.n_actions), bool)
    for s in range(m.n_states):
        for a in range(m.n_actions):
            sa = s * m.n_actions + a
            if m.nsa[sa]:
                tried[s, a] = True
                R[s, a] = m.rsum[sa] / m.nsa[sa]
                for j in range(m.nk[sa]):
                    P[s, a, m.succ[sa, j]] += m.cnt[sa, j] / m.nsa[sa]
    for _ in range(sweeps):
        q = np.where(tried, R + gamma * P @ v, 0.0)
        nv = q.max(axis=1)
        if np.abs(nv - v).max() < 1e-12:
            break
        v = nv
    return v, q


@pytest.mark.parametrize("method", ["exact", "iterative"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_policy_iteration_matches_value_iteration(method, seed):
    rng = np.random.default_rng(seed)
    m = random_model(rng)
    gamma = 0.95
    v_ref, q_ref = brute_force(m, gamma)
    info = m.policy_iteration(gamma, method, tol=1e-10, max_iter=100)
    assert info["iterations"] < 100
    np.testing.assert_allclose(m.v, v_ref, atol=1e-7)
    assert np.all(q_ref[np.arange(m.n_states), m.policy] >= q_ref.max(axis=1) - 1e-7)


def test_untried_pairs_are_optimistic():
    m = TabularModel(3, 2)
    m.merge(np.array([0, 1]), np.array([0, 0]), np.array([1, 2]), np.array([-1.0, -2.0]), 2, terminal=2, restart=False)
    m.policy_iteration(0.9)
    q = m.q(0.9)
    assert q[0, 1] == 0.0 and q[0, 0] < 0
    assert m.policy[0] == 1  # the untried action is preferred


def test_merge_counts_and_growth():
    m = TabularModel(5, 1, slots=1)
    s = np.array([0, 0, 0, 0, 0])
    s2 = np.array([1, 2, 3, 1, 4])
    r = np.array([-1.0, -2.0, -3.0, -4.0, -5.0])
    m.merge(s, np.zeros(5, np.int64), s2, r, 5, terminal=4, restart=False)
    assert m.nk[0] == 4 and m.nsa[0] == 5 and m.rsum[0] == pytest.approx(-15)
    counts = dict(zip(m.succ[0, :4], m.cnt[0, :4], strict=True))
    assert counts == {1: 2, 2: 1, 3: 1, 4: 1}


def test_restart_model_links_terminal_to_restart_state():
    m = TabularModel(4, 2)
    # s=0 --a0--> terminal (3), then the plant restarted in state 1
    m.merge(np.array([0, 1]), np.array([0, 1]), np.array([3, 2]), np.array([-100.0, -1.0]), 2, terminal=3,
            restart=True)
    for a in range(2):
        sa = 3 * 2 + a
        assert m.nsa[sa] == 1 and m.succ[sa, 0] == 1 and m.rsum[sa] == 0.0


def grid_model(rng, n_theta, n_thetad, n_actions=2, n=6000):
    """A random model on a theta x theta_d grid: moves to neighbouring cells, theta wraps,
    leaving theta_d's range goes to the terminal state, which restarts."""
    from acrolearn.mdp.grid import solver_order

    ns = n_theta * n_thetad + 1
    term = ns - 1
    m = TabularModel(ns, n_actions, slots=2, order=solver_order(n_theta, n_thetad))
    it = rng.integers(0, n_theta, n)
    iv = rng.integers(0, n_thetad, n)
    it2 = (it + rng.integers(-1, 2, n)) % n_theta
    iv2 = iv + rng.integers(-1, 2, n)
    s = it * n_thetad + iv
    s2 = np.where((iv2 < 0) | (iv2 >= n_thetad), term, it2 * n_thetad + iv2)
    r = -rng.uniform(0, 5, n) - np.where(s2 == term, 100.0, 0.0)
    a = rng.integers(0, n_actions, n)
    m.merge(s, a, s2, r, n, terminal=term, restart=True)
    return m


def dense_evaluation(m, gamma):
    A = np.eye(m.n_states)
    b = np.zeros(m.n_states)
    for s in range(m.n_states):
        sa = s * m.n_actions + m.policy[s]
        if m.nsa[sa]:
            b[s] = m.rsum[sa] / m.nsa[sa]
            for j in range(m.nk[sa]):
                A[s, m.succ[sa, j]] -= gamma * m.cnt[sa, j] / m.nsa[sa]
    return np.linalg.solve(A, b)


@pytest.mark.parametrize("shape", [(6, 5), (9, 3), (1, 4), (2, 2)])
def test_solver_order_makes_a_narrow_band(shape):
    from acrolearn.mdp.grid import solver_order

    nth, nv = shape
    pos = solver_order(nth, nv)
    assert np.array_equal(np.sort(pos), np.arange(nth * nv + 1)) and pos[-1] == nth * nv
    width = 0
    for it in range(nth):
        for iv in range(nv):
            for dt in (-1, 0, 1):
                for dv in (-1, 0, 1):
                    if 0 <= iv + dv < nv:
                        width = max(width, abs(pos[it * nv + iv] - pos[((it + dt) % nth) * nv + iv + dv]))
    assert width <= min(nth + 2, 2 * nv + 1)


@pytest.mark.parametrize("shape", [(6, 5), (4, 9)])
def test_band_evaluation_matches_a_dense_solve(shape):
    rng = np.random.default_rng(3)
    m = grid_model(rng, *shape)
    m.policy[:] = rng.integers(0, 2, m.n_states)
    gamma = 0.999
    ref = dense_evaluation(m, gamma)
    m.evaluate(gamma, "exact")
    np.testing.assert_allclose(m.v, ref, rtol=1e-10, atol=1e-8)
    # the band kernels themselves, compiled and as plain Python
    from acrolearn.learning import banded as L

    outs = []
    for f in (lambda fn: fn, py_func):
        kl, ku = f(L.band_extent)(m.succ, m.nk, m.nsa, m.policy, m.n_actions, m.order, m.border)
        ku = -(-max(ku, 1) // L.BAND_PAD) * L.BAND_PAD
        n = m.n_states - 1
        w = kl + ku + 1
        ab, prow, rhs, col, row = np.empty(n * w), np.empty(ku), np.empty(n + 1), np.empty(n), np.empty(n)
        e = f(L.band_fill)(m.succ, m.cnt, m.nk, m.nsa, m.rsum, m.policy, gamma, m.n_actions, m.order, m.border,
                           kl, w, ab, rhs, col, row)
        f(L.band_solve)(ab, n, kl, ku, w, prow, rhs, col, row, e)
        outs.append(rhs[m.order])
    np.testing.assert_allclose(outs[0], ref, rtol=1e-10, atol=1e-8)
    np.testing.assert_allclose(outs[1], ref, rtol=1e-10, atol=1e-8)


def test_policy_iteration_on_a_grid_matches_value_iteration():
    rng = np.random.default_rng(5)
    m = grid_model(rng, 5, 4, n_actions=3, n=3000)
    gamma = 0.95
    v_ref, q_ref = brute_force(m, gamma)
    m.policy_iteration(gamma, "exact")
    np.testing.assert_allclose(m.v, v_ref, atol=1e-7)


def test_low_rank_update_matches_a_dense_solve():
    rng = np.random.default_rng(7)
    m = grid_model(rng, 6, 5, n_actions=3)
    gamma = 0.999
    # the band LU keeps its factors; evaluate() takes it when compiled (SuperLU keeps none),
    # so without numba the band path is called directly: it runs as plain Python then
    def band_evaluate():
        if JIT_ENABLED:
            assert m.evaluate(gamma, "exact") == 1
        else:
            assert m._evaluate_band(gamma)

    band_evaluate()  # factorises this policy
    fact = m._fact
    assert fact is not None and fact["max_changed"] >= 2 and np.array_equal(fact["policy"], m.policy)
    base = m.policy.copy()
    for c in (0, 1, 2):
        m.policy[:] = base
        idx = rng.choice(m.n_states, c, replace=False)
        m.policy[idx] = (m.policy[idx] + 1) % 3
        band_evaluate()
        assert m._fact is fact  # reused, not refactorised
        np.testing.assert_allclose(m.v, dense_evaluation(m, gamma), rtol=1e-10, atol=1e-8)
    # a change in more states than the update handles: factorised anew
    m.policy[:] = (base + 1) % 3
    band_evaluate()
    assert m._fact is not fact and np.array_equal(m._fact["policy"], m.policy)
    np.testing.assert_allclose(m.v, dense_evaluation(m, gamma), rtol=1e-10, atol=1e-8)
    # new counts invalidate the factors
    fact = m._fact
    m.merge(np.array([0]), np.array([0]), np.array([1]), np.array([-1.0]), 1, terminal=m.n_states - 1, restart=True)
    band_evaluate()
    assert m._fact is not fact and m._fact["version"] == m._version
    np.testing.assert_allclose(m.v, dense_evaluation(m, gamma), rtol=1e-10, atol=1e-8)


def test_merge_in_pieces_equals_one_merge():
    rng = np.random.default_rng(11)
    n, ns = 3000, 12
    s = rng.integers(0, ns - 1, n)
    s2 = np.where(rng.uniform(size=n) < 0.1, ns - 1, rng.integers(0, ns - 1, n))
    s[1:][s2[:-1] == ns - 1] = 3  # the restart state follows every exit
    a = rng.integers(0, 2, n)
    r = -rng.uniform(0, 1, n)
    one = TabularModel(ns, 2, slots=2)
    one.merge(s, a, s2, r, n, terminal=ns - 1, restart=True)
    two = TabularModel(ns, 2, slots=2)
    cut = int(np.flatnonzero(s2 == ns - 1)[5]) + 1  # a piece that ends with an exit
    two.merge(s[:cut], a[:cut], s2[:cut], r[:cut], cut, terminal=ns - 1, restart=True, next_state=int(s[cut]))
    two.merge(s[cut:], a[cut:], s2[cut:], r[cut:], n - cut, terminal=ns - 1, restart=True)
    for k in ("succ", "cnt", "nk", "nsa", "rsum"):
        np.testing.assert_array_equal(getattr(one, k), getattr(two, k), err_msg=k)


# ----------------------------------------------------------------------------- certified rounds
def test_improve_checked_is_improve_policy_or_refuses():
    """Far from a tie it makes improve_policy's step; within the error bound of a tie it refuses."""
    from acrolearn.learning.greedy import improve_checked, improve_policy

    rng = np.random.default_rng(3)
    m = random_model(rng, n_states=40, n_actions=3)
    q = m.q(0.9).copy()
    want = m.policy.copy()
    n_changed = improve_policy(q.copy(), want)
    got = m.policy.copy()
    work = np.zeros(m.n_states, dtype=np.int64)
    assert improve_checked(q.copy(), got, m.succ, m.cnt, m.nk, m.nsa, m.rsum, 0.0, work) == n_changed
    np.testing.assert_array_equal(got, want)
    s = int(np.flatnonzero(m.nsa.reshape(-1, 3).min(axis=1) > 0)[0])  # a state with every action tried
    q2 = q.copy()
    q2[s, 1] = q2[s, 0] + 1e-9  # a near-tie, closer than the error bound below
    before = m.policy.copy()
    assert improve_checked(q2, before, m.succ, m.cnt, m.nk, m.nsa, m.rsum, 1e-8, work) == -1
    np.testing.assert_array_equal(before, m.policy)  # left as it was


def test_gmres_right_solves_on_the_factors_of_a_nearby_matrix():
    """From the factors of A, GMRES solves a matrix that differs from A in a few rows within
    that many steps plus one; with A's own factors, in one step; kmax caps the steps."""
    from scipy.sparse import csr_matrix, identity
    from scipy.sparse import random as sprandom
    from scipy.sparse.linalg import splu

    from acrolearn.learning.sparse import gmres_right

    rng = np.random.default_rng(5)
    n = 300
    p = sprandom(n, n, density=0.02, random_state=rng, format="csr")
    p = csr_matrix(p.multiply(1.0 / np.maximum(np.asarray(p.sum(axis=1)), 1e-300)))  # stochastic (or zero) rows
    a = (identity(n, format="csr") - 0.999 * p).tocsr()
    b = -rng.random(n)
    lu = splu(a.tocsc())
    x, steps = gmres_right(a, b, np.zeros(n), lu.solve, 1e-12 * np.linalg.norm(b), 20)
    assert steps == 1
    np.testing.assert_allclose(a @ x, b, atol=1e-10)
    a2 = a.tolil()
    for r in (3, 50, 200):  # three rows replaced
        a2[r, :] = 0.0
        a2[r, r] = 1.0
        a2[r, (r + 7) % n] = -0.999
    a2 = a2.tocsr()
    want = splu(a2.tocsc()).solve(b)
    x, steps = gmres_right(a2, b, np.zeros(n), lu.solve, 1e-12 * np.linalg.norm(b), 20)
    assert steps <= 4
    np.testing.assert_allclose(x, want, rtol=1e-9, atol=1e-9)
    x, steps = gmres_right(a2, b, np.zeros(n), lu.solve, 0.0, 2)
    assert steps == 2


@pytest.mark.skipif(not JIT_ENABLED, reason="the certified rounds are of the compiled path")
def test_a_round_on_newer_counts_is_certified_on_the_older_factors(monkeypatch):
    """After a few more transitions (an episode's merge), the first round is solved on the
    factors of the counts before them, and policy iteration ends where the exact solver does."""
    import acrolearn.learning.sparse as sparse
    from acrolearn.config.presets import load_preset
    from acrolearn.learning.train import train_batch

    cfg = load_preset("ico", {"actuator.model": "physical", "run.episodes": 12, "run.episode_seconds": 40.0})
    gamma = cfg.learner.gamma ** cfg.learner.hold_steps
    m = train_batch(cfg, [0])[0].model
    m.policy_iteration(gamma, exact_at_end=False)  # the factors are of these counts
    na = m.n_actions
    pairs = np.flatnonzero(m.nsa.reshape(-1, na)[np.arange(m.n_states), m.policy] > 0)[:40]
    for s in pairs:  # one more transition of each: to its first successor, at its mean reward
        sa = s * na + int(m.policy[s])
        m.rsum[sa] += m.rsum[sa] / m.nsa[sa]
        m.cnt[sa, 0] += 1
        m.nsa[sa] += 1
    m._version += 1
    ref = TabularModel.from_arrays(m.n_states, m.n_actions, {k: v.copy() for k, v in m.arrays().items()},
                                   order=m.order)
    ref.policy_iteration(gamma)  # every round exact
    before = (m._slu.carried, m._slu.factorisations)
    monkeypatch.setattr(sparse, "WORTH", 1e9)  # MAX_STEPS, whatever the steps and factorisations cost here
    m.policy_iteration(gamma, exact_at_end=False)
    assert m._slu.carried > before[0]  # rounds on the newer counts, solved on the older factors ...
    assert m._slu.factorisations == before[1]  # ... with no new factorisation
    np.testing.assert_array_equal(m.policy, ref.policy)
    np.testing.assert_allclose(m.v, ref.v, rtol=1e-9, atol=1e-9)


@pytest.mark.skipif(not JIT_ENABLED, reason="the certified rounds are of the compiled path")
@pytest.mark.parametrize("preset,actuator", [("ico", "physical"), ("case4", "physical"), ("case8", "paper")])
def test_certified_rounds_give_the_exact_solvers_policy_after_every_episode(monkeypatch, preset, actuator):
    """Every episode's policy (and iteration count), the curves and the final values equal those
    of policy iteration that evaluates every round exactly, by SuperLU with its own COLAMD ordering
    each time (the solver before the row ordering was kept between factorisations: the values
    then differ in rounding only)."""
    import acrolearn.learning.sparse as sparse
    from acrolearn.config.presets import load_preset
    from acrolearn.learning.train import train_batch

    cfg = load_preset(preset, {"actuator.model": actuator, "run.episodes": 12, "run.episode_seconds": 40.0,
                               "run.runs": 2})
    seen: list[tuple[np.ndarray, int]] = []
    rounds = {"certified": 0}
    pi = TabularModel.policy_iteration
    approximate = sparse.SparseEvaluation.approximate

    def recording(self, *a, **k):
        info = pi(self, *a, **k)
        seen.append((self.policy.copy(), info["iterations"]))
        return info

    def counted(self, *a):
        out = approximate(self, *a)
        rounds["certified"] += out is not None
        return out

    monkeypatch.setattr(TabularModel, "policy_iteration", recording)
    monkeypatch.setattr(sparse.SparseEvaluation, "approximate", counted)
    fast = train_batch(cfg, [0, 1])
    fast_seen = list(seen)
    seen.clear()
    monkeypatch.setattr(sparse.SparseEvaluation, "approximate", lambda self, *a: None)
    monkeypatch.setattr(sparse, "REORDER_EVERY", 0)
    exact = train_batch(cfg, [0, 1])
    assert len(fast_seen) == len(seen) == 24
    for (p1, i1), (p2, i2) in zip(fast_seen, seen, strict=True):
        np.testing.assert_array_equal(p1, p2)
        assert i1 == i2
    for a, b in zip(fast, exact, strict=True):
        for k in ("mean_reward", "pi_iterations", "grid_exits"):
            np.testing.assert_array_equal(a.episodes[k], b.episodes[k])
        np.testing.assert_allclose(a.model.v, b.model.v, rtol=1e-12, atol=0.0)
        if actuator == "paper":  # the band LU alone: bit for bit
            np.testing.assert_array_equal(a.model.v, b.model.v)
        np.testing.assert_array_equal(a.model.policy, b.model.policy)
    if actuator == "physical" and preset == "ico":
        assert rounds["certified"] > 0  # the band is too wide there: certified rounds ran
    # the solvers' own counts (bench_core.py --pi-physical reports them) are those rounds
    assert sum(r.model._slu.certified for r in fast if r.model._slu is not None) == rounds["certified"]
