"""The database file: opened (created, checked, migrated), its transactions, and closed.

A new database that has nothing written to it when it is closed (the command was refused
or failed first) is removed again, with its WAL and the folders made for it.
"""

from __future__ import annotations

from pathlib import Path

from acrolearn.config.errors import require_name
from acrolearn.store.errors import StoreInputError, StoreRuntimeError, classify
from acrolearn.store.schema import FORMAT, MIGRATIONS, SCHEMA_VERSION, create_tables, migrate
from acrolearn.store.shield import shielded


def one(cur):
    """The first row of a result (or None), reading it to the end (DuckDB wants results finished)."""
    rows = cur.fetchall()
    return rows[0] if rows else None


# DuckDB's file: a main header and two database headers of 4096 bytes each, then the blocks
_HEADER_BYTES = 3 * 4096
# the main header: a checksum (8 bytes), then these magic bytes
_MAGIC, _MAGIC_AT = b"DUCK", 8

class Database:
    """Opening, checking, migrating and closing the database file, and its transactions
    (the base of :class:`acrolearn.store.Store`)."""

    @shielded
    def __init__(self, path: str | Path, read_only: bool = False, create: bool = True):
        import duckdb

        require_name(path, "--db", error=StoreInputError)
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
        if exists:
            self._check_magic()
        self._had_wal = self._wal().exists()  # a WAL replayed at open may leave blocks not yet in the file
        try:
            try:
                self.con = duckdb.connect(str(self.path), read_only=read_only)
            except duckdb.Error as e:
                raise classify(e, self.path) from None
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
                raise classify(e, self.path) from None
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
    @shielded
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

    @shielded
    def discard_if_new(self):
        """Close, and remove the file if this Store created it: for a command that failed before
        its first result (a full disk after the study was registered), so that no database
        without results is left behind.  An existing file is never removed."""
        self.close()
        if self._new:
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

    @shielded
    def __exit__(self, *exc):
        self.close()

    def _check_magic(self):
        """A file that is not empty and does not begin with DuckDB's header is refused before DuckDB
        opens it: DuckDB would take an SQLite file for an attached database and load (or download)
        its SQLite extension, and fail with an I/O error."""
        try:
            with open(self.path, "rb") as f:
                head = f.read(_MAGIC_AT + len(_MAGIC))
        except OSError:
            return  # DuckDB's own open says what is wrong
        if head and head[_MAGIC_AT:] != _MAGIC:
            raise StoreInputError(f"--db: {self.path} is not a DuckDB database; give an acrolearn results database "
                                  "or a new file name")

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
        if v == SCHEMA_VERSION or v in MIGRATIONS:
            return v
        if isinstance(v, str) and v.isdigit() and int(v) > int(SCHEMA_VERSION):
            raise StoreInputError(f"--db: {self.path} has schema version {v}, written by a newer acrolearn; "
                                  f"this acrolearn reads versions 1 to {SCHEMA_VERSION} (upgrade acrolearn)")
        raise StoreInputError(f"--db: {self.path} has an unknown schema version {v!r}; "
                              f"this acrolearn reads versions 1 to {SCHEMA_VERSION}")

    def _check_size(self):
        """A file shorter than the blocks in use is truncated, even where the blocks read first (the
        catalog) are still there.  The blocks in use are the metadata blocks and every persistent
        column segment's; the header's ``total_blocks`` is no bound, because a checkpoint cuts
        free blocks off the end of the file without lowering it.  Only for a file that had no WAL
        when it was opened: replaying one (after a crash or a kill) may list blocks that are not
        written yet."""
        if self._had_wal or self._wal().exists():
            return
        cur = self.con.execute("PRAGMA database_size")
        row = dict(zip([d[0] for d in cur.description], cur.fetchall()[0], strict=True))
        size, block = self.path.stat().st_size, int(row["block_size"])
        if size >= _HEADER_BYTES + int(row["total_blocks"]) * block:
            return
        used = max(self._blocks_in_use(), default=-1)
        need = _HEADER_BYTES + (used + 1) * block
        if size < need:
            raise StoreInputError(f"--db: {self.path} is truncated ({size} bytes, its blocks in use "
                                  f"need {need}); restore it from a copy or give a new file name")

    def _blocks_in_use(self):
        """The ids of the blocks this database reads: its metadata blocks and its column segments'."""
        ids = [r[0] for r in self.con.execute("SELECT block_id FROM pragma_metadata_info()").fetchall()]
        tables = self.con.execute("SELECT table_name FROM duckdb_tables() WHERE database_name = current_database() "
                                  "AND schema_name = 'main'").fetchall()
        for (t,) in tables:
            q = f"SELECT block_id, additional_block_ids FROM pragma_storage_info('{t}') WHERE persistent"
            for b, extra in self.con.execute(q).fetchall():
                ids.append(b)
                ids.extend(extra or ())
        return [int(i) for i in ids if i is not None and int(i) >= 0]

    def _migrate(self, con, version: str):
        """Bring a database of an older schema version to this one, in one transaction."""
        migrate(con, version, self.path)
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
            create_tables(self.con)
            self.con.execute("COMMIT")
        except Exception as e:
            self._rollback()
            raise classify(e, self.path) from None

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
