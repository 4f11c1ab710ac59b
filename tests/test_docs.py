"""The documentation: the site builds with ``mkdocs build --strict``, renders in Chromium with no
failed resource, and every shell command block of README.md and docs/ either runs here or says
why not.

A shell block (```bash) runs as it stands, in a fresh folder per page, the page's blocks in
order (as a reader would type them). A comment on the line before the block may say otherwise,
visibly in the page's source:

- ``<!-- docs-test: short variant`` + the commands the suite runs instead + ``-->``;
- ``<!-- docs-test: long-running, run by benchmarks/NAME.py ... -->``: the benchmark exists and
  the page links to it;
- ``<!-- docs-test: covered by tests/test_x.py::test_name ... -->`` (the test exists) or
  ``covered by .ci/run`` (every command of the block is a line of .ci/run);
- ``<!-- docs-test: needs cc -->``: runs where a C compiler is (CI: always, ACROLEARN_REQUIRE_CC).
"""

from __future__ import annotations

import functools
import http.server
import importlib.util
import inspect
import json
import os
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from _browser import CHROMIUM, launch

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted(p for p in (ROOT / "docs").rglob("*.md") if "_hooks" not in p.parts)]
FENCE = re.compile(r"^```([a-z]*)[^\n]*\n(.*?)^```[ \t]*$", re.M | re.S)
MARKER = re.compile(r"<!-- docs-test: (.*?)-->\s*", re.S)
SHELLS = {"bash", "sh", "shell", "console"}
HAVE_MKDOCS = all(importlib.util.find_spec(m) for m in ("mkdocs", "material", "mkdocstrings_handlers"))
NO_MKDOCS = "mkdocs, mkdocs-material or mkdocstrings[python] is not installed (pip install -e '.[docs]')"


def _rel(page: Path) -> str:
    return page.relative_to(ROOT).as_posix()


@functools.cache
def _blocks(page: Path) -> list[dict]:
    """The page's shell blocks: the text, the marker before it (or None) and what to run."""
    text = page.read_text()
    out = []
    for m in FENCE.finditer(text):
        if m.group(1) not in SHELLS:
            continue
        before = text[: m.start()]
        mk = MARKER.fullmatch(before[before.rfind("<!-- docs-test:"):]) if "<!-- docs-test:" in before else None
        marker = mk.group(1).strip() if mk and "-->" not in mk.group(1) else None
        block = {"page": page, "code": m.group(2), "marker": marker, "run": None, "needs_cc": False}
        if marker is None:
            block["run"] = m.group(2)
        elif marker.startswith("short variant"):
            first, _, rest = marker.partition("\n")
            assert rest.strip(), f"{_rel(page)}: a short variant without commands"
            block["run"] = rest
        elif marker.startswith("needs cc"):
            block["run"], block["needs_cc"] = m.group(2), True
        elif marker.startswith("long-running, run by "):
            bench = marker.removeprefix("long-running, run by ").split()[0]
            block["bench"] = bench
        elif marker.startswith("covered by "):
            block["covered"] = marker.removeprefix("covered by ").split()[0]
        else:
            raise AssertionError(f"{_rel(page)}: unknown docs-test marker {marker!r}")
        out.append(block)
    return out


def _commands(code: str) -> list[str]:
    return [ln.split("  #")[0].strip() for ln in code.splitlines() if ln.strip() and not ln.strip().startswith("#")]


# ----------------------------------------------------------------------------- the blocks say what they are
def test_every_shell_block_runs_or_says_why_not():
    runnable = 0
    for page in PAGES:
        for b in _blocks(page):
            where = f"{_rel(page)}: block {b['code'][:60]!r}"
            if "bench" in b:
                bench = ROOT / b["bench"]
                assert bench.is_file() and bench.parent == ROOT / "benchmarks", f"{where}: no benchmark {b['bench']}"
                assert _links_to_benchmark(page, bench), f"{where}: no link on the page resolves to {b['bench']}"
            elif "covered" in b:
                path, _, test = b["covered"].partition("::")
                target = ROOT / path
                assert target.is_file(), f"{where}: {path} does not exist"
                if test:
                    assert re.search(rf"^def {re.escape(test)}\(", target.read_text(), re.M), f"{where}: no {test}"
                elif path == ".ci/run":
                    ci = {ln.strip().replace(" -q ", " ") for ln in target.read_text().splitlines()}
                    for cmd in _commands(b["code"]):
                        assert any(cmd in ln for ln in ci), f"{where}: {cmd!r} is not in .ci/run"
                else:
                    raise AssertionError(f"{where}: 'covered by' names a test (tests/x.py::name) or .ci/run")
            else:
                runnable += 1
    assert runnable >= 10


