"""The one Python decision maker of a tabular policy: decide, hold, explore.

:class:`Agent` holds a policy over the encoded states of :mod:`acrolearn.mdp.encoding`, the elbow
memory that is part of that state, the decision in flight and how many control steps it is
still held (``learner.hold_steps``), and the exploration in flight.  Each control step:

- ``s = agent.state(g, u)``: the encoded state of grid cell ``g`` and elbow angle ``u`` (with
  the agent's memory); only needed where a decision is due (``agent.due``) or to be logged;
- ``a = agent.decide(s, rng)``: the action index.  A decision is held for ``hold_steps``
  steps.  Without ``rng`` every decision is greedy, ``policy[s]``.  With ``rng`` each
  decision draws one uniform; an exploratory action that still lasts is kept (a ``"repeat"``),
  else with probability ``epsilon`` the action is uniform among the actions (``"explore"``;
  with ``explore_decisions`` Z > 1 one more draw: it is kept for 1 ... Z decisions), else
  greedy.  ``agent.kind`` says which (``None`` while a decision is held);
- ``agent.moved(du)``: the elbow moved by ``du`` during the step (the memory follows it);
- ``agent.saw(e)``: the step ended at task energy ``e`` (the stall bit's count follows it;
  a grid exit's step counts as energy beyond the grid, ``math.inf``);
- ``agent.restarted()``: after a grid exit (a restart) or a transition cut short, the next
  step is a new decision.

Used by :class:`acrolearn.control.tabular.TabularPolicy` (greedy, on the simulated plant) and the
rig's :meth:`acrolearn.rig.runtime.RigRuntime.episode` (epsilon-greedy, on the IMU); the
compiled training kernel (:mod:`acrolearn.learning.kernel`) does the same in numba, and the C header
of :mod:`acrolearn.export.c_header` the greedy part.
"""

from __future__ import annotations

import numpy as np

from acrolearn.mdp.encoding import E_HOLD, E_REPEAT, E_STALL_X, encode, memory_after, stall_after, stall_digit

GREEDY, EXPLORE, REPEAT = "greedy", "explore", "repeat"


class Agent:
    """A tabular policy's decisions: ``decide`` (see the module's docstring).

    ``policy``: action index per encoded state (read at each decision, so a model's policy
    array may be passed and replaced between episodes by building a new agent); ``E``: the
    encoder array (:func:`acrolearn.mdp.encoding.encoder_array`; it gives ``hold_steps`` and
    ``explore_decisions``); ``n_actions``: the actions to explore among; ``epsilon``: the
    probability that a decision explores (when ``decide`` gets an ``rng``).
    """

    __slots__ = ("policy", "E", "n_actions", "hold", "zmax", "epsilon", "m", "a", "left", "rep", "kind",
                 "decisions", "explored", "repeats", "low")

    def __init__(self, policy: np.ndarray, E: np.ndarray, n_actions: int, epsilon: float = 0.0):
        self.policy = policy
        self.E = E
        self.n_actions = int(n_actions)
        self.hold = int(E[E_HOLD])
        self.zmax = int(E[E_REPEAT])
        self.epsilon = float(epsilon)
        self.reset()

    def reset(self):
        """A new run: no decision in flight, memory 0, the counters at 0."""
        self.m = 0  # elbow memory (direction: 0 down / 1 up; or the last action)
        self.low = 0  # control steps of low energy (the stall bit, learner.stall_seconds)
        self.a: int | None = None  # the action in flight
        self.left = 0  # control steps left of the decision in flight
        self.rep = 0  # decisions an exploratory action still lasts
        self.kind: str | None = None  # how the last step's action came: greedy, explore, repeat, None (held)
        self.decisions = self.explored = self.repeats = 0

    @property
    def due(self) -> bool:
        """Is the next step a new decision?"""
        return self.left <= 0

    def state(self, g: int, u: float) -> int:
        """The encoded state of grid cell ``g`` and elbow angle ``u`` with the agent's memory."""
        return int(encode(g, u, self.m + stall_digit(self.low, self.E), self.E))

    def decide(self, s: int | None, rng: np.random.Generator | None = None) -> int:
        """The action index of this control step in encoded state ``s`` (read only where a
        decision is due); ``rng``: epsilon-greedy with exploration that lasts (else greedy)."""
        self.kind = None
        if self.left <= 0:
            if rng is None:
                self.a = int(self.policy[s])
                self.kind = GREEDY
            else:
                x = rng.random()  # one uniform per decision, also when a repeat makes it unused
                if self.rep > 0:  # an exploratory action that lasts several decisions
                    self.rep -= 1
                    self.explored += 1
                    self.repeats += 1
                    self.kind = REPEAT
                elif x < self.epsilon:
                    self.a = int(rng.integers(self.n_actions))
                    if self.zmax > 1:  # its duration: 0 ... zmax-1 repeats
                        self.rep = int(rng.integers(self.zmax))
                    self.explored += 1
                    self.kind = EXPLORE
                else:
                    self.a = int(self.policy[s])
                    self.kind = GREEDY
                if self.kind != GREEDY and self.E[E_STALL_X] > 0:  # learner.stall_explore_restarts
                    self.low = 0
            self.decisions += 1
            self.left = self.hold
        self.left -= 1
        return self.a

    def moved(self, du: float):
        """The elbow moved by ``du`` [rad] in the step of the action in flight."""
        self.m = int(memory_after(self.m, self.a, du, self.E))

    def saw(self, energy: float):
        """The step ended at task energy ``energy`` (a grid exit: ``math.inf``)."""
        self.low = int(stall_after(self.low, energy, self.E))

    def restarted(self):
        """The next step is a new decision (after a restart, or a transition cut short)."""
        self.left = 0
