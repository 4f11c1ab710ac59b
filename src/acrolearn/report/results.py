"""results/: the evidence of a `reproduce simulation` run as small files (JSON and CSV) to commit.

One folder per actuator model, ``simulation-ACTUATOR/``, written whole through
:func:`acrolearn.outputs.staged_output`:

- ``runs.csv``            label, config_id, run, seed, final_lc30, first_lc: every run judged
- ``configurations.csv``  per label: runs, final LC30 mean, IQM, sigma and its 95 % interval
- ``claims-pilot.json``   the claims decided on the first ``pilot`` runs of each configuration
- ``claims-decided.json`` (with ``--decide``) decided on all runs of the design
- ``claims.csv``          one row per check of the last decision: interval, region, delta, verdict

Each JSON records acrolearn's version and commit, the SHA-256 of the claims file and the
commit that last changed it.  :func:`render_markdown` turns the folders into the tables that
the README and docs show (and a test compares them).
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from acrolearn.analysis.curves import final_lc30
from acrolearn.analysis.intervals import mean_interval

__all__ = ["AFTER_S", "FILES", "SCHEMA", "after_companions", "collect", "claims_commit", "experiment_files",
           "render_markdown", "render_verdicts", "results_files", "rotation_files", "run_seconds", "write_results"]

AFTER_S = 60.0  # the episode-length claims' variant: the reward after the first 60 s of each episode
AFTER_STUDY = "episode-length"

FILES = ("runs.csv", "configurations.csv", "claims-pilot.json", "claims.csv")
RUN_COLUMNS = ("label", "config_id", "run", "seed", "final_lc30", "first_lc")
CONFIG_COLUMNS = ("label", "config_id", "runs", "final_lc30_mean", "final_lc30_iqm", "final_lc30_std",
                  "final_lc30_low", "final_lc30_high")
CHECK_COLUMNS = ("claim", "check", "expr", "estimate", "iqm", "low", "high", "level", "region", "delta", "verdict",
                 "claim_verdict")
#: the keys every claims-*.json holds
SCHEMA = ("format", "acrolearn_version", "git_commit", "actuator", "kind", "claims_sha256", "claims_commit",
          "runs_per_configuration", "counts", "claims", "wall_seconds", "design")


def claims_commit() -> dict:
    """The commit that last changed the shipped claims.toml (a source checkout only, else None),
    and whether the file that judged is that commit's version (``committed``)."""
    import hashlib
    import subprocess

    from acrolearn.analysis.rules import claims_digest
    from acrolearn.provenance import _git, source_checkout

    path = "src/acrolearn/analysis/claims.toml"
    top = source_checkout()
    if top is None:
        return {"commit": None, "committed": None}
    try:
        commit = _git(["log", "-1", "--format=%H", "--", path], top) or None
        text = _git(["show", f"{commit}:{path}"], top) + "\n" if commit else None
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "committed": None}
    same = text is not None and hashlib.sha256(text.encode()).hexdigest() == claims_digest()
    return {"commit": commit, "committed": same}


def after_companions(actuator: str, runs: int, overrides: dict | None = None) -> list[tuple[str, object]]:
    """(label, config) of the episode-length study's configurations with ``task.metric_after_s`` =
    :data:`AFTER_S`: the same learning (the statistic does not change it, nor the seeds), whose
    stored "mean_reward_after" is the reward after the first 60 s of each episode."""
    from acrolearn.experiments.studies import get_study, study_members

    return study_members(get_study(AFTER_STUDY), actuator, runs, {**(overrides or {}), "task.metric_after_s": AFTER_S})


def _after(store, data: dict, actuator: str, overrides: dict | None) -> None:
    """Add "lc_after" to the labels whose companion has the same runs stored."""
    from acrolearn.store import config_id

    for label, cfg in after_companions(actuator, 1, overrides):
        d = data.get(label)
        if d is None:
            continue
        cid = config_id(cfg)
        have = store.done_runs(cid)
        if not set(d["runs"]) <= have:
            continue
        d["lc_after"] = store.episode_matrix(cid, "mean_reward_after", d["runs"])
        d["lc_after_config_id"] = cid