def _links_to_benchmark(page: Path, bench: Path) -> bool:
    """Whether a Markdown link of ``page`` resolves to the script ``bench`` itself or to its
    section of the generated benchmarks page (the hook writes a heading `benchmarks/NAME.py`
    for every script with a docstring; its anchor is that text, slugified)."""
    import ast

    anchor = "benchmarks" + re.sub(r"[^a-z0-9_]", "", bench.name.lower())
    documented = bool(ast.get_docstring(ast.parse(bench.read_text())))
    for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
        path, _, frag = target.partition("#")
        resolved = (page.parent / path).resolve() if path else page.resolve()
        if resolved == bench.resolve():
            return True
        if resolved == ROOT / "docs" / "reference" / "benchmarks.md" and frag == anchor and documented:
            return True
    return False


def _shims(tmp: Path) -> Path:
    """A bin folder that makes `acrolearn` and `python` this interpreter and this checkout."""
    bin_ = tmp / ".bin"
    bin_.mkdir()
    (bin_ / "acrolearn").write_text(f'#!/bin/sh\nexec "{sys.executable}" -m acrolearn "$@"\n')
    (bin_ / "python").write_text(f'#!/bin/sh\nexec "{sys.executable}" "$@"\n')
    for f in bin_.iterdir():
        f.chmod(0o755)
    return bin_


RUN_PAGES = [p for p in PAGES if any(b["run"] for b in _blocks(p))]


SHELL_SYNTAX = re.compile(r"[|&;<>()$`*?\[\]~{}\\]")
STATEFUL = re.compile(r"^\s*(cd|export|source|\.)\s|^\s*[A-Za-z_]\w*=", re.M)


def _steps(script: str) -> list[tuple[str, object]]:
    """The page's commands as the steps that run them, in order.

    A line that is one plain command, ``acrolearn ARGS`` or ``python FILE.py ARGS`` (no pipe,
    redirection, expansion or other shell syntax), is a step of its own, run in this process:
    ``acrolearn`` through the console script's :func:`acrolearn.cli.app.main`, ``python FILE``
    as ``__main__`` (runpy), with that command's argv, in the page's folder.  This spares each
    command the start of a Python process and numba's load of every compiled function (about
    2 s of CPU for a short ``acrolearn train``, 0.05 s in process).  Every other line (a
    heredoc, ``&&``, ``cc``) goes to bash, whole, with ``set -euo pipefail``.  A script that sets
    shell state (``cd``, ``export``, an assignment) runs in bash as one piece.
    """
    import shlex

    if STATEFUL.search(script):
        return [("sh", script)]
    steps, shell = [], []
    lines = iter(script.splitlines())
    for ln in lines:
        try:
            words = shlex.split(ln, comments=True)
        except ValueError:
            words = []
        plain = words and not ln.rstrip().endswith("\\") and not any(SHELL_SYNTAX.search(w) for w in words)
        if plain and words[0] == "acrolearn":
            kind = "cli"
        elif plain and words[0] == "python" and len(words) > 1 and words[1].endswith(".py"):
            kind = "py"
        else:
            shell.append(ln)
            if m := re.search(r"<<-?\s*['\"]?(\w+)", ln):  # a heredoc: its body goes with it
                for body in lines:
                    shell.append(body)
                    if body.strip() == m.group(1):
                        break
            continue
        if any(x.strip() for x in shell):
            steps.append(("sh", "\n".join(shell)))
        shell = []
        steps.append((kind, words[1:]))
    if any(x.strip() for x in shell):
        steps.append(("sh", "\n".join(shell)))
    return steps


