"""The results database: an embedded DuckDB file that every command can add to.

Tables (plain SQL answers questions such as "final LC30 per configuration")::

    meta            (key, value)                       format marker and schema version
    configurations  (config_id, name, description, config_toml, actuator_model, n_states,
                     n_actions, episodes, steps_per_episode, ...)   one row per distinct config
    studies         (study, actuator, title, runs_planned, ...)     a study run under one actuator
    study_configs   (study, actuator, label, config_id, position)   which configs a study holds
    runs            (config_id, run, seed, status, steps, final_lc30, first_lc, wall_seconds,
                     kernel_seconds, merge_seconds, pi_seconds, steps_per_second, backend, ...)
    episodes        (config_id, run, episode, mean_reward, lc30, mean_energy, grid_exits, ...)
    trajectories    (config_id, run, episode, sample, t, theta, theta_d, u, energy, reward)
    value_functions (config_id, run, state, i_theta, i_thetad, i_elbow, i_memory, terminal, v, policy)
                    the encoded state (encoder.py) and its decoded parts: the grid cell
                    (i_theta, i_thetad), the elbow cell and the elbow memory; NULL at the terminal state
    experiments     (experiment, config_id, run, episode, swingup_reward, hold_reward, mean_energy,
                     hold_energy, ...)   the experimental study on the twin, one row per run and episode

A configuration is identified by a hash of its resolved parameters (name, description
and the number of runs excluded), so the ICO shared by four studies runs once, and a
changed parameter is a new configuration, never mixed with old results.  Each finished
run is written in one transaction (its ``runs`` row together with all its episodes,
trajectories and values), so a runner killed at any moment leaves only whole runs behind.
A new database that has nothing written to it when it is closed (the command was refused
or failed first) is removed again, with its WAL.

Schema versions: 1 recorded the grid's states in ``configurations.n_states`` and decoded
``value_functions.state`` as a grid index, which is wrong for the general learner; 2 records
the encoder's states and decodes them.  A version-1 database is migrated when it is opened
(one transaction); a newer one is refused.

Timing columns (their values differ between two identical runs): ``runs.wall_seconds``,
``kernel_seconds``, ``merge_seconds``, ``pi_seconds``, ``steps_per_second``,
``finished_at``, ``backend`` and ``episodes.pi_seconds``, ``episodes.episode_seconds_wall``.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from .analysis import final_lc30, moving_average
from .config import Config
from .engine import EPISODE_COLUMNS, REC_FIELDS, RunResult
from .provenance import provenance

FORMAT = "acrolearn-results"
SCHEMA_VERSION = "2"
TIMING_COLUMNS = {
    "runs": ("wall_seconds", "kernel_seconds", "merge_seconds", "pi_seconds", "steps_per_second",
             "finished_at", "backend"),
    "episodes": ("pi_seconds", "episode_seconds_wall"),
    "studies": ("created_at",),
    "comparisons": ("created_at",),
    "robustness": ("created_at",),
    "configurations": ("created_at",),
    "experiments": ("pi_seconds", "created_at"),
}
TABLES = ("meta", "configurations", "studies", "study_configs", "runs", "episodes", "trajectories",
          "value_functions", "comparisons", "comparison_trajectories", "robustness", "experiments")


class StoreInputError(ValueError):
    """The file given is not an acrolearn database (bad input: exit code 2)."""


class StoreRuntimeError(RuntimeError):
    """The database cannot be used now: locked by another process, disk full (exit code 1)."""


_INT_EPISODE_COLS = {"episode", "grid_exits", "explored", "pi_iterations"}
_EP_COLS = [c for c in EPISODE_COLUMNS if c != "episode"]

_SCHEMA = [
    "CREATE TABLE IF NOT EXISTS meta (key VARCHAR PRIMARY KEY, value VARCHAR)",
    """CREATE TABLE IF NOT EXISTS configurations (
        config_id VARCHAR PRIMARY KEY, name VARCHAR, description VARCHAR, config_toml VARCHAR,
        actuator_model VARCHAR, n_states INTEGER, n_actions INTEGER, episodes INTEGER,
        steps_per_episode BIGINT, acrolearn_version VARCHAR, git_commit VARCHAR,
        created_at TIMESTAMP DEFAULT current_timestamp)""",
    """CREATE TABLE IF NOT EXISTS studies (
        study VARCHAR, actuator VARCHAR, title VARCHAR, runs_planned INTEGER,
        acrolearn_version VARCHAR, git_commit VARCHAR, created_at TIMESTAMP DEFAULT current_timestamp,
        PRIMARY KEY (study, actuator))""",
    """CREATE TABLE IF NOT EXISTS study_configs (
        study VARCHAR, actuator VARCHAR, label VARCHAR, config_id VARCHAR, position INTEGER,
        PRIMARY KEY (study, actuator, label))""",
    """CREATE TABLE IF NOT EXISTS runs (
        config_id VARCHAR, run INTEGER, seed BIGINT, status VARCHAR, steps BIGINT,
        episodes INTEGER, final_lc30 DOUBLE, first_lc DOUBLE, wall_seconds DOUBLE,
        kernel_seconds DOUBLE, merge_seconds DOUBLE, pi_seconds DOUBLE, steps_per_second DOUBLE,
        backend VARCHAR, acrolearn_version VARCHAR, git_commit VARCHAR,
        finished_at TIMESTAMP DEFAULT current_timestamp, PRIMARY KEY (config_id, run))""",
    "CREATE TABLE IF NOT EXISTS episodes (config_id VARCHAR, run INTEGER, episode INTEGER, lc30 DOUBLE, "
    + ", ".join(f"{c} {'BIGINT' if c in _INT_EPISODE_COLS else 'DOUBLE'}" for c in _EP_COLS)
    + ", PRIMARY KEY (config_id, run, episode))",
    "CREATE TABLE IF NOT EXISTS trajectories (config_id VARCHAR, run INTEGER, episode INTEGER, sample INTEGER, "
    + ", ".join(f"{c} DOUBLE" for c in REC_FIELDS) + ")",
    """CREATE TABLE IF NOT EXISTS value_functions (
        config_id VARCHAR, run INTEGER, state INTEGER, i_theta INTEGER, i_thetad INTEGER,
        i_elbow INTEGER, i_memory INTEGER, terminal BOOLEAN, v DOUBLE, policy INTEGER)""",
    """CREATE TABLE IF NOT EXISTS comparisons (
        actuator VARCHAR, controller VARCHAR, level DOUBLE, h0_over_alpha DOUBLE, start_seed INTEGER,
        policy_run INTEGER, rms DOUBLE, max_dev DOUBLE, mean_h_over_alpha DOUBLE, settling_s DOUBLE,
        travel_deg_s DOUBLE, rotations INTEGER, power_w DOUBLE, abs_power_w DOUBLE, reward_per_step DOUBLE,
        seconds DOUBLE, gains_json VARCHAR, acrolearn_version VARCHAR, git_commit VARCHAR,
        created_at TIMESTAMP DEFAULT current_timestamp)""",
    """CREATE TABLE IF NOT EXISTS robustness (
        controller VARCHAR, perturbation VARCHAR, level DOUBLE, level_name VARCHAR, seed INTEGER, score DOUBLE,
        rms DOUBLE, grid_exits INTEGER, seconds DOUBLE, last_seconds DOUBLE, acrolearn_version VARCHAR,
        git_commit VARCHAR, created_at TIMESTAMP DEFAULT current_timestamp)""",
    """CREATE TABLE IF NOT EXISTS experiments (
        experiment VARCHAR, config_id VARCHAR, run INTEGER, seed BIGINT, twin_seed BIGINT, episode INTEGER,
        device VARCHAR, episode_seconds DOUBLE, swingup_end_s DOUBLE, hold_end_s DOUBLE, swingup_reward DOUBLE,
        hold_reward DOUBLE, mean_reward DOUBLE, mean_energy DOUBLE, swingup_energy DOUBLE, hold_energy DOUBLE,
        power_w DOUBLE, grid_exits INTEGER, explored INTEGER, overruns INTEGER, pi_iterations INTEGER,
        pi_seconds DOUBLE, brake_seconds DOUBLE, acrolearn_version VARCHAR, git_commit VARCHAR,
        created_at TIMESTAMP DEFAULT current_timestamp, PRIMARY KEY (experiment, config_id, run, episode))""",
    """CREATE TABLE IF NOT EXISTS comparison_trajectories (
        actuator VARCHAR, controller VARCHAR, level DOUBLE, sample INTEGER, t DOUBLE, theta DOUBLE,
        theta_d DOUBLE, u DOUBLE, energy DOUBLE, command DOUBLE, torque DOUBLE, power DOUBLE)""",
]


_LATER_DEFAULTS = {"learner": {"elbow_cells": 1, "elbow_memory": "none", "hold_steps": 1, "epsilon_decay": 0.0,
                               "explore_decisions": 1}}


class _Shield:
    """Ctrl-C is held back while the store talks to DuckDB and raised when it is done.

    A KeyboardInterrupt raised inside a DuckDB call surfaces as some DuckDB or Python error
    ("Query interrupted", a failed Arrow scan); held back, it arrives as a KeyboardInterrupt
    between two statements, with every committed run intact and nothing half-written.
    Only the main thread's default handler is replaced, and only while a store call runs.
    """

    depth = 0
    pending = False
    previous = None

    @classmethod
    def _handler(cls, signum, frame):
        cls.pending = True

    @classmethod
    def enter(cls):
        import signal
        import threading

        if cls.depth == 0 and threading.current_thread() is threading.main_thread():
            if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
                cls.previous = signal.signal(signal.SIGINT, cls._handler)
        cls.depth += 1

    @classmethod
    def exit(cls):
        import signal

        cls.depth -= 1
        if cls.depth == 0 and cls.previous is not None:
            signal.signal(signal.SIGINT, cls.previous)
            cls.previous = None
            if cls.pending:
                cls.pending = False
                raise KeyboardInterrupt


def _shielded(fn):
    """A Store method behind the Ctrl-C shield, whose DuckDB errors (a read that finds a corrupt
    block, a lost lock) surface as StoreInputError or StoreRuntimeError naming the file."""
    import functools

    @functools.wraps(fn)
    def wrapper(self, *args, **kwargs):
        _Shield.enter()
        try:
            out = fn(self, *args, **kwargs)
        except Exception as e:
            duckdb = sys.modules.get("duckdb")
            if duckdb is not None and isinstance(e, duckdb.Error):
                raise _classify(e, self.path) from None
            raise
        finally:
            _Shield.exit()
        return out

    return wrapper


def _one(cur):
    """The first row of a result (or None), reading it to the end (DuckDB wants results finished)."""
    rows = cur.fetchall()
    return rows[0] if rows else None


def config_id(cfg: Config) -> str:
    """Identity of a configuration: a hash of its resolved parameters.

    ``name``, ``description`` and ``run.runs`` are left out: they do not change what a run
    computes (run r always uses seed ``run.seed + r``).
    """
    d = cfg.to_dict()
    d.pop("name", None)
    d.pop("description", None)
    d["run"] = {k: v for k, v in d["run"].items() if k != "runs"}
    # options added after results were first stored leave old identities unchanged when off
    for sec, defaults in _LATER_DEFAULTS.items():
        d[sec] = {k: v for k, v in d[sec].items() if not (k in defaults and v == defaults[k])}
    text = json.dumps(d, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _first_line(e: BaseException) -> str:
    msg = str(e).strip()
    return msg.splitlines()[0] if msg else type(e).__name__


def _classify(e: BaseException, path: Path) -> BaseException:
    """The store's error for a DuckDB (or OS) error ``e`` on the database ``path``.

    Classified by DuckDB's exception classes, never by loose words of the message.  DuckDB
    raises one class, ``IOException``, for a file that is not a database, a truncated file,
    a lock held by another process and a failed read or write; within that class alone the
    message is refined by exact phrases of DuckDB's own messages (``Conflicting lock is
    held``, ``not a valid DuckDB database file``, ``Could not read enough bytes``).  A block
    whose checksum does not match is a plain ``duckdb.Error`` ("Corrupt database file").
    Anything not recognised is a run-time fault (exit 1), with DuckDB's first line.
    """
    import duckdb

    if isinstance(e, (StoreInputError, StoreRuntimeError, KeyboardInterrupt)):
        return e
    line = _first_line(e)
    if isinstance(e, duckdb.InterruptException):
        return KeyboardInterrupt()  # Ctrl-C inside a query: DuckDB rolled the transaction back
    if isinstance(e, duckdb.IOException):
        if "Conflicting lock is held" in line:
            return StoreRuntimeError(f"database {path} is locked by another process (one writer at a time)")
        if "not a valid DuckDB database file" in line:
            what = "an empty file" if path.is_file() and path.stat().st_size == 0 else "not a DuckDB database"
            return StoreInputError(f"--db: {path} is {what}; give an acrolearn results database or a new file name")
        if "Could not read enough bytes" in line:
            return StoreInputError(f"--db: {path} is truncated (shorter than the database it holds); "
                                   "restore it from a copy or give a new file name")
        if "with version number" in line:  # written by another DuckDB storage version
            return StoreInputError(f"--db: {path} was written by an incompatible DuckDB version ({line})")
        if "No space left" in line or "File too large" in line or "Disk quota" in line:
            return StoreRuntimeError(f"database {path}: write failed, disk full or file-size limit ({line})")
        return StoreRuntimeError(f"database {path}: I/O error ({line})")
    if isinstance(e, duckdb.TransactionException) and ("No space left" in line or "File too large" in line):
        return StoreRuntimeError(f"database {path}: write failed, disk full or file-size limit ({line})")
    if isinstance(e, (duckdb.SerializationException, duckdb.CatalogException, duckdb.BinderException,
                      duckdb.ConversionException, duckdb.InvalidInputException)):
        # the file's contents do not read as the tables acrolearn wrote
        return StoreInputError(f"--db: {path} is damaged or not a complete acrolearn database ({line})")
    if type(e) is duckdb.Error and line.startswith("Corrupt database file"):
        return StoreInputError(f"--db: {path} is corrupt ({line}); restore it from a copy")
    if isinstance(e, duckdb.OutOfMemoryException):
        return StoreRuntimeError(f"database {path}: out of memory ({line})")
    if isinstance(e, OSError):
        return StoreRuntimeError(f"database {path}: {e.strerror or line}")
    return StoreRuntimeError(f"database {path}: {line}")


def _decoded_states(cfg: Config, ns: int) -> dict[str, np.ndarray]:
    """The encoded states 0 .. ns-1 of ``cfg`` (encoder.py) and their decoded parts, masked at
    the terminal state: s = (g * N + i_elbow) * D + i_memory and g = i_theta * n_thetad + i_thetad."""
    from .encoder import E_D, E_N, E_TERM, encoder_array

    enc = encoder_array(cfg)
    n, d, term = int(enc[E_N]), int(enc[E_D]), int(enc[E_TERM])
    if ns != term + 1:
        raise ValueError(f"value function of {ns} states for a model of {term + 1}")
    s = np.arange(ns, dtype=np.int64)
    g = s // (n * d)
    nv = cfg.grid.n_thetad
    return {"state": s.astype(np.int32), "i_theta": g // nv, "i_thetad": g % nv, "i_elbow": (s // d) % n,
            "i_memory": s % d, "terminal": s == term}


def _encoding(cfg: Config) -> tuple[int, int, int, int]:
    """(n_thetad, elbow cells N, memory values D, terminal state) of a configuration's encoder."""
    from .encoder import E_D, E_N, E_TERM, encoder_array

    enc = encoder_array(cfg)
    return cfg.grid.n_thetad, int(enc[E_N]), int(enc[E_D]), int(enc[E_TERM])


