"""Claims: the shipped table parses; regions, metrics, intervals and the four verdicts."""

import math

import numpy as np
import pytest

from acrolearn.analysis import claims as C
from acrolearn.analysis.intervals import bootstrap_interval, expanded_level, iqm, mean_interval
from acrolearn.analysis.metrics import Metrics
from acrolearn.analysis.rules import claims_digest, parse_check
from acrolearn.config.presets import list_presets

EPISODES = {"el1": 600, "el2": 375, "el3": 250, "el4": 150}
SECONDS = {"el1": 500.0, "el2": 800.0, "el3": 1200.0, "el4": 2000.0}
FAST = {"n_resamples": 400}


def _lc(final, n=300, runs=10, sig_run=0.5, sig_ep=0.3, seed=0):
    rng = np.random.default_rng(seed)
    ep = np.arange(n)
    return (final + rng.normal(0, sig_run, (runs, 1)) + (-8 - final) * np.exp(-ep / 30.0)[None, :]
            + rng.normal(0, sig_ep, (runs, n)))


def _claim(cid, *exprs, delta=0.5):
    return {"id": cid, "section": "s", "statement": "a statement", "study": "ico",
            "checks": [{"expr": e, "sentence": "a sentence", "delta": delta} for e in exprs]}


def _all_data(runs=6):
    rng = np.random.default_rng(1)
    out = {k: {"lc": _lc(-1.0 - 0.1 * i, n=EPISODES.get(k, 300), runs=runs, seed=i),
               "grid_exits": (rng.random((runs, EPISODES.get(k, 300))) < 0.3).astype(float),
               "episode_seconds": SECONDS.get(k, 1000.0)}
           for i, k in enumerate(list_presets())}
    for k in ("ico", "el1", "el2", "el3", "el4"):  # the companions' reward after the first 60 s
        out[k]["lc_after"] = out[k]["lc"] + 0.3
    out["rotation"]["per_run"] = {"sustained": list((rng.random(runs) < 0.9).astype(float)),
                                  "mean_abs_thetad": list(4.7 + rng.normal(0, 0.3, runs)),
                                  "rel_error": list(rng.normal(0, 0.05, runs))}
    out["compare"] = {"samples": {f"{c}@{lev:g}": {"rms": list(0.05 * (j + 1) + 0.01 * rng.random(5)),
                                                   "max_dev": list(0.1 * (j + 1) + 0.01 * rng.random(5))}
                                  for j, c in enumerate(("learned", "smc", "smc-from-0.25"))
                                  for lev in (0.75, 1.0, 1.2)}}
    return out


def test_shipped_claims_load_cover_the_sections_and_cite_the_paper():
    cl = C.load_claims()
    assert len(cl) >= 35 and len({c.id for c in cl}) == len(cl)
    for s in ("Simulation", "State space discretization", "Length of the episodes", "Augmented action space",
              "Mass of the actuated pendulum", "Comparison with sliding mode control"):
        assert s in {c.section for c in cl}
    for c in cl:
        for ch in c.checks:
            assert len(ch.sentence) > 20 and ch.delta > 0, (c.id, ch.expr)
            assert ch.low < ch.high
    used = set().union(*(ch.labels for c in cl for ch in c.checks))
    assert {"ico", "case11", "case12", "el1", "el4", "A1", "A2", "A3", "A-all", "m2-1.0", "m2-4.0"} <= used
    assert len(claims_digest()) == 64


@pytest.mark.parametrize("expr,low,high,ordering", [
    ("final('a') < final('b')", -math.inf, 0.0, True),
    ("final('a') >= final('b')", 0.0, math.inf, True),
    ("final('a') <= final('b') - 1", -math.inf, 0.0, False),  # a shifted bound: not an ordering
    ("final('a') >= -2", -2.0, math.inf, False),
    ("-2 < final('a')", -2.0, math.inf, False),
    ("-2 <= final('a') <= -1", -2.0, -1.0, False),
    ("abs(final('a') - final('b')) <= 0.3", -0.3, 0.3, False),
])
def test_regions_derived_from_the_comparison(expr, low, high, ordering):
    _, lo, hi, o, _, _ = parse_check(expr, "x")
    assert (lo, hi, o) == (low, high, ordering)


@pytest.mark.parametrize("expr", [
    "__import__('os').system('true') > 0", "final('ico').real > 0", "(lambda: 1)() > 0", "final('ico')[0] > 0",
    "open('x') > 0", "x > 1", "final(x='ico') > 1", "final('ico') ** 2 > 1", "final('ico')", "final(1) > 0",
    "final('ico') == 1", "final('ico') > 1 and first('ico') < 0", "final('a') < final('b') < final('c')",
    "1 < 2", "final('ico', 'b') > 1", "-1 <= final('a') <= -2", "at('a', first('b')) > 0",
])
def test_unsafe_or_malformed_expressions_rejected(expr):
    with pytest.raises(ValueError, match="claim bad-one"):
        C.evaluate([_claim("bad-one", expr)], {"ico": {"lc": _lc(-1.0)}})


