"""The Ray backend's checks that need no cluster: --runtime-env, and a worker running other code."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

try:
    import ray  # noqa: F401
except ImportError:  # pragma: no cover - the test extra installs it
    pytest.skip("Ray is not installed (pip install 'acrolearn[ray]')", allow_module_level=True)

TINY = ["--runs", "1", "--set", "run.episodes=2", "--set", "run.episode_seconds=4"]


def cli(*args):
    return subprocess.run([sys.executable, "-m", "acrolearn", *args], capture_output=True, text=True,
                          env=dict(os.environ), timeout=120)


@pytest.mark.parametrize("value, words", [
    ("[1, 2]", "expected a JSON object"),
    ("{not json", "not valid JSON"),
    ("missing.json", "cannot read"),
    ('{"pip": 3}', "--runtime-env"),
])
def test_bad_runtime_env_is_one_config_error(value, words):
    import argparse

    from acrolearn.cli.study import _runtime_env
    from acrolearn.config.schema import ConfigError

    with pytest.raises(ConfigError, match=words) as e:
        _runtime_env(argparse.Namespace(runtime_env=value, backend="ray"))
    assert str(e.value).startswith("--runtime-env:") and "\n" not in str(e.value)
    with pytest.raises(ConfigError, match="only with --backend ray"):
        _runtime_env(argparse.Namespace(runtime_env="{}", backend="local"))
    assert _runtime_env(argparse.Namespace(runtime_env='{"py_modules": ["src/acrolearn"]}', backend="ray")) == {
        "py_modules": ["src/acrolearn"]}


@pytest.mark.parametrize("content, words", [
    (b"\xff\xfe{}", r"is not valid JSON \(not UTF-8 text\)"),
    (b"{not json", "not valid JSON"),
])
def test_bad_runtime_env_file_is_one_config_error(content, words, tmp_path):
    import argparse

    from acrolearn.cli.study import _runtime_env
    from acrolearn.config.schema import ConfigError

    f = tmp_path / "env.json"
    f.write_bytes(content)
    with pytest.raises(ConfigError, match=words) as e:
        _runtime_env(argparse.Namespace(runtime_env=str(f), backend="ray"))
    assert str(e.value).startswith("--runtime-env:") and "\n" not in str(e.value)


def test_bad_runtime_env_exit_2_nothing_written(tmp_path):
    db = tmp_path / "r.duckdb"
    r = cli("study", "run", "mass", "--db", str(db), "--backend", "ray", "--runtime-env", "[1]", *TINY)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--runtime-env: expected a JSON object" in lines[0], r.stderr
    assert not db.exists()


@pytest.mark.parametrize("address", ["notanaddress", "host:", ":6379", "ray://head:port", "head:99999", "head:0"])
def test_bad_address_is_refused_before_the_database(address, tmp_path, capsys):
    from acrolearn.cli import main

    db = tmp_path / "r.duckdb"
    assert main(["study", "run", "mass", "--db", str(db), "--backend", "ray", "--address", address, "--quiet",
                 *TINY]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("acrolearn: error: --address: expected HOST:PORT"), lines
    assert not db.exists()  # was a traceback after the study was registered in a new database


def _closed_port() -> tuple:
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))  # bound, not listening: a connection is refused while it stays open
    return s, f"127.0.0.1:{s.getsockname()[1]}"


def test_a_cluster_that_does_not_answer_leaves_no_new_database(tmp_path, capsys):
    from acrolearn.cli import main

    db = tmp_path / "r.duckdb"
    s, address = _closed_port()
    with s:
        assert main(["study", "run", "mass", "--db", str(db), "--backend", "ray", "--address", address, "--quiet",
                     *TINY]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "does not answer" in lines[0] and lines[0].endswith("; nothing written"), lines
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # was a new database with the study and no runs


def test_a_cluster_that_does_not_answer_keeps_an_existing_database(tmp_path, capsys):
    from acrolearn.cli import main
    from acrolearn.config.presets import load_preset
    from acrolearn.store import Store

    db = tmp_path / "r.duckdb"
    with Store(db) as store:
        store.register_config(load_preset("ico"))
    s, address = _closed_port()
    with s:
        assert main(["study", "run", "mass", "--db", str(db), "--backend", "ray", "--address", address, "--quiet",
                     *TINY]) == 1
    line = capsys.readouterr().err.strip()
    assert "does not answer" in line and f"saved in {db}" in line, line
    assert db.exists()


def test_worker_running_other_code_is_refused(monkeypatch):
    """A result whose acrolearn version differs from the runner's stops the study (exit 1 in the CLI)."""
    from acrolearn.experiments.backends import BackendError
    from acrolearn.experiments.backends import ray as rb

    class FakeTask:  # only the parts execute_ray reads
        def __init__(self):
            from acrolearn.config.presets import load_preset

            self.cfg, self.config_id, self.runs = load_preset("ico"), "x", [0]

    class Plan:
        tasks = [FakeTask()]

    committed = []
    monkeypatch.setattr(rb, "_code", lambda: ("0.0-other", "0" * 40))  # the runner here; the workers import theirs
    with pytest.raises(BackendError, match=r"runs acrolearn .*, this runner 0\.0-other"):
        rb.execute_ray(Plan(), 1, None, lambda *a: committed.append(a), None)
    assert committed == []
