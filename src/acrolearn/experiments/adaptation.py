"""Adaptation: the plant changes at an episode and the learner keeps learning; its recovery time K.

Each learner is trained on the nominal plant for ``at`` episodes; then the plant changes (one
perturbation of :mod:`acrolearn.experiments.robustness` at the level of :data:`ADAPT_LEVELS`) and
the same runs go on learning for ``after`` episodes (:func:`acrolearn.learning.train.train` with
``resume``: the models, values, policies and random generators carry over).  The reference is
the final LC30 of the same learner trained from scratch on the changed plant for ``at``
episodes.

K (:func:`recovery_episode`) is the first episode after the change (1: the first episode on the
new plant) from which the mean over runs of a ``window``-episode trailing LC stays at or above
the reference minus ``tol`` until the last episode observed.  The trailing LC averages the
episodes after the change only (the first window - 1 average what exists), so nominal episodes
never count toward recovery; a learner that ends above the reference (it kept what still holds)
has recovered.  Not reached: K is None, and its interval's upper end is ``after + 1``.  The
interval is a stratified bootstrap over runs (the continued runs and the reference runs,
each resampled on its own; :func:`acrolearn.analysis.intervals.bootstrap_interval`).
"""

from __future__ import annotations

import numpy as np

from acrolearn.analysis.curves import final_lc30, moving_average
from acrolearn.analysis.intervals import bootstrap_interval, mean_interval
from acrolearn.config.errors import ConfigError
from acrolearn.config.schema import Config
from acrolearn.experiments.robustness import PERTURBATIONS, perturbed_config

__all__ = ["ADAPT_LEVELS", "WINDOW", "TOL", "changed_config", "recovery_episode", "recovery", "reference", "run",
           "with_recovery"]

#: the plant changes of the adaptation experiment: perturbation -> level (units of PERTURBATIONS)
ADAPT_LEVELS = {"m2": -25.0, "servo": -25.0, "d1": 3.0, "delay": 30.0}
#: changes the training kernel cannot apply (its plant has no sensor noise): refused, one line
NOT_TRAINABLE = {"noise": "the training plant has no sensor", "combined": "it includes sensor noise",
                 "imu": "the training plant has no IMU"}
WINDOW = 10  # episodes of the trailing LC
TOL = 0.2  # LC units below the reference that count as recovered


def changed_config(cfg: Config, change: str, level: float) -> Config:
    """``cfg`` on the plant changed by ``change`` at ``level``: the robustness sweep's
    :func:`acrolearn.experiments.robustness.perturbed_config`, and a delay (ms) as training's fixed
    actuation delay (``learner.random_delay_min_ms`` = ``random_delay_ms`` = the level: the kernel
    delays every setpoint by that many control steps)."""
    if change == "delay":
        return cfg.with_overrides({"learner.random_delay_ms": level, "learner.random_delay_min_ms": level})
    return perturbed_config(cfg, change, level)


def check_changes(names) -> list[str]:
    """The perturbations of an adaptation run (default every one of :data:`ADAPT_LEVELS`); ConfigError naming
    the allowed ones otherwise."""
    names = list(names or ADAPT_LEVELS)
    for p in names:
        if p in NOT_TRAINABLE:
            raise ConfigError(f"--perturbation: {p} cannot change the plant while learning ({NOT_TRAINABLE[p]}); "
                              f"allowed with --adapt: {', '.join(ADAPT_LEVELS)}")
        if p not in ADAPT_LEVELS:
            allowed = ", ".join(ADAPT_LEVELS)
            raise ConfigError(f"--perturbation: unknown perturbation {p!r}; allowed with --adapt: {allowed}")
    return names


def _trailing(lc_after: np.ndarray, window: int) -> np.ndarray:
    """Each run's trailing ``window``-episode LC over the episodes after the change (runs x episodes)."""
    return np.array([moving_average(x, window) for x in np.atleast_2d(lc_after)])