def test_load_claims_errors_name_the_claim(tmp_path):
    def write(body):
        p = tmp_path / "c.toml"
        p.write_text(body)
        return p

    ok = '[[claims]]\nid = "c1"\nsection = "s"\nstatement = "x"\nstudy = "ico"\n'
    chk = '[[claims.checks]]\nexpr = "final(\'ico\') > -2"\nsentence = "the paper says"\n'
    assert C.load_claims(write(ok + chk + "delta = 0.5\n"))[0].checks[0].delta == 0.5
    with pytest.raises(ValueError, match="claim c1: .*missing field 'delta'"):
        C.load_claims(write(ok + chk))
    with pytest.raises(ValueError, match="claim c1: field 'delta' must be a number > 0"):
        C.load_claims(write(ok + chk + "delta = 0\n"))
    with pytest.raises(ValueError, match="claim c1: missing field 'checks'"):
        C.load_claims(write(ok))
    with pytest.raises(ValueError, match="claim c1: unknown configuration 'icoo'"):
        C.load_claims(write(ok + chk.replace("'ico'", "'icoo'") + "delta = 1\n"), known_labels=["ico"])
    with pytest.raises(ValueError, match="claim c1: unknown check field"):
        C.load_claims(write(ok + chk + "delta = 1\ntolerance = 'x'\n"))
    with pytest.raises(ValueError, match="not valid TOML"):
        C.load_claims(write("[[claims]\n"))


def test_fewer_than_three_runs_is_undecided_however_far_the_runs_lie():
    """Two runs give a bootstrap interval that is their range (every resample is one run or their
    mean): no verdict rests on it, however clear it looks; three runs do give one."""
    data = {"good": {"lc": _lc(-1.0, seed=1, runs=2)}, "bad": {"lc": _lc(-6.0, seed=2, runs=2)},
            "good3": {"lc": _lc(-1.0, seed=1, runs=3)}, "bad3": {"lc": _lc(-6.0, seed=2, runs=3)}}
    (r2,) = C.evaluate([_claim("c", "final('good') < final('bad')")], data, **FAST)
    assert r2["verdict"] == "undecided" and r2["checks"][0]["low"] is None
    assert r2["checks"][0]["estimate"] > 4  # the estimate is still reported
    (r3,) = C.evaluate([_claim("c", "final('good3') < final('bad3')")], data, **FAST)
    assert r3["verdict"] == "refuted"
    assert C.MIN_RUNS == 3


def test_an_episode_number_not_within_the_run_is_a_lower_bound_only():
    """Two curves that never reach a level both report episodes + 1: their difference is 0 by
    construction, which must not read as "within the noise" (was: within the noise); one that is
    never reached against one that is reached early still orders them."""
    data = {"lo1": {"lc": _lc(-6.0, seed=1, runs=5)}, "lo2": {"lc": _lc(-6.0, seed=2, runs=5)},
            "hi": {"lc": _lc(-0.2, seed=3, runs=5)}}
    (both,) = C.evaluate([_claim("c", "reach('lo1', -1.0) > reach('lo2', -1.0)", delta=5.0)], data, **FAST)
    ch = both["checks"][0]
    assert (ch["estimate"], ch["low"], ch["high"]) == (0.0, 0.0, 0.0)  # 301 - 301 in every resample
    assert ch["verdict"] == "undecided" and ch["censored"] == ["reach('lo1', -1.0)", "reach('lo2', -1.0)"]
    (one,) = C.evaluate([_claim("c", "reach('lo1', -3.0) > reach('hi', -3.0)", delta=5.0)], data, **FAST)
    assert one["verdict"] == "reproduced" and one["checks"][0]["censored"] == ["reach('lo1', -3.0)"]
    (none,) = C.evaluate([_claim("c", "reach('hi', -3.0) < 300", delta=5.0)], data, **FAST)
    assert none["checks"][0]["censored"] == [] and none["verdict"] == "reproduced"
    assert "lower bound" in C.RULE


