"""State encoders of the general tabular learner ("Beyond the paper").

The paper's state is the (theta, theta_d) grid cell g (or the terminal state).  The
general learner composes it with, optionally, the elbow angle u in N equal cells of
[u_min, u_max] and a memory m of the elbow: the sign of its last motion (2 values) or the
last action (n_actions values)::

    s = (g * N + i_u) * D + m         for g inside the grid,
    s = n_grid * N * D                 the terminal state.

With N = 1 and no memory (D = 1) this is the paper's s = g, terminal = n_grid.  With a stall
bit (``learner.stall_seconds`` > 0) the memory m has 2 D values: m + D while the task energy has
stayed below ``stall_energy`` * E_d for the last stall_seconds (:func:`stall_after`, :func:`stall_digit`);
with K stall levels (``learner.stall_levels``, the time stalled) (1 + K) D values, m + (1 + j) D at
stall level j.
"""

from __future__ import annotations

import numpy as np

from acrolearn._jit import njit
from acrolearn.config.schema import Config
from acrolearn.mdp.grid import grid_states

E_N = 0  # elbow cells N
E_MEM = 1  # 0 none, 1 direction, 2 last action
E_D = 2  # memory values D
E_HOLD = 3  # control steps per decision
E_NGRID = 4  # (theta, theta_d) cells
E_TERM = 5  # terminal state of the encoded space
E_UMIN = 6  # rad
E_UMAX = 7  # rad
E_REPEAT = 8  # decisions an exploratory action lasts: 1 ... this, uniformly
E_STALL = 9  # control steps of low energy after which the stall bit is on (0: no stall bit)
E_STALL_E = 10  # the low-energy threshold: stall_energy * E_d
E_DMEM = 11  # values of the elbow memory alone (E_D = (1 + K) E_DMEM with the stall bit or K levels)
E_STALL_K = 12  # stall levels K (1: one stall bit)
E_STALL_X = 13  # 1: an exploratory decision restarts the stall count (learner.stall_explore_restarts)
ENC_SIZE = 14

MEM_NONE = 0
MEM_DIRECTION = 1
MEM_LAST_ACTION = 2


def encoder_array(cfg: Config) -> np.ndarray:
    import math

    le = cfg.learner
    n_grid = grid_states(cfg.grid) - 1
    mem = {"none": MEM_NONE, "direction": MEM_DIRECTION, "last_action": MEM_LAST_ACTION}[le.elbow_memory]
    d = {MEM_NONE: 1, MEM_DIRECTION: 2, MEM_LAST_ACTION: len(cfg.actuator.actions)}[mem]
    stall = int(round(le.stall_seconds / cfg.run.dt))
    out = np.empty(ENC_SIZE)
    out[E_N] = le.elbow_cells
    out[E_MEM] = mem
    out[E_D] = (1 + le.stall_levels) * d if stall > 0 else d
    out[E_HOLD] = le.hold_steps
    out[E_NGRID] = n_grid
    out[E_TERM] = n_grid * le.elbow_cells * out[E_D]
    out[E_UMIN] = math.radians(cfg.actuator.u_min_deg)
    out[E_UMAX] = math.radians(cfg.actuator.u_max_deg)
    out[E_REPEAT] = le.explore_decisions
    out[E_STALL] = stall
    e_d = cfg.target_value if cfg.task.kind == "energy" else 0.5 * cfg.target_value**2
    out[E_STALL_E] = le.stall_energy * e_d
    out[E_DMEM] = d
    out[E_STALL_K] = le.stall_levels
    out[E_STALL_X] = 1.0 if le.stall_explore_restarts else 0.0
    return out


def encoded_states(cfg: Config) -> int:
    """States of the learner's encoded space (grid cell x elbow cell x memory), the terminal state
    included: the size of the model's policy and values.  For the paper's learner (one elbow
    cell, no memory) it equals :func:`acrolearn.mdp.grid.grid_states`."""
    return int(encoder_array(cfg)[E_TERM]) + 1


n_states = encoded_states  # the old name, kept for one release: use encoded_states


@njit
def encode(g, u, m, E):
    """Encoded state of grid cell ``g`` (terminal if >= n_grid), elbow angle ``u``, memory ``m``."""
    n_grid = int(E[E_NGRID])
    if g >= n_grid:
        return int(E[E_TERM])
    n = int(E[E_N])
    iu = 0
    if n > 1:
        iu = int((u - E[E_UMIN]) / (E[E_UMAX] - E[E_UMIN]) * n)
        if iu < 0:
            iu = 0
        elif iu >= n:
            iu = n - 1
    return (g * n + iu) * int(E[E_D]) + m


@njit
def memory_after(m, a, du, E):
    """The elbow memory after a step with action index ``a`` that moved the elbow by ``du``."""
    kind = int(E[E_MEM])
    if kind == MEM_DIRECTION:
        if du > 1e-12:
            return 1
        if du < -1e-12:
            return 0
        return m
    if kind == MEM_LAST_ACTION:
        return a
    return 0


@njit
def stall_after(low, e, E):
    """Control steps of low energy after a step that ended at task energy ``e`` (``low`` before it).

    A step at or above ``E[E_STALL_E]`` (also a grid exit's, beyond the grid) starts the count again.
    """
    if e < E[E_STALL_E]:
        return low + 1
    return 0


@njit
def stall_digit(low, E):
    """The stall bit's part of the memory: 0 unless the energy has stayed low for k = ``E[E_STALL]``
    control steps (always 0 without a stall bit), then the memory's values D times 1 + j, j the
    stall level: 0 with one stall bit, with K = ``E[E_STALL_K]`` > 1 levels low // k - 1, at most K - 1."""
    k = E[E_STALL]
    if k <= 0 or low < k:
        return 0
    j = min(int(low // k) - 1, int(E[E_STALL_K]) - 1)
    return int(E[E_DMEM]) * (1 + j)