def collect(store, names: list[str], actuator: str, runs: dict[str, int] | int,
            overrides: dict | None = None) -> tuple[dict, list[dict]]:
    """(claim data, run rows) of the studies ``names`` under ``actuator``: the first ``runs``
    runs of each label (an int for all, or label -> int); with the reward after the first 60 s
    ("lc_after") where :func:`after_companions` have the same runs stored."""
    data, rows = {}, []
    for name in names:
        for label, cid in store.study_members(name, actuator):
            if label in data:
                continue
            n = runs if isinstance(runs, int) else runs.get(label, 0)
            ids = store.run_ids(cid, n)
            if not ids:
                continue
            cfg = store.config(cid)
            lc = store.episode_matrix(cid, "mean_reward", ids)
            data[label] = {"lc": lc, "grid_exits": store.episode_matrix(cid, "grid_exits", ids),
                           "episode_seconds": cfg.run.episode_seconds, "config_id": cid, "runs": list(ids)}
            for run, x in zip(ids, lc, strict=True):
                rows.append({"label": label, "config_id": cid, "run": run, "seed": cfg.run.seed + run,
                             "final_lc30": final_lc30(x), "first_lc": float(x[0])})
    _after(store, data, actuator, overrides)
    return data, rows


def _csv(columns, rows) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else ("" if v is None else v)) for k, v in r.items()})
    return buf.getvalue()


def _config_rows(data: dict) -> list[dict]:
    out = []
    for label, d in data.items():
        s = mean_interval([final_lc30(x) for x in d["lc"]])
        out.append({"label": label, "config_id": d["config_id"], "runs": s["n"], "final_lc30_mean": s["mean"],
                    "final_lc30_iqm": s["iqm"], "final_lc30_std": s["std"], "final_lc30_low": s["low"],
                    "final_lc30_high": s["high"]})
    return out


def _check_rows(results: list[dict]) -> list[dict]:
    return [{"claim": r["id"], "check": i + 1, "expr": k["expr"], "estimate": k["estimate"], "iqm": k["iqm"],
             "low": k["low"], "high": k["high"], "level": k["level"], "region": k["region"], "delta": k["delta"],
             "verdict": k["verdict"], "claim_verdict": r["verdict"]}
            for r in results for i, k in enumerate(r["checks"])]


def _clean(o):
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (np.floating, float)):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, np.integer):
        return int(o)
    return o


def results_files(actuator: str, kind: str, data: dict, rows: list[dict], results: list[dict], *,
                  wall_seconds: float | None, design: dict | None, previous: dict | None = None,
                  run_seconds: float | None = None) -> dict[str, str]:
    """The files of one results folder (name -> text); ``previous``: files kept from the pilot.
    ``wall_seconds``: the calls' own wall time (a resumed call counts only what it ran);
    ``run_seconds``: the stored wall time of every run judged, summed (:func:`run_seconds`),
    whichever call made it."""
    files = dict(previous or {})
    extra = {} if run_seconds is None else {"run_seconds": run_seconds}
    files.update({"runs.csv": _csv(RUN_COLUMNS, rows), "configurations.csv": _csv(CONFIG_COLUMNS, _config_rows(data)),
                  **_claims_files(actuator, kind, {lab: int(d["lc"].shape[0]) for lab, d in data.items()}, results,
                                  wall_seconds, design, **extra)})
    return files


def run_seconds(store, rows: list[dict]) -> float:
    """The summed wall time [s] the store recorded for the runs of ``rows`` (each run's own, in
    its worker): what the evidence cost, also when it was made over several resumed calls."""
    want: dict[str, set] = {}
    for r in rows:
        want.setdefault(r["config_id"], set()).add(int(r["run"]))
    return float(sum(float(x["wall_seconds"] or 0.0) for cid, runs in want.items()
                     for x in store.runs_table(cid) if int(x["run"]) in runs))


