"""``rig identify`` on seeded twin draws: recovery, the standard errors' coverage, run time.

    nice python benchmarks/bench_identify.py              # 50 draws, 100 s of excitation each
    nice python benchmarks/bench_identify.py --draws 10   # a quicker look
    nice python benchmarks/bench_identify.py --predict 3  # held-out 2 s-ahead prediction, 3 draws
    nice -n 10 python benchmarks/bench_identify.py --start 0 --draws 25 --predict-too --out /tmp/a.json &
    nice -n 10 python benchmarks/bench_identify.py --start 25 --draws 25 --out /tmp/b.json &
    python benchmarks/bench_identify.py --merge /tmp/a.json /tmp/b.json   # -> results/identify*.json

Each draw: parameter values 20-50 % from the defaults (:func:`acrolearn.rig.identify_twin.draw`;
latency 1.2-2.5x, d1 1.2-3x, c +-20-30 %), the excitation on the twin with IMU noise on,
the log stripped of the truth, the fit.  Reported per parameter: the fraction of draws
within the tolerance (speed and acceleration limit 10 %, latency 5 ms, d1 20 %, c 2 %), and
the coverage, the fraction of draws with the true value within +-2 standard errors (the
gyro bias against its mean over the samples: it walks; the latency against the twin's
write-to-sampled-response latency, which its 1 ms physics step rounds; its tolerance is also
checked against the drawn ``twin.latency_s``), for the fit's own standard errors (the block
jackknife) and for the alternatives of :data:`SE_METHODS` computed from the same fit.  Writes
benchmarks/results/identify.json (one record per draw, and the summary); ``--merge`` joins
shards, and writes the ``--predict-too`` draws' held-out predictions to identify-predict.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

TOL = {"speed_dps": ("rel", 0.10), "accel_limit": ("rel", 0.10), "latency_s": ("abs", 0.005), "d1": ("rel", 0.20),
       "c": ("rel", 0.02), "gyro_bias_dps": ("abs", math.inf)}
TRUTH = {"speed_dps": "servo.speed_dps", "accel_limit": "servo.accel_limit", "latency_s": "latency_s",
         "d1": "learn.set.plant.d1", "c": "c", "gyro_bias_dps": "gyro_bias_mean_dps"}


#: the standard errors compared: the fit's own (the block jackknife over 2 windows) and the alternatives
SE_METHODS = {"jackknife_2": ("jk", 2), "jackknife_1": ("jk", 1), "jackknife_4": ("jk", 4),
              "newey_west_2": ("hac", 2), "newey_west_andrews": ("hac", None)}


def se_methods(f) -> dict:
    """Each parameter's standard error by each of :data:`SE_METHODS` (units as the fit's output):
    the five free globals' from their covariance, the mean gyro bias's from it and the fit's
    bias parts (:func:`acrolearn.rig.identify_errors.bias_se`)."""
    from acrolearn.rig.identify import PARAMS
    from acrolearn.rig.identify_errors import FREE_GLOBALS, bias_se, hac_cov, jackknife_cov

    out = {}
    for m, (kind, arg) in SE_METHODS.items():
        cov = jackknife_cov(f.scores, f.info, arg) if kind == "jk" else hac_cov(f.scores, f.info, arg)
        se = dict(zip(FREE_GLOBALS, np.sqrt(np.clip(np.diag(cov), 0.0, None)), strict=True))
        se[4] = bias_se(f.bias_parts, cov)
        out[m] = {p[0]: float(math.degrees(se[i]) if i in (0, 4) else se[i]) for i, p in enumerate(PARAMS)}
    return out


def one(k: int, seed: int, seconds: float, tmp: Path, keep=None, predict_too: bool = False) -> dict:
    from acrolearn.config.rig import learn_config, load_settings
    from acrolearn.rig.identify import fit
    from acrolearn.rig.identify_logs import read_logs
    from acrolearn.rig.identify_twin import draw, record

    rs = load_settings()
    cfg = learn_config(rs)
    over = draw(np.random.default_rng([seed, k]), rs)
    t0 = time.perf_counter()
    truth = record(tmp / f"draw-{k}", over, seconds=seconds, seed=k)
    t1, c1 = time.perf_counter(), time.process_time()
    f = fit(read_logs([tmp / f"draw-{k}" / "steps.jsonl"], rs, cfg), rs, cfg)
    t2, c2 = time.perf_counter(), time.process_time()
    rec = {"draw": k, "truth": truth, "record_s": round(t1 - t0, 2), "fit_s": round(t2 - t1, 2),
           "fit_cpu_s": round(c2 - c1, 2),
           "residual_rms_dps": f.residual_rms_dps, "seconds": f.seconds, "params": {}}
    for name, p in f.params.items():
        tv = float(truth[TRUTH[name]])
        err = p["value"] - tv
        kind, tol = TOL[name]
        ok = abs(err) <= (tol * abs(tv) if kind == "rel" else tol)
        rec["params"][name] = {"true": tv, "value": p["value"], "se": p["se"], "err": err,
                               "within_tol": bool(ok), "within_2se": bool(abs(err) <= 2 * p["se"])}
    rec["se_methods"] = se_methods(f)
    if keep is not None:
        np.savez(Path(keep) / f"draw-{k}.npz", scores=f.scores, info=f.info, bias_own=f.bias_parts[0],
                 bias_q=f.bias_parts[1])
    if predict_too:
        rec["predict"] = held_out(k, f, truth, over, rs, cfg, seconds, tmp)
    rec["latency_within_tol_of_drawn"] = bool(abs(f.params["latency_s"]["value"] - truth["twin.latency_s"]) <= 0.005)
    return rec


def predict_error(log: Path, x6, rs, cfg, lead_s: float = 0.3, ahead_s: float = 2.0) -> float:
    """rms error [deg/s] of theta_d predicted ``ahead_s`` from each window's state, fitted to the
    window's first ``lead_s`` only, with the global parameters ``x6`` (v, a, L, d1, b, c) fixed
    (b: the held-out log's own still-period bias, for every twin alike)."""
    from dataclasses import replace

    from scipy.optimize import least_squares

    from acrolearn.dynamics.plant import plant_array
    from acrolearn.rig import identify as I
    from acrolearn.rig import identify_logs as L

    d = L.layout(L.read_logs([log], rs, cfg), rs.imu, lead_s + ahead_s, rs.estimation)
    n_lead = int(round(lead_s / rs.imu.period))
    ok = d.w1 - d.w0 > n_lead + 10
    d = replace(d, w0=d.w0[ok], w1=d.w1[ok])
    P = plant_array(cfg.plant_params)
    lead = I.Model(replace(d, w1=d.w0 + n_lead), P, 0.005)
    full = I.Model(d, P, 0.005)
    x = np.zeros(6 + I.PER_WINDOW * d.w0.size)  # the windows' bias offsets stay 0: one bias, as a rig uses
    x[:6] = x6
    x[4] = d.bias0  # every twin with the bias the held-out run's own still period measured (as a rig re-measures it)
    x6 = x[:6]
    x[6::I.PER_WINDOW] = d.th_acc[d.w0]
    x[7::I.PER_WINDOW] = d.gm[d.w0] - x6[4]
    states = np.zeros(x.size, dtype=bool)
    states[6::I.PER_WINDOW] = states[7::I.PER_WINDOW] = True
    S = I.jac_sparsity(lead.d, lead.mask, 6)[:, np.flatnonzero(states)]

    def r(z):
        y = x.copy()
        y[states] = z
        return lead.residuals(y)

    x[states] = least_squares(r, x[states], jac_sparsity=S, method="trf", max_nfev=50).x
    full.run(x)
    ahead = np.zeros(d.t.size, dtype=bool)
    for a, b in zip(d.w0, d.w1, strict=True):
        ahead[a + n_lead:b] = True
    e = full.om[ahead] + x6[4] - d.gm[ahead]
    return math.degrees(float(np.sqrt(np.mean(e * e))))


def held_out(k: int, f, truth: dict, over: dict, rs, cfg, seconds: float, tmp: Path) -> dict:
    """The 2 s-ahead prediction of another excitation of the same twin (other sequence and noise
    seeds) by the identified, the true and the default twin."""
    from acrolearn.rig.calibration import model_c
    from acrolearn.rig.identify_twin import record

    held = record(tmp / f"p{k}-held", {**over, "twin.seed": over["twin.seed"] + 1}, seconds=seconds, seed=k + 1000)
    p = f.params
    fitted = [math.radians(p["speed_dps"]["value"]), p["accel_limit"]["value"], p["latency_s"]["value"],
              p["d1"]["value"], math.radians(p["gyro_bias_dps"]["value"]), p["c"]["value"]]
    true = [math.radians(truth["servo.speed_dps"]), truth["servo.accel_limit"], held["latency_s"],
            truth["learn.set.plant.d1"], math.radians(held["gyro_bias_mean_dps"]), truth["c"]]
    default = [math.radians(rs.servo.speed_dps), rs.servo.accel_limit, rs.twin.latency_s, cfg.plant_params.d1,
               math.radians(held["gyro_bias_mean_dps"]), model_c(cfg.plant_params)]
    log = tmp / f"p{k}-held" / "steps.jsonl"
    err = {name: predict_error(log, np.array(x), rs, cfg) for name, x in
           (("identified", fitted), ("true", true), ("default", default))}
    return {"draw": k, "rms_deg_s": err, "identified_over_true": err["identified"] / err["true"],
            "identified_over_default": err["identified"] / err["default"]}


def predict(k: int, seed: int, seconds: float, tmp: Path) -> dict:
    """Fit on one excitation, predict another of the same twin."""
    from acrolearn.config.rig import learn_config, load_settings
    from acrolearn.rig.identify import fit
    from acrolearn.rig.identify_logs import read_logs
    from acrolearn.rig.identify_twin import draw, record

    rs = load_settings()
    cfg = learn_config(rs)
    over = draw(np.random.default_rng([seed, k]), rs)
    truth = record(tmp / f"p{k}-fit", over, seconds=seconds, seed=k)
    f = fit(read_logs([tmp / f"p{k}-fit" / "steps.jsonl"], rs, cfg), rs, cfg)
    return held_out(k, f, truth, over, rs, cfg, seconds, tmp)


def predict_summary(rows: list[dict]) -> dict:
    it = np.array([r["identified_over_true"] for r in rows])
    idf = np.array([r["identified_over_default"] for r in rows])
    return {"draws": len(rows), "identified_over_true_max": float(it.max()), "identified_over_true_median":
            float(np.median(it)), "identified_over_default_max": float(idf.max()),
            "identified_over_default_median": float(np.median(idf))}


def summary(recs: list[dict]) -> dict:
    out = {}
    out["coverage_2se_by_method"] = {
        m: {name: float(np.mean([abs(r["params"][name]["err"]) <= 2 * r["se_methods"][m][name] for r in recs]))
            for name in TOL} for m in SE_METHODS}
    for name in TOL:
        rows = [r["params"][name] for r in recs]
        z = np.array([abs(x["err"]) / x["se"] if x["se"] > 0 else np.inf for x in rows])
        out[name] = {"within_tolerance": float(np.mean([x["within_tol"] for x in rows])),
                     "coverage_2se": float(np.mean([x["within_2se"] for x in rows])),
                     "median_abs_err_over_se": float(np.median(z)),
                     "max_abs_rel_err": float(max(abs(x["err"]) / abs(x["true"]) for x in rows))}
    out["latency_within_tolerance_of_drawn"] = float(np.mean([r["latency_within_tol_of_drawn"] for r in recs]))
    out["draws"] = len(recs)
    out["fit_seconds_max"] = max(r["fit_s"] for r in recs)
    out["fit_seconds_median"] = float(np.median([r["fit_s"] for r in recs]))
    cpu = [r["fit_cpu_s"] for r in recs if "fit_cpu_s" in r]
    if cpu:
        out["fit_cpu_seconds_median"], out["fit_cpu_seconds_max"] = float(np.median(cpu)), max(cpu)
    out["log_seconds_max"] = max(r["seconds"] for r in recs)
    if any("predict" in r for r in recs):
        out["predict"] = predict_summary([r["predict"] for r in recs if "predict" in r])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=50)
    ap.add_argument("--start", type=int, default=0, help="first draw (shards: --start 25 --draws 25 --out ...)")
    ap.add_argument("--keep", help="also save each draw's window scores and information here (npz)")
    ap.add_argument("--predict-too", action="store_true",
                    help="also the held-out 2 s-ahead prediction of every draw (one more excitation each)")
    ap.add_argument("--merge", nargs="+", help="instead: merge these result files (shards) into --out")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--seconds", type=float, default=100.0, help="excitation per draw [s] (the log is a few s more)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "identify.json"))
    ap.add_argument("--predict", type=int, default=0, help="instead: held-out 2 s-ahead prediction on N draws")
    ap.add_argument("--note", help="with --merge: how the shards ran (machine, load, commit), in place of their notes")
    args = ap.parse_args(argv)
    if args.merge:
        docs = [json.loads(Path(f).read_text()) for f in args.merge]
        recs = sorted((r for d in docs for r in d["draws"]), key=lambda r: r["draw"])
        notes = [args.note] if args.note else [d["note"] for d in docs if d.get("note")]  # --note replaces theirs
        shards = [s for d in docs for s in (d.get("shards") or ([d["run"]] if "run" in d else []))]
        Path(args.out).write_text(json.dumps({**({"note": " | ".join(notes)} if notes else {}), "shards": shards,
                                              "summary": summary(recs), "draws": recs}, indent=1) + "\n")
        rows = [r["predict"] for r in recs if "predict" in r]
        if rows:  # the held-out predictions of --predict-too, as --predict writes them
            Path(args.out).with_name("identify-predict.json").write_text(
                json.dumps({"summary": predict_summary(rows), "predict": rows}, indent=1) + "\n")
        print(json.dumps(summary(recs), indent=2))
        return 0
    if args.predict:
        with tempfile.TemporaryDirectory(prefix="acrolearn-bench-predict-") as tmp:
            rows = []
            for k in range(args.start, args.start + args.predict):
                rows.append(predict(k, args.seed + 1, args.seconds, Path(tmp)))
                print(json.dumps(rows[-1]), flush=True)
        Path(args.out).write_text(json.dumps({"summary": predict_summary(rows), "predict": rows}, indent=1) + "\n")
        return 0
    from acrolearn.provenance import provenance

    run = {**provenance(), "draws": [args.start, args.start + args.draws - 1], "seed": args.seed,
           "seconds": args.seconds, "node": platform.node(), "cpus": os.cpu_count(), "load_before": os.getloadavg()}
    recs = []
    with tempfile.TemporaryDirectory(prefix="acrolearn-bench-identify-") as tmp:
        for k in range(args.start, args.start + args.draws):
            rec = one(k, args.seed, args.seconds, Path(tmp), args.keep, args.predict_too)
            recs.append(rec)
            print(json.dumps({"draw": k, "fit_s": rec["fit_s"], **{n: round(p["err"] / p["se"], 2)
                                                                    for n, p in rec["params"].items()}}), flush=True)
            rec["load"] = os.getloadavg()
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            Path(args.out).write_text(json.dumps({"run": run, "summary": summary(recs), "draws": recs},
                                                 indent=1) + "\n")
    print(json.dumps(summary(recs), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