def test_steps_split_plain_commands_from_shell():
    script = ("acrolearn presets\nacrolearn train --out 'a b'   # a comment\ncat > x.py <<'PY'\nacrolearn x\nPY\n"
              "python x.py --n 2\nacrolearn export a | head\nmkdir -p fw && acrolearn export b\n")
    assert _steps(script) == [("cli", ["presets"]), ("cli", ["train", "--out", "a b"]),
                              ("sh", "cat > x.py <<'PY'\nacrolearn x\nPY"), ("py", ["x.py", "--n", "2"]),
                              ("sh", "acrolearn export a | head\nmkdir -p fw && acrolearn export b")]
    assert _steps("cd runs\nacrolearn presets\n") == [("sh", "cd runs\nacrolearn presets\n")]


def _run_in_process(kind: str, argv: list[str]) -> int:
    import runpy

    if kind == "cli":
        from acrolearn.cli.app import main

        return main(argv)
    old = sys.argv
    sys.argv = list(argv)
    try:
        runpy.run_path(argv[0], run_name="__main__")
    except SystemExit as e:
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        sys.argv = old
    return 0


@pytest.mark.parametrize("page", RUN_PAGES, ids=_rel)
def test_the_page_commands_run(page, tmp_path, monkeypatch):
    blocks = [b for b in _blocks(page) if b["run"]]
    if any(b["needs_cc"] for b in blocks) and not shutil.which("cc"):
        if os.environ.get("ACROLEARN_REQUIRE_CC"):
            pytest.fail("a C compiler is required (ACROLEARN_REQUIRE_CC is set)")
        blocks = [b for b in blocks if not b["needs_cc"]]
    work = tmp_path / "work"
    work.mkdir()
    (work / "benchmarks").symlink_to(ROOT / "benchmarks")
    script = "\n".join(b["run"] for b in blocks)
    env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}
    env.update(PATH=f"{_shims(tmp_path)}{os.pathsep}{env.get('PATH', '')}", PYTHONPATH=str(ROOT / "src"),
               MPLBACKEND="Agg")
    for k in [k for k in os.environ if k.startswith("GIT_")]:
        monkeypatch.delenv(k)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.chdir(work)
    saved = dict(os.environ)  # what a command sets (a worker pool's BLAS threads) stays in its step
    # one core, as on a one-core machine: every command's default worker count (all cores) is 1, so
    # no pool of processes is started (each would import numpy, numba and matplotlib, more work than
    # a short variant's); the pools themselves are tested where they are (test_parallel, test_store)
    cores = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    if cores:
        os.sched_setaffinity(0, {min(cores)})
    try:
        for kind, what in _steps(script):
            if kind == "sh":
                p = subprocess.run(["bash", "-c", "set -euo pipefail\n" + what], cwd=work, env=env,
                                   capture_output=True, text=True, timeout=300)
                out = f"{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
                assert p.returncode == 0, f"{_rel(page)}: exit {p.returncode}\n{what}\n{out}"
            else:
                rc = _run_in_process(kind, what)
                cmd = f"{'acrolearn' if kind == 'cli' else 'python'} {' '.join(what)}"
                assert rc == 0, f"{_rel(page)}: exit {rc}: {cmd}"
    finally:
        os.environ.clear()
        os.environ.update(saved)
        if cores:
            os.sched_setaffinity(0, cores)


# ----------------------------------------------------------------------------- the README's promises
def _readme_table(head: str) -> list[list[str]]:
    text = (ROOT / "README.md").read_text()
    i = text.index(head)
    rows = []
    for ln in text[i:].splitlines()[1:]:
        if ln.startswith("|"):
            rows.append([c.strip() for c in ln.strip("|").split("|")])
        elif rows:
            break
    return rows[1:]  # without the rule under the header


def _numbers(obj) -> list[float]:
    if isinstance(obj, dict):
        return [x for v in obj.values() for x in _numbers(v)]
    if isinstance(obj, list):
        return [x for v in obj for x in _numbers(v)]
    return [float(obj)] if isinstance(obj, int | float) and not isinstance(obj, bool) else []