def _claims_files(actuator: str, kind: str, runs: dict[str, int], results: list[dict], wall_seconds, design,
                  **extra) -> dict[str, str]:
    """claims-KIND.json (the :data:`SCHEMA`) and claims.csv of one decision."""
    from acrolearn.analysis.claims import verdict_counts
    from acrolearn.analysis.rules import claims_digest
    from acrolearn.provenance import provenance

    prov = provenance()
    doc = {"format": "acrolearn-results/1", "acrolearn_version": prov["acrolearn_version"],
           "git_commit": prov["git_commit"], "actuator": actuator, "kind": kind, "claims_sha256": claims_digest(),
           "claims_commit": claims_commit(), "runs_per_configuration": runs, "counts": verdict_counts(results),
           "claims": results, "wall_seconds": wall_seconds, "design": design, **extra}
    return {f"claims-{kind}.json": json.dumps(_clean(doc), indent=1) + "\n",
            "claims.csv": _csv(CHECK_COLUMNS, _check_rows(results))}


ROTATION_COLUMNS = ("label", "config_id", "run", "seed", "final_lc30_after", "sustained", "mean_abs_thetad",
                    "rel_error")


def rotation_files(res: dict, actuator: str, wall_seconds: float | None) -> dict[str, str]:
    """``reproduce rotation --results``: the rotation claims decided on ``res`` (run_rotation's result).

    The LC is the paper's curve, the reward after the first 20 s of each episode; per run the
    greedy evaluation's ``sustained``, ``mean_abs_thetad`` and ``rel_error``."""
    from acrolearn.analysis import claims as C
    from acrolearn.store import config_id

    cfg = res["config"]
    cid = config_id(cfg)
    lc = np.array([r.episodes["mean_reward_after"] for r in res["results"]], dtype=float)
    keys = ("sustained", "mean_abs_thetad", "rel_error")
    per_run = {k: [float(e[k]) for e in res["evals"]] for k in keys}
    data = {cfg.name: {"lc": lc, "per_run": per_run, "episode_seconds": cfg.run.episode_seconds}}
    results = C.evaluate(C.claims_of(C.load_claims(), ["rotation"]), data)
    rows = [{"label": cfg.name, "config_id": cid, "run": r.run, "seed": cfg.run.seed + r.run,
             "final_lc30_after": final_lc30(x), **{k: per_run[k][i] for k in keys}}
            for i, (r, x) in enumerate(zip(res["results"], lc, strict=True))]
    return {"runs.csv": _csv(ROTATION_COLUMNS, rows),
            **_claims_files(actuator, "pilot", {cfg.name: int(lc.shape[0])}, results, wall_seconds, None)}


EXPERIMENT_WINDOW = 10  # the experimental study's smooth_episodes: its claims use a 10-episode moving average
EXPERIMENT_COLUMNS = ("experiment", "run", "seed", "twin_seed", "episodes", "last10_swingup_reward",
                      "last10_hold_reward", "last10_hold_energy")


def experiment_files(grouped: dict[str, dict], wall_seconds: float | None, episodes: int | None = None
                     ) -> dict[str, str]:
    """``reproduce experiment --results``: the experimental study's claims decided on the twin's runs.

    grouped: :func:`acrolearn.rig.summary.collect`'s result (experiment -> {field: runs x
    episodes, "runs": [...]}); labels EXPERIMENT.FIELD (:data:`acrolearn.analysis.rules.EXPERIMENT_FIELDS`)."""
    from acrolearn.analysis import claims as C
    from acrolearn.analysis.rules import EXPERIMENT_FIELDS

    data, rows, runs = {}, [], {}
    for name, g in grouped.items():
        for f in EXPERIMENT_FIELDS:
            data[f"{name}.{f}"] = {"lc": np.asarray(g[f], dtype=float)}
        runs[name] = len(g["runs"])
        for i, r in enumerate(g["runs"]):
            rows.append({"experiment": name, "run": r["run"], "seed": r["seed"], "twin_seed": r["twin_seed"],
                         "episodes": int(np.asarray(g["swingup_reward"]).shape[1]),
                         **{f"last10_{f}": float(np.nanmean(np.asarray(g[f], dtype=float)[i, -10:]))
                            for f in ("swingup_reward", "hold_reward", "hold_energy")}})
    results = C.evaluate(C.claims_of(C.load_claims(), ["experiment"]), data, window=EXPERIMENT_WINDOW)
    return {"runs.csv": _csv(EXPERIMENT_COLUMNS, rows),
            **_claims_files("twin", "pilot", runs, results, wall_seconds, None, window=EXPERIMENT_WINDOW,
                            episodes=episodes)}


