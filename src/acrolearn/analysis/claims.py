"""The paper's claims, decided against measured runs with intervals, not means alone.

``claims.toml`` (package data, read by :mod:`acrolearn.analysis.rules`) lists each claim
of the paper's simulation sections with its checks; a check is one comparison of metrics
(:mod:`acrolearn.analysis.metrics`) that defines a quantity Q, its claimed region R, the
smallest meaningful difference delta and the sentence of the paper it tests.  No value and
no verdict is typed in: all are computed from the runs.

Verdict rule (:data:`RULE`): Q gets a confidence interval over runs at level 1 - alpha/m
(alpha = 0.05, m = the claim's number of checks: Bonferroni), a stratified BCa bootstrap
(:mod:`acrolearn.analysis.intervals`).  A check is

- *within the noise* (first, for an ordering of configurations) when the interval lies
  inside [-delta, delta]: any difference is smaller than the smallest one that matters;
- else *holds* when the interval lies inside R;
- else *refuted* when it lies wholly outside R (the opposite is shown);
- else *undecided*; *no data* when a configuration it uses has no runs.  A check with fewer
  than :data:`MIN_RUNS` runs in a configuration it uses is *undecided*: with two runs every
  bootstrap resample is one of them or their mean, so the interval is their range, far below
  its nominal level.  So is a check that compares two episode numbers that are both "not within
  the run" (reported as episodes + 1, a lower bound only), and no check is *within the noise* on
  such a number (:data:`CENSORED_RULE`).

A claim is *refuted* when one of its checks is refuted, *reproduced* when all hold, *within
the noise* when each holds or is within the noise, else *undecided*; *no data* when no check
has data, and marked incomplete when only some have.  Verdicts use the mean over runs; the
interquartile mean (IQM) is reported beside it.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from acrolearn.analysis.intervals import ALPHA, N_RESAMPLES, bootstrap_interval, iqm
from acrolearn.analysis.metrics import METRICS, WINDOW, Metrics, NoData
from acrolearn.analysis.rules import BUILTINS, Check, Claim, claims_from_dict, load_claims, parse_check

__all__ = ["CENSORED_RULE", "CHECK_VERDICTS", "JUDGED_APART", "METRICS", "MIN_RUNS", "RULE", "VERDICTS", "Check",
           "Claim", "NoData", "claim_verdict", "claims_of", "decide", "evaluate", "format_results", "load_claims",
           "parse_check", "verdict_counts"]

#: an episode number that the curve never reaches within the run is reported as (episodes + 1), a lower
#: bound only: two such values compared tell nothing, and no equivalence rests on one
CENSORED_RULE = ("A check is 'undecided' when two of its episode numbers (reach, settle, stays_above) are "
                 "'not within the run' (episodes + 1: a lower bound only), and cannot be 'within the noise' "
                 "when one is.")
RULE = ("Each check's quantity Q gets a confidence interval over runs at level 1 - 0.05/m (m: the claim's "
        "checks; a stratified BCa bootstrap). A check is 'within the noise' (an ordering of configurations) "
        "when the interval lies inside [-delta, delta], else 'holds' when it lies inside the claimed region R, "
        "'refuted' when it lies wholly outside R, else 'undecided' (also below 3 runs per configuration). "
        "A claim is refuted when one check is refuted, "
        "reproduced when all hold, within the noise when each holds or is within the noise, else undecided. "
        "Verdicts use the mean over runs; the IQM is shown beside it. " + CENSORED_RULE)
#: the fewest runs per configuration that give a check an interval (fewer: undecided)
MIN_RUNS = 3
CHECK_VERDICTS = ("within the noise", "holds", "refuted", "undecided", "no data")
#: studies whose claims are judged by their own commands (``reproduce rotation|experiment --results``),
#: not with the simulation study's
JUDGED_APART = ("rotation", "experiment")
VERDICTS = ("reproduced", "refuted", "within the noise", "undecided", "no data")


def decide(low, high, r_low: float, r_high: float, delta: float, ordering: bool, open_low: bool = False,
           open_high: bool = False) -> np.ndarray:
    """The verdict of intervals [low, high] (arrays) against R = [r_low, r_high] and delta.

    open_low / open_high: R excludes that end (a strict inequality), so that a check and its
    reverse (R's complement) swap "holds" and "refuted" exactly, boundary included.
    """
    low, high = np.asarray(low, float), np.asarray(high, float)
    within = bool(ordering) & (low >= -delta) & (high <= delta)
    holds = ((low > r_low) if open_low else (low >= r_low)) & ((high < r_high) if open_high else (high <= r_high))
    refuted = ((high <= r_low) if open_low else (high < r_low)) | ((low >= r_high) if open_high else (low > r_high))
    out = np.full(low.shape, "undecided", dtype=object)
    out[refuted] = "refuted"
    out[holds] = "holds"
    out[within] = "within the noise"
    out[~(np.isfinite(low) & np.isfinite(high))] = "undecided"
    return out


def claims_of(claims: Sequence[Claim], studies=None, *, simulation: bool = False) -> list[Claim]:
    """The claims of ``studies`` (names); ``simulation``: those of the simulation study (every
    study but :data:`JUDGED_APART`)."""
    if simulation:
        return [c for c in claims if c.study not in JUDGED_APART]
    return [c for c in claims if c.study in set(studies or ())]


def claim_verdict(check_verdicts: Sequence[str]) -> str:
    """A claim's verdict from its checks' (see :data:`RULE`)."""
    judged = [v for v in check_verdicts if v != "no data"]
    if not judged:
        return "no data"
    if "refuted" in judged:
        return "refuted"
    if all(v == "holds" for v in judged):
        return "reproduced"
    if all(v in ("holds", "within the noise") for v in judged):
        return "within the noise"
    return "undecided"


def _calls(tree) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call) and n.func.id in METRICS]


def _args(call: ast.Call) -> tuple:
    return tuple(a.value if isinstance(a, ast.Constant) else ast.literal_eval(ast.unparse(a)) for a in call.args)


class _Quantity:
    """A check's quantity as a function of resampled run indices, one array per stratum."""

    def __init__(self, metrics: Metrics, tree):
        self.m, self.tree = metrics, tree
        self.calls = [(c, c.func.id, _args(c)) for c in _calls(tree)]
        strata = {}
        for _, name, args in self.calls:
            key, n = metrics.stratum(name, args)
            strata[key] = n
        self.keys = sorted(strata)
        self.sizes = [strata[k] for k in self.keys]
        self.where = {id(c): self.keys.index(metrics.stratum(name, args)[0]) for c, name, args in self.calls}

    def samples(self) -> list[np.ndarray]:
        return [np.arange(n) for n in self.sizes]

    def __call__(self, *idx, axis=-1, agg=np.mean):
        idx = [np.asarray(i).astype(np.intp) for i in idx]
        return self._ev(self.tree, idx, agg)

    def _ev(self, node, idx, agg):
        if isinstance(node, ast.Constant):
            return float(node.value)
        if isinstance(node, ast.UnaryOp):
            v = self._ev(node.operand, idx, agg)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.BinOp):
            a, b = self._ev(node.left, idx, agg), self._ev(node.right, idx, agg)
            with np.errstate(all="ignore"):
                return {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply,
                        ast.Div: np.divide}[type(node.op)](a, b)
        name = node.func.id
        if name in BUILTINS:
            vals = np.broadcast_arrays(*[self._ev(a, idx, agg) for a in node.args])
            return {"abs": lambda v: np.abs(v[0]), "min": lambda v: np.minimum.reduce(v),
                    "max": lambda v: np.maximum.reduce(v)}[name](vals)
        return self.m.value(name, _args(node), idx[self.where[id(node)]], agg)


