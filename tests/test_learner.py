"""Policy iteration against brute-force value iteration; the sparse model's bookkeeping."""

import numpy as np
import pytest

from acrolearn.learner import TabularModel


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
    counts = dict(zip(m.succ[0, :4], m.cnt[0, :4]))
    assert counts == {1: 2, 2: 1, 3: 1, 4: 1}


def test_restart_model_links_terminal_to_restart_state():
    m = TabularModel(4, 2)
    # s=0 --a0--> terminal (3), then the plant restarted in state 1
    m.merge(np.array([0, 1]), np.array([0, 1]), np.array([3, 2]), np.array([-100.0, -1.0]), 2, terminal=3,
            restart=True)
    for a in range(2):
        sa = 3 * 2 + a
        assert m.nsa[sa] == 1 and m.succ[sa, 0] == 1 and m.rsum[sa] == 0.0
