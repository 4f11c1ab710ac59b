"""acrolearn installs like a real package: a wheel and an sdist built from a clean clone (the
release path: sdist first, the wheel from the sdist), `twine check`, what they hold, and the
provenance an installed acrolearn records inside somebody else's git repository: acrolearn's
version and commit, never the other repository's.  Also the metadata's promises (extras,
README's two commands and .ci/run) and where git is asked at run time."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
import sysconfig
import tarfile
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
SHA = re.compile(r"^[0-9a-f]{40}$")


def _env(**extra):
    """The machine's environment without this checkout on the path and without git overrides."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME") and not k.startswith("GIT_")}
    env.update(extra)
    return env


def _run(cmd, cwd=None, timeout=300, **kw):
    p = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, **kw)
    assert p.returncode == 0, (f"{shlex.join(map(str, cmd))} exited {p.returncode}\n"
                               f"{p.stdout[-3000:]}\n{p.stderr[-3000:]}")
    return p.stdout


def _git(*args, cwd):
    return _run(["git", "-c", "user.name=t", "-c", "user.email=t@example.invalid", *args], cwd=cwd,
                env=_env()).strip()


# ------------------------------------------------------------------ built from a clean clone
@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """sdist and wheel of a clean clone of this checkout's HEAD (`python -m build`)."""
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout of acrolearn (an unpacked sdist): nothing to clone")
    tmp = tmp_path_factory.mktemp("build")
    clone = tmp / "acrolearn"
    _run(["git", "clone", "--quiet", "--no-hardlinks", str(ROOT), str(clone)], env=_env())
    head = _git("rev-parse", "HEAD", cwd=clone)
    commits = int(_git("rev-list", "--count", "HEAD", cwd=clone))
    _run([sys.executable, "-m", "build", "--outdir", str(tmp / "dist"), str(clone)], env=_env(), timeout=600)
    wheel, = (tmp / "dist").glob("acrolearn-*.whl")
    sdist, = (tmp / "dist").glob("acrolearn-*.tar.gz")
    return {"head": head, "commits": commits, "wheel": wheel, "sdist": sdist, "version": wheel.name.split("-")[1]}


@pytest.mark.packaging
def test_twine_check_passes_on_the_wheel_and_the_sdist(built):
    out = _run([sys.executable, "-m", "twine", "check", "--strict", str(built["wheel"]), str(built["sdist"])],
               env=_env())
    assert out.count("PASSED") == 2, out


@pytest.mark.packaging
def test_the_wheel_and_the_sdist_hold_license_version_file_and_data(built):
    head, version = built["head"], built["version"]
    # no tags yet: 0.1.devN+g<abbreviated HEAD>, N the number of commits
    m = re.fullmatch(r"0\.1\.dev(\d+)\+g([0-9a-f]{7,40})", version)
    assert m, version
    assert int(m.group(1)) == built["commits"] and head.startswith(m.group(2))
    with zipfile.ZipFile(built["wheel"]) as z:
        names = set(z.namelist())
        meta = z.read(f"acrolearn-{version}.dist-info/METADATA").decode()
        version_py = z.read("acrolearn/_version.py").decode()
        license_text = z.read(f"acrolearn-{version}.dist-info/licenses/LICENSE").decode()
    assert "MIT License" in license_text and "acrolearn developers" in license_text
    for f in ("acrolearn/py.typed", "acrolearn/analysis/claims.toml", "acrolearn/config/presets/ico.toml",
              "acrolearn/config/rig-default.toml", "acrolearn/rig/experiments.toml",
              "acrolearn/rig/paper_data/README.md", "acrolearn/rig/paper_data/exp_swingup_ico.csv",
              "acrolearn/report/__init__.py", "acrolearn/report/templates/style.css"):
        assert f in names, f
    # the report's templates, every one that the source tree holds
    templates = sorted((ROOT / "src/acrolearn/report/templates").glob("*.html.j2"))
    assert len(templates) >= 5
    for t in templates:
        assert f"acrolearn/report/templates/{t.name}" in names, t.name
    # the commit in full, from the wheel that was built from the sdist (setup.cfg's egg_base)
    assert f"__commit_id__ = commit_id = 'g{head}'" in version_py, version_py
    assert f"__version__ = version = '{version}'" in version_py
    assert "__dirty__ = dirty = False" in version_py
    for field in ("License-Expression: MIT", "Author: acrolearn developers", "Project-URL: ",
                  "Classifier: Typing :: Typed", "Keywords: ", "Provides-Extra: fast", "Provides-Extra: study"):
        assert field in meta, field
    assert not any(line.startswith("Requires-Dist: numba") and "extra ==" not in line for line in meta.splitlines())
    with tarfile.open(built["sdist"]) as t:
        top = f"acrolearn-{version}"
        snames = set(t.getnames())
    for f in ("LICENSE", "CHANGELOG.md", "CITATION.cff", "README.md", "pyproject.toml", "src/acrolearn/py.typed",
              "src/acrolearn/_version.py", "acrolearn.egg-info/scm_version.json"):
        assert f"{top}/{f}" in snames, f


