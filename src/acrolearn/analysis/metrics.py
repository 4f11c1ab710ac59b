"""The metrics that claims use, computed for any resample of the runs at once.

Every metric belongs to one configuration label (its STRATUM: the runs resampled
together) and is a function of an index array ``idx`` of shape (..., n) into the label's
runs: the bootstrap (:mod:`acrolearn.analysis.intervals`) hands over thousands of resamples
in one array and gets one value per resample.  ``agg`` is the aggregate over runs: the
mean (verdicts) or the interquartile mean (reported beside it).

LC: mean reward per step of each episode (runs x episodes); LC30: its trailing 30-episode
moving average; episodes 1-based, negative = from the end.  Episode numbers that a curve
never reaches are reported as (episodes + 1): "not within the run".

- ``final(x)``  the aggregate of each run's final LC30 (mean LC of its last 30 episodes)
- ``std(x)``  sigma over runs of the final LC30;  ``std_at(x, k)``  sigma over runs of LC30 at k
- ``first(x)``  LC of episode 1;  ``at(x, k)``  LC30 at episode k
- ``mean_between(x, a, b)``  each run's mean LC over episodes a..b
- ``final_time(x, T)``  each run's mean LC over its last T seconds of learning (equal simulated
  time for configurations of different episode lengths)
- ``best_min_from(x, k)``  the best run's lowest LC30 from episode k on
- ``share_below(x, thr, k)``  share of the episodes >= k at which the aggregate LC30 curve is below thr
- ``settle(x[, tol])``  first episode from which the aggregate LC30 curve stays within tol (0.5) of its end
- ``stays_above(x, thr)``  first episode from which the aggregate LC30 curve stays >= thr
- ``reach(x, thr)``  first episode at which the aggregate LC30 curve is >= thr
- ``irregularity(x)``  sigma of the episode-to-episode LC differences, second half of each run
- ``irregularity_time(x, T)``  the same over blocks of T simulated seconds (the LC averaged over
  each block, weighted by episode length): equal simulated time for every episode length
- ``exits(x)``  grid exits per episode over the last 30 episodes
- ``exit_cost(x)``  LC of the second half's episodes with a grid exit minus that of those without
- ``final_time_after(x, T)``, ``irregularity_time_after(x, T)``  the same two on the reward after
  the first ``task.metric_after_s`` seconds of each episode ("lc_after": configurations that set it)
- ``run_value(x, name)``  the aggregate of a per-run value ("per_run": e.g. a greedy evaluation's)
- ``cmp(metric, controller, level)``  a metric of the controller comparison, over its start phases
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping

import numpy as np

from acrolearn.analysis.curves import moving_average
from acrolearn.analysis.intervals import iqm

__all__ = ["CENSORED", "METRICS", "NoData", "Metrics", "SETTLE_TOL", "WINDOW", "comparison_samples"]

WINDOW = 30
SETTLE_TOL = 0.5

# name -> (min args, max args); the first argument is a configuration label (a metric name for cmp)
METRICS: dict[str, tuple[int, int]] = {
    "final": (1, 1), "std": (1, 1), "best_min_from": (2, 2), "first": (1, 1), "at": (2, 2), "std_at": (2, 2),
    "mean_between": (3, 3), "final_time": (2, 2), "share_below": (3, 3), "settle": (1, 2), "stays_above": (2, 2),
    "reach": (2, 2), "irregularity": (1, 1), "irregularity_time": (2, 2), "exits": (1, 1), "exit_cost": (1, 1),
    "final_time_after": (2, 2), "irregularity_time_after": (2, 2), "run_value": (2, 2), "cmp": (3, 3),
}


#: the metrics that report an episode number, (episodes + 1) where the curve never gets there
CENSORED = ("reach", "settle", "stays_above")


class NoData(Exception):
    """A metric was asked for a configuration without data (or episodes the runs do not have)."""

    def __init__(self, what: str):
        super().__init__(what)
        self.what = what


def _ep(n: int, k, what: str) -> int:
    k = int(k)
    if k == 0:
        raise ValueError(f"{what}: episode 0 does not exist (episodes are 1-based)")
    if abs(k) > n:  # a shorter run than the claim speaks of (e.g. a test-sized study)
        raise NoData(f"{what}: episode {k} (the runs have {n})")
    return k - 1 if k > 0 else n + k


def _first_from(ok: np.ndarray) -> np.ndarray:
    """1-based first index from which ``ok`` (..., E) holds to the end; E + 1 if not even at the end."""
    e = ok.shape[-1]
    bad = ~ok
    last_bad = np.where(bad.any(-1), e - 1 - np.argmax(bad[..., ::-1], axis=-1), -1)
    return (last_bad + 2).astype(float)


def _agg_nan(v: np.ndarray, agg) -> np.ndarray:
    if agg is np.mean:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanmean(v, axis=-1)
    return np.array([iqm(r[np.isfinite(r)]) if np.isfinite(r).any() else np.nan
                     for r in v.reshape(-1, v.shape[-1])]).reshape(v.shape[:-1])


class Metrics:
    """Metric values of a study's data for resampled runs.

    data: label -> {"lc": runs x episodes, "grid_exits": same shape (optional),
    "episode_seconds": float (for the equal-time metrics)}; "compare" -> {"samples":
    {"controller@level": {metric: values per start phase}}}.
    """

    def __init__(self, data: Mapping[str, Mapping], window: int = WINDOW):
        self.data, self.w = data, window
        self._cache: dict = {}

    # ------------------------------------------------------------------ strata
    def stratum(self, name: str, args: tuple) -> tuple[str, int]:
        """(key, number of runs) of the sample a metric call resamples."""
        if name == "cmp":
            key = self._cmp_key(args[1], args[2])
            d = self.data.get("compare", {}).get("samples", {})
            if key not in d or not d[key]:
                raise NoData(f"comparison {key}")
            return "cmp:" + key, len(next(iter(d[key].values())))
        if name in ("exits", "exit_cost"):
            self._exits(args[0])
        return args[0], self._lc(args[0]).shape[0]

    @staticmethod
    def _cmp_key(controller, level) -> str:
        return f"{controller}@{float(level):g}"

    def _lc(self, x: str, key: str = "lc") -> np.ndarray:
        """runs x episodes of ``key``: "lc" (mean reward per step) or "lc_after" (after task.metric_after_s)."""
        d = self.data.get(x)
        if d is None or d.get(key) is None:
            raise NoData(x if key == "lc" else f"{x} ({key})")
        lc = np.asarray(d[key], dtype=float)
        if lc.ndim == 1:
            lc = lc[None, :]
        if lc.ndim != 2 or lc.size == 0:
            raise NoData(x if key == "lc" else f"{x} ({key})")
        return lc

    def _lc30(self, x: str) -> np.ndarray:
        key = ("lc30", x)
        if key not in self._cache:
            self._cache[key] = np.vstack([moving_average(r, self.w) for r in self._lc(x)])
        return self._cache[key]

    def _exits(self, x: str) -> np.ndarray:
        d = self.data.get(x)
        if d is None or d.get("grid_exits") is None or np.asarray(d["grid_exits"]).size == 0:
            raise NoData(f"{x} (grid exits)")
        return np.atleast_2d(np.asarray(d["grid_exits"], dtype=float))

    def _per_run(self, x: str, name: str, fn) -> np.ndarray:
        key = (name, x)
        if key not in self._cache:
            self._cache[key] = fn()
        return self._cache[key]

    def _seconds(self, x: str) -> float:
        s = self.data.get(x, {}).get("episode_seconds")
        if not s:
            raise NoData(f"{x} (episode length)")
        return float(s)

    # ------------------------------------------------------------------ metrics
    def censored_at(self, name: str, args: tuple) -> float | None:
        """The value a metric reports for "not within the run" (episodes + 1) where it can report one
        (``reach``, ``settle``, ``stays_above``: episode numbers of a curve); None for the others."""
        if name not in CENSORED:
            return None
        return float(self._lc30(args[0]).shape[-1] + 1)

    def value(self, name: str, args: tuple, idx: np.ndarray, agg=np.mean) -> np.ndarray:
        """The metric for every resample in ``idx`` (..., n) of its stratum."""
        return np.asarray(getattr(self, "m_" + name)(idx, agg, *args), dtype=float)

    def m_final(self, idx, agg, x):
        f = self._per_run(x, "final", lambda: self._lc(x)[:, -self.w:].mean(axis=1))
        return agg(f[idx], axis=-1)

    def m_std(self, idx, agg, x):
        f = self._per_run(x, "final", lambda: self._lc(x)[:, -self.w:].mean(axis=1))
        return f[idx].std(axis=-1)

    def m_best_min_from(self, idx, agg, x, k):
        a = self._lc30(x)
        m = a[:, _ep(a.shape[1], k, f"best_min_from({x!r})"):].min(axis=1)
        return m[idx].max(axis=-1)

    def m_first(self, idx, agg, x):
        return agg(self._lc(x)[:, 0][idx], axis=-1)

    def m_at(self, idx, agg, x, k):
        a = self._lc30(x)
        return agg(a[:, _ep(a.shape[1], k, f"at({x!r})")][idx], axis=-1)

    def m_std_at(self, idx, agg, x, k):
        a = self._lc30(x)
        return a[:, _ep(a.shape[1], k, f"std_at({x!r})")][idx].std(axis=-1)

    def m_mean_between(self, idx, agg, x, a, b):
        lc = self._lc(x)
        i, j = _ep(lc.shape[1], a, f"mean_between({x!r})"), _ep(lc.shape[1], b, f"mean_between({x!r})")
        if j < i:
            raise ValueError(f"mean_between({x!r}): episode range {a}..{b} is empty")
        return agg(lc[:, i:j + 1].mean(axis=1)[idx], axis=-1)

    def m_final_time(self, idx, agg, x, t, key="lc"):
        lc = self._lc(x, key)
        k = int(round(float(t) / self._seconds(x)))
        if not 1 <= k <= lc.shape[1]:
            raise NoData(f"final_time({x!r}): {t:g} s is {k} episodes (the runs have {lc.shape[1]})")
        return agg(lc[:, -k:].mean(axis=1)[idx], axis=-1)

    def m_final_time_after(self, idx, agg, x, t):
        return self.m_final_time(idx, agg, x, t, "lc_after")

    def _curve(self, x, idx, agg):
        return agg(self._lc30(x)[idx], axis=-2)  # (..., episodes)

    def m_share_below(self, idx, agg, x, thr, k):
        m = self._curve(x, idx, agg)
        return (m[..., _ep(m.shape[-1], k, f"share_below({x!r})"):] < thr).mean(axis=-1)

    def m_settle(self, idx, agg, x, tol=SETTLE_TOL):
        m = self._curve(x, idx, agg)
        return _first_from(np.abs(m - m[..., -1:]) <= tol)

    def m_stays_above(self, idx, agg, x, thr):
        return _first_from(self._curve(x, idx, agg) >= thr)

    def m_reach(self, idx, agg, x, thr):
        ok = self._curve(x, idx, agg) >= thr
        return np.where(ok.any(-1), np.argmax(ok, axis=-1) + 1, ok.shape[-1] + 1).astype(float)

    def m_irregularity(self, idx, agg, x):
        def per_run():
            lc = self._lc(x)
            half = lc[:, lc.shape[1] // 2:]
            if half.shape[1] < 3:
                raise NoData(f"irregularity({x!r}): too few episodes")
            return np.diff(half, axis=1).std(axis=1)
        return agg(self._per_run(x, "irregularity", per_run)[idx], axis=-1)

    def m_irregularity_time(self, idx, agg, x, t, key="lc"):
        def per_run():
            lc, sec = self._lc(x, key), self._seconds(x)
            half = lc[:, lc.shape[1] // 2:]
            k = float(t) / sec  # episodes per block (may be fractional: episodes split by time)
            n_blocks = int(half.shape[1] // k)
            if n_blocks < 3:
                raise NoData(f"irregularity_time({x!r}): fewer than 3 blocks of {t:g} s")
            edges = np.arange(n_blocks + 1) * k
            c = np.concatenate([np.zeros((lc.shape[0], 1)), np.cumsum(half, axis=1)], axis=1)
            pos = np.arange(c.shape[1])
            cum = np.vstack([np.interp(edges, pos, row) for row in c])  # time-weighted cumulative LC
            blocks = np.diff(cum, axis=1) / k
            return np.diff(blocks, axis=1).std(axis=1)
        return agg(self._per_run(x, f"irregularity_time{t}{key}", per_run)[idx], axis=-1)

    def m_irregularity_time_after(self, idx, agg, x, t):
        return self.m_irregularity_time(idx, agg, x, t, "lc_after")

    def m_run_value(self, idx, agg, x, name):
        v = self.data.get(x, {}).get("per_run", {}).get(name)
        if v is None:
            raise NoData(f"{x} (per-run {name!r})")
        v = np.asarray([np.nan if e is None else e for e in v], dtype=float)
        if v.shape[0] != self._lc(x).shape[0]:
            raise ValueError(f"run_value({x!r}, {name!r}): {v.shape[0]} values for {self._lc(x).shape[0]} runs")
        return _agg_nan(v[idx], agg)

    def m_exits(self, idx, agg, x):
        return agg(self._exits(x)[:, -self.w:].mean(axis=1)[idx], axis=-1)

    def m_exit_cost(self, idx, agg, x):
        def per_run():
            lc, g = self._lc(x), self._exits(x)
            h = lc.shape[1] // 2
            lc, g = lc[:, h:], g[:, h:]
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # a run without (or with only) exits: NaN
                hit = np.where(g > 0, lc, np.nan)
                miss = np.where(g > 0, np.nan, lc)
                return np.nanmean(hit, axis=1) - np.nanmean(miss, axis=1)
        v = self._per_run(x, "exit_cost", per_run)
        if not np.isfinite(v).any():
            raise NoData(f"exit_cost({x!r}): no run has episodes both with and without a grid exit")
        return _agg_nan(v[idx], agg)

    def m_cmp(self, idx, agg, metric, controller, level):
        d = self.data["compare"]["samples"][self._cmp_key(controller, level)]
        if metric not in d:
            raise NoData(f"comparison metric {metric!r}")
        v = np.asarray([np.nan if x is None else x for x in d[metric]], dtype=float)
        return _agg_nan(v[idx], agg)


def comparison_samples(rows) -> dict:
    """The controller comparison's rows as :class:`Metrics` samples: "controller@level" -> {metric: per start}."""
    out: dict = {}
    for r in rows:
        d = out.setdefault(Metrics._cmp_key(r["controller"], r["level"]), {})
        for m in ("rms", "max_dev", "mean_h_over_alpha", "settling_s", "reward_per_step"):
            d.setdefault(m, []).append(r.get(m))
    return {"samples": out}