def _migrate_1(con) -> None:
    """Schema 1 -> 2 (inside the caller's transaction): the encoder's state count in
    ``configurations.n_states`` and the decoded parts of ``value_functions.state``.

    Version 1 stored the state index and the value correctly but decoded the state as a grid
    index (wrong for the general learner) and counted the grid's states.  Both are recomputed
    from each configuration's ``config_toml``; a configuration that no longer parses keeps its
    n_states and gets NULL decoded columns (unknown) rather than wrong ones.
    """
    from .encoder import n_states

    for col, typ in (("i_elbow", "INTEGER"), ("i_memory", "INTEGER"), ("terminal", "BOOLEAN")):
        con.execute(f"ALTER TABLE value_functions ADD COLUMN {col} {typ}")
    enc = []
    for cid, text in con.execute("SELECT config_id, config_toml FROM configurations").fetchall():
        try:
            cfg = Config.from_toml(text)
            enc.append((cid, n_states(cfg), *_encoding(cfg)))
        except Exception:  # an unreadable old config: its rows are marked unknown (NULL)
            continue
    con.execute("CREATE TEMP TABLE _enc (config_id VARCHAR, ns INTEGER, nv INTEGER, n INTEGER, d INTEGER, "
                "term INTEGER)")
    if enc:
        con.executemany("INSERT INTO _enc VALUES (?, ?, ?, ?, ?, ?)", enc)
    con.execute("UPDATE configurations SET n_states = e.ns FROM _enc e WHERE configurations.config_id = e.config_id")
    con.execute("UPDATE value_functions SET i_theta = NULL, i_thetad = NULL")
    con.execute(
        """UPDATE value_functions SET
             terminal = value_functions.state = e.term,
             i_theta = CASE WHEN value_functions.state = e.term THEN NULL
                            ELSE value_functions.state // (e.n * e.d) // e.nv END,
             i_thetad = CASE WHEN value_functions.state = e.term THEN NULL
                             ELSE (value_functions.state // (e.n * e.d)) % e.nv END,
             i_elbow = CASE WHEN value_functions.state = e.term THEN NULL
                            ELSE (value_functions.state // e.d) % e.n END,
             i_memory = CASE WHEN value_functions.state = e.term THEN NULL ELSE value_functions.state % e.d END
           FROM _enc e WHERE value_functions.config_id = e.config_id""")
    con.execute("DROP TABLE _enc")


