"""Every command of the main CLI that writes a folder or a file keeps what acrolearn did not
write, refuses a target that holds the database it uses, stops on Ctrl-C (130) or SIGTERM
(143) saying only what is true, and leaves no staging folder behind.

The refusals happen before any long work, so most tests run the command in-process with the
shortest configurations; the signal and file-size tests run ``python -m acrolearn``.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from acrolearn import outputs
from acrolearn.cli import main
from acrolearn.cli.common import Terminated
from acrolearn.outputs import MANIFEST

TRAIN = ["train", "--episodes", "1", "--episode-seconds", "2", "--runs", "1", "--no-greedy", "--quiet",
         "--workers", "1"]
SRC = str(Path(__file__).resolve().parents[1] / "src")


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("acrolearn: error: ") and "Traceback" not in err, err
    return lines[0]


def _leftovers(folder: Path) -> list[str]:
    """Staging, aside or temporary entries that a writer left in ``folder``."""
    return sorted(p.name for p in Path(folder).iterdir()
                  if p.name.startswith(".") and (".stage-" in p.name or ".old-" in p.name or p.name.endswith(".tmp")))


def _snapshot(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(Path(folder).rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """One training (folder + database), and a database with a small study."""
    from acrolearn.experiments.studies import run_studies
    from acrolearn.store import Store

    root = tmp_path_factory.mktemp("made")
    assert main([*TRAIN, "--out", str(root / "run"), "--db", str(root / "train.duckdb")]) == 0
    with Store(root / "study.duckdb") as s:
        run_studies(s, ["mass"], "paper", runs=1, overrides={"run.episodes": 1, "run.episode_seconds": 2.0},
                    workers=1)
    return {"run": root / "run", "model": root / "run" / "models" / "run-000.npz", "db": root / "train.duckdb",
            "study_db": root / "study.duckdb"}


def _commands(made, out: Path, db: Path | None = None) -> dict[str, list[str]]:
    """Every command of the main CLI with --out (or --parquet / --c), writing to ``out``."""
    d = [] if db is None else ["--db", str(db)]
    return {
        "train": [*TRAIN, "--out", str(out), *d],
        "report --db": ["report", "--db", str(db or made["db"]), "--out", str(out)],
        "report --run": ["report", "--run", str(made["run"]), "--out", str(out)],
        "simulate": ["simulate", "--controller", "pumping", "--seconds", "2", "--out", str(out)],
        "compare smc": ["compare", "smc", "--runs", "1", "--episodes", "1", "--episode-seconds", "2", "--starts", "1",
                        "--seconds", "2", "--workers", "1", "--out", str(out), *d],
        "reproduce smc": ["reproduce", "smc", "--runs", "1", "--episodes", "1", "--episode-seconds", "2", "--starts",
                          "1", "--seconds", "2", "--workers", "1", "--out", str(out), *d],
        "robustness": ["robustness", "--train-episodes", "1", "--seeds", "1", "--seconds", "2", "--last-seconds",
                       "1", "--perturbation", "noise", "--workers", "1", "--out", str(out), *d],
        "reproduce rotation": ["reproduce", "rotation", "--runs", "1", "--set", "run.episodes=1",
                               "--set", "run.episode_seconds=2", "--workers", "1", "--out", str(out), *d],
        "study export": ["study", "export", "mass", "--db", str(db or made["study_db"]), "--parquet", str(out)],
        "reproduce simulation": ["reproduce", "simulation", "--runs", "1", "--set", "run.episodes=1",
                                 "--set", "run.episode_seconds=2", "--workers", "1", "--quiet", "--out", str(out),
                                 "--db", str(db or out.parent / "sim.duckdb")],
    }


NAMES = ["train", "report --db", "report --run", "simulate", "compare smc", "reproduce smc", "robustness",
         "reproduce rotation", "study export", "reproduce simulation"]


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("overwrite", [False, True])
def test_a_users_folder_survives(made, tmp_path, capsys, name, overwrite):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    (out / "results.duckdb").write_bytes(b"my database")
    (out / "sub").mkdir()
    (out / "sub" / "data.csv").write_text("1,2\n")
    before = _snapshot(out)
    argv = _commands(made, out)[name] + (["--overwrite"] if overwrite else [])
    assert main(argv) == 2
    line = _one_line(capsys.readouterr().err)
    assert "--parquet:" in line if name == "study export" else "--out:" in line
    assert "not written by acrolearn" in line
    assert _snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]  # no staging folder, no database


@pytest.mark.parametrize("name", [n for n in NAMES if n not in ("simulate", "report --run")])
def test_a_database_inside_the_target_survives(made, tmp_path, capsys, name):
    import shutil

    out = tmp_path / "out"
    out.mkdir()
    src = made["study_db"] if name == "study export" else made["db"]
    db = out / "results.duckdb"
    shutil.copy(src, db)
    before = db.read_bytes()
    for extra in ([], ["--overwrite"]):
        assert main(_commands(made, out, db)[name] + extra) == 2
        line = _one_line(capsys.readouterr().err)
        assert "results.duckdb" in line and "which this command uses" in line
        assert db.read_bytes() == before and sorted(p.name for p in out.iterdir()) == ["results.duckdb"]
        assert _leftovers(tmp_path) == []


def test_a_new_database_inside_the_target_is_refused_before_training(tmp_path, capsys):
    out = tmp_path / "X"
    assert main([*TRAIN, "--out", str(out), "--db", str(out / "results.duckdb")]) == 2
    assert "which this command uses" in _one_line(capsys.readouterr().err)
    assert list(tmp_path.iterdir()) == []


def test_report_into_the_folder_of_its_database_is_refused(made, tmp_path, capsys):
    import shutil

    shutil.copy(made["db"], tmp_path / "results.duckdb")
    before = _snapshot(tmp_path)
    assert main(["report", "--db", str(tmp_path / "results.duckdb"), "--out", str(tmp_path)]) == 2
    _one_line(capsys.readouterr().err)
    assert main(["report", "--run", str(made["run"]), "--out", str(made["run"])]) == 2
    _one_line(capsys.readouterr().err)
    assert _snapshot(tmp_path) == before and (made["run"] / MANIFEST).is_file()


def test_report_default_out_keeps_a_users_report_folder(made, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "report").mkdir()
    (tmp_path / "report" / "draft.html").write_text("my draft")
    assert main(["report", "--db", str(made["db"])]) == 2
    assert "report" in _one_line(capsys.readouterr().err)
    assert (tmp_path / "report" / "draft.html").read_text() == "my draft"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


@pytest.mark.parametrize("target", [".", "..", "~"])
def test_the_working_folder_its_parents_and_home_are_refused(tmp_path, capsys, monkeypatch, target):
    work = tmp_path / "home" / "work"
    work.mkdir(parents=True)
    (work / "keep.txt").write_text("x")
    monkeypatch.chdir(work)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    before = _snapshot(tmp_path)
    assert main([*TRAIN, "--out", os.path.expanduser(target), "--overwrite"]) == 2
    assert "--out:" in _one_line(capsys.readouterr().err)
    assert _snapshot(tmp_path) == before and _leftovers(work) == [] and _leftovers(tmp_path / "home") == []


def test_overwrite_replaces_only_acrolearns_own_folder(tmp_path, capsys):
    out = tmp_path / "run"
    old_umask = os.umask(0o022)
    try:
        assert main([*TRAIN, "--out", str(out)]) == 0
    finally:
        os.umask(old_umask)
    capsys.readouterr()
    # normal permissions, not a temporary folder's 0700
    assert out.stat().st_mode & 0o777 == 0o755 and (out / "models").stat().st_mode & 0o777 == 0o755
    assert (out / "config.toml").stat().st_mode & 0o777 == 0o644
    m = json.loads((out / MANIFEST).read_text())
    assert m["command"] == "train" and "models/run-000.npz" in m["files"] and "[learner]" in m["config_toml"]
    before = _snapshot(out)
    assert main([*TRAIN, "--out", str(out)]) == 2  # an earlier output needs --overwrite
    assert "--overwrite" in _one_line(capsys.readouterr().err)
    assert _snapshot(out) == before
    assert main([*TRAIN, "--out", str(out), "--overwrite", "--seed", "5"]) == 0
    capsys.readouterr()
    assert json.loads((out / "summary.json").read_text())["preset"] == "ico" and _snapshot(out) != before
    (out / "my-analysis.ipynb").write_text("{}")  # a file the user added: the folder is no longer only acrolearn's
    before = _snapshot(out)
    assert main([*TRAIN, "--out", str(out), "--overwrite"]) == 2
    assert "my-analysis.ipynb" in _one_line(capsys.readouterr().err)
    assert _snapshot(out) == before and _leftovers(tmp_path) == []


def test_a_parent_that_is_a_file_is_bad_input(made, tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    bad = tmp_path / "f" / "sub" / "out"
    for argv in ([*TRAIN, "--out", str(bad)], ["simulate", "--controller", "smc", "--seconds", "2", "--out", str(bad)],
                 ["report", "--run", str(made["run"]), "--out", str(bad)],
                 ["export", "--c", str(bad) + ".h", str(made["model"])]):
        assert main(argv) == 2, argv
        assert "is a file" in _one_line(capsys.readouterr().err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"] and (tmp_path / "f").read_text() == "x"


def test_study_export_replaces_its_own_earlier_export(made, tmp_path, capsys):
    out = tmp_path / "pq"
    argv = ["study", "export", "mass", "--db", str(made["study_db"]), "--parquet", str(out)]
    assert main(argv) == 0
    assert main(argv) == 2 and "--overwrite" in _one_line(capsys.readouterr().err)
    assert main([*argv, "--overwrite"]) == 0
    assert (out / "runs.parquet").is_file() and json.loads((out / MANIFEST).read_text())["command"] == "study export"


def test_export_c_replaces_only_a_header_it_wrote(made, tmp_path, capsys):
    h = tmp_path / "policy.h"
    h.write_text("/* my own controller */\nint x;\n")
    for extra in ([], ["--overwrite"]):
        assert main(["export", "--c", str(h), *extra, str(made["model"])]) == 2
        assert "not a header written by" in _one_line(capsys.readouterr().err)
        assert h.read_text() == "/* my own controller */\nint x;\n"
    h.unlink()
    assert main(["export", "--c", str(h), str(made["model"])]) == 0
    first = h.read_bytes()
    assert main(["export", "--c", str(h), str(made["model"])]) == 2
    assert "--overwrite" in _one_line(capsys.readouterr().err) and h.read_bytes() == first
    assert main(["export", "--c", str(h), "--overwrite", "--prefix", "p2_", str(made["model"])]) == 0
    assert b"p2_policy_action" in h.read_bytes() and sorted(p.name for p in tmp_path.iterdir()) == ["policy.h"]


def test_reproduce_all_checks_every_output_before_any_work(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "report-parts" / "smc").mkdir(parents=True)
    (tmp_path / "report-parts" / "smc" / "mine.txt").write_text("x")
    assert main(["reproduce", "all", "--runs", "1"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "report-parts/smc" in line and "not written by acrolearn" in line
    assert not (tmp_path / "results.duckdb").exists() and not (tmp_path / "report").exists()
    assert (tmp_path / "report-parts" / "smc" / "mine.txt").read_text() == "x"
    assert sorted(p.name for p in (tmp_path / "report-parts").iterdir()) == ["smc"]


@pytest.mark.parametrize("db, says", [("/proc/acrolearn-test.duckdb", "--db: cannot write to /proc"),
                                      ("TEXT", "is not a DuckDB database")])
def test_reproduce_all_checks_its_database_before_any_step(db, says, tmp_path, capsys):
    if db.startswith("/proc") and not os.path.ismount("/proc"):
        pytest.skip("no /proc")
    if db == "TEXT":
        db = str(tmp_path / "notes.duckdb")
        Path(db).write_text("mine\n")
    assert main(["reproduce", "all", "--runs", "1", "--db", db,
                 "--out", str(tmp_path / "report")]) == 2  # was found by the first step, after its echo line
    assert says in _one_line(capsys.readouterr().err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ([] if db.startswith("/proc") else ["notes.duckdb"])


# ----------------------------------------------------------------------------- Ctrl-C at named stages
def _kbi(*a, **k):
    raise KeyboardInterrupt


def test_ctrl_c_during_training(tmp_path, capsys, monkeypatch):
    import acrolearn.learning.train

    monkeypatch.setattr(acrolearn.learning.train, "train", _kbi)
    assert main([*TRAIN, "--out", str(tmp_path / "o")]) == 130
    assert _one_line(capsys.readouterr().err) == "acrolearn: error: interrupted; nothing written"
    assert list(tmp_path.iterdir()) == []


def _wrapped(stop):
    def raise_wrapped(*a, **k):  # what numba's dispatcher returns when Ctrl-C lands in its unpickling callback
        try:
            raise stop()
        except BaseException as e:
            raise SystemError("CPUDispatcher(<function q_values>) returned a result with an exception set") from e
    return raise_wrapped


@pytest.mark.parametrize("stop, code, line", [
    (KeyboardInterrupt, 130, "acrolearn: error: interrupted; nothing written"),
    (Terminated, 143, "acrolearn: error: terminated; nothing written"),
])
def test_ctrl_c_inside_numbas_dispatcher_during_training(stop, code, line, tmp_path, capsys, monkeypatch):
    import acrolearn.learning.train

    monkeypatch.setattr(acrolearn.learning.train, "train", _wrapped(stop))  # was a SystemError traceback, exit 1
    assert main([*TRAIN, "--out", str(tmp_path / "o")]) == code
    assert _one_line(capsys.readouterr().err) == line
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_inside_numbas_dispatcher_where_no_command_catches_it(tmp_path, capsys, monkeypatch):
    from acrolearn.experiments import studies

    monkeypatch.setattr(studies, "execute", _wrapped(KeyboardInterrupt))
    assert main(["study", "run", "mass", "--db", str(tmp_path / "r.duckdb"), "--runs", "1", "--quiet"]) == 130
    assert _one_line(capsys.readouterr().err) == "acrolearn: error: interrupted"


def test_ctrl_c_during_a_database_write(tmp_path, capsys, monkeypatch):
    from acrolearn.store import Store

    write, calls = Store.write_run, []

    def second_fails(self, *a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return write(self, *a, **k)

    monkeypatch.setattr(Store, "write_run", second_fails)
    db, out = tmp_path / "r.duckdb", tmp_path / "o"
    argv = [*TRAIN, "--out", str(out), "--db", str(db)]
    argv[argv.index("--runs") + 1] = "2"
    assert main(argv) == 130
    line = _one_line(capsys.readouterr().err)
    assert line == f"acrolearn: error: interrupted; 1 of 2 runs saved in {db}, --out {out} not written"
    monkeypatch.setattr(Store, "write_run", write)
    with Store(db, read_only=True) as s:
        assert s.con.execute("SELECT count(*) FROM runs").fetchall()[0][0] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.duckdb"]


@pytest.mark.parametrize("earlier", [False, True])
def test_ctrl_c_during_the_move_into_place(tmp_path, capsys, monkeypatch, earlier):
    out, db = tmp_path / "o", tmp_path / "r.duckdb"
    if earlier:
        assert main([*TRAIN, "--out", str(out)]) == 0
        capsys.readouterr()
    before = _snapshot(out) if earlier else None
    monkeypatch.setattr(outputs, "_move_into_place", _kbi)
    assert main([*TRAIN, "--out", str(out), "--db", str(db), "--overwrite"]) == 130
    line = _one_line(capsys.readouterr().err)
    assert line == f"acrolearn: error: interrupted; 1 of 1 runs saved in {db}, --out {out} not written"
    assert (_snapshot(out) == before) if earlier else not out.exists()
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("name", ["simulate", "report --run", "study export", "compare smc"])
def test_ctrl_c_while_writing_any_folder(made, tmp_path, capsys, monkeypatch, name):
    out = tmp_path / "o"
    monkeypatch.setattr(outputs, "_move_into_place", _kbi)
    assert main(_commands(made, out)[name]) == 130
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("acrolearn: error: interrupted; ") and ("nothing written" in line or "not written" in line)
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_while_writing_a_header(made, tmp_path, capsys, monkeypatch):
    import acrolearn.export.c_header

    monkeypatch.setattr(acrolearn.export.c_header, "write_file_atomic", _kbi)
    assert main(["export", "--c", str(tmp_path / "p.h"), str(made["model"])]) == 130
    assert "not written" in _one_line(capsys.readouterr().err) and list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- SIGTERM, file-size limit
def _env():
    return {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}


def test_sigterm_mid_training_exits_143_and_leaves_no_staging_folder(tmp_path):
    out = tmp_path / "o"
    argv = [*TRAIN, "--out", str(out)]
    argv[argv.index("--episodes") + 1] = "100000"  # far longer than the test waits
    p = subprocess.Popen([sys.executable, "-m", "acrolearn", *argv], cwd=tmp_path, env=_env(),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not list(tmp_path.glob(".o.stage-*")):  # started: the staging folder exists
            assert p.poll() is None, p.communicate()
            assert time.monotonic() < deadline, "the staging folder never appeared"
            time.sleep(0.05)
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 143, err
    assert _one_line(err) == "acrolearn: error: terminated; nothing written"
    assert list(tmp_path.iterdir()) == []


def _limit_file_size():
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
    resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))


@pytest.mark.parametrize("name", ["train", "report --run", "simulate", "export --c"])
def test_a_file_size_limit_is_one_line_exit_1_and_leaves_nothing(made, tmp_path, name):
    out = tmp_path / "o"
    argv = {"export --c": ["export", "--c", str(tmp_path / "p.h"), str(made["model"])]}.get(name) \
        or _commands(made, out)[name]
    r = subprocess.run([sys.executable, "-m", "acrolearn", *argv], cwd=tmp_path, env=_env(), capture_output=True,
                       text=True, preexec_fn=_limit_file_size, timeout=120)
    assert r.returncode == 1, r.stderr
    line = _one_line(r.stderr)
    assert "File too large" in line and "written" in line
    assert list(tmp_path.iterdir()) == []