@pytest.mark.packaging
def test_installed_wheel_in_another_repository_records_acrolearn_commit(built, tmp_path):
    """The wheel, installed (no -e) into a fresh venv inside another git repository, run from
    inside that repository: every record names acrolearn's version and commit."""
    head, version = built["head"], built["version"]
    user = tmp_path / "user-project"
    user.mkdir()
    _git("init", "-q", cwd=user)
    (user / "pyproject.toml").write_text('[project]\nname = "acrolearn"\n')  # even one that says acrolearn
    (user / "notes.txt").write_text("the user's own project\n")
    _git("add", "-A", cwd=user)
    _git("commit", "-q", "-m", "user's commit", cwd=user)
    user_head = _git("rev-parse", "HEAD", cwd=user)
    venv = user / ".venv"
    # numpy, numba, duckdb, ... come from the site-packages of the Python that runs the tests (a
    # venv's too: --system-site-packages would give the base interpreter's, which may lack them),
    # as a plain path after the new venv's own, so that acrolearn comes from the wheel; an
    # editable acrolearn there is not seen (its .pth files are not processed from a path line)
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], env=_env())
    py = venv / "bin" / "python"
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], env=_env()).strip())
    here = [sysconfig.get_paths()[k] for k in ("purelib", "platlib")]
    (site / "acrolearn-test-deps.pth").write_text("\n".join(dict.fromkeys(here)) + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--quiet", "--no-deps", "--no-index",
          str(built["wheel"])], env=_env())

    probe = ("import json, acrolearn, acrolearn.provenance as p;"
             "print(json.dumps({'file': acrolearn.__file__, 'version': acrolearn.__version__,"
             " 'checkout': str(p.source_checkout()), **p.provenance()}))")
    info = json.loads(_run([str(py), "-c", probe], cwd=user, env=_env()))
    assert Path(info["file"]).resolve().is_relative_to(venv.resolve()), info  # the venv's copy, not an editable one
    assert info["checkout"] == "None"
    assert info["version"] == info["acrolearn_version"] == version
    assert info["git_commit"] == head != user_head

    assert _run([str(py), "-m", "acrolearn", "--version"], cwd=user, env=_env()).strip() == f"acrolearn {version}"
    # plain Python, asked for: compiling the kernels of a fresh install would take most of this test's time
    _run([str(venv / "bin" / "acrolearn"), "train", "--preset", "ico", "--runs", "1", "--episodes", "2",
          "--episode-seconds", "5", "--no-greedy", "--quiet", "--out", "o"], cwd=user,
         env=_env(ACROLEARN_DISABLE_JIT="1"), timeout=300)
    out = user / "o"
    prov = tomllib.loads((out / "config.toml").read_text())["provenance"]
    assert prov == {"acrolearn_version": version, "git_commit": head}
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["acrolearn_version"], summary["git_commit"]) == (version, head)
    records = [prov, summary]
    # the output manifest (acrolearn.outputs) as the installed package writes it
    if not (out / ".acrolearn-manifest.json").exists():
        _run([str(py), "-c", "from acrolearn.outputs import write_manifest; write_manifest('o', 'train')"],
             cwd=user, env=_env())
    manifest = json.loads((out / ".acrolearn-manifest.json").read_text())
    records.append(manifest)
    for r in records:
        assert r["git_commit"] == head and r["git_commit"] != user_head and r["acrolearn_version"] == version
    assert "config.toml" in manifest["files"]
    assert _git("rev-parse", "HEAD", cwd=user) == user_head  # the user's repository is untouched


# ------------------------------------------------------------------ git at run time: only acrolearn's checkout
def _tree(tmp_path, name="acrolearn", layout="src", git=True):
    """A folder with this checkout's package source at ``<layout>/acrolearn`` (no _version.py)."""
    top = tmp_path / "tree"
    pkg = top / layout / "acrolearn" if layout else top / "acrolearn"
    pkg.mkdir(parents=True)
    for f in ("__init__.py", "provenance.py"):
        (pkg / f).write_text((ROOT / "src" / "acrolearn" / f).read_text())
    (top / "pyproject.toml").write_text(f'[project]\nname = "{name}"\n')
    if git:
        _git("init", "-q", cwd=top)
        _git("add", "-A", cwd=top)
        _git("commit", "-q", "-m", "c", cwd=top)
    return top, pkg.parent


def _provenance_of(path_entry: Path, cwd: Path) -> dict:
    code = ("import json, acrolearn.provenance as p;"
            "print(json.dumps({'checkout': str(p.source_checkout()), **p.provenance()}))")
    return json.loads(_run([sys.executable, "-c", code], cwd=cwd, env=_env(PYTHONPATH=str(path_entry))))


