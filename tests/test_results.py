"""results/: the committed evidence parses, matches its schema and the tables shown in the docs;
`reproduce simulation --decide --results` writes it (here on a tiny study) and resumes."""

from __future__ import annotations

import argparse
import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest

from acrolearn.analysis.claims import CHECK_VERDICTS, VERDICTS, claims_of, load_claims
from acrolearn.report.results import (
    CHECK_COLUMNS,
    CONFIG_COLUMNS,
    RUN_COLUMNS,
    SCHEMA,
    render_markdown,
    render_verdicts,
)

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
BLOCK = re.compile(r"<!-- results:begin -->\n(.*?)<!-- results:end -->", re.S)


def _rows(path):
    with open(path, newline="") as f:
        r = csv.DictReader(f)
        return r.fieldnames, list(r)


def _folders(root=RESULTS):
    return sorted(p for p in root.glob("simulation-*") if p.is_dir())


def _check_claims(folder: Path, ids: set[str], kinds=("pilot", "decided")) -> list[dict]:
    """The claims-*.json of a folder: the schema, counts, verdicts; every claim one of ``ids``."""
    cols, checks = _rows(folder / "claims.csv")
    assert tuple(cols) == CHECK_COLUMNS and {r["verdict"] for r in checks} <= set(CHECK_VERDICTS)
    docs = []
    for k in [k for k in kinds if (folder / f"claims-{k}.json").is_file()]:
        d = json.loads((folder / f"claims-{k}.json").read_text())
        assert set(SCHEMA) <= set(d) and d["kind"] == k
        assert len(d["claims_sha256"]) == 64 and d["git_commit"]
        assert sum(d["counts"].values()) == len(d["claims"]) and {c["id"] for c in d["claims"]} <= ids
        assert set(d["counts"]) == set(VERDICTS)
        for c in d["claims"]:
            assert c["verdict"] in VERDICTS
            for ch in c["checks"]:
                assert ch["verdict"] in CHECK_VERDICTS and ch["sentence"]
                if ch["verdict"] != "no data":
                    if ch["low"] is None:  # fewer than MIN_RUNS runs in a configuration: no interval, undecided
                        assert ch["high"] is None and ch["verdict"] == "undecided"
                    else:
                        assert ch["low"] <= ch["high"]
        docs.append(d)
    assert docs and docs[0]["kind"] == "pilot"
    return docs


def _check_folder(folder: Path, n_claims: int | None = None):
    cols, runs = _rows(folder / "runs.csv")
    assert tuple(cols) == RUN_COLUMNS and runs
    cols, configs = _rows(folder / "configurations.csv")
    assert tuple(cols) == CONFIG_COLUMNS
    by_label = {}
    for r in runs:
        by_label.setdefault(r["label"], []).append(float(r["final_lc30"]))
        assert int(r["seed"]) >= int(r["run"])
    for c in configs:
        f = np.array(by_label[c["label"]])
        assert int(c["runs"]) == f.size
        assert float(c["final_lc30_mean"]) == pytest.approx(f.mean(), rel=1e-5, abs=1e-5)
        assert float(c["final_lc30_low"]) <= float(c["final_lc30_mean"]) <= float(c["final_lc30_high"])
    docs = _check_claims(folder, {c.id for c in claims_of(load_claims(), simulation=True)})
    for d in docs:
        assert d["actuator"] == folder.name.split("-", 1)[1]
        assert n_claims is None or len(d["claims"]) == n_claims
    kinds = [d["kind"] for d in docs]
    last = json.loads((folder / f"claims-{kinds[-1]}.json").read_text())
    assert {r["label"]: int(r["runs"]) for r in configs} == last["runs_per_configuration"]
    return last


def test_committed_results_parse_and_match_the_schema():
    folders = _folders()
    assert folders, "results/ holds no simulation-ACTUATOR folder"
    for folder in folders:
        last = _check_folder(folder)
        # judged by a committed claims file, whose commit is recorded
        assert last["claims_commit"]["commit"] and last["claims_commit"]["committed"] is True
    cl = load_claims()
    for study in ("rotation", "experiment"):  # the studies judged apart, where they ran
        for folder in sorted(p for p in RESULTS.glob(f"{study}-*") if p.is_dir()):
            (d,) = _check_claims(folder, {c.id for c in claims_of(cl, [study])}, kinds=("pilot",))
            assert d["claims_commit"]["committed"] is True and _rows(folder / "runs.csv")[1]