def test_readme_headline_numbers_are_the_result_files():
    rows = _readme_table("| what | the paper | acrolearn | result file |")
    assert len(rows) >= 5
    for what, _paper, ours, source in rows:
        file = re.search(r"\]\(([^)]+\.json)\)", source).group(1)
        values = _numbers(json.loads((ROOT / file).read_text()))
        for s in re.findall(r"-?\d+(?:\.\d+)?", ours):
            digits = len(s.partition(".")[2])
            assert any(round(v, digits) == float(s) for v in values), f"{what}: {s} is not in {file}"


def _hook():
    """docs/_hooks/generated.py, the mkdocs hook that writes the generated blocks, as a module."""
    spec = importlib.util.spec_from_file_location("acrolearn_docs_hook", ROOT / "docs" / "_hooks" / "generated.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_readme_verdict_table_is_results():
    """The README's table of the claims' verdict counts is the one rendered from every
    results/simulation-*/ folder (a new folder or a new decision fails this until it is shown)."""
    expected = _hook().results_verdicts().strip()
    m = re.search(r"<!-- verdicts:begin[^>]*-->\n(.*?)\n<!-- verdicts:end -->", (ROOT / "README.md").read_text(), re.S)
    assert m, "README.md has no <!-- verdicts:begin --> ... <!-- verdicts:end --> block"
    assert m.group(1).strip() == expected, (
        f"README.md's verdict table is not results/'s (python docs/_hooks/generated.py results-verdicts):\n{expected}")


def test_results_page_shows_every_results_folder(tmp_path):
    """A folder that appears under results/ (another actuator, a decided study) shows up on the
    Results page with no edit of the page: the hook reads whatever folders are there."""
    hook = _hook()
    src = ROOT / "results" / "simulation-paper"
    for act in ("paper", "physical"):
        shutil.copytree(src, tmp_path / f"simulation-{act}")
        (tmp_path / f"simulation-{act}" / "claims-decided.json").unlink(missing_ok=True)  # pilots only
    doc = json.loads((src / "claims-pilot.json").read_text())
    first = doc["claims"][0]
    flipped = next(v for v in ("refuted", "reproduced") if v != first["verdict"])
    decided = {**doc, "kind": "decided", "claims": [{**first, "verdict": flipped}, *doc["claims"][1:]],
               "counts": {**doc["counts"], first["verdict"]: doc["counts"][first["verdict"]] - 1,
                          flipped: doc["counts"][flipped] + 1}}
    (tmp_path / "simulation-physical" / "claims-decided.json").write_text(json.dumps(decided))
    hook.RESULTS = tmp_path
    counts = hook.results_verdicts().splitlines()
    assert [r.split(" | ")[:2] for r in counts[2:]] == [["| paper", "pilot"], ["| physical", "pilot"],
                                                       ["| physical", "decided"]]
    claims = hook.results_claims()
    assert "| physical, decided (10 runs) |" in claims.splitlines()[0]
    row = next(r for r in claims.splitlines() if r.startswith(f"| `{first['id']}` |"))
    assert row.endswith(f"| {first['verdict']} | {first['verdict']} | {flipped} |"), row
    assert "results/simulation-physical/claims-decided.json" in claims
    hook.RESULTS = tmp_path / "none"
    assert "No `results/simulation-*/` folder" in hook.results_verdicts()


def test_readme_command_table_lists_every_command():
    from acrolearn.cli.app import make_parser

    parser = make_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    listed = [re.fullmatch(r"`acrolearn (\S+)`", r[0]).group(1) for r in _readme_table("| command | what it does |")]
    assert listed == list(sub.choices)


def test_no_reference_outside_the_repository():
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout (an unpacked sdist): no file list")
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    # spelled in pieces, so that this file does not match itself
    words = ["/wo" + "rk/", "sha" + "red/", "SPEC" + "-NOTES", r"\biss" + r"ue \d", "ISS" + "UE-"]
    bad = re.compile("|".join(words), re.I)
    hits = []
    for f in files:
        path = ROOT / f
        if path.suffix in {".png", ".npz", ".parquet", ".duckdb"} or not path.is_file():
            continue
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        hits += [f"{f}: {m.group(0)}" for m in bad.finditer(text)]
    assert hits == []


# ----------------------------------------------------------------------------- the site
def _not_docs_packages() -> list[str]:
    """The packages of the extras other than ``[docs]`` (and the test tools) that a fresh
    `pip install -e '.[docs]'` does not bring: not the base install's, not the docs extra's,
    nor what those require in turn (mkdocs brings Jinja2)."""
    import importlib.metadata as md
    import tomllib

    from packaging.requirements import Requirement

    def key(name):
        return re.sub(r"[-_.]+", "_", name).lower()

    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = meta["optional-dependencies"]
    brought, todo = set(), [Requirement(r) for r in meta["dependencies"] + extras["docs"]]
    while todo:
        req = todo.pop()
        if key(req.name) in brought:
            continue
        brought.add(key(req.name))
        try:
            reqs = [Requirement(r) for r in md.requires(req.name) or []]
        except md.PackageNotFoundError:
            continue
        todo += [r for r in reqs if r.marker is None
                 or any(r.marker.evaluate({"extra": e}) for e in (req.extras or {""}))]
    other = {key(Requirement(r).name) for k, v in extras.items() if k not in ("docs", "test") for r in v}
    return sorted(other - brought - {"acrolearn"})


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The site, built once for the tests below, by `mkdocs build --strict` in a process where the
    packages of the other extras do not import: a fresh clone with `pip install -e '.[docs]'`
    builds it (the generated blocks import acrolearn)."""
    if not HAVE_MKDOCS:
        pytest.skip(NO_MKDOCS)
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "NO_MKDOCS_2_WARNING": "1"}
    argv = ["mkdocs", "build", "--strict", "--config-file", str(ROOT / "mkdocs.yml"), "--site-dir", str(out)]
    code = ("import sys\n"
            "class Missing:  # an extra that is not installed: its packages do not import\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            f"        if name.partition('.')[0] in {_not_docs_packages()!r}:\n"
            "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
            "sys.meta_path.insert(0, Missing())\n"
            f"sys.argv = {argv!r}\n"
            "from mkdocs.__main__ import cli\n"
            "cli()\n")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    return out, p


def test_the_site_builds_strict(site):
    out, p = site
    assert p.returncode == 0, p.stderr[-4000:]
    assert "numba" in _not_docs_packages() and "duckdb" not in _not_docs_packages()  # built without numba
    assert (out / "index.html").is_file() and (out / "assets" / "headline.png").is_file()
    from acrolearn.cli.app import make_parser
    from acrolearn.store.schema import TABLES

    cli = (out / "reference" / "cli" / "index.html").read_text()
    for opt in ("acrolearn train", "--preset", "acrolearn study run", "acrolearn rig learn", "--angle-step"):
        assert opt in cli, opt
    assert make_parser().prog in cli
    db = (out / "reference" / "database" / "index.html").read_text()
    assert all(f"<code>{t}</code>" in db for t in TABLES)
    results = (out / "results" / "index.html").read_text()
    assert "-1.76 ± 1.00" in results and "A3 -0.47 ± 0.22" in results  # generated from study-paper.json
    for folder in sorted((ROOT / "results").glob("simulation-*")):  # every claim's verdict, from results/
        for decision in sorted(folder.glob("claims-*.json")):
            assert f"{folder.name}/{decision.name}" in results, decision
            for c in json.loads(decision.read_text())["claims"]:
                row = re.search(rf"<td><code>{re.escape(c['id'])}</code></td>(.*?)</tr>", results, re.S)
                assert row and f"<td>{c['verdict']}</td>" in row.group(1), c["id"]
    # nothing the browser would fetch from the network
    for html in out.rglob("*.html"):
        text = html.read_text()
        assert not re.search(r"""(src|href)=["']?(https?:)?//(?!127\.0\.0\.1)[^"' >]*\.(js|css|woff2?)""", text), html


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


def _serve(root: Path):
    """The built site over HTTP on the loopback (file:// would block the search's web worker)."""
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_Quiet, directory=str(root)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


@pytest.mark.skipif(CHROMIUM is None and not os.environ.get("ACROLEARN_REQUIRE_BROWSER"),
                    reason="Debian's chromium is not installed (apt-get install chromium)")
def test_the_site_renders_in_headless_chromium(site):
    assert CHROMIUM, "chromium is required (ACROLEARN_REQUIRE_BROWSER is set)"
    out, p = site
    assert p.returncode == 0, p.stderr[-4000:]
    from playwright.sync_api import sync_playwright

    from acrolearn.config.presets import load_preset

    server = _serve(out)
    base = f"http://127.0.0.1:{server.server_address[1]}/"
    failed, outside, errors, seen = [], [], [], {}
    try:
        with sync_playwright() as pw:
            browser = launch(pw)
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 900})
                page.route(lambda url: not url.startswith(base),
                           lambda route: (outside.append(route.request.url), route.abort()))
                page.on("requestfailed", lambda r: failed.append(f"{r.url}: {r.failure}"))
                page.on("response", lambda r: failed.append(f"{r.url}: {r.status}") if r.status >= 400 else None)
                page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
                page.on("pageerror", lambda e: errors.append(str(e)))
                for name in ("index.html", "reference/api/config/index.html"):
                    page.goto(base + name, wait_until="networkidle")
                    seen[name] = {
                        "nav": page.evaluate("() => document.querySelectorAll('nav.md-nav a.md-nav__link').length"),
                        "images": page.evaluate("() => Array.from(document.images).map(i => [i.src, i.naturalWidth])"),
                        "text": page.inner_text("article"),
                    }
                sig_text = page.inner_text("h3[id='acrolearn.config.presets.load_preset'] + div.doc-signature")
            finally:
                browser.close()
    finally:
        server.shutdown()
    assert failed == [] and outside == [] and errors == []
    for name, s in seen.items():
        assert s["nav"] >= 20, (name, s["nav"])  # the whole navigation, every section
        assert all(w > 0 for _, w in s["images"]), s["images"]
    assert any(src.endswith("headline.png") for src, _ in seen["index.html"]["images"])
    # the real signature of load_preset, as inspect reads it from the code
    sig = inspect.signature(load_preset)
    expected = [f"{q.name}: {q.annotation}" + (f" = {q.default!r}" if q.default is not q.empty else "")
                for q in sig.parameters.values()]
    flat = re.sub(r"\s+", " ", sig_text).strip().replace("( ", "(").replace(" )", ")")
    assert flat == f"load_preset({', '.join(expected)}) -> {sig.return_annotation}", flat


