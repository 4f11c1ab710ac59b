"""The rig's model file: ``model.npz`` saved atomically after every episode, read back to resume.

Functions of a :class:`acrolearn.rig.runtime.RigRuntime` (``rt``), which calls them as its
methods ``new_model``, ``save``, ``load`` and ``load_model``.
"""

from __future__ import annotations

import numpy as np

from acrolearn.config.errors import ConfigError
from acrolearn.learning.model import TabularModel
from acrolearn.mdp.grid import solver_order

MODEL_NAME = "model.npz"


def new_model(rt) -> TabularModel:
    """An empty model of the runtime's state space (the paper's learner: band-ordered for the solver)."""
    g = rt.cfg.grid
    weighted = rt.cfg.learner.forget_episodes > 0  # counts that forget (float weights)
    if rt.general:  # the grid's band ordering does not apply to an encoded state space
        return TabularModel(rt.n_states, len(rt.codes), rt.cfg.learner.successor_slots, weighted=weighted)
    return TabularModel(g.grid_states, len(rt.codes), rt.cfg.learner.successor_slots,
                        order=solver_order(g.n_theta, g.n_thetad), weighted=weighted)


def save(rt, model: TabularModel, episodes_done: int):
    """Write ``model.npz`` atomically: a failure leaves the previous model as it was."""
    import io

    from acrolearn.learning.modelfile import save_model
    from acrolearn.outputs import write_file_atomic

    buf = io.BytesIO()
    save_model(buf, model, rt.cfg, {"episodes_done": int(episodes_done), "rig": "acrolearn.rig"})
    path = rt.out / MODEL_NAME
    try:
        write_file_atomic(path, buf.getvalue(), fsync=True)
    except OSError as e:
        raise OSError(e.errno, e.strerror, str(path)) from None
    rt.saved_episodes = int(episodes_done)
    rt.files_changed()


def load(rt) -> tuple[TabularModel, int]:
    """The saved model and its episode count, or a fresh model and 0.  A model file that
    cannot be read or does not fit the config raises ConfigError naming it."""
    p = rt.out / MODEL_NAME if rt.out is not None else None
    if p is None or not (p.exists() or p.is_symlink()):
        return rt.new_model(), 0
    try:
        return rt.load_model(p)
    except ConfigError as e:
        msg = str(e).removeprefix("policy: ")
        raise ConfigError(f"--out: cannot resume: {msg if str(p) in msg else f'{p}: {msg}'}") from None
    except Exception as e:  # a corrupt, truncated or inconsistent file (zip, zlib, EOF, index, memory)
        raise ConfigError(f"--out: cannot resume: {p} is not a readable acrolearn model file "
                          f"({type(e).__name__}); move it away to start afresh in a new folder") from None


def files_changed(rt):
    """Keep the manifest of an output folder (``rig learn``'s) listing the files it holds."""
    from acrolearn.outputs import MANIFEST, update_manifest

    if rt.out is None or not (rt.out / MANIFEST).exists():
        return
    names = {p.name for p in rt.out.iterdir() if p.name != MANIFEST}
    if names != getattr(rt, "_listed", None):
        update_manifest(rt.out)
        rt._listed = names


def load_model(rt, path) -> tuple[TabularModel, int]:
    """A model file that must fit this runtime's config (grid, actions, encoder), ready for
    policy iteration; and the episodes it was learned in (0 when it does not say)."""
    from acrolearn.config.schema import MAX_EPISODES
    from acrolearn.store.artifacts import load_model as read_model

    model, _, meta = read_model(path, expect=rt.cfg)
    done = meta.get("episodes_done", 0)
    if isinstance(done, bool) or not isinstance(done, int) or not 0 <= done <= MAX_EPISODES:
        raise ConfigError(f"policy: {path} says episodes_done = {done!r}; allowed an integer in "
                          f"[0, {MAX_EPISODES:,}] (MAX_EPISODES)")
    if not rt.general:
        g = rt.cfg.grid
        model.order = solver_order(g.n_theta, g.n_thetad)
        model.border = int(np.argmax(model.order))
    return model, done