def write_results(folder: Path, files: dict[str, str], *, overwrite: bool, command: str) -> Path:
    """Write ``files`` as the folder ``folder`` (an earlier one of acrolearn's replaced with ``overwrite``)."""
    from acrolearn import outputs

    with outputs.staged_output(folder, command, overwrite=overwrite, option="--results") as stage:
        for name, text in files.items():
            (stage / name).write_text(text)
    return Path(folder)


# ----------------------------------------------------------------------------- tables
def _read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _num(s: str, nd: int = 2) -> str:
    return "—" if s in ("", None) else f"{float(s):.{nd}f}"


def render_markdown(results: Path | str) -> str:
    """The tables of the results folders under ``results`` as Markdown (README and docs show these).

    One table of the final LC30 per configuration and actuator (mean, its 95 % interval, IQM,
    runs) and one of the claims' verdict counts per actuator and decision.
    """
    root = Path(results)
    acts = [p.name.removeprefix("simulation-") for p in sorted(root.glob("simulation-*")) if p.is_dir()]
    configs = {a: {r["label"]: r for r in _read_csv(root / f"simulation-{a}" / "configurations.csv")} for a in acts}
    labels = list(dict.fromkeys(lab for a in acts for lab in configs[a]))
    head = "| configuration | " + " | ".join(f"{a}: final LC30 mean [95 % CI] (IQM), runs" for a in acts) + " |"
    lines = [head, "|---|" + "---|" * len(acts)]
    for lab in labels:
        cells = []
        for a in acts:
            r = configs[a].get(lab)
            cells.append("—" if r is None else f"{_num(r['final_lc30_mean'])} [{_num(r['final_lc30_low'])}, "
                                               f"{_num(r['final_lc30_high'])}] ({_num(r['final_lc30_iqm'])}), "
                                               f"{r['runs']}")
        lines.append(f"| {lab} | " + " | ".join(cells) + " |")
    from acrolearn.analysis.claims import VERDICTS

    lines += ["", "| actuator | decision | runs per configuration | " + " | ".join(VERDICTS) + " |",
              "|---|---|---|" + "---|" * len(VERDICTS)]
    for a in acts:
        for kind in ("pilot", "decided"):
            p = root / f"simulation-{a}" / f"claims-{kind}.json"
            if not p.is_file():
                continue
            d = json.loads(p.read_text())
            n = sorted(set(d["runs_per_configuration"].values()))
            runs = str(n[0]) if len(n) == 1 else f"{n[0]}–{n[-1]}"
            lines.append(f"| {a} | {kind} | {runs} | " + " | ".join(str(d["counts"][v]) for v in VERDICTS) + " |")
    return "\n".join(lines) + "\n"


def render_verdicts(results: Path | str) -> str:
    """One Markdown table of the claims' verdict counts per results folder and decision: the
    simulation study under each actuator model (``simulation-ACTUATOR``), rotation control
    (``rotation-ACTUATOR``) and the experimental study on the twin (``experiment-twin``), with the
    runs per configuration and the claims file's commit that judged them."""
    from acrolearn.analysis.claims import VERDICTS

    root = Path(results)
    lines = ["| study | actuator | decision | runs per configuration | " + " | ".join(VERDICTS) + " | judged by |",
             "|---|---|---|---|" + "---|" * len(VERDICTS) + "---|"]
    for study in ("simulation", "rotation", "experiment"):
        for folder in sorted(p for p in root.glob(f"{study}-*") if p.is_dir()):
            for kind in ("pilot", "decided"):
                p = folder / f"claims-{kind}.json"
                if not p.is_file():
                    continue
                d = json.loads(p.read_text())
                n = sorted(set(d["runs_per_configuration"].values()))
                runs = str(n[0]) if len(n) == 1 else f"{n[0]}–{n[-1]}"
                commit = (d["claims_commit"].get("commit") or "")[:7] or "—"
                lines.append(f"| {study} | {d['actuator']} | {kind} | {runs} | "
                             + " | ".join(str(d["counts"][v]) for v in VERDICTS) + f" | {commit} |")
    return "\n".join(lines) + "\n"