def test_verdict_table_is_rendered_from_every_results_folder():
    table = render_verdicts(RESULTS)
    studies = (ROOT / "docs" / "studies.md").read_text()
    docs = re.search(r"<!-- verdicts:begin -->\n\n(.*?)<!-- verdicts:end -->", studies, re.S)
    assert docs and docs.group(1) == table, "docs/studies.md: the verdict table is not the one rendered from results/"
    for folder in sorted(p for p in RESULTS.iterdir() if p.is_dir()):
        for k in ("pilot", "decided"):
            f = folder / f"claims-{k}.json"
            if f.is_file():
                d = json.loads(f.read_text())
                row = (f"| {folder.name.split('-', 1)[0]} | {d['actuator']} | {k} | ")
                line = next(ln for ln in table.splitlines() if ln.startswith(row))
                assert line.split(" | ")[4:4 + len(VERDICTS)] == [str(d["counts"][v]) for v in VERDICTS]


def test_docs_tables_are_generated_from_results():
    table = render_markdown(RESULTS)
    assert "| ico |" in table
    shown = [(p, m.group(1)) for p in (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")))
             for m in BLOCK.finditer(p.read_text())]
    assert any(p.name == "studies.md" for p, _ in shown)
    for p, block in shown:
        assert block == table, f"{p.name}: the results table is not the one rendered from results/"


def test_decide_writes_results_and_resumes(tmp_path):
    from acrolearn.cli.decide import decide_and_record
    from acrolearn.experiments.studies import list_studies, run_studies
    from acrolearn.store import Store

    db, names = tmp_path / "r.duckdb", list(list_studies(paper_only=True))
    ov = {"run.episodes": 3, "run.episode_seconds": 2.0}
    with Store(db) as s:
        run_studies(s, names, "paper", runs=3, overrides=ov, workers=1)  # a pilot of MIN_RUNS
    args = argparse.Namespace(db=str(db), actuator="paper", runs=3, decide=True, max_runs=4, backend="local",
                              address=None, workers=1, set=[f"{k}={v}" for k, v in ov.items()],
                              results=str(tmp_path / "res"), overwrite=False)
    code, out = decide_and_record(args, names, {"wall_seconds": 1.0})
    assert code == 0, out
    folder = tmp_path / "res" / "simulation-paper"
    last = _check_folder(folder, len(claims_of(load_claims(), simulation=True)))
    assert last["kind"] == "decided" and last["design"]["pilot_runs"] == 3
    pilot = json.loads((folder / "claims-pilot.json").read_text())
    # the runs' own stored time, not the call's (1.0 s given): the same when the call is a resumption
    assert 0 < pilot["run_seconds"] <= last["run_seconds"] and pilot["wall_seconds"] == 1.0
    assert out["companion_runs_written"] == 3  # tiny episodes: the five after-60 companions are one config
    grown = [lab for lab, n in last["runs_per_configuration"].items() if n == 4]
    _, configs = _rows(folder / "configurations.csv")
    cids = {r["config_id"] for r in configs if r["label"] in grown}  # tiny episodes: el1..el4 are the ICO
    # and the after-60 companion (one config here, labelled ico) grows with the ICO
    assert grown and out["runs_written"] == len(cids) + ("ico" in grown)
    _, runs = _rows(folder / "runs.csv")
    assert {int(r["seed"]) for r in runs if r["label"] == grown[0]} == {0, 1, 2, 3}  # run 3: a seed the pilot lacks
    # the same command again: nothing more to run (the design is fixed by the pilot alone)
    args.overwrite = True
    code, again = decide_and_record(args, names, {"wall_seconds": 1.0})
    assert code == 0 and again["runs_written"] == 0 and again["runs_per_configuration"] == out["runs_per_configuration"]
    from acrolearn.report.results import after_companions
    from acrolearn.store import config_id

    (lab, comp), *_ = after_companions("paper", 3, ov)
    with Store(db) as s:  # the statistic does not change the learning: the same curves
        member = dict(s.study_members("episode-length", "paper"))[lab]
        assert config_id(comp) != member
        np.testing.assert_array_equal(s.episode_matrix(config_id(comp), "mean_reward", [0, 1]),
                                      s.episode_matrix(member, "mean_reward", [0, 1]))
