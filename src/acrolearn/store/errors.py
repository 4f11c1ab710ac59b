"""The store's two errors and the classification of DuckDB's exceptions into them.

Bad input (the file is not an acrolearn database, truncated, corrupt, of another DuckDB
version) is :class:`StoreInputError` (exit code 2); a fault of the moment (a lock held by
another process, a full disk, no memory) is :class:`StoreRuntimeError` (exit code 1).
"""

from __future__ import annotations

from pathlib import Path


class StoreInputError(ValueError):
    """The file given is not an acrolearn database (bad input: exit code 2)."""


class StoreRuntimeError(RuntimeError):
    """The database cannot be used now: locked by another process, disk full (exit code 1)."""


def _first_line(e: BaseException) -> str:
    msg = str(e).strip()
    return msg.splitlines()[0] if msg else type(e).__name__


def classify(e: BaseException, path: Path) -> BaseException:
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