def test_metrics_on_crafted_curves_for_every_resample():
    lc = np.array([[-10.0] * 10 + [-2.0] * 80, [-10.0] * 10 + [-4.0] * 80])  # 2 runs x 90
    ex = np.zeros_like(lc)
    ex[:, -30:] = 2.0
    dips, ex2 = lc.copy(), np.zeros_like(lc)
    dips[:, 50:55] -= 3.0  # the second half's episodes with a grid exit score 3 lower
    ex2[:, 50:55] = 1.0
    m = Metrics({"x": {"lc": lc, "grid_exits": ex, "episode_seconds": 10.0}, "y": {"lc": dips, "grid_exits": ex2}})
    both, only0 = np.array([0, 1]), np.array([[0, 0], [1, 1]])
    assert m.value("final", ("x",), both) == pytest.approx(-3.0)
    assert m.value("final", ("x",), only0).tolist() == pytest.approx([-2.0, -4.0])  # vectorised over resamples
    assert m.value("std", ("x",), both) == pytest.approx(1.0)
    assert m.value("first", ("x",), both) == pytest.approx(-10.0)
    assert m.value("exits", ("x",), both) == pytest.approx(2.0)
    assert m.value("mean_between", ("x", 1, 10), both) == pytest.approx(-10.0)
    assert m.value("final_time", ("x", 100.0), both) == pytest.approx(-3.0)  # the last 10 episodes
    # mean LC30 = -3 - 7 k / 30 with k episodes at -10 in the window: within 0.5 of -3 for k <= 2
    assert m.value("settle", ("x",), both) == 38
    assert m.value("reach", ("x", 0.0), both) == 91  # never: episodes + 1
    assert m.value("stays_above", ("x", -3.5), both) == m.value("reach", ("x", -3.5), both)
    assert m.value("best_min_from", ("x", 40), both) == pytest.approx(-2.0)
    assert m.value("exit_cost", ("y",), both) == pytest.approx(-3.0)
    assert m.value("final", ("x",), both, agg=iqm) == pytest.approx(-3.0)
    noisy = np.array([[0.0, 1.0] * 21])
    assert Metrics({"n": {"lc": noisy}}).value("irregularity", ("n",), np.array([0])) == pytest.approx(1.0)
    with pytest.raises(C.NoData):
        m.value("at", ("x", 100), both)


def test_intervals_bootstrap_and_summary():
    assert expanded_level(0.95, 10) == pytest.approx(0.983, abs=1e-3)
    assert expanded_level(0.95, 10_000) == pytest.approx(0.95, abs=1e-3)
    x = np.random.default_rng(0).normal(-1.0, 1.0, (200, 10))  # 200 studies at once
    lo, hi = bootstrap_interval([x], lambda s, axis=-1: s.mean(axis=axis), 0.95, n_resamples=500)
    assert lo.shape == (200,) and np.all(lo < x.mean(-1)) and np.all(x.mean(-1) < hi)
    assert 0.85 < np.mean((lo < -1.0) & (-1.0 < hi)) <= 1.0
    s = mean_interval(x[0])
    assert s["low"] < s["mean"] < s["high"] and s["n"] == 10 and s["iqm"] is not None


def test_decide_the_four_verdicts_in_their_order():
    v = C.decide([-0.2, 0.1, 0.7, -1.0, -0.3], [0.2, 0.6, 1.0, -0.6, 0.8], 0.0, math.inf, 0.5, True)
    assert v.tolist() == ["within the noise", "holds", "holds", "refuted", "undecided"]
    v = C.decide([-0.2, -1.0], [0.2, -0.6], 0.0, math.inf, 0.5, False)  # not an ordering: no "within the noise"
    assert v.tolist() == ["undecided", "refuted"]
    assert C.claim_verdict(["holds", "holds"]) == "reproduced"
    assert C.claim_verdict(["holds", "refuted", "undecided"]) == "refuted"
    assert C.claim_verdict(["holds", "within the noise"]) == "within the noise"
    assert C.claim_verdict(["holds", "undecided", "no data"]) == "undecided"
    assert C.claim_verdict(["no data"]) == "no data"


def test_evaluate_decides_clear_cases_and_reports_the_numbers():
    data = {"good": {"lc": _lc(-1.0, seed=1)}, "bad": {"lc": _lc(-3.0, seed=2)},
            "good2": {"lc": _lc(-1.0, seed=3, sig_run=0.05, sig_ep=0.05)},
            "good3": {"lc": _lc(-1.0, seed=4, sig_run=0.05, sig_ep=0.05)}}
    cl = [_claim("holds", "final('good') > final('bad')", "final('good') >= -2"),
          _claim("refuted", "final('good') < final('bad')"),
          _claim("noise", "final('good2') > final('good3')"),
          _claim("nodata", "final('zzz') > 1"),
          _claim("mixed", "final('good') > final('bad')", "final('zzz') > 1")]
    res = {r["id"]: r for r in C.evaluate(cl, data, **FAST)}
    assert res["holds"]["verdict"] == "reproduced"
    k = res["holds"]["checks"][0]
    assert k["low"] < k["estimate"] < k["high"] and k["level"] == pytest.approx(0.975)
    assert k["values"]["final('good')"]["mean"] == pytest.approx(data["good"]["lc"][:, -30:].mean())
    assert k["runs"] == {"bad": 10, "good": 10}
    assert res["refuted"]["verdict"] == "refuted"
    assert res["noise"]["verdict"] == "within the noise"
    assert res["nodata"]["verdict"] == "no data" and res["nodata"]["checks"][0]["missing"] == "zzz"
    assert res["mixed"]["verdict"] == "reproduced" and res["mixed"]["incomplete"]
    assert "Verdict rule" in C.format_results(list(res.values()))