def test_every_public_module_has_an_api_page():
    """The API reference lists every public module of the package (a moved or new module that
    no page names would silently drop out of the site).  The command line (``acrolearn.cli``)
    is documented by the CLI reference generated from its parser instead."""
    import re

    src = ROOT / "src" / "acrolearn"
    public = set()
    for p in src.rglob("*.py"):
        parts = p.relative_to(src.parent).with_suffix("").parts
        if parts[-1] == "__init__" or any(x.startswith("_") for x in parts[1:]) or len(parts) < 3 \
                or parts[1] == "cli":
            continue
        public.add(".".join(parts))
    named = set()
    for page in (ROOT / "docs" / "reference" / "api").glob("*.md"):
        named |= set(re.findall(r"^::: (\S+)", page.read_text(), flags=re.M))
    missing = sorted(public - named)
    assert not missing, f"modules without an API page (add a '::: module' line to docs/reference/api/): {missing}"
    stale = sorted(n for n in named if n.count(".") >= 2 and n not in public)
    assert not stale, f"API pages name modules that do not exist: {stale}"


def _same(shown: str, value) -> bool:
    shown = shown.strip().strip("`").strip('"')
    if isinstance(value, (tuple, list)):
        return [x.strip().strip('"`') for x in shown.strip("[]").split(",")] == [str(v) for v in value]
    if isinstance(value, bool):  # as a TOML file writes it
        return shown == str(value).lower()
    if isinstance(value, str):
        return shown == str(value)
    return float(shown.replace(",", "")) == float(value)