def _interval(q: _Quantity, level: float, n_resamples: int, seed: int) -> tuple[float, float, float, float]:
    """(estimate, IQM estimate, low, high) of a quantity."""
    full = q.samples()
    est = float(q(*full))
    est_iqm = float(q(*full, agg=iqm))
    if min(q.sizes) < MIN_RUNS:  # no interval that means its level: undecided (see MIN_RUNS)
        return est, est_iqm, math.nan, math.nan
    lo, hi = bootstrap_interval(full, q, level, n_resamples=n_resamples, seed=seed)
    return est, est_iqm, float(lo), float(hi)


def _num(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def _check_result(metrics: Metrics, claim: Claim, ch: Check, level: float, n_resamples: int, seed: int,
                  cache: dict) -> dict:
    out = {"expr": ch.expr, "sentence": ch.sentence, "delta": ch.delta, "reason": ch.reason,
           "region": ch.region, "r_low": _num(ch.low), "r_high": _num(ch.high), "ordering": ch.ordering,
           "quantity": ast.unparse(ch.quantity), "level": level, "values": {}, "missing": None}
    try:
        q = _Quantity(metrics, ch.quantity)
        for c, _, _ in q.calls:  # every metric the check uses, with its own 95 % interval
            key = ast.unparse(c)
            if key not in cache:
                e, ei, lo, hi = _interval(_Quantity(metrics, c), 1 - ALPHA, n_resamples, seed)
                cache[key] = {"mean": _num(e), "iqm": _num(ei), "low": _num(lo), "high": _num(hi)}
            out["values"][key] = cache[key]
        est, est_iqm, lo, hi = _interval(q, level, n_resamples, seed)
        censored = sorted({ast.unparse(c) for c, name, args in q.calls
                           if (at := metrics.censored_at(name, args)) is not None
                           and out["values"][ast.unparse(c)]["mean"] == at})
    except NoData as e:
        return {**out, "verdict": "no data", "missing": e.what, "estimate": None, "iqm": None, "low": None,
                "high": None, "runs": None}
    v = str(decide(lo, hi, ch.low, ch.high, ch.delta, ch.ordering, ch.open_low, ch.open_high))
    if len(censored) > 1 or (censored and v == "within the noise"):
        v = "undecided"  # see CENSORED_RULE
    return {**out, "verdict": v, "estimate": _num(est), "iqm": _num(est_iqm), "low": _num(lo), "high": _num(hi),
            "runs": dict(zip(q.keys, q.sizes, strict=True)), "censored": censored}


def _as_claims(claims) -> list[Claim]:
    if isinstance(claims, (str, Path)):
        return load_claims(claims)
    out = []
    for c in claims:
        if isinstance(c, Claim):
            out.append(c)
        elif isinstance(c, Mapping):
            out.extend(claims_from_dict({"claims": [dict(c)]}, "claims", None))
        else:
            raise TypeError(f"evaluate: a claim must be a Claim or a mapping, got {type(c).__name__}")
    return out


def evaluate(claims, data: Mapping[str, Mapping], *, alpha: float = ALPHA, n_resamples: int = N_RESAMPLES,
             seed: int = 0, window: int = WINDOW) -> list[dict]:
    """Decide every claim on ``data`` (see :class:`acrolearn.analysis.metrics.Metrics` for its shape).

    Returns one dict per claim: id, section, statement, study, verdict, rule, incomplete,
    alpha, and checks (expr, sentence, delta, region, estimate, iqm, low, high, level,
    verdict, values {metric call: mean, iqm, 95 % interval}, runs per stratum, missing).
    """
    metrics = Metrics(data, window)
    cache: dict = {}
    results = []
    for c in _as_claims(claims):
        level = 1 - alpha / len(c.checks)
        checks = [_check_result(metrics, c, ch, level, n_resamples, seed, cache) for ch in c.checks]
        verdicts = [k["verdict"] for k in checks]
        judged = [v for v in verdicts if v != "no data"]
        results.append({"id": c.id, "section": c.section, "statement": c.statement, "study": c.study,
                        "verdict": claim_verdict(verdicts), "rule": RULE, "alpha": alpha,
                        "incomplete": 0 < len(judged) < len(checks), "checks": checks})
    return results


def verdict_counts(results: Sequence[Mapping]) -> dict[str, int]:
    """How many claims got each verdict."""
    out = {v: 0 for v in VERDICTS}
    for r in results:
        out[r["verdict"]] += 1
    return out


def _fmt(v) -> str:
    return "undefined" if v is None else f"{v:.3g}" if isinstance(v, float) else str(v)


def format_results(results: Sequence[Mapping]) -> str:
    """A plain-text table of the verdicts with each check's interval, region and delta."""
    lines = [f"Verdict rule: {RULE}", ""]
    for r in results:
        flag = " (incomplete)" if r["incomplete"] else ""
        lines.append(f"[{r['verdict']}{flag}] {r['id']} ({r['section']}): {r['statement']}")
        for k in r["checks"]:
            if k["verdict"] == "no data":
                lines.append(f"    no data           {k['expr']}   [missing: {k['missing']}]")
                continue
            lines.append(f"    {k['verdict']:17s} {k['expr']}   Q = {_fmt(k['estimate'])} (IQM {_fmt(k['iqm'])}), "
                         f"{k['level']:.1%} interval [{_fmt(k['low'])}, {_fmt(k['high'])}]; R: {k['region']}, "
                         f"delta {k['delta']:g}")
    lines.append("")
    lines.append(", ".join(f"{n} {v}" for v, n in verdict_counts(results).items()))
    return "\n".join(lines)
