"""The learner's section of the configuration: :class:`LearnerParams`, the paper's tabular learner
and the general learner's options (``docs/general-learner.md``), re-exported by
:mod:`acrolearn.config.schema`."""

from __future__ import annotations

from dataclasses import dataclass

from acrolearn.config.domains import Limit, choice, flag, integer, real, validate
from acrolearn.config.errors import fail

__all__ = ["LearnerParams", "MAX_POLICY_ITERATIONS", "MAX_DELAY_STEPS", "MIN_FORGET_EPISODES", "check_random_delay",
           "delay_steps_range"]

MAX_POLICY_ITERATIONS = Limit(1_000_000, "MAX_POLICY_ITERATIONS")
MAX_DELAY_STEPS = Limit(16, "MAX_DELAY_STEPS, the kernel's delay buffer")
#: the shortest time constant of counts that forget: exp(-1/tau) = 3.7e-44 per episode, still far above the
#: floor that empties a row (acrolearn.learning.forgetting.FORGET_FLOOR); a shorter one underflows to 0
MIN_FORGET_EPISODES = 0.01


@dataclass(frozen=True)
class LearnerParams:
    """The paper's model-based tabular learner.

    gamma: discount per decision (0 < gamma < 1); epsilon: exploration probability in
    [0, 1]; evaluation: ``exact`` (sparse LU solve of the Bellman equation of the current
    policy) or ``iterative`` (Gauss-Seidel sweeps until max |delta v| < tol, warm-started,
    the paper's literal description); max_policy_iterations bounds the improvement loop
    after each episode; successor_slots is the initial width of the sparse successor list
    (it grows when a state-action pair sees more successors).

    The general learner ("Beyond the paper"; all off by default, which is the paper's
    learner): elbow_cells N >= 1 adds the elbow angle u in N equal cells of
    [u_min, u_max] to the state (1: not in the state); elbow_memory adds the sign of the
    last elbow motion (``direction``) or the last action (``last_action``) to the state
    (``none``: neither); hold_steps k >= 1 holds each decision for k control steps (one
    transition = k steps, its reward the discounted sum of theirs, discounted by gamma^k
    to the next decision); epsilon_decay >= 0 makes the exploration probability
    epsilon / (1 + epsilon_decay * episode) (0: constant, the paper's);
    explore_decisions Z >= 1 repeats an exploratory action for 1 ... Z decisions, uniformly
    (temporally extended epsilon-greedy, Dabney, Ostrovski and Barreto, ICLR 2021; 1: one
    decision, the paper's).  The duration comes from the same uniform draw that chose the
    action, so the random stream is the same with and without it.  stall_seconds T > 0 adds a
    stall bit to the memory: on while the task energy E has stayed below stall_energy * E_d
    (rotation: of theta_d,target^2 / 2) for the last T seconds, which tells an energy-neutral
    dither near rest from a passage through the same cells (0: off).  stall_levels K > 1 splits
    the stalled memory into K values by the time stalled (a dwell counter): level j from (j+1) T
    to (j+2) T, j = 0 ... K-1 (the last one open).
    stall_explore_restarts: an exploratory decision (and each repeat of one) restarts the stall
    count, so that an escape that exploration caused is not learned as the greedy action's in a
    stalled state.

    Adaptation: forget_episodes tau > 0 makes the counts forget with the time constant tau
    episodes (after each episode every count and reward sum is multiplied by exp(-1/tau));
    P and R are ratios of counts, so they follow the recent episodes while a row that sees
    no new data keeps its estimate (0: off, the counts of the paper).
    """

    gamma: float = real(0.999, gt=0, lt=1)
    epsilon: float = real(0.1, ge=0, le=1)
    evaluation: str = choice("exact", ("exact", "iterative"))
    tol: float = real(1e-3, gt=0)
    max_policy_iterations: int = integer(100, ge=1, le=MAX_POLICY_ITERATIONS)
    successor_slots: int = integer(8, ge=1, le=4096)
    # the general learner's options came after the first stored results (0.1.dev): since= leaves
    # them out of the config identity at their defaults, the paper's learner (acrolearn.config.identity)
    elbow_cells: int = integer(1, ge=1, le=360, note="(1: elbow angle not in the state)", since="0.1")
    elbow_memory: str = choice("none", ("none", "direction", "last_action"), since="0.1")
    hold_steps: int = integer(1, ge=1, le=1000, since="0.1")
    epsilon_decay: float = real(0.0, ge=0, since="0.1")
    explore_decisions: int = integer(1, ge=1, le=10_000, note="(1: the paper's one-decision exploration)",
                                     since="0.1")
    # never stuck at rest (docs/general-learner.md): a stall bit in the state, on while the task
    # energy has stayed below stall_energy * E_d for the last stall_seconds (0: off, the paper's state)
    stall_seconds: float = real(0.0, ge=0, le=100, note="(0: off)", since="0.2")
    stall_energy: float = real(0.1, gt=0, le=1, note="(a fraction of E_d)", since="0.2")
    # ---- never stuck at rest, the stall's refinements (docs/general-learner.md, "Never stuck at
    # rest"), all off by default: stall_levels splits the stalled memory by the time stalled, in
    # steps of stall_seconds (1: the single stall bit)
    stall_levels: int = integer(1, ge=1, le=16, note="(1: one stall bit)", since="0.3")
    # an exploratory decision restarts the stall count: stalled states then hold only what the
    # greedy policy does after stall_seconds without exploration (false: exploration counts too)
    stall_explore_restarts: bool = flag(False, since="0.3")

    # ---- domain randomisation (docs/general-learner.md, "Robust training"): per training episode
    # each run draws its plant and servo from these ranges (all off by default: the nominal plant);
    # the draws come from a stream of their own (acrolearn.learning.domain), the paper's is untouched
    random_m2: float = real(0.0, ge=0, lt=1, note="(m2 x U(1 - r, 1 + r); 0: off)", since="0.3")
    random_d1_min: float = real(1.0, ge=0, le=100, note="(d1 x U(min, max); 1, 1: off)", since="0.3")
    random_d1_max: float = real(1.0, ge=0, le=100, note="(d1 x U(min, max); 1, 1: off)", since="0.3")
    random_servo: float = real(0.0, ge=0, lt=1, note="(servo_speed x U(1 - r, 1 + r); 0: off)", since="0.3")
    random_delay_ms: float = real(0.0, ge=0, le=1000, note="(actuation delay of 0 ... this, whole control "
                                  "steps, uniform; 0: off)", since="0.3")
    # the shortest delay drawn (random_delay_min_ms = random_delay_ms: a fixed delay in training,
    # as the adaptation experiment's changed plant has)
    random_delay_min_ms: float = real(0.0, ge=0, le=1000, note="(the delay drawn from this ... "
                                      "random_delay_ms)", since="0.3")

    # -- adaptation (docs/general-learner.md, "Adaptation"): counts that forget.  After every episode
    # the counts N(s, a, s'), N(s, a) and the reward sums are multiplied by exp(-1 / forget_episodes),
    # so an episode k episodes ago weighs exp(-k / forget_episodes) (0: off, the paper's counts)
    forget_episodes: float = real(0.0, ge=0, le=1e6, note="(a time constant in episodes, 0 or at least "
                                  "MIN_FORGET_EPISODES = 0.01; 0: off, never forget)",
                                  since="0.3")

    def __post_init__(self):
        validate(self, "learner")
        if self.stall_levels > 1 and self.stall_seconds == 0.0:
            fail("learner.stall_levels", f"{self.stall_levels} needs the stall bit on (learner.stall_seconds > 0)")
        if self.stall_explore_restarts and self.stall_seconds == 0.0:
            fail("learner.stall_explore_restarts", "true needs the stall bit on (learner.stall_seconds > 0)")
        if self.random_delay_min_ms > self.random_delay_ms:
            fail("learner.random_delay_min_ms", f"must be <= random_delay_ms = {self.random_delay_ms:g}, "
                 f"got {self.random_delay_min_ms:g}")
        if 0.0 < self.forget_episodes < MIN_FORGET_EPISODES:
            fail("learner.forget_episodes", f"must be 0 (off) or in [{MIN_FORGET_EPISODES:g}, 1e+06] (a time "
                 f"constant in episodes), got {self.forget_episodes!r}")
        if self.random_d1_min > self.random_d1_max:
            fail("learner.random_d1_min", f"must be <= random_d1_max = {self.random_d1_max:g}, "
                 f"got {self.random_d1_min:g}")

    @property
    def randomized(self) -> bool:
        """True when a training episode draws its plant or servo (domain randomisation)."""
        return (self.random_m2 > 0 or self.random_servo > 0 or self.random_delay_ms > 0
                or (self.random_d1_min, self.random_d1_max) != (1.0, 1.0))

    @property
    def is_paper_learner(self) -> bool:
        """True when none of the general learner's options is on."""
        return (self.elbow_cells == 1 and self.elbow_memory == "none" and self.hold_steps == 1
                and self.epsilon_decay == 0.0 and self.explore_decisions == 1 and self.stall_seconds == 0.0)

    def epsilon_at(self, episode: int) -> float:
        """Exploration probability in episode ``episode`` (0-based)."""
        return self.epsilon / (1.0 + self.epsilon_decay * episode)


def delay_steps_range(le: LearnerParams, dt: float) -> tuple[int, int]:
    """The shortest and the longest training delay in control steps of ``dt``
    (``learner.random_delay_min_ms``, ``random_delay_ms``); refused (one line) above :data:`MAX_DELAY_STEPS`."""
    return int(round(le.random_delay_min_ms / 1000.0 / dt)), check_random_delay(le, dt)


def check_random_delay(le: LearnerParams, dt: float) -> int:
    """The largest training delay in control steps of ``dt`` (``learner.random_delay_ms``); refused
    (one line) above :data:`MAX_DELAY_STEPS`."""
    n = int(round(le.random_delay_ms / 1000.0 / dt))
    if n > MAX_DELAY_STEPS:
        fail("learner.random_delay_ms", f"must round to at most {int(MAX_DELAY_STEPS)} control steps of dt = {dt:g} s "
             f"({MAX_DELAY_STEPS * dt * 1000:g} ms; limit {MAX_DELAY_STEPS.name}), got {le.random_delay_ms:g}")
    return n