def test_parameters_page_gives_every_field_unit_default_and_reason():
    """docs/parameters.md has a row `| field | default | unit | why |` for every field of every
    section of a training's configuration, its default that of the `ico` preset and its reason
    not empty (a field added to the config without a row fails this)."""
    import dataclasses

    from acrolearn.config.presets import load_preset

    cfg = load_preset("ico")
    text = (ROOT / "docs" / "parameters.md").read_text()
    rows, section = {}, None
    for ln in text.splitlines():
        if m := re.match(r"## `\[([a-z]+)\]`", ln):
            section = m.group(1)
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", ln.strip())[1:-1]] if ln.startswith("| `") else []
        if len(cells) == 4 and section:
            names = re.findall(r"`([a-z0-9_]+)`", cells[0])
            defaults = [cells[1]] if len(names) == 1 else re.split(r",\s*(?![^\[]*\])", cells[1])
            for name, default in zip(names, defaults, strict=True):
                rows.setdefault(f"{section}.{name}", (default, cells[3]))
    missing, wrong = [], []
    for section in (f for f in dataclasses.fields(cfg) if dataclasses.is_dataclass(getattr(cfg, f.name))):
        for f in dataclasses.fields(getattr(cfg, section.name)):
            value, key = getattr(getattr(cfg, section.name), f.name), f"{section.name}.{f.name}"
            if key not in rows or not rows[key][1]:
                missing.append(key)
            elif not _same(rows[key][0], value):
                wrong.append(f"{key}: page {rows[key][0]!r}, preset {value!r}")
    assert not missing, f"docs/parameters.md: no row (field | default | unit | why) for {missing}"
    assert not wrong, wrong


def test_results_page_bold_numbers_are_the_result_files():
    """On docs/results.md, every number set in bold in a section that names result files
    (`benchmarks/results/NAME.json`) is a value of one of those files, to the digits shown
    (``%`` a share, ``k`` and ``M`` thousands and millions): a re-measured file whose page was
    not updated fails here."""
    text = (ROOT / "docs" / "results.md").read_text()
    scale = {"%": 100.0, "k": 1e-3, "M": 1e-6}
    bad = []
    for section in re.split(r"^## ", text, flags=re.M)[1:]:
        files = sorted(set(re.findall(r"benchmarks/results/([\w.-]+\.json)", section)))
        if not files:
            continue
        values = [v for f in files for v in _numbers(json.loads((ROOT / "benchmarks" / "results" / f).read_text()))]
        for bold in re.findall(r"\*\*([^*]+)\*\*", section):
            for s, unit in re.findall(r"(-?\d+(?:\.\d+)?)\s*(%|k\b|M\b)?", bold):
                digits, k = len(s.partition(".")[2]), scale.get(unit, 1.0)
                if not any(round(v * k, digits) == float(s) for v in values):
                    bad.append(f"{section.splitlines()[0]}: {s}{unit} ({bold!r}) is not in {files}")
    assert not bad, bad


def test_paper_map_lists_every_equation_once_with_its_code():
    """The paper-map's equation table names (1) ... (14), the paper's numbered equations, each once
    and in order, each with its section and at least one function of the API it links to."""
    text = (ROOT / "docs" / "explanation" / "paper-map.md").read_text()
    table = text[text.index("## Equations"):text.index("## Algorithms and definitions")]
    numbers, linked = [], []
    for row in (ln for ln in table.splitlines() if ln.startswith("| (")):
        cells = [c.strip() for c in row.strip("|").split(" | ")]
        numbers += [int(n) for n in re.findall(r"\((\d+)\)", cells[0])]
        assert re.fullmatch(r"[IVX]+(-[A-D])?", cells[2]), row
        linked.append(bool(re.search(r"\]\[acrolearn\.[\w.]+\]", cells[-1])))
    assert numbers == list(range(1, 15)) and all(linked), (numbers, linked)
    assert "fourteen equations" in text