def _first_stay(curve: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """1-based first index from which ``curve[..., k] >= floor[...]`` holds to the end (len + 1: never)."""
    ok = curve >= floor[..., None]
    n = curve.shape[-1]
    bad = ~ok
    last_bad = np.where(bad.any(axis=-1), n - 1 - np.argmax(bad[..., ::-1], axis=-1), -1)
    return last_bad + 2


def recovery_episode(lc_after, reference: float, window: int = WINDOW, tol: float = TOL) -> int | None:
    """K of the runs' LC after the change (runs x episodes) against ``reference`` (a final LC30): the
    first episode from which the mean over runs of the trailing LC stays >= reference - tol; None if
    it does not by the last episode."""
    mean = _trailing(np.asarray(lc_after, float), window).mean(axis=0)
    k = int(_first_stay(mean, np.asarray(reference - tol)))
    return k if k <= mean.size else None


def recovery(lc_after, reference_runs, window: int = WINDOW, tol: float = TOL, level: float = 0.95,
             seed: int = 0) -> dict:
    """K with its ``level`` interval (stratified bootstrap over the continued runs and the reference
    runs).  lc_after: runs x episodes after the change; reference_runs: each reference run's final LC30."""
    lc_after = np.atleast_2d(np.asarray(lc_after, float))
    ref = np.asarray(reference_runs, float)
    trail = _trailing(lc_after, window)  # runs x episodes
    n_ep = trail.shape[1]

    def stat(ia, ir, axis=-1):
        ia, ir = np.asarray(ia, dtype=np.int64), np.asarray(ir, dtype=np.int64)
        curves = trail[ia].mean(axis=-2)  # (..., episodes)
        return _first_stay(curves, ref[ir].mean(axis=-1) - tol).astype(float)

    k = recovery_episode(lc_after, float(ref.mean()), window, tol)
    out = {"K": k, "reached": k is not None, "horizon": n_ep, "reference": float(ref.mean()), "window": window,
           "tol": tol, "level": level, "ci_low": None, "ci_high": None,
           "mean_trailing_lc": trail.mean(axis=0).tolist()}
    if lc_after.shape[0] >= 2 and ref.size >= 2:
        lo, hi = bootstrap_interval([np.arange(lc_after.shape[0]), np.arange(ref.size)], stat, level, seed=seed)
        out["ci_low"], out["ci_high"] = float(lo), float(hi)  # n_ep + 1: not reached in that resample
    return out


def reference(cfg: Config, change: str, at: int = 300, runs: int | None = None, workers: int | None = None,
              progress=None) -> list[float]:
    """Each run's final LC30 of ``cfg`` trained from scratch for ``at`` episodes on the plant changed by
    ``change`` (``runs`` runs, default ``cfg.run.runs``): the reference of :func:`run`."""
    from acrolearn.learning.train import train

    n = cfg.run.runs if runs is None else runs
    if n < 2:
        raise ConfigError(f"reference runs: at least 2 for an interval, got {n}")
    pcfg = changed_config(cfg, check_changes([change])[0], ADAPT_LEVELS[change])
    res = train(pcfg.with_overrides({"run.episodes": at, "run.runs": n}), workers=workers, progress=progress)
    return [final_lc30(r.episodes["mean_reward"]) for r in res]


def run(cfg: Config, changes=None, at: int = 300, after: int = 100, workers: int | None = None,
        progress=None, reference_runs: int | None = None, on_stage=None, references: dict | None = None) -> dict:
    """Train ``cfg`` (``cfg.run.runs`` runs) for ``at`` episodes, change the plant, learn ``after`` more;
    the reference from scratch on each changed plant (:func:`reference`, ``reference_runs`` runs, default
    as many); K per change (:func:`recovery`).

    progress(stage, run, episodes_done), if given, is called as episodes finish; on_stage(stage) as each
    stage ends.  ``references``: change -> the reference runs' final LC30, computed elsewhere (an empty
    dict: none, and no K; :func:`with_recovery` adds it later).  Returns a JSON-ready dict.
    """
    from acrolearn.learning.train import train

    changes = check_changes(changes)
    n_ref = cfg.run.runs if reference_runs is None else reference_runs
    if n_ref < 2:
        raise ConfigError(f"reference runs: at least 2 for an interval, got {n_ref}")
    done = on_stage or (lambda stage: None)
    given = references is not None

    def prog(stage):
        return None if progress is None else (lambda r, ep: progress(stage, r, ep))

    nominal = train(cfg.with_overrides({"run.episodes": at}), workers=workers, progress=prog("nominal"))
    lc_nom = np.array([r.episodes["mean_reward"] for r in nominal])
    done("nominal")
    out = {"preset": cfg.name, "at": at, "after": after, "runs": len(nominal), "reference_runs": n_ref,
           "window": WINDOW, "tol": TOL,
           "nominal_final_lc30": mean_interval([final_lc30(x) for x in lc_nom]),
           "nominal_lc": lc_nom.mean(axis=0).tolist(), "changes": {}}
    for p in changes:
        level = ADAPT_LEVELS[p]
        pcfg = changed_config(cfg, p, level)
        cont = train(pcfg.with_overrides({"run.episodes": after}), workers=workers, resume=nominal,
                     progress=prog(f"{p} after"))
        done(f"{p} after")
        lc_after = np.array([r.episodes["mean_reward"] for r in cont])
        out["changes"][p] = {"what": PERTURBATIONS[p][0], "level": level, "unit": PERTURBATIONS[p][1],
                             "final_lc30_after": mean_interval([final_lc30(x) for x in lc_after]),
                             "lc_after_runs": lc_after.tolist(),
                             "wall_seconds": float(sum(r.wall_seconds for r in cont))}
        if not given:
            refs = reference(cfg, p, at, n_ref, workers, progress=prog(f"{p} scratch"))
            done(f"{p} scratch")
        elif p in references:
            refs = references[p]
        else:
            continue
        with_recovery(out["changes"][p], refs)
    out["wall_seconds_nominal"] = float(sum(r.wall_seconds for r in nominal))
    return out


def with_recovery(change: dict, reference_runs) -> dict:
    """Add the reference (each run's final LC30 from scratch) and K (:func:`recovery`) to a change of
    :func:`run`'s result (its ``lc_after_runs``)."""
    change["reference_final_lc30"] = mean_interval(reference_runs)
    change["recovery"] = recovery(np.array(change["lc_after_runs"]), reference_runs)
    return change


def k_text(rec: dict) -> str:
    """K and its interval in words ("12 [8, 17]", "not reached in 100 [60, >100]")."""
    n = rec["horizon"]

    def end(v):
        return "-" if v is None else (f">{n}" if v > n else f"{v:.0f}")

    k = f"{rec['K']}" if rec["reached"] else f"not reached in {n}"
    return f"{k} [{end(rec['ci_low'])}, {end(rec['ci_high'])}]"