def _experiment_data(runs=4):
    from acrolearn.analysis.rules import EXPERIMENT_FIELDS, experiment_labels

    rng = np.random.default_rng(2)
    exps = sorted({lab.split(".")[0] for lab in experiment_labels()})
    out = {}
    for i, e in enumerate(exps):
        for f in EXPERIMENT_FIELDS:
            end = 4.3 if "energy" in f else (-6.0 if f == "swingup_reward" else -0.6) - 0.3 * i
            start = 0.5 if "energy" in f else -18.0
            curve = end + (start - end) * np.exp(-np.arange(100) / (8.0 + 3 * i))
            out[f"{e}.{f}"] = {"lc": curve + rng.normal(0, 0.2, (runs, 100))}
    return out


def _reversals(cl, data, **kw) -> tuple[list[dict], int]:
    """Evaluate, then reverse every one-sided check: holds and refuted swap, the rest stays."""
    res = C.evaluate(cl, data, **FAST, **kw)
    n_swapped = 0
    for c, r in zip(cl, res, strict=True):
        one_sided = [i for i, ch in enumerate(c.checks) if math.isinf(ch.low) or math.isinf(ch.high)]
        if not one_sided:
            continue
        rev = C.Claim(c.id, c.section, c.statement, c.study,
                      tuple(ch.reversed() if i in one_sided else ch for i, ch in enumerate(c.checks)))
        (rr,) = C.evaluate([rev], data, **FAST, **kw)
        for i in one_sided:
            a, b = r["checks"][i]["verdict"], rr["checks"][i]["verdict"]
            assert (a, b) in {("holds", "refuted"), ("refuted", "holds"), ("undecided", "undecided"),
                              ("within the noise", "within the noise")}, (c.id, c.checks[i].expr, a, b)
            n_swapped += a in ("holds", "refuted")
    return res, n_swapped


def test_shipped_claims_evaluate_and_reversing_a_check_swaps_holds_and_refuted():
    cl = C.load_claims()
    sim = C.claims_of(cl, simulation=True) + C.claims_of(cl, ["rotation"])
    res, n_swapped = _reversals(sim, _all_data())
    assert {r["verdict"] for r in res} <= set(C.VERDICTS) and "no data" not in {r["verdict"] for r in res}
    assert n_swapped >= 20
    exp = C.claims_of(cl, ["experiment"])
    assert exp and not {c.study for c in sim} & set(C.JUDGED_APART) - {"rotation"}
    res, n_swapped = _reversals(exp, _experiment_data(), window=10)
    assert "no data" not in {r["verdict"] for r in res} and n_swapped >= 5


def test_the_after_60_s_and_per_run_metrics():
    lc = np.tile(np.arange(10.0), (3, 1))  # 3 runs x 10 episodes of 100 s
    m = Metrics({"x": {"lc": lc, "lc_after": lc + 1.0, "episode_seconds": 100.0,
                       "per_run": {"sustained": [1.0, 0.0, 1.0]}}})
    idx = np.arange(3)
    assert m.value("final_time_after", ("x", 300.0), idx) == pytest.approx(9.0)  # episodes 8-10, + 1
    assert m.value("final_time", ("x", 300.0), idx) == pytest.approx(8.0)
    # blocks of 100 s of the second half's after-60 curve: 6, 7, ..., 10, differences 1 everywhere: sigma 0
    assert m.value("irregularity_time_after", ("x", 100.0), idx) == pytest.approx(0.0)
    assert m.value("irregularity_time_after", ("x", 100.0), idx) == m.value("irregularity_time", ("x", 100.0), idx)
    assert m.value("run_value", ("x", "sustained"), idx) == pytest.approx(2 / 3)
    assert m.value("run_value", ("x", "sustained"), np.array([[0, 0, 2], [1, 1, 1]])).tolist() == [1.0, 0.0]
    with pytest.raises(C.NoData):
        Metrics({"x": {"lc": lc, "episode_seconds": 100.0}}).value("final_time_after", ("x", 300.0), idx)
    with pytest.raises(C.NoData):
        m.value("run_value", ("x", "speed"), idx)