_MIGRATIONS = {"1": _migrate_1}  # from version key to key + 1, applied in turn


class Store:
    """An open acrolearn results database.

    ``Store(path)`` creates the file if missing; ``read_only=True`` opens an existing one
    for reading (several readers may share it, no writer).  Use as a context manager.
    """

    def __init__(self, path: str | Path, read_only: bool = False, create: bool = True):
        import duckdb

        self.path = Path(path)
        self.read_only = read_only
        self.schema_version = SCHEMA_VERSION  # of the open file (an older one only if it could not be migrated)
        self.con = None
        self._new = False  # this Store created the file: removed again when closed with nothing written
        self._wrote = False
        self._tx = False
        self._beside: list[Path] = []  # what DuckDB may create beside a new file: its WAL and temp folder
        self._folders: list[Path] = []  # the folders made for a new file
        if self.path.is_dir():
            raise StoreInputError(f"--db: {self.path} is a directory, expected a database file")
        exists = self.path.exists() or self.path.is_symlink()
        if (read_only or not create) and not exists:
            raise StoreInputError(f"--db: {self.path} does not exist")
        if not exists:
            self._new = True
            self._beside = [q for q in (self._wal(), self.path.with_name(self.path.name + ".tmp")) if not q.exists()]
            self._make_parents()
        try:
            try:
                self.con = duckdb.connect(str(self.path), read_only=read_only)
            except duckdb.Error as e:
                raise _classify(e, self.path) from None
            version = self._check_format() if exists else None
            if version not in (None, SCHEMA_VERSION):
                if read_only:
                    self._migrate_read_only(version)
                else:
                    self._migrate(self.con, version)
            if not read_only:
                self._create()
        except BaseException as e:
            self.close()
            if isinstance(e, duckdb.Error):
                raise _classify(e, self.path) from None
            raise

    def _wal(self) -> Path:
        return self.path.with_name(self.path.name + ".wal")

    def _make_parents(self):
        for q in self.path.parents:
            if q.exists():
                if not q.is_dir():
                    raise StoreInputError(f"--db: {self.path}: {q} is a file, not a folder")
                break
        missing = [q for q in self.path.parents if not q.exists()]
        for q in reversed(missing):
            try:
                q.mkdir()
            except FileExistsError:
                continue
            except OSError as e:
                self._remove_new()
                raise StoreRuntimeError(f"database {self.path}: cannot create {q} ({e.strerror or e})") from None
            self._folders.append(q)

    # ---- lifecycle -------------------------------------------------------------------
    def close(self):
        """Close the database; a file this Store created is removed again if nothing was written to it
        (a refused or failed command leaves no empty or half-made database behind)."""
        con, self.con = self.con, None
        if con is not None:
            try:
                con.close()
            except Exception:  # pragma: no cover
                pass
        if self._new and not self._wrote:
            self._remove_new()

    def _remove_new(self):
        """Remove the file this Store created, its WAL and temp folder and the folders made for it."""
        if self._new:
            for q in (self.path, *self._beside, *reversed(self._folders)):
                try:
                    if q.is_dir() and not q.is_symlink():
                        q.rmdir()  # only when empty: a folder someone filled meanwhile stays
                    elif q.exists() or q.is_symlink():
                        q.unlink()
                except OSError:
                    pass
        self._new = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _check_format(self) -> str | None:
        """The schema version of an existing file (None for a DuckDB file with no tables yet)."""
        self._check_size()
        tables = {r[0] for r in self.con.execute("SELECT table_name FROM information_schema.tables").fetchall()}
        if "meta" not in tables:
            if tables:
                raise StoreInputError(f"--db: {self.path} is a DuckDB database but not an acrolearn database "
                                      f"(it has tables {', '.join(sorted(tables)[:5])})")
            return None
        rows = dict(self.con.execute("SELECT key, value FROM meta").fetchall())
        if rows.get("format") != FORMAT:
            raise StoreInputError(f"--db: {self.path} is not an acrolearn database (format {rows.get('format')!r})")
        v = rows.get("schema_version")
        if v == SCHEMA_VERSION or v in _MIGRATIONS:
            return v
        if isinstance(v, str) and v.isdigit() and int(v) > int(SCHEMA_VERSION):
            raise StoreInputError(f"--db: {self.path} has schema version {v}, written by a newer acrolearn; "
                                  f"this acrolearn reads versions 1 to {SCHEMA_VERSION} (upgrade acrolearn)")
        raise StoreInputError(f"--db: {self.path} has an unknown schema version {v!r}; "
                              f"this acrolearn reads versions 1 to {SCHEMA_VERSION}")

    def _check_size(self):
        """A file shorter than the blocks DuckDB's header lists is truncated, even where the blocks
        read first (the catalog) are still there.  Without a WAL only: replaying one may add blocks
        that are not written yet."""
        if self._wal().exists():
            return
        cur = self.con.execute("PRAGMA database_size")
        row = dict(zip([d[0] for d in cur.description], cur.fetchall()[0], strict=True))
        need = int(row["total_blocks"]) * int(row["block_size"])
        size = self.path.stat().st_size
        if size < need:
            raise StoreInputError(f"--db: {self.path} is truncated ({size} bytes, its {row['total_blocks']} blocks "
                                  f"need {need}); restore it from a copy or give a new file name")

    def _migrate(self, con, version: str):
        """Bring a database of an older schema version to this one, in one transaction."""
        prov = provenance()
        try:
            con.execute("BEGIN TRANSACTION")
            v = version
            while v != SCHEMA_VERSION:
                _MIGRATIONS[v](con)
                v = str(int(v) + 1)
            con.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", [SCHEMA_VERSION])
            con.execute("INSERT OR REPLACE INTO meta VALUES ('migrated_by', ?)",
                        [f"acrolearn {prov['acrolearn_version']} ({prov['git_commit']}) from schema version {version}"])
            con.execute("COMMIT")
        except BaseException as e:
            try:
                con.execute("ROLLBACK")
            except Exception:
                pass
            raise _classify(e, self.path) if isinstance(e, Exception) else e from None
        self.schema_version = SCHEMA_VERSION

    def _migrate_read_only(self, version: str):
        """A reader of an older database migrates it when it can write it; otherwise (shared with other
        readers, a read-only file) it reads it as it is, in its own version."""
        import duckdb

        self.con.close()
        self.con = None
        try:
            con = duckdb.connect(str(self.path))
        except duckdb.Error:
            con = None
        if con is not None:
            try:
                self._migrate(con, version)
            except StoreRuntimeError:
                pass  # e.g. no space left to migrate: read the old version
            finally:
                con.close()
        self.con = duckdb.connect(str(self.path), read_only=True)
        if self.schema_version != SCHEMA_VERSION:
            self.schema_version = version

    def _create(self):
        try:
            self.con.execute("BEGIN TRANSACTION")
            for stmt in _SCHEMA:
                self.con.execute(stmt)
            prov = provenance()
            self.con.execute("INSERT OR IGNORE INTO meta VALUES ('format', ?), ('schema_version', ?), "
                             "('created_by', ?)", [FORMAT, SCHEMA_VERSION,
                                                   f"acrolearn {prov['acrolearn_version']} ({prov['git_commit']})"])
            self.con.execute("COMMIT")
        except Exception as e:
            self._rollback()
            raise _classify(e, self.path) from None

    def _begin(self):
        self.con.execute("BEGIN TRANSACTION")
        self._tx = True

    def _commit(self):
        self.con.execute("COMMIT")
        self._tx = False
        self._wrote = True

    def _rollback(self):
        self._tx = False
        try:
            self.con.execute("ROLLBACK")
        except Exception:
            pass

    # ---- writing ---------------------------------------------------------------------
    def register_config(self, cfg: Config) -> str:
        """Insert ``cfg`` (if new) and return its config_id; ``n_states`` counts the encoder's states
        (the grid's for the paper learner), the terminal state included."""
        from .encoder import n_states

        cid = config_id(cfg)
        prov = provenance()
        try:
            self.con.execute(
                "INSERT OR IGNORE INTO configurations (config_id, name, description, config_toml, actuator_model, "
                "n_states, n_actions, episodes, steps_per_episode, acrolearn_version, git_commit) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [cid, cfg.name, cfg.description, cfg.to_toml(), cfg.actuator.model, n_states(cfg),
                 len(cfg.actuator.actions), cfg.run.episodes, cfg.run.steps_per_episode,
                 prov["acrolearn_version"], prov["git_commit"]])
        except Exception as e:
            raise _classify(e, self.path) from None
        if not self._tx:
            self._wrote = True
        return cid

    def register_study(self, study: str, actuator: str, title: str, runs: int,
                       members: list[tuple[str, Config]]) -> list[str]:
        """Record a study's membership (label -> config); returns the config ids in order.

        A study rerun with other parameters (another ``--set``, more runs) updates its
        membership; results of configurations no longer in it stay in the database.
        """
        prov = provenance()
        try:
            self._begin()
            cids = [self.register_config(cfg) for _, cfg in members]
            self.con.execute("DELETE FROM studies WHERE study = ? AND actuator = ?", [study, actuator])
            self.con.execute("INSERT INTO studies (study, actuator, title, runs_planned, acrolearn_version, "
                             "git_commit) VALUES (?, ?, ?, ?, ?, ?)",
                             [study, actuator, title, runs, prov["acrolearn_version"], prov["git_commit"]])
            self.con.execute("DELETE FROM study_configs WHERE study = ? AND actuator = ?", [study, actuator])
            for pos, ((label, _), cid) in enumerate(zip(members, cids, strict=True)):
                self.con.execute("INSERT INTO study_configs VALUES (?, ?, ?, ?, ?)", [study, actuator, label, cid, pos])
            self._commit()
        except Exception as e:
            self._rollback()
            raise _classify(e, self.path) from None
        return cids

    def done_runs(self, cid: str) -> set[int]:
        return {r[0] for r in self.con.execute("SELECT run FROM runs WHERE config_id = ? AND status = 'done'",
                                               [cid]).fetchall()}

    def write_run(self, cfg: Config, result: RunResult, backend: str = "local", replace: bool = False) -> str:
        """Write one finished run, atomically; returns its config_id.

        With ``replace`` an earlier row of the same (config, run) is replaced (used by
        ``train --db``); otherwise a run already present is left as it is.
        """
        import pyarrow as pa

        cid = config_id(cfg)
        ep = result.episodes
        n = len(ep["episode"])
        lc = np.asarray(ep["mean_reward"], dtype=float)
        ep_cols = {"config_id": pa.array([cid] * n), "run": np.full(n, result.run, dtype=np.int32),
                   "episode": np.asarray(ep["episode"], dtype=np.int32), "lc30": moving_average(lc)}
        for c in _EP_COLS:
            ep_cols[c] = np.asarray(ep[c], dtype=np.int64 if c in _INT_EPISODE_COLS else np.float64)
        episodes = pa.table(ep_cols)
        parts = []
        for e, rec in sorted(result.recordings.items()):
            m = len(rec)
            d = {"config_id": pa.array([cid] * m), "run": np.full(m, result.run, dtype=np.int32),
                 "episode": np.full(m, e, dtype=np.int32), "sample": np.arange(m, dtype=np.int32)}
            for i, k in enumerate(REC_FIELDS):
                d[k] = np.ascontiguousarray(rec[:, i], dtype=np.float64)
            parts.append(pa.table(d))
        traj = pa.concat_tables(parts) if parts else None
        v = np.asarray(result.model.v, dtype=np.float64)
        pol = np.asarray(result.model.policy, dtype=np.int32)
        ns = v.size
        dec = _decoded_states(cfg, ns)
        term = dec["terminal"]
        values = pa.table({"config_id": pa.array([cid] * ns), "run": np.full(ns, result.run, dtype=np.int32),
                           "state": dec["state"],
                           **{k: pa.array(np.where(term, -1, dec[k]).astype(np.int32), mask=term)
                              for k in ("i_theta", "i_thetad", "i_elbow", "i_memory")},
                           "terminal": term, "v": v, "policy": pol})
        prov = provenance()
        busy = result.wall_seconds
        row = [cid, result.run, result.seed, "done", result.steps, n, final_lc30(lc) if n else None,
               float(lc[0]) if n else None, result.wall_seconds, result.kernel_seconds, result.merge_seconds,
               result.pi_seconds, result.steps / busy if busy else None, backend, prov["acrolearn_version"],
               prov["git_commit"]]
        con = self.con
        try:
            self._begin()
            self.register_config(cfg)
            exists = _one(con.execute("SELECT count(*) FROM runs WHERE config_id = ? AND run = ?",
                                      [cid, result.run]))[0]
            if exists and not replace:
                self._rollback()
                return cid
            if exists:
                for t in ("runs", "episodes", "trajectories", "value_functions"):
                    con.execute(f"DELETE FROM {t} WHERE config_id = ? AND run = ?", [cid, result.run])
            con.register("_ep", episodes)
            con.execute("INSERT INTO episodes BY NAME SELECT * FROM _ep")
            con.unregister("_ep")
            if traj is not None:
                con.register("_tr", traj)
                con.execute("INSERT INTO trajectories BY NAME SELECT * FROM _tr")
                con.unregister("_tr")
            con.register("_vf", values)
            con.execute("INSERT INTO value_functions BY NAME SELECT * FROM _vf")
            con.unregister("_vf")
            con.execute("INSERT INTO runs (config_id, run, seed, status, steps, episodes, final_lc30, first_lc, "
                        "wall_seconds, kernel_seconds, merge_seconds, pi_seconds, steps_per_second, backend, "
                        "acrolearn_version, git_commit) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", row)
            self._commit()
        except Exception as e:
            self._rollback()
            raise _classify(e, self.path) from None
        return cid

    def write_comparison(self, result: dict):
        """Replace the controller comparison of one actuator model (one transaction)."""
        import pyarrow as pa

        act = result["actuator"]
        prov = provenance()
        rows = result["rows"]
        cols = ("controller", "level", "h0_over_alpha", "start_seed", "policy_run", "rms", "max_dev",
                "mean_h_over_alpha", "settling_s", "travel_deg_s", "rotations", "power_w", "abs_power_w",
                "reward_per_step")
        table = pa.table({"actuator": [act] * len(rows), **{c: [r[c] for r in rows] for c in cols},
                          "seconds": [float(result["seconds"])] * len(rows),
                          "gains_json": [json.dumps(result["gains"], sort_keys=True)] * len(rows),
                          "acrolearn_version": [prov["acrolearn_version"]] * len(rows),
                          "git_commit": [prov["git_commit"]] * len(rows)})
        parts = []
        for (ctrl, lev), tr in sorted(result["trajectories"].items()):
            n = len(tr["t"])
            parts.append(pa.table({"actuator": [act] * n, "controller": [ctrl] * n, "level": np.full(n, float(lev)),
                                   "sample": np.arange(n, dtype=np.int32),
                                   **{k: np.asarray(tr[k], dtype=float) for k in
                                      ("t", "theta", "theta_d", "u", "energy", "command", "torque", "power")}}))
        con = self.con
        try:
            self._begin()
            con.execute("DELETE FROM comparisons WHERE actuator = ?", [act])
            con.execute("DELETE FROM comparison_trajectories WHERE actuator = ?", [act])
            con.register("_cmp", table)
            con.execute("INSERT INTO comparisons BY NAME SELECT * FROM _cmp")
            con.unregister("_cmp")
            if parts:
                con.register("_ctr", pa.concat_tables(parts))
                con.execute("INSERT INTO comparison_trajectories BY NAME SELECT * FROM _ctr")
                con.unregister("_ctr")
            self._commit()
        except Exception as e:
            self._rollback()
            raise _classify(e, self.path) from None

    def write_robustness(self, result: dict):
        """Replace the robustness rows of the controllers in ``result`` (one transaction)."""
        prov = provenance()
        rows = result["rows"]
        try:
            self._begin()
            for label in {r["controller"] for r in rows}:
                self.con.execute("DELETE FROM robustness WHERE controller = ?", [label])
            self.con.executemany(
                "INSERT INTO robustness (controller, perturbation, level, level_name, seed, score, rms, grid_exits, "
                "seconds, last_seconds, acrolearn_version, git_commit) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [[r["controller"], r["perturbation"], r["level"], r["level_name"], r["seed"], r["score"], r["rms"],
                  r["grid_exits"], r["seconds"], r["last_seconds"], prov["acrolearn_version"], prov["git_commit"]]
                 for r in rows])
            self._commit()
        except Exception as e:
            self._rollback()
            raise _classify(e, self.path) from None

    def write_experiment(self, cfg: Config, rows: list[dict]) -> str:
        """Replace one experiment's rows (``rig.experiment.db_rows``) under ``cfg``'s config_id, with
        the config registered; one transaction.  Returns the config_id."""
        prov = provenance()
        cid = config_id(cfg)
        cols = ("experiment", "config_id", "run", "seed", "twin_seed", "episode", "device", "episode_seconds",
                "swingup_end_s", "hold_end_s", "swingup_reward", "hold_reward", "mean_reward", "mean_energy",
                "swingup_energy", "hold_energy", "power_w", "grid_exits", "explored", "overruns", "pi_iterations",
                "pi_seconds", "brake_seconds")
        names = {r["experiment"] for r in rows}
        try:
            self._begin()
            self.register_config(cfg)
            for n in names:
                self.con.execute("DELETE FROM experiments WHERE experiment = ? AND config_id = ?", [n, cid])
            self.con.executemany(
                f"INSERT INTO experiments ({', '.join(cols)}, acrolearn_version, git_commit) "
                f"VALUES ({', '.join('?' * (len(cols) + 2))})",
                [[cid if c == "config_id" else r.get(c) for c in cols] + [prov["acrolearn_version"], prov["git_commit"]]
                 for r in rows])
            self._commit()
        except Exception as e:
            self._rollback()
            raise _classify(e, self.path) from None
        return cid

    def has_table(self, name: str) -> bool:
        """Whether the database has a table (an older database opened read-only may lack newer ones)."""
        return bool(self.con.execute("SELECT count(*) FROM information_schema.tables WHERE table_name = ?",
                                     [name]).fetchall()[0][0])

    def robustness_rows(self) -> list[tuple]:
        if not self.has_table("robustness"):
            return []
        return self.con.execute("SELECT controller, perturbation, level, level_name, seed, score, last_seconds "
                                "FROM robustness ORDER BY controller, perturbation, level, seed").fetchall()

    def comparison(self, actuator: str) -> dict | None:
        """The stored comparison of one actuator in the shape of compare.run_comparison's result."""
        if not self.has_table("comparisons"):
            return None
        cur = self.con.execute("SELECT * FROM comparisons WHERE actuator = ? ORDER BY level, controller, start_seed, "
                               "policy_run", [actuator])
        names = [d[0] for d in cur.description]
        rows = [dict(zip(names, r, strict=True)) for r in cur.fetchall()]
        if not rows:
            return None
        res = self.con.execute("SELECT controller, level, t, theta, theta_d, u, energy, command, torque, power FROM "
                               "comparison_trajectories WHERE actuator = ? ORDER BY controller, level, sample",
                               [actuator]).fetchnumpy()
        trajs = {}
        if len(res["t"]):
            keys = list(zip(res["controller"], res["level"], strict=True))
            for key in dict.fromkeys(keys):
                m = (res["controller"] == key[0]) & (res["level"] == key[1])
                trajs[(str(key[0]), float(key[1]))] = {k: np.asarray(res[k][m], dtype=float) for k in
                                                       ("t", "theta", "theta_d", "u", "energy", "command",
                                                        "torque", "power")}
        return {"actuator": actuator, "rows": rows, "gains": json.loads(rows[0]["gains_json"]),
                "seconds": rows[0]["seconds"], "trajectories": trajs,
                "levels": sorted({r["level"] for r in rows if r["controller"] != "smc-from-0.25"})}

    # ---- reading ---------------------------------------------------------------------
    def config(self, cid: str) -> Config:
        row = _one(self.con.execute("SELECT config_toml FROM configurations WHERE config_id = ?", [cid]))
        if row is None:
            raise KeyError(cid)
        return Config.from_toml(row[0])

    def studies(self) -> list[dict]:
        rows = self.con.execute("SELECT study, actuator, title, runs_planned FROM studies ORDER BY study, actuator"
                                ).fetchall()
        return [dict(zip(("study", "actuator", "title", "runs_planned"), r, strict=True)) for r in rows]

    def study_members(self, study: str, actuator: str) -> list[tuple[str, str]]:
        """(label, config_id) of a study, in its order."""
        return [(r[0], r[1]) for r in self.con.execute(
            "SELECT label, config_id FROM study_configs WHERE study = ? AND actuator = ? ORDER BY position",
            [study, actuator]).fetchall()]

    def study_status(self, study: str, actuator: str) -> list[dict]:
        """Per configuration: label, config_id, runs done, runs planned, final LC30 mean and sigma."""
        planned = _one(self.con.execute("SELECT runs_planned FROM studies WHERE study = ? AND actuator = ?",
                                        [study, actuator]))
        if planned is None:
            return []
        rows = self.con.execute(
            """SELECT sc.label, sc.config_id, count(r.run) AS done, avg(r.final_lc30), stddev_pop(r.final_lc30),
                      sum(r.steps), sum(r.wall_seconds)
               FROM study_configs sc LEFT JOIN runs r
                 ON r.config_id = sc.config_id AND r.status = 'done' AND r.run < ?
               WHERE sc.study = ? AND sc.actuator = ? GROUP BY sc.label, sc.config_id, sc.position
               ORDER BY sc.position""", [planned[0], study, actuator]).fetchall()
        return [{"label": r[0], "config_id": r[1], "runs_done": int(r[2]), "runs_planned": int(planned[0]),
                 "final_lc30_mean": r[3], "final_lc30_std": r[4], "steps": int(r[5] or 0),
                 "run_seconds": float(r[6] or 0.0)} for r in rows]

    def run_ids(self, cid: str, limit: int | None = None) -> list[int]:
        q = "SELECT run FROM runs WHERE config_id = ? AND status = 'done' ORDER BY run"
        runs = [r[0] for r in self.con.execute(q, [cid]).fetchall()]
        return runs if limit is None else [r for r in runs if r < limit]

    def episode_matrix(self, cid: str, column: str = "mean_reward", runs: list[int] | None = None) -> np.ndarray:
        """(runs x episodes) array of one per-episode column, runs in order."""
        if column not in set(_EP_COLS) | {"lc30"}:
            raise ValueError(f"column: unknown episode column {column!r}")
        runs = self.run_ids(cid) if runs is None else runs
        if not runs:
            return np.zeros((0, 0))
        res = self.con.execute(
            f"SELECT run, episode, {column} FROM episodes WHERE config_id = ? AND run IN "
            f"(SELECT unnest(?::INTEGER[])) ORDER BY run, episode", [cid, runs]).fetchnumpy()
        n_ep = int(res["episode"].max()) if len(res["episode"]) else 0
        out = np.full((len(runs), n_ep), np.nan)
        idx = {r: i for i, r in enumerate(runs)}
        ri = np.array([idx[int(r)] for r in res["run"]], dtype=np.int64)
        out[ri, res["episode"].astype(np.int64) - 1] = np.asarray(res[column], dtype=float)
        return out

    def runs_table(self, cid: str) -> list[dict]:
        cur = self.con.execute("SELECT * FROM runs WHERE config_id = ? ORDER BY run", [cid])
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r, strict=True)) for r in cur.fetchall()]

    def trajectory(self, cid: str, run: int, episode: int) -> np.ndarray:
        """(n, len(REC_FIELDS)) recorded samples of one episode (empty if not recorded)."""
        res = self.con.execute(
            f"SELECT {', '.join(REC_FIELDS)} FROM trajectories WHERE config_id = ? AND run = ? AND episode = ? "
            "ORDER BY sample", [cid, run, episode]).fetchnumpy()
        return np.column_stack([np.asarray(res[k], dtype=float) for k in REC_FIELDS]) if len(res["t"]) else \
            np.zeros((0, len(REC_FIELDS)))

    def recorded_episodes(self, cid: str, run: int) -> list[int]:
        return [r[0] for r in self.con.execute(
            "SELECT DISTINCT episode FROM trajectories WHERE config_id = ? AND run = ? ORDER BY episode",
            [cid, run]).fetchall()]

    def value_function(self, cid: str, run: int) -> tuple[np.ndarray, np.ndarray]:
        res = self.con.execute("SELECT v, policy FROM value_functions WHERE config_id = ? AND run = ? ORDER BY state",
                               [cid, run]).fetchnumpy()
        return np.asarray(res["v"], dtype=float), np.asarray(res["policy"], dtype=np.int64)

    # ---- export ----------------------------------------------------------------------
    def export_parquet(self, study: str, actuator: str, out: Path) -> list[Path]:
        """Write the study's rows of every table as Parquet files in ``out``."""
        out = Path(out)
        members = self.study_members(study, actuator)
        cids = [c for _, c in members]
        prov = provenance()
        queries = {
            "studies": ("SELECT * FROM studies WHERE study = ? AND actuator = ?", [study, actuator]),
            "study_configs": ("SELECT * FROM study_configs WHERE study = ? AND actuator = ?", [study, actuator]),
        }
        for t in ("configurations", "runs", "episodes", "trajectories", "value_functions"):
            queries[t] = (f"SELECT * FROM {t} WHERE config_id IN (SELECT unnest(?::VARCHAR[]))", [cids])
        import pyarrow.parquet as pq

        paths = []
        for t, (q, params) in queries.items():
            p = out / f"{t}.parquet"
            try:
                table = self.con.sql(q, params=params).to_arrow_table()
                meta = {k.encode(): str(v).encode() for k, v in {**prov, "study": study, "actuator": actuator,
                                                                 "table": t}.items()}
                table = table.replace_schema_metadata({**(table.schema.metadata or {}), **meta})
                pq.write_table(table, p)
            except OSError as e:
                raise StoreRuntimeError(f"writing {p} failed: {e.strerror or e}") from None
            paths.append(p)
        return paths

    def table_rows(self, table: str, drop_timing: bool = True) -> list[tuple]:
        """All rows of a table, sorted, without timing columns (to compare two databases); the columns
        in the order of their names (a migrated table has its added columns last)."""
        if table not in TABLES:
            raise ValueError(table)
        cols = sorted(r[0] for r in self.con.execute(
            "SELECT column_name FROM information_schema.columns WHERE table_name = ?", [table]).fetchall())
        if drop_timing:
            cols = [c for c in cols if c not in TIMING_COLUMNS.get(table, ())]
            if table == "meta":
                return sorted(r for r in self.con.execute(
                    "SELECT key, value FROM meta WHERE key NOT IN ('created_by', 'migrated_by')").fetchall())
        sel = ", ".join(cols)
        rows = self.con.execute(f"SELECT {sel} FROM {table} ORDER BY {sel}").fetchall()
        # NaN != NaN: compare them as a marker
        return [tuple("NaN" if isinstance(x, float) and x != x else x for x in r) for r in rows]


for _name, _fn in list(vars(Store).items()):
    if callable(_fn) and (not _name.startswith("__") or _name in ("__init__", "__exit__")):
        setattr(Store, _name, _shielded(_fn))
del _name, _fn
