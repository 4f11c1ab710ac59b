"""The static HTML report: built from a small database and a training folder, rendered in
headless Chromium (Debian's package, driven by Playwright) without console errors."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from _browser import CHROMIUM, launch
from acrolearn.analysis.claims import VERDICTS, claims_of, load_claims
from acrolearn.experiments.studies import run_studies
from acrolearn.store import Store

OV = {"run.episodes": 4, "run.episode_seconds": 8.0}


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("rep")
    db = root / "r.duckdb"
    with Store(db) as s:
        run_studies(s, ["actions", "mass"], "paper", runs=2, overrides=OV, workers=1)
    r = subprocess.run([sys.executable, "-m", "acrolearn", "report", "--db", str(db), "--out", str(root / "report")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return root / "report"


def test_report_has_every_figure_table_and_a_verdict_per_claim(report_dir):
    page = (report_dir / "index.html").read_text()
    imgs = re.findall(r'<img src="([^"]+)"', page)
    assert len(imgs) >= 10
    for src in imgs:
        assert (report_dir / src).stat().st_size > 1000
        assert (report_dir / src.replace(".png", ".svg")).is_file()
    # the final LC30 table holds every configuration of both studies
    for label in ("ico", "A1", "A2", "A3", "A-all", "m2-1.0", "m2-1.5", "m2-3.0", "m2-4.0"):
        assert f"<b>{label}</b>" in page
    claims = claims_of(load_claims(), simulation=True)  # rotation and the experiment: judged apart
    verdicts = re.findall(r"<td class='verdict v-[a-z-]+'>([a-z ]+)", page)
    verdicts = [v.strip() for v in verdicts]
    assert len(verdicts) == len(claims)
    assert set(verdicts) <= set(VERDICTS)
    data = json.loads((report_dir / "claims-paper.json").read_text())
    assert data["git_commit"] and len(data["claims"]) == len(claims)
    # the discretization study is not in this database: its claims have no data
    by_id = {c["id"]: c for c in data["claims"]}
    assert by_id["disc-case1112-identical"]["verdict"] == "no data"
    assert by_id["act-A1"]["verdict"] != "no data"


def test_figures_carry_provenance(report_dir):
    from acrolearn.viz.figures import read_png_metadata

    png = next((report_dir / "figures").glob("*lc-bands.png"))
    meta = read_png_metadata(png)
    assert "git_commit" in meta["Description"] and "acrolearn_version" in meta["Description"]


@pytest.mark.skipif(CHROMIUM is None and not os.environ.get("ACROLEARN_REQUIRE_BROWSER"),
                    reason="Debian's chromium is not installed (apt-get install chromium)")
def test_report_renders_in_headless_chromium(report_dir, tmp_path):
    assert CHROMIUM, "chromium is required (ACROLEARN_REQUIRE_BROWSER is set)"
    from playwright.sync_api import sync_playwright

    shot = tmp_path / "shot.png"
    with sync_playwright() as p:
        browser = launch(p)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 1600})
            errors = []
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto((report_dir / "index.html").as_uri(), wait_until="load")
            page.evaluate("""() => Promise.all(Array.from(document.images).map(i => {
                i.loading = 'eager';
                return i.complete ? 1 : new Promise(r => { i.onload = r; i.onerror = r; }); }))""")
            broken = page.evaluate(
                "() => Array.from(document.images).filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src)")
            n_img = page.evaluate("() => document.images.length")
            n_verdicts = page.evaluate("() => document.querySelectorAll('td.verdict').length")
            page.screenshot(path=str(shot), full_page=True)
        finally:
            browser.close()
    assert errors == []
    assert n_img >= 10 and broken == []
    assert n_verdicts == len(claims_of(load_claims(), simulation=True))
    import matplotlib.image as mpimg

    img = mpimg.imread(shot)
    assert img.shape[0] > 2000 and img.shape[1] == 1280
    # not blank: text, tables and figures give plenty of contrast
    assert float(np.std(img[..., :3])) > 0.05


def test_run_folder_report_and_bad_inputs(tmp_path):
    run = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "acrolearn", "train", "--preset", "ico", "--runs", "2", "--episodes", "3",
                        "--episode-seconds", "5", "--out", str(run), "--quiet", "--set", "run.record_episodes=[1, -1]"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "rep"
    r = subprocess.run([sys.executable, "-m", "acrolearn", "report", "--run", str(run), "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    page = (out / "index.html").read_text()
    assert page.count("<img ") == 5 and "value function" in page
    # bad inputs: one line, exit 2, nothing written
    for args in (["--run", str(tmp_path)], ["--db", str(tmp_path / "none.duckdb")], []):
        bad = tmp_path / "bad-out"
        r = subprocess.run([sys.executable, "-m", "acrolearn", "report", *args, "--out", str(bad)],
                           capture_output=True, text=True)
        assert r.returncode == 2, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1
        assert not bad.exists()


def test_general_study_section_compares_the_learners_on_both_actuators(tmp_path):
    db = tmp_path / "g.duckdb"
    ov = {"run.episodes": 2, "run.episode_seconds": 3.0}
    with Store(db) as s:
        for act in ("paper", "physical"):
            run_studies(s, ["general"], act, runs=1, overrides=ov, workers=1)
    r = subprocess.run([sys.executable, "-m", "acrolearn", "report", "--db", str(db), "--out", str(tmp_path / "rep")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    page = (tmp_path / "rep" / "index.html").read_text()
    sec = page[page.index("<h2 id='general'>"):]
    assert "figures/general-learners-lc-bands.png" in sec
    # the ablation table: every configuration of the study, a final LC30 under each actuator
    for label in ("ico", "ico-physical", "ico-physical-no-elbow", "ico-physical-no-direction",
                  "ico-physical-no-hold", "ico-physical-no-decay", "ico-physical-no-extended"):
        assert f"<b>{label}</b>" in sec
    assert "final LC30, paper actuator" in sec and "final LC30, physical actuator" in sec
    assert len(re.findall(r"-?\d+\.\d{3} ± \d+\.\d{3} \(1 run\)", sec)) == 14
    # `reproduce simulation` runs the paper's tables only
    from acrolearn.experiments.studies import list_studies

    assert "general" in list_studies() and "general" not in list_studies(paper_only=True)


EVIL = "<script>alert(1)</script>"


def test_values_from_the_run_folder_and_the_database_reach_the_page_escaped(tmp_path, capsys):
    """A name and a description with markup and quotes (recorded into a training folder and a
    database) appear as text on the page: escaped in the tables, the captions (attributes
    included), the TOML and the title, never as markup."""
    from acrolearn.cli import main

    name = f"evil\"'{EVIL}"
    desc = f"a description & {EVIL}"
    code = main(["train", "--preset", "ico", "--runs", "1", "--episodes", "2", "--episode-seconds", "3", "--quiet",
                 "--no-greedy", "--workers", "1", "--set", f"name={name}", "--set", f"description={desc}",
                 "--out", str(tmp_path / "run"), "--db", str(tmp_path / "t.duckdb")])
    assert code == 0, capsys.readouterr().err
    for args in (["--run", str(tmp_path / "run")], ["--db", str(tmp_path / "t.duckdb")]):
        out = tmp_path / f"rep{args[0]}"
        assert main(["report", *args, "--out", str(out)]) == 0, capsys.readouterr().err
        page = (out / "index.html").read_text()
        assert "<script" not in page and "alert(1)</" not in page, args
        assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page
        assert "a description &amp; &lt;script&gt;" in page  # the table's description cell
        # the label in a figure's alt attribute: both quotes escaped, the attribute stays closed
        alts = re.findall(r'<img src="[^"]+" alt="([^"]*)"', page)
        assert alts and all("'" not in a for a in alts)
        assert any("evil&#34;&#39;&lt;script&gt;" in a for a in alts), alts
        if args[0] == "--run":
            assert "<title>acrolearn report: evil&#34;&#39;&lt;script&gt;" in page


def test_the_templates_escape_with_autoescape_on():
    """Every template of the package renders through the autoescaping environment."""
    from importlib.resources import files

    from acrolearn.report.figures import FigureRef
    from acrolearn.report.html import environment, render

    env = environment()
    names = sorted(p.name for p in files("acrolearn.report").joinpath("templates").iterdir()
                   if p.name.endswith(".html.j2"))
    assert set(env.list_templates(filter_func=lambda n: n.endswith(".html.j2"))) == set(names)
    for n in names:
        assert env.autoescape is True or env.autoescape(n), n
    html = render("toc.html.j2", s={"actuators": [("paper", [("x", EVIL)])], "general": False, "robustness": False,
                                    "experiments": False})
    assert EVIL not in html and "&lt;script&gt;" in html
    fig = env.get_template("macros.html.j2").module.figure(FigureRef("a-b", 'say "hi" <b>'))
    assert 'alt="say &#34;hi&#34; &lt;b&gt;"' in str(fig)


def test_no_html_outside_the_templates_and_small_modules():
    """The report's Python modules hand data to the templates: no tag in their code, and each
    module stays about 400 lines at most."""
    from pathlib import Path

    import acrolearn.report as rep

    mods = sorted(Path(rep.__file__).parent.glob("*.py"))
    assert len(mods) >= 6
    for p in mods:
        text = p.read_text()
        assert len(text.splitlines()) <= 400, p.name
        code = re.sub(r'"""(.*?)"""', "", text, flags=re.S)  # docstrings may name a file as <template>
        tags = re.findall(r"</?(?:html|head|body|h[1-6]|p|a|b|br|ul|li|td|th|tr|table|code|small|img|figure|pre|"
                          r"details|sub)[\s>]", code)
        assert tags == [], (p.name, tags)
