"""The results database under bad input and faults: corrupt files, a held lock, a full disk.

Bad input (not a DuckDB file, not acrolearn's, corrupt, a newer schema) -> exit 2; a fault at
run time (locked, disk full) -> exit 1; always one line naming the file, no traceback, the file
unchanged, and a new database that got nothing written is not left behind.
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys

import duckdb
import pytest

from acrolearn.cli import main
from acrolearn.store import Store, StoreInputError, StoreRuntimeError

TRAIN = ["train", "--preset", "ico", "--runs", "1", "--episodes", "2", "--episode-seconds", "4", "--workers", "1",
         "--no-greedy", "--quiet"]


def run_cli(capsys, *args):
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, err


def one_line(err):
    lines = err.strip().splitlines()
    return len(lines) == 1 and lines[0].startswith("acrolearn: error: ") and "Traceback" not in err


def leftovers(p):
    return sorted(q.name for q in p.parent.iterdir() if q.name.startswith(p.name))


@pytest.fixture(scope="module")
def real_db(tmp_path_factory):
    """A real (small) acrolearn database: one run of each configuration of the `mass` study."""
    p = tmp_path_factory.mktemp("real") / "real.duckdb"
    assert main(["study", "run", "mass", "--db", str(p), "--runs", "1", "--set", "run.episodes=2",
                 "--set", "run.episode_seconds=4", "--workers", "1", "--quiet"]) == 0
    return p


def _corrupt(kind, real_db, p):
    if kind == "random":
        p.write_bytes(os.urandom(64 * 1024))
    elif kind == "empty":
        p.write_bytes(b"")
    elif kind == "truncated":
        b = real_db.read_bytes()
        p.write_bytes(b[: len(b) // 2])
    elif kind == "text":
        p.write_text("config_id,run\n" * 500)
    elif kind == "foreign":  # a DuckDB database, not acrolearn's
        con = duckdb.connect(str(p))
        con.execute("CREATE TABLE customers (id INTEGER, name VARCHAR)")
        con.execute("INSERT INTO customers VALUES (1, 'a')")
        con.close()
    elif kind == "other-format":  # has a meta table, another program's
        con = duckdb.connect(str(p))
        con.execute("CREATE TABLE meta (key VARCHAR, value VARCHAR)")
        con.execute("INSERT INTO meta VALUES ('format', 'someone-else')")
        con.close()
    elif kind == "sqlite":  # DuckDB would load (or download) its SQLite extension for it
        import sqlite3

        con = sqlite3.connect(p)
        con.execute("CREATE TABLE runs (id INTEGER)")
        con.commit()
        con.close()
    elif kind == "newer-schema":
        p.write_bytes(real_db.read_bytes())
        con = duckdb.connect(str(p))
        con.execute("UPDATE meta SET value = '3' WHERE key = 'schema_version'")
        con.close()
    else:  # pragma: no cover
        raise ValueError(kind)


KINDS = ["random", "empty", "truncated", "text", "sqlite", "foreign", "other-format", "newer-schema"]
COMMANDS = {
    "status": lambda p, tmp: ["study", "status", "mass", "--db", p],
    "export": lambda p, tmp: ["study", "export", "mass", "--db", p, "--parquet", tmp / "pq"],
    "report": lambda p, tmp: ["report", "--db", p, "--out", tmp / "rep"],
    "train": lambda p, tmp: [*TRAIN, "--db", p],
    "study-run": lambda p, tmp: ["study", "run", "mass", "--db", p, "--runs", "1", "--set", "run.episodes=1",
                                 "--set", "run.episode_seconds=2", "--quiet"],
}


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("command", list(COMMANDS))
def test_bad_database_file_exit_2_one_line_file_unchanged(kind, command, real_db, tmp_path, capsys):
    p = tmp_path / "bad.duckdb"
    _corrupt(kind, real_db, p)
    before = p.read_bytes()
    rc, err = run_cli(capsys, *COMMANDS[command](p, tmp_path))
    assert rc == 2, err
    assert one_line(err), err
    assert str(p) in err and "locked" not in err
    if kind == "newer-schema":
        assert "schema version 3" in err
    assert p.read_bytes() == before
    assert leftovers(p) == ["bad.duckdb"]  # no WAL, no temp files
    assert not (tmp_path / "pq").exists() and not (tmp_path / "rep").exists()


def _flipped(real_db, tmp_path):
    """Copies of the database with bytes flipped at the start of one block each (what a block's
    checksum covers)."""
    con = duckdb.connect(str(real_db), read_only=True)
    cur = con.execute("PRAGMA database_size")
    row = dict(zip([d[0] for d in cur.description], cur.fetchall()[0], strict=True))
    con.close()
    b = real_db.read_bytes()
    bs, header = int(row["block_size"]), len(b) - int(row["total_blocks"]) * int(row["block_size"])
    for k in range(int(row["total_blocks"])):
        pos = header + k * bs + 8  # after the block's own checksum
        c = bytearray(b)
        c[pos:pos + 64] = bytes(x ^ 0x5A for x in c[pos:pos + 64])
        p = tmp_path / f"flip{k}.duckdb"
        p.write_bytes(bytes(c))
        yield p


def _read_all(p):
    with Store(p, read_only=True) as s:
        for t in ("meta", "configurations", "studies", "study_configs", "runs", "episodes", "trajectories",
                  "value_functions"):
            s.table_rows(t)


def test_corrupt_block_is_bad_input_not_a_lock(real_db, tmp_path):
    """A checksum mismatch ("... in block at location ...") is a corrupt file (exit 2), never
    "locked by another process"; at open or at a later read."""
    hits = 0
    for p in _flipped(real_db, tmp_path):
        try:
            _read_all(p)
        except StoreInputError as e:
            msg = str(e)
            assert "locked" not in msg and str(p) in msg and "\n" not in msg and "corrupt" in msg, msg
            hits += 1
    assert hits >= 3


@pytest.mark.parametrize("command", ["export", "report"])
def test_corrupt_block_through_the_cli_exit_2(command, real_db, tmp_path, capsys):
    """Corruption found mid-command (the file opened, a later read fails) ends in one line and exit 2."""
    for p in _flipped(real_db, tmp_path):
        try:
            with Store(p, read_only=True):
                pass  # opens ...
        except StoreInputError:
            continue
        try:
            _read_all(p)
        except StoreInputError:
            break  # ... and a later read finds the corrupt block
    else:  # pragma: no cover
        pytest.fail("no flipped block was read")
    before = p.read_bytes()
    rc, err = run_cli(capsys, *COMMANDS[command](p, tmp_path))
    assert rc == 2 and one_line(err) and "corrupt" in err, err
    assert p.read_bytes() == before and not (tmp_path / "rep").exists() and not (tmp_path / "pq").exists()


# ----------------------------------------------------------------------------- locked
@pytest.fixture
def locked_db(real_db, tmp_path):
    p = tmp_path / "l.duckdb"
    p.write_bytes(real_db.read_bytes())
    holder = subprocess.Popen([sys.executable, "-c", f"import duckdb, time; c = duckdb.connect({str(p)!r}); "
                               "print('ready', flush=True); time.sleep(120)"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "ready"
        yield p
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.parametrize("command", ["train", "status", "study-run"])
def test_locked_database_exit_1_one_line(command, locked_db, tmp_path, capsys):
    rc, err = run_cli(capsys, *COMMANDS[command](locked_db, tmp_path))
    assert rc == 1, err
    assert one_line(err) and "locked by another process" in err and str(locked_db) in err, err


@pytest.mark.parametrize("where", ["x.duckdb", "sub/x.duckdb"])
@pytest.mark.parametrize("command", ["train", "study-run"])
def test_new_db_where_nothing_can_be_written_exit_2_before_any_work(command, where, tmp_path, capsys):
    """/proc (a file system that takes no new files; a permission test alone passes for root) is
    refused like an --out there (it was exit 1, an I/O error of DuckDB's)."""
    if not os.path.ismount("/proc"):
        pytest.skip("no /proc")
    rc, err = run_cli(capsys, *COMMANDS[command](f"/proc/acrolearn-test/{where}", tmp_path))
    assert rc == 2, err
    assert one_line(err) and "--db: cannot write to /proc" in err, err


# ----------------------------------------------------------------------------- a new database that fails
def _fsize_child(limit):
    def pre():  # a file-size limit, which DuckDB's own writes hit
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return pre


@pytest.mark.parametrize("limit", [0, 5000])
def test_new_db_on_a_full_disk_is_not_left_behind(limit, tmp_path):
    """The first write of a new database fails (disk full): exit 1, one line, and no empty or
    half-written file that the next run would call "not a DuckDB database"."""
    p = tmp_path / "sub" / "new.duckdb"
    r = subprocess.run([sys.executable, "-m", "acrolearn", *TRAIN, "--db", str(p)], capture_output=True,
                       text=True, preexec_fn=_fsize_child(limit), timeout=240)
    assert r.returncode == 1, r.stderr
    assert one_line(r.stderr) and str(p) in r.stderr, r.stderr
    assert not (tmp_path / "sub").exists()  # the file, its WAL and the folder made for it are gone
    r = subprocess.run([sys.executable, "-m", "acrolearn", *TRAIN, "--db", str(p)], capture_output=True, text=True,
                       timeout=240)
    assert r.returncode == 0, r.stderr


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_new_db_in_a_read_only_folder(tmp_path, capsys):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    try:
        rc, err = run_cli(capsys, *TRAIN, "--db", d / "x.duckdb")
        assert rc == 1 and one_line(err), err
        assert list(d.iterdir()) == []
    finally:
        d.chmod(0o755)


def test_new_db_closed_with_nothing_written_is_removed(tmp_path):
    p = tmp_path / "a" / "b" / "new.duckdb"
    with Store(p) as s:
        assert p.exists()
        s.done_runs("x")  # reads are not writes
    assert not (tmp_path / "a").exists()
    from acrolearn.config.presets import load_preset

    with Store(p) as s:
        s.register_config(load_preset("ico"))
    assert p.exists()
    with Store(p) as s:  # an existing file is never removed, written to or not
        pass
    assert p.exists()


def test_empty_file_of_the_user_is_never_removed(tmp_path):
    p = tmp_path / "mine.duckdb"
    p.touch()
    with pytest.raises(StoreInputError, match="empty file"):
        Store(p)
    assert p.exists() and p.stat().st_size == 0


def test_a_part_of_the_path_is_a_file(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("mine")
    rc, err = run_cli(capsys, *TRAIN, "--db", f / "x.duckdb")
    assert rc == 2 and one_line(err) and "is a file" in err, err
    assert f.read_text() == "mine"


def test_classification_is_by_class(tmp_path):
    """A DuckDB error whose text happens to contain "lock" (as "block" does) is not a lock."""
    from acrolearn.store.errors import classify as _classify

    p = tmp_path / "x.duckdb"
    corrupt = duckdb.Error("Corrupt database file: computed checksum 1 does not match stored checksum 2 in block "
                           "at location 4096")
    assert isinstance(_classify(corrupt, p), StoreInputError)
    assert isinstance(_classify(duckdb.TransactionException("Failed to commit: Could not write file: File too "
                                                            "large"), p), StoreRuntimeError)
    # the word "lock" alone, outside DuckDB's lock message, is no lock
    e = _classify(duckdb.InvalidInputException("block size mismatch"), p)
    assert "locked" not in str(e)
    assert "locked" in str(_classify(duckdb.IOException('Could not set lock on file "x": Conflicting lock is held '
                                                        "in python (PID 1)"), p))


def test_a_file_that_duckdb_shortened_is_not_called_truncated(real_db, tmp_path, capsys):
    """A checkpoint cuts free blocks off the end of the file and leaves the header's block count as
    it was: the file is then shorter than total_blocks x block_size and still whole.  Only blocks
    in use count (a second write session in a row that frees the last blocks made it happen)."""
    p = tmp_path / "shortened.duckdb"
    p.write_bytes(real_db.read_bytes())
    con = duckdb.connect(str(p))  # another session writes a large table and drops it
    con.execute("CREATE TABLE scratch AS SELECT random() AS a, random() AS b FROM range(400000)")
    con.execute("CHECKPOINT")
    con.execute("DROP TABLE scratch")
    con.close()
    con = duckdb.connect(str(p), read_only=True)
    row = con.execute("SELECT total_blocks, block_size FROM pragma_database_size()").fetchone()
    con.close()
    assert p.stat().st_size < row[0] * row[1]  # the case: DuckDB's own count exceeds the file
    assert main(["study", "status", "mass", "--db", str(p)]) == 0, capsys.readouterr().err
    b = p.read_bytes()  # and a file cut inside a block in use is still truncated
    p.write_bytes(b[: len(b) - 30])
    assert main(["study", "status", "mass", "--db", str(p)]) == 2
    assert "truncated" in capsys.readouterr().err
