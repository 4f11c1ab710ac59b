"""Never stuck at rest: the dither of a greedy ``ico-physical`` policy, why it is a fixed point, and
the stall bit (``learner.stall_seconds``) that leaves it (docs/general-learner.md, "Never stuck at rest").

The dither: near rest the elbow reverses every decision (100 ms, +-20 deg); the reversal kicks
cancel, so link 1 gains no energy and the (theta, theta_d) cells near rest are never left.  It is a
fixed point of the greedy policy because those cells are also passed through with energy during a
swing-up: the model of the dither's states mixes the passages' escapes with the dither's own
transitions, so the dither keeps the value of an escape that never comes.  The stall bit is on after the energy
has stayed below stall_energy * E_d for stall_seconds: a dither that lasts then continues in
states of its own, which no passage reaches, whose model holds only what the dither does.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from acrolearn.config.errors import ConfigError
from acrolearn.config.presets import load_preset
from acrolearn.control.tabular import TabularPolicy
from acrolearn.dynamics.actuators import action_codes
from acrolearn.learning.agent import Agent
from acrolearn.learning.model import TabularModel
from acrolearn.learning.train import train_batch
from acrolearn.mdp.encoding import E_D, E_DMEM, E_STALL, encoder_array, n_states, stall_digit
from acrolearn.sim.closedloop import Plant
from acrolearn.sim.rollout import evaluate

STALL = {"learner.stall_seconds": 1.0, "learner.stall_energy": 0.1}  # ico-physical's (tested below)


def dither_policy(cfg) -> np.ndarray:
    """Reverse the elbow at every decision: a2 (up) after a downward motion, a1 (down) after an upward one."""
    E = encoder_array(cfg)
    s = np.arange(n_states(cfg))
    return np.where((s % int(E[E_D])) % int(E[E_DMEM]) == 0, 1, 0).astype(np.int64)


def decision_log(policy, cfg, theta0_deg: float, seconds: float):
    """One greedy run on the plant, logged as the learner logs it: (s, a, s', r) per decision, and
    the task energy of every step."""
    plant = Plant(cfg)
    plant.reset(math.radians(theta0_deg), 0.0)
    E = encoder_array(cfg)
    ag = Agent(policy, E, len(cfg.actuator.actions))
    codes = action_codes(cfg.actuator.actions)
    gamma = cfg.learner.gamma
    n = int(round(seconds / cfg.run.dt))
    log, energy = [], np.empty(n)
    tr = None
    for i in range(n):
        s = ag.state(plant.state_index(), plant.u)
        if ag.due:
            tr = [s, 0, 0.0, 1.0]
        tr[1] = ag.decide(s)
        u0 = plant.u
        rec = plant.step(plant.setpoint_after(int(codes[tr[1]])))
        ag.moved(plant.u - u0)
        ag.saw(rec["energy"])
        energy[i] = rec["energy"]
        tr[2] += tr[3] * rec["reward"]
        tr[3] *= gamma
        if ag.due or i == n - 1:
            log.append((tr[0], tr[1], ag.state(plant.state_index(), plant.u), tr[2]))
    arr = np.array(log)
    return (arr[:, 0].astype(np.int64), arr[:, 1].astype(np.int64), arr[:, 2].astype(np.int64), arr[:, 3]), energy


def test_the_dither_is_a_trap_of_the_plant():
    """The elbow cannot leave the cells near rest by its own reversals: the energy stays below
    10 % of E_d for a minute, from exact rest and from a few degrees off it."""
    cfg = load_preset("ico-physical")
    pol = dither_policy(cfg)
    for th in (0.0, 3.0, -6.0):
        (s, _a, _s2, _r), energy = decision_log(pol, cfg, th, 60.0)
        assert energy.max() < 0.1 * cfg.target_value
        assert len(set(s[50:].tolist())) <= 12  # a short cycle of encoded states
        r = evaluate(TabularPolicy(pol, cfg), cfg, 60.0, last_seconds=30.0, theta0=math.radians(th))
        assert r["swing_up_s"] is None and r["score"] < -9.0


def _aliased_model(cfg, dither, passages: int = 20):
    """The learned model of a dither that training also passed through: the dither's own
    transitions (a greedy run at rest, merged as the learner merges it); in its bit-off states the
    other action's, to the same successors (tried there in training too), and for each action
    ``passages`` transitions into a good state G (G absorbing, reward 0), the escapes of the passages
    through these cells, the dither's action's a little more often."""
    ns = n_states(cfg)
    model = TabularModel(ns, 2, slots=8)
    log, _ = decision_log(dither, cfg, 3.0, 30.0)
    s, a, s2, r = log
    model.merge(s, a, s2, r, len(s), ns - 1, True)
    E = encoder_array(cfg)
    bit_off = [x for x in sorted(set(s.tolist())) if (x % int(E[E_D])) < int(E[E_DMEM])]
    good = ns - 2  # a state the dither never visits
    # the other action, tried there too in training, led to the same cells near rest ...
    off = np.isin(s, bit_off)
    ps, pa, ps2, pr = list(s[off]), list(1 - a[off]), list(s2[off]), list(r[off])
    _merge_escapes(model, dither, (ps, pa, ps2, pr), bit_off, good, passages)  # ... and both to the escapes
    return model, set(s.tolist())


def _merge_escapes(model, dither, log, states, good, passages):
    """Merge ``log`` (lists s, a, s', r) with, from each of ``states`` and for each action,
    ``passages`` escapes into the absorbing good state ``good`` (the dither's action 2 more)."""
    ps, pa, ps2, pr = log
    for x in states:
        for act in (0, 1):
            k = passages + (2 if act == dither[x] else 0)
            ps += [x] * k
            pa += [act] * k
            ps2 += [good] * k
            pr += [-50.0] * k
    ps += [good, good]
    pa += [0, 1]
    ps2 += [good, good]
    pr += [0.0, 0.0]
    model.merge(np.array(ps), np.array(pa), np.array(ps2), np.array(pr), len(ps), model.policy.size - 1, True)
    model.policy[:] = dither


def _learn(model, cfg):
    le = cfg.learner
    model.policy_iteration(le.gamma**le.hold_steps, le.evaluation, le.tol, le.max_policy_iterations)


def test_without_the_stall_bit_the_dither_is_a_fixed_point_of_the_greedy_policy():
    cfg = load_preset("ico-physical")
    dither = dither_policy(cfg)
    model, visited = _aliased_model(cfg, dither)
    _learn(model, cfg)
    # the other action has been tried too: the dither stays greedy, on the passages' escapes
    assert all(model.policy[x] == dither[x] for x in visited)
    # and the greedy policy on the plant never swings up: it dithers at rest for a minute
    (s, _a, _s2, _r), energy = decision_log(model.policy, cfg, 3.0, 60.0)
    assert energy.max() < 0.1 * cfg.target_value and set(s.tolist()) <= visited


def test_the_stall_bit_leaves_the_dither():
    cfg = load_preset("ico-physical", STALL)
    E = encoder_array(cfg)
    dither = dither_policy(cfg)
    model, visited = _aliased_model(cfg, dither)
    stalled = {x for x in visited if (x % int(E[E_D])) >= int(E[E_DMEM])}
    assert stalled  # after 1 s at rest the dither goes on in stalled states, which no passage reaches
    _learn(model, cfg)
    # in them the model holds the dither alone: the greedy policy changes where it stalls
    assert any(model.policy[x] != dither[x] for x in stalled)
    assert all(model.v[x] < -0.9 * 97.0 / (1 - cfg.learner.gamma**cfg.learner.hold_steps) for x in stalled
               if model.policy[x] == dither[x])
    (s, _a, _s2, _r), energy = decision_log(model.policy, cfg, 3.0, 60.0)
    assert not set(s[40:].tolist()) <= visited  # the greedy run leaves the dither's cycle


def test_the_stall_bit_is_off_by_default_and_its_bad_values():
    assert n_states(load_preset("ico-physical")) == 34561
    phys = load_preset("ico-physical-stall")
    assert (phys.learner.stall_seconds, phys.learner.stall_energy) == (1.0, 0.1) == tuple(STALL.values())
    assert n_states(phys) == 2 * 34561 - 1
    assert not load_preset("ico", {"learner.stall_seconds": 1.0}).learner.is_paper_learner
    for bad in ({"learner.stall_seconds": -1.0}, {"learner.stall_energy": 0.0}, {"learner.stall_energy": 2.0}):
        with pytest.raises(ConfigError, match="learner.stall_"):
            load_preset("ico-physical", bad)


def test_the_compiled_kernel_and_the_python_agent_see_the_same_stall_bit():
    """Greedy (epsilon 0) from the same start with the initial policy (all a1): the states that the
    compiled episode loop logs are those the Python agent computes, stalled ones included."""
    cfg = load_preset("ico-physical", {**STALL, "run.episodes": 1, "run.episode_seconds": 20.0,
                                       "learner.epsilon": 0.0})
    res = train_batch(cfg, [0])[0]
    rng = np.random.default_rng(cfg.run.seed)
    theta0 = math.degrees((2.0 * rng.random() - 1.0) * math.radians(cfg.task.start_theta_deg))
    (s, a, s2, _r), _ = decision_log(np.zeros(n_states(cfg), dtype=np.int64), cfg, theta0, 20.0)
    kernel = set(np.flatnonzero(res.model.nsa.reshape(-1, 2)[:, 0]).tolist())
    assert kernel == set(s.tolist())
    E = encoder_array(cfg)
    assert any((x % int(E[E_D])) >= int(E[E_DMEM]) for x in kernel)



LEVELS = {**STALL, "learner.stall_levels": 6}  # stalled for 1, 2, ... 6 s and more (a dwell counter)


def _stalls_aliased_model(cfg, dither, passages: int = 20):
    """The learned model of a dither at rest whose cells stalled swings also pass through: the
    dither's own transitions (a greedy run from 3 deg for 30 s, merged as the learner merges it);
    the other action's, to the same successors, tried there in training before the stall and in
    short stalls (stalled for 1.5 s: an episode's start, +-20 deg, has 5 % of E_d); and in those short
    stalls, for each action, ``passages`` escapes into a good state G (G absorbing, reward 0), the
    swings that stayed below 10 % of E_d for 1.5 s and then grew.  With one stall bit the short
    stalls are the dither's own stalled states; with stall levels they are the first level only."""
    ns = n_states(cfg)
    E = encoder_array(cfg)
    d, dm = int(E[E_D]), int(E[E_DMEM])
    model = TabularModel(ns, 2, slots=8)
    (s, a, s2, r), _ = decision_log(dither, cfg, 3.0, 30.0)
    model.merge(s, a, s2, r, len(s), ns - 1, True)
    visited = sorted(set(s.tolist()))
    stalled = [x for x in visited if x % d >= dm]
    swing = stall_digit(int(1.5 * E[E_STALL]), E)  # the stall digit of a swing stalled for 1.5 s

    def short(x):  # the same cell, elbow cell and memory, in a short stall (if stalled)
        return x if x % d < dm else x - x % d + x % dm + swing

    other = ([short(x) for x in s], list(1 - a), [short(x) for x in s2], list(r))
    _merge_escapes(model, dither, other, sorted({short(x) for x in stalled}), ns - 2, passages)
    return model, set(visited), set(stalled)


def test_with_one_stall_bit_stalled_swings_keep_the_dither_a_fixed_point():
    """The aliasing that is left with the bit: the escapes of swings that stalled for a while are in
    the dither's stalled states, so the greedy policy keeps the dither there and stays at rest."""
    cfg = load_preset("ico-physical", STALL)
    dither = dither_policy(cfg)
    model, visited, stalled = _stalls_aliased_model(cfg, dither)
    assert stalled
    _learn(model, cfg)
    assert all(model.policy[x] == dither[x] for x in visited)
    (s, _a, _s2, _r), energy = decision_log(model.policy, cfg, 3.0, 60.0)
    assert energy.max() < 0.1 * cfg.target_value and set(s.tolist()) <= visited


def test_stall_levels_leave_the_dither():
    """With the stalled memory split by the time stalled, a dither that lasts 6 s goes on in states
    of the last level, which the short stalls (first level) do not reach: there the model holds the
    dither alone, the other action wins, and the run leaves the cycle."""
    cfg = load_preset("ico-physical", LEVELS)
    E = encoder_array(cfg)
    dither = dither_policy(cfg)
    model, visited, stalled = _stalls_aliased_model(cfg, dither)
    level = {x: (x % int(E[E_D])) // int(E[E_DMEM]) for x in stalled}
    assert set(level.values()) == {1, 2, 3, 4, 5, 6}
    _learn(model, cfg)
    assert all(model.policy[x] == dither[x] for x in stalled if level[x] == 1)  # aliased: kept
    assert any(model.policy[x] != dither[x] for x in stalled if level[x] == 6)
    (s, _a, _s2, _r), _energy = decision_log(model.policy, cfg, 3.0, 60.0)
    assert not set(s[100:].tolist()) <= visited


def test_stall_levels_digits_and_bad_values():
    cfg = load_preset("ico-physical", {**STALL, "learner.stall_levels": 3})
    E = encoder_array(cfg)
    dm, k = int(E[E_DMEM]), int(E[E_STALL])
    assert n_states(cfg) == 4 * 34560 + 1 and n_states(load_preset("ico-physical", LEVELS)) == 7 * 34560 + 1
    assert [stall_digit(x, E) // dm for x in (0, k - 1, k, 2 * k - 1, 2 * k, 3 * k, 10 * k)] == [0, 0, 1, 1, 2, 3, 3]
    one = encoder_array(load_preset("ico-physical", STALL))
    assert [stall_digit(x, one) // dm for x in (k - 1, k, 10 * k)] == [0, 1, 1]
    for bad in ({"learner.stall_levels": 3}, {"learner.stall_explore_restarts": True}):
        with pytest.raises(ConfigError, match="needs the stall bit on"):
            load_preset("ico-physical", bad)
    with pytest.raises(ConfigError, match="learner.stall_levels"):
        load_preset("ico-physical", {**STALL, "learner.stall_levels": 0})


def test_an_exploratory_decision_restarts_the_stall_count():
    """learner.stall_explore_restarts: exploring at every decision (epsilon 1) from near rest, the
    compiled loop and the Python agent never stall; without it both do."""
    for restarts in (False, True):
        cfg = load_preset("ico-physical", {**STALL, "learner.stall_explore_restarts": restarts,
                                           "run.episodes": 1, "run.episode_seconds": 5.0,
                                           "learner.epsilon": 1.0, "task.start_theta_deg": 1.0})
        E = encoder_array(cfg)
        res = train_batch(cfg, [0])[0]
        kernel = np.flatnonzero(res.model.nsa.reshape(-1, 2).sum(axis=1))
        ag = Agent(np.zeros(n_states(cfg), dtype=np.int64), E, 2, epsilon=1.0)
        rng = np.random.default_rng(0)
        agent = []
        for _ in range(500):
            if ag.due:
                agent.append(ag.state(0, math.pi))
            ag.decide(agent[-1], rng)
            ag.saw(0.0)
        for states in (kernel, np.array(agent)):
            assert np.any(states % int(E[E_D]) >= int(E[E_DMEM])) != restarts
