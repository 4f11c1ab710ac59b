"""The compiled episode kernel: one loop over the control steps of a batch of runs.

:func:`run_steps` composes the hot functions of the plant, actuator, grid, task and
learner into a single compiled loop (:func:`run_episodes`: one whole episode);
:class:`Compiled` packs a configuration into the arrays it reads.  The runs, the model
update and policy iteration that drive it are in :mod:`acrolearn.learning.train`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from acrolearn._jit import njit
from acrolearn.config.learner import MAX_DELAY_STEPS
from acrolearn.config.schema import Config
from acrolearn.dynamics.actuators import (
    AMAX,
    DT,
    MODEL,
    NSUB,
    PAPER,
    VMAX,
    action_codes,
    actuator_array,
    actuator_step,
    apply_action,
)
from acrolearn.dynamics.numerics import sincos
from acrolearn.dynamics.plant import momentum_jump, plant_array, rk4_step
from acrolearn.mdp.encoding import (
    E_HOLD,
    E_REPEAT,
    E_STALL,
    E_STALL_X,
    encode,
    encoded_states,
    encoder_array,
    memory_after,
    stall_after,
    stall_digit,
)
from acrolearn.mdp.grid import TERMINAL, grid_array, state_index, wrap_angle
from acrolearn.mdp.rewards import AFTER_STEP, PENALTY, energy_and_reward, task_array

# per-episode statistics written by run_steps
ST_SUM_R = 0  # sum of rewards (LC = ST_SUM_R / steps)
ST_SUM_E = 1  # sum of the task energy E (h or H~)
ST_EXITS = 2  # grid exits
ST_SUM_R_AFTER = 3  # sum of rewards at steps >= AFTER_STEP
ST_N_AFTER = 4
ST_SUM_ABS_OM = 5  # sum |theta_d|
ST_MAX_E = 6
ST_TRAVEL = 7  # elbow travel [rad]
ST_SUM_R_BEFORE = 8  # sum of rewards at steps < AFTER_STEP
ST_EXPLORED = 9  # exploratory (random) decisions
ST_SUM_E_AFTER = 10
STATS_SIZE = 11

REC_FIELDS = ("t", "theta", "theta_d", "u", "energy", "reward")
# the per-run state's columns past the first 13: the actuation delay d in control steps (0: none,
# domain randomisation, acrolearn.learning.domain) and its ring of the d setpoints in flight
S_DELAY = 13
S_DELAY_BUF = 14
MAX_DELAY = int(MAX_DELAY_STEPS)
STATE_SIZE = S_DELAY_BUF + MAX_DELAY  # columns of the per-run state that run_steps reads and writes
CHUNK = 4096  # steps per piece of an episode (a multiple of 256, see run_steps)
_U32 = 2.0**-32


@njit
def run_episodes(P, A, G, T, actions, policies, eps, states, raw, n_steps,
                 log_s, log_a, log_s2, log_r, rec_every, rec, stats, E, gamma, ntr):
    """One whole episode of ``n_steps`` steps for each run of the batch: :func:`run_steps`
    from step 0 with the statistics reset.  Returns the number of records."""
    for b in range(states.shape[0]):
        for k in range(STATS_SIZE):
            stats[b, k] = 0.0
        stats[b, ST_MAX_E] = -1e300
    return run_steps(P, A, G, T, actions, policies, eps, states, raw, 0, n_steps,
                     log_s, log_a, log_s2, log_r, rec_every, rec, 0, stats, E, gamma, n_steps, ntr)


@njit(error_model="numpy")
def run_steps(P, A, G, T, actions, policies, eps, states, raw, t0, t1,
              log_s, log_a, log_s2, log_r, rec_every, rec, nrec, stats, E, gamma, t_end, ntr):
    """Control steps ``t0 .. t1-1`` of an episode for each of B independent runs, in lockstep.

    Steps are counted from the episode's start (``t0`` a multiple of 256, see below);
    ``raw``, the ``log_*`` arrays are indexed from ``t0`` (``raw[b, (t - t0) >> 1]``,
    ``log_s[b, t - t0]``), records continue at ``nrec``, and ``stats`` accumulates (the
    caller resets it at the episode's start; ``ST_MAX_E`` holds the running maximum).  An
    episode run in pieces gives exactly the results of one call for the whole episode.

    Run b acts greedily on ``policies[b]`` except with probability ``eps``.  ``states[b]`` =
    [theta, theta_d, u, u_d, setpoint, elbow memory, action, steps left of the decision,
    and the decision in flight: its state, reward so far, discount; the exploratory repeats
    left, the stall count of :func:`acrolearn.mdp.encoding.stall_after`, the actuation delay d
    in control steps and the d setpoints in flight] is read and written back (``STATE_SIZE``
    columns).  With d > 0 the setpoint that step t's action gives (from the servo's current
    one) reaches the servo at step t + d, as :class:`acrolearn.experiments.robustness.Perturbed`
    delays a controller's commands.  The learner's state is the encoded state
    (:func:`acrolearn.mdp.encoding.encode` with ``E``: the grid cell and, for the general
    learner, the elbow cell and memory).  A decision is held for ``E[E_HOLD]`` control
    steps; one transition is logged per decision, with the ``gamma``-discounted sum of
    its steps' rewards; it ends early at a grid exit and at the episode's last step
    ``t_end - 1``.  ``ntr[b]`` receives the number of transitions logged in this piece.
    For the paper's learner (one step per decision, no elbow cell or memory) that is one
    transition per step with the step's reward, as in the paper.  ``raw[b]`` holds
    ``ceil((t1 - t0)/2)`` raw 64-bit draws of run b's generator; each gives two 32-bit
    uniforms, one per step (a uniform below eps also picks the random action).
    Transitions go to ``log_*[b]``; every ``rec_every``-th step (0: none) to ``rec[b]``.

    The runs never interact: stepping them together only lets the CPU overlap their
    independent arithmetic.  A step whose elbow moves at one constant speed for the whole
    step (every a1/a2/a3 step of the rate-limited models) takes the batched path, one
    :func:`rk4_step` per RK4 sub-step with sin/cos carried from the previous step
    (re-anchored exactly every 256 steps); any other step takes
    :func:`actuator_step`.  Which path a step takes depends on that run alone, so a run's
    results do not depend on what it is batched with.  Returns the number of records.
    """
    B = states.shape[0]
    n_actions = actions.shape[0]
    terminal = int(G[TERMINAL])
    after = int(T[AFTER_STEP])
    dt = A[DT]
    v = A[VMAX]
    nsub = int(A[NSUB])
    h = dt / nsub
    rate_limited = A[MODEL] == PAPER or A[AMAX] == math.inf
    jumps = A[MODEL] != PAPER
    vdt_lo = v * dt * (1.0 - 1e-9)
    vdt_hi = v * dt * (1.0 + 1e-9)
    mask = np.uint64(0xFFFFFFFF)
    sh = np.uint64(32)
    # the plant state of the batch lives in one flat lane-major array, the rows of
    # theta, theta_d, sin/cos theta, sin/cos u and the elbow speed of the step: the RK4
    # loop over runs then has no aliasing to rule out and vectorises across runs
    X = np.empty(7 * B)
    I_OM = B
    I_ST = 2 * B
    I_CT = 3 * B
    I_SU = 4 * B
    I_CU = 5 * B
    I_WS = 6 * B
    Pt = (P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8])
    # the other parameter vectors as tuples too: values, not memory that a store in the
    # loop might change, so their reads and int conversions are hoisted out of the loop
    At = (A[0], A[1], A[2], A[3], A[4], A[5], A[6], A[7], A[8])
    Gt = (G[0], G[1], G[2], G[3], G[4], G[5])
    Tt = (T[0], T[1], T[2], T[3], T[4], T[5], T[6])
    Et = (E[0], E[1], E[2], E[3], E[4], E[5], E[6], E[7], E[8], E[9], E[10], E[11], E[12], E[13])
    stall = E[E_STALL] > 0
    explore_restarts = stall and E[E_STALL_X] > 0  # an exploratory decision restarts the stall count
    u = np.empty(B)
    w = np.empty(B)
    c = np.empty(B)
    th0 = np.empty(B)  # theta, theta_d before a step that takes actuator_step
    om0 = np.empty(B)
    ae = np.empty(B)
    fast = np.zeros(B, dtype=np.bool_)
    s = np.empty(B, dtype=np.int64)
    max_e = np.empty(B)
    hold = int(E[E_HOLD])
    zmax = int(E[E_REPEAT])
    mem = np.empty(B, dtype=np.int64)
    cur_a = np.empty(B, dtype=np.int64)
    left = np.empty(B, dtype=np.int64)
    tr_s = np.empty(B, dtype=np.int64)
    tr_r = np.empty(B)
    tr_d = np.empty(B)
    rep = np.empty(B, dtype=np.int64)
    low = np.empty(B, dtype=np.int64)  # control steps of low energy (the stall bit's count)
    dl = np.empty(B, dtype=np.int64)  # the actuation delay [control steps]
    dq = np.empty((B, MAX_DELAY))  # its setpoints in flight: step t's leaves and enters at t % d
    for b in range(B):
        X[b] = states[b, 0]
        X[I_OM + b] = states[b, 1]
        u[b] = states[b, 2]
        w[b] = states[b, 3]
        c[b] = states[b, 4]
        mem[b] = int(states[b, 5])
        cur_a[b] = int(states[b, 6])
        left[b] = int(states[b, 7])
        tr_s[b] = int(states[b, 8])
        tr_r[b] = states[b, 9]
        tr_d[b] = states[b, 10]
        rep[b] = int(states[b, 11])
        low[b] = int(states[b, 12])
        dl[b] = int(states[b, S_DELAY])
        for k in range(dl[b]):
            dq[b, k] = states[b, S_DELAY_BUF + k]
        s[b] = state_index(X[b], X[I_OM + b], Gt)
        max_e[b] = stats[b, ST_MAX_E]
        ntr[b] = 0
    # step t's decision and step t-1's end are one pass over the runs, then step t's RK4
    for t in range(t0, t1 + 1):
        for b in range(B):
            if t > t0:
                # -- the end of step t-1: other steps, state index, reward, log, statistics
                tp = t - 1
                u_old = u[b]
                if fast[b]:
                    if X[I_WS + b] == 0.0 or ae[b] <= vdt_hi:
                        u[b] = c[b]
                    else:
                        u[b] = u[b] + X[I_WS + b] * dt
                    w[b] = X[I_WS + b]
                else:
                    X[b], X[I_OM + b], u[b], w[b], X[I_ST + b], X[I_CT + b] = actuator_step(
                        th0[b], om0[b], u[b], w[b], c[b], P, A)
                    X[I_SU + b], X[I_CU + b] = sincos(u[b])
                thb = wrap_angle(X[b])
                X[b] = thb
                omb = X[I_OM + b]
                stats[b, ST_TRAVEL] += abs(u[b] - u_old)
                s2 = state_index(thb, omb, Gt)
                e, r = energy_and_reward(omb, X[I_CT + b], Tt)
                if s2 == terminal:
                    r = Tt[PENALTY]
                    stats[b, ST_EXITS] += 1.0
                tr_r[b] += tr_d[b] * r
                tr_d[b] *= gamma
                mem[b] = memory_after(mem[b], cur_a[b], u[b] - u_old, Et)
                if stall:
                    low[b] = stall_after(low[b], e, Et)
                if left[b] <= 0 or s2 == terminal or tp == t_end - 1:
                    n = ntr[b]
                    log_s[b, n] = tr_s[b]
                    log_a[b, n] = cur_a[b]
                    log_s2[b, n] = encode(s2, u[b], mem[b] + stall_digit(low[b], Et), Et)
                    log_r[b, n] = tr_r[b]
                    ntr[b] = n + 1
                    left[b] = 0
                stats[b, ST_SUM_R] += r
                stats[b, ST_SUM_E] += e
                stats[b, ST_SUM_ABS_OM] += abs(omb)
                if e > max_e[b]:
                    max_e[b] = e
                if tp >= after:
                    stats[b, ST_SUM_R_AFTER] += r
                    stats[b, ST_SUM_E_AFTER] += e
                    stats[b, ST_N_AFTER] += 1.0
                else:
                    stats[b, ST_SUM_R_BEFORE] += r
                if rec_every > 0 and tp % rec_every == 0 and nrec < rec.shape[1]:
                    rec[b, nrec, 0] = (tp + 1) * dt
                    rec[b, nrec, 1] = thb
                    rec[b, nrec, 2] = omb
                    rec[b, nrec, 3] = u[b]
                    rec[b, nrec, 4] = e
                    rec[b, nrec, 5] = r
                if s2 == terminal:
                    # link 1 restarts at rest (zero energy); the elbow keeps its angle, at rest
                    X[b] = 0.0
                    X[I_OM + b] = 0.0
                    w[b] = 0.0
                    X[I_ST + b] = 0.0
                    X[I_CT + b] = 1.0
                    s[b] = state_index(0.0, 0.0, Gt)
                else:
                    s[b] = s2
            if t < t1:
                # -- the decision of step t: action, setpoint, which integration path
                if (t & 255) == 0:
                    X[I_ST + b], X[I_CT + b] = sincos(X[b])
                    X[I_SU + b], X[I_CU + b] = sincos(u[b])
                if left[b] <= 0:  # a decision
                    x = raw[b, (t - t0) >> 1]
                    if t & 1:
                        bits = x & mask
                    else:
                        bits = x >> sh
                    r_u = float(bits) * _U32
                    se = encode(s[b], u[b], mem[b] + stall_digit(low[b], Et), Et)
                    explored = True
                    if rep[b] > 0:  # an exploratory action that lasts several decisions
                        ai = cur_a[b]
                        rep[b] -= 1
                        stats[b, ST_EXPLORED] += 1.0
                    elif r_u < eps:
                        y = r_u / eps * n_actions
                        ai = int(y)
                        if ai >= n_actions:
                            ai = n_actions - 1
                        if zmax > 1:  # its duration from the rest of the same draw: 0 ... zmax-1 repeats
                            rep[b] = min(int((y - ai) * zmax), zmax - 1)
                        stats[b, ST_EXPLORED] += 1.0
                    else:
                        ai = policies[b, se]
                        explored = False
                    if explore_restarts and explored:
                        low[b] = 0
                    cur_a[b] = ai
                    tr_s[b] = se
                    tr_r[b] = 0.0
                    tr_d[b] = 1.0
                    left[b] = hold
                ai = cur_a[b]
                left[b] -= 1
                cb = apply_action(actions[ai], c[b], At)
                if dl[b] > 0:  # the setpoint commanded d steps ago arrives now
                    k = t % dl[b]
                    cq = dq[b, k]
                    dq[b, k] = cb
                    cb = cq
                c[b] = cb
                e = cb - u[b]
                a_e = abs(e)
                ae[b] = a_e
                if rate_limited and (a_e <= 1e-12 or a_e >= vdt_lo) and abs(X[I_OM + b]) * h < 0.2:
                    wsb = 0.0
                    if a_e > 1e-12:
                        wsb = v if e > 0 else -v
                    if jumps and w[b] != wsb:
                        X[I_OM + b] += momentum_jump(u[b], wsb - w[b], P)
                    X[I_WS + b] = wsb
                    fast[b] = True
                else:
                    th0[b] = X[b]
                    om0[b] = X[I_OM + b]
                    X[I_WS + b] = 0.0
                    fast[b] = False
        if t > t0 and rec_every > 0 and (t - 1) % rec_every == 0 and nrec < rec.shape[1]:
            nrec += 1
        if t < t1:
            # -- integrate step t of every run together (results used where fast) ------
            for _k in range(nsub):
                for b in range(B):
                    X[b], X[I_OM + b], X[I_ST + b], X[I_CT + b], X[I_SU + b], X[I_CU + b] = rk4_step(
                        X[b], X[I_OM + b], X[I_ST + b], X[I_CT + b], X[I_SU + b], X[I_CU + b], X[I_WS + b],
                        0.0, h, Pt)
    for b in range(B):
        stats[b, ST_MAX_E] = max_e[b]
        states[b, 0] = X[b]
        states[b, 1] = X[I_OM + b]
        states[b, 2] = u[b]
        states[b, 3] = w[b]
        states[b, 4] = c[b]
        states[b, 5] = mem[b]
        states[b, 6] = cur_a[b]
        states[b, 7] = left[b]
        states[b, 8] = tr_s[b]
        states[b, 9] = tr_r[b]
        states[b, 10] = tr_d[b]
        states[b, 11] = rep[b]
        states[b, 12] = low[b]
        for k in range(dl[b]):
            states[b, S_DELAY_BUF + k] = dq[b, k]
    return nrec


# ----------------------------------------------------------------------------- the kernel's inputs
@dataclass
class Compiled:
    """The packed arrays of a configuration, as the hot code reads them."""

    P: np.ndarray
    A: np.ndarray
    G: np.ndarray
    T: np.ndarray
    actions: np.ndarray
    n_states: int
    n_steps: int
    E: np.ndarray = None

    @classmethod
    def from_config(cls, cfg: Config) -> Compiled:
        return cls(
            P=plant_array(cfg.plant_params),
            A=actuator_array(cfg.actuator, cfg.run.dt, cfg.run.substeps),
            G=grid_array(cfg.grid),
            T=task_array(cfg),
            actions=action_codes(cfg.actuator.actions),
            n_states=encoded_states(cfg),
            n_steps=cfg.run.steps_per_episode,
            E=encoder_array(cfg),
        )