def test_git_is_asked_in_a_source_checkout_of_acrolearn(tmp_path):
    top, src = _tree(tmp_path)
    info = _provenance_of(src, tmp_path)
    assert info["checkout"] == str(top.resolve())
    assert info["git_commit"] == _git("rev-parse", "HEAD", cwd=top)
    (top / "src" / "acrolearn" / "provenance.py").write_text((top / "src" / "acrolearn" / "provenance.py").read_text()
                                                            + "\n# changed\n")
    assert _provenance_of(src, tmp_path)["git_commit"] == _git("rev-parse", "HEAD", cwd=top) + "+dirty"


@pytest.mark.parametrize("case", ["other project", "not src layout", "no git"])
def test_git_is_not_asked_outside_acrolearn_checkout(tmp_path, case):
    """The same package files inside a git repository that is not acrolearn's checkout: the
    commit is the build's (none here: 'unknown'), never the repository's HEAD."""
    top, src = _tree(tmp_path, name="myproject" if case == "other project" else "acrolearn",
                     layout="lib" if case == "not src layout" else "src", git=case != "no git")
    info = _provenance_of(src, top)
    assert info["checkout"] == "None"
    assert info["git_commit"] == "unknown"


def test_commit_recorded_at_build_time_is_used_when_not_a_checkout(tmp_path):
    top, src = _tree(tmp_path, name="myproject")
    sha = "0123456789abcdef0123456789abcdef01234567"
    (src / "acrolearn" / "_version.py").write_text(
        f"__version__ = version = '0.1.dev7+g0123456789'\n__commit_id__ = commit_id = 'g{sha}'\n"
        "__dirty__ = dirty = True\n")
    info = _provenance_of(src, top)
    assert (info["acrolearn_version"], info["git_commit"]) == ("0.1.dev7+g0123456789", sha + "+dirty")
    # an sdist's rebuild without the commit: the abbreviation in the version's local part
    (src / "acrolearn" / "_version.py").write_text("__version__ = version = '0.1.dev7+g0123456789'\n"
                                                   "__commit_id__ = commit_id = None\n__dirty__ = dirty = False\n")
    assert _provenance_of(src, top)["git_commit"] == "0123456789"


def test_this_checkout_records_its_own_head():
    """Run from this source tree (the tests' PYTHONPATH=src or an editable install)."""
    from acrolearn import provenance as p

    if p.source_checkout() is None:
        pytest.skip("acrolearn is imported from an installed copy, not from a checkout")
    head = _git("rev-parse", "HEAD", cwd=ROOT)
    assert p.source_checkout() == ROOT and p.git_commit().split("+")[0] == head


# ------------------------------------------------------------------ the metadata's promises
def test_extras_hold_ranges_and_the_base_is_the_rig_install():
    deps = PYPROJECT["project"]["dependencies"]
    assert sorted(re.split(r"[<>=!~ \[;]", d)[0] for d in deps) == ["numpy", "scipy", "tomli-w"]
    for extra, reqs in PYPROJECT["project"]["optional-dependencies"].items():
        for r in reqs:
            assert "==" not in r, f"[{extra}] pins {r}: give a range"
    assert any(r.startswith("torch>=") for r in PYPROJECT["project"]["optional-dependencies"]["rl"])


def test_every_module_an_extra_provides_is_in_that_extra():
    from acrolearn._extras import EXTRAS

    opt = PYPROJECT["project"]["optional-dependencies"]
    for extra, modules in EXTRAS.items():
        names = {re.split(r"[<>=!~ \[;]", r)[0].lower() for r in opt[extra]}
        for m in modules:
            assert m in names, f"acrolearn._extras says [{extra}] provides {m}; pyproject's [{extra}] lacks it"


def _readme_commands():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"```bash\n(.*?)```", text, re.S).group(1).strip().splitlines()
    assert len(block) == 2, block
    return block


def test_readme_first_command_names_the_extras_its_job_needs():
    from acrolearn._extras import COMMANDS

    first, _ = _readme_commands()
    install, job = (s.strip() for s in first.split("&&"))
    named = set(re.search(r"\.\[([a-z,-]+)\]", install).group(1).split(","))
    words = shlex.split(job)
    assert words[0] == "acrolearn"
    cmd = " ".join(w for w in words[1:3] if not w.startswith("-"))
    needs = {spec.partition(":")[0] for spec in COMMANDS[cmd]}
    assert needs and needs <= named, (cmd, needs, named)


def test_ci_runs_exactly_the_readme_test_command():
    _, second = _readme_commands()
    lines = [ln.strip() for ln in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert lines[-1] == second
    assert "torch==2.13.0" in " ".join(lines) and any(".[rl]" in ln for ln in lines)
    assert any("ACROLEARN_REQUIRE_CC=1" in ln for ln in lines)


def test_ruff_is_clean():
    ruff = pytest.importorskip("ruff")  # in the test extra
    del ruff
    p = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "--output-format", "concise", str(ROOT)],
                       capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stdout[-4000:]
