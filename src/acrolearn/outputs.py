"""Writing output folders and files without ever losing what acrolearn did not write.

Every command that writes a folder (``train --out``, ``report --out``, ``study export
--parquet``, ...) goes through :func:`staged_output`:

1. :func:`check_target` runs before any work.  The place must be writable (a folder is
   made there and removed at once), and the target may be missing, an empty
   folder, or a folder that acrolearn wrote: it holds acrolearn's manifest
   (:data:`MANIFEST`) and nothing the manifest does not list.  Anything else is refused
   with :class:`OutputError` (bad input, exit 2) and left untouched, and so are ``.``, a
   parent of the working directory, the home folder, the file system's root and a
   folder that holds a file the command reads or writes (``--db``).  Replacing a folder
   of acrolearn's needs ``overwrite=True``.
2. The command writes into a staging folder ``.NAME.stage-XXXX`` beside the target.
3. On success the manifest (files, acrolearn version and commit, the command, the
   config) is written, permissions are set from the umask (a staging folder starts as
   0700), the target is checked again and the staging folder is renamed into place.  An
   earlier folder of acrolearn's is first renamed aside and removed only after the new
   one is in place.
4. On any exception, Ctrl-C and SIGTERM included, the staging folder is removed and the
   exception propagates: nothing is half-written.

:func:`write_file_atomic` does the same for one file (``export --c``).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

__all__ = [
    "MANIFEST",
    "MANIFEST_FORMAT",
    "OutputError",
    "check_target",
    "check_writable",
    "claim_folder",
    "commit_stage",
    "read_manifest",
    "staged_output",
    "update_manifest",
    "write_file_atomic",
    "write_manifest",
]

MANIFEST = ".acrolearn-manifest.json"
MANIFEST_FORMAT = "acrolearn-output/1"


class OutputError(ValueError):
    """An output location cannot be used (bad input: exit code 2).  Nothing was written."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _forbidden(path: Path) -> str | None:
    """Why ``path`` (resolved) may never be replaced as a whole, or None."""
    cwd = Path.cwd().resolve()
    if path == cwd:
        return "is the working directory"
    if path in cwd.parents:
        return "is a parent of the working directory"
    home = Path.home().resolve()
    if path == home:
        return "is the home folder"
    if path == Path(path.anchor):
        return "is the file system's root"
    return None


def _check_text(out, option: str):
    """An empty path, or one that starts with a ``~`` the shell did not expand (it was quoted),
    is refused: the second would make a folder named ``~`` here, a trap for a later ``rm -r ~``."""
    text = str(out)
    if not text.strip():
        raise OutputError(f"{option}: must be a folder name, got an empty string")
    if text.startswith("~"):
        raise OutputError(f"{option}: {text!r} starts with '~', which the shell did not expand (it was quoted); "
                          f"write the path out, e.g. $HOME/{text[1:].lstrip('/') or 'NAME'}")


def _usable(out, option: str) -> tuple[Path, Path]:
    """``(out, resolved)`` of a path that may hold an output at all (not empty, not a quoted
    ``~``, not ``.``, a parent of it, the home folder or the root)."""
    _check_text(out, option)
    out = Path(out)
    target = out.resolve()
    why = _forbidden(target)
    if why:
        raise OutputError(f"{option}: {out} {why}; choose a new folder, e.g. {option} runs/NAME")
    return out, target


def read_manifest(folder: Path) -> dict | None:
    """The manifest of a folder acrolearn wrote, or None (no manifest, or not readable as one)."""
    p = Path(folder) / MANIFEST
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(d, dict) or d.get("format") != MANIFEST_FORMAT or not isinstance(d.get("files"), list):
        return None
    return d


def _listing(folder: Path) -> set[str]:
    """Every file and folder below ``folder``, as POSIX paths relative to it."""
    out = set()
    for root, dirs, files in os.walk(folder):
        rel = Path(root).relative_to(folder)
        for n in dirs + files:
            out.add((rel / n).as_posix())
    return out


def _foreign(folder: Path, manifest: dict) -> list[str]:
    """Entries of ``folder`` that its manifest does not list (folders of listed files are allowed)."""
    listed = {str(f) for f in manifest["files"]} | {MANIFEST}
    allowed = set(listed)
    for f in listed:
        allowed.update(p.as_posix() for p in Path(f).parents if p != Path("."))
    return sorted(_listing(folder) - allowed)


def check_writable(folder: Path, option: str):
    """Refuse, before any work, a place where the staging folder cannot be made (a read-only folder or
    file system, /proc): a folder is made there and removed at once (a permission test alone passes
    for root).  The staging folder is made in ``folder`` or in a new folder below it."""
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".acrolearn-check-", dir=folder))
    except OSError as e:
        raise OutputError(f"{option}: cannot write to {folder} ({e.strerror or e})") from None


def check_target(out: Path, *, option: str = "--out", overwrite: bool = False,
                 protect: Iterable[Path | str | None] = ()) -> Path:
    """Check, before any work, that ``out`` may receive a new folder; returns it resolved.

    ``protect``: files the command reads or writes (``--db``); ``out`` may not hold one.
    Raises :class:`OutputError` naming ``option`` and what is allowed.
    """
    out, target = _usable(out, option)
    for p in protect:
        if p is None:
            continue
        pr = Path(p).resolve()
        if pr == target or target in pr.parents:
            raise OutputError(f"{option}: {out} holds {p}, which this command uses; choose a folder beside it")
    for parent in target.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{option}: {out}: {parent} is a file, not a folder")
            check_writable(parent, option)
            break
    if not out.exists():
        if out.is_symlink():
            raise OutputError(f"{option}: {out} is a dangling symbolic link")
        return target
    if not out.is_dir():
        raise OutputError(f"{option}: {out} exists and is not a folder; choose a new folder")
    try:
        entries = list(out.iterdir())
    except OSError as e:
        raise OutputError(f"{option}: cannot read {out} ({e.strerror or e})") from None
    if not entries:
        return target
    manifest = read_manifest(out)
    if manifest is None:
        raise OutputError(f"{option}: {out} is not empty and was not written by acrolearn (it has no {MANIFEST}); "
                          f"choose a new or empty folder")
    foreign = _foreign(out, manifest)
    if foreign:
        raise OutputError(f"{option}: {out} holds {foreign[0]!r}, which acrolearn did not write; "
                          f"choose a new or empty folder")
    if not overwrite:
        raise OutputError(f"{option}: {out} holds an earlier `acrolearn {manifest.get('command', '?')}` output; "
                          f"pass --overwrite to replace it, or choose a new folder")
    return target


def _manifest(folder: Path, command: str, config_toml: str | None, extra: dict | None) -> dict:
    from acrolearn.provenance import provenance

    files = sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*")
                   if p.is_file() and p.name != MANIFEST)
    return {"format": MANIFEST_FORMAT, "command": command, **provenance(),
            "created_at": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "files": files, **({"config_toml": config_toml} if config_toml is not None else {}),
            **(extra or {})}


def write_manifest(folder: Path, command: str, config_toml: str | None = None, extra: dict | None = None) -> dict:
    """Write (atomically) the manifest of ``folder``: every file in it, provenance, command, config."""
    folder = Path(folder)
    m = _manifest(folder, command, config_toml, extra)
    write_file_atomic(folder / MANIFEST, json.dumps(m, indent=1) + "\n", fsync=True)
    return m


def update_manifest(folder: Path) -> dict:
    """Re-list the files of a live folder (``rig learn``), keeping the rest of its manifest."""
    folder = Path(folder)
    m = read_manifest(folder) or {}
    rest = {k: v for k, v in m.items() if k not in ("format", "files", "created_at", "acrolearn_version",
                                                      "git_commit", "command", "config_toml")}
    return write_manifest(folder, m.get("command", "?"), m.get("config_toml"), rest)


def _set_permissions(folder: Path):
    mask = _umask()
    for root, _dirs, files in os.walk(folder):
        os.chmod(root, 0o777 & ~mask)
        for f in files:
            os.chmod(os.path.join(root, f), 0o666 & ~mask)


def _remove(path: Path):
    shutil.rmtree(path, ignore_errors=True)


@contextlib.contextmanager
def staged_output(out: Path | str, command: str, *, overwrite: bool = False, option: str = "--out",
                  protect: Iterable[Path | str | None] = (), config_toml: str | None = None,
                  extra: dict | None = None, checked: bool = False, state: dict | None = None) -> Iterator[Path]:
    """Yield a staging folder for ``out``; move it into place when the block succeeds.

    With ``checked=False`` the target is checked first (:func:`check_target`), so call
    this before any long work, or call :func:`check_target` early and pass ``checked=True``
    (it is checked again just before the move in either case).  ``state`` (a dict), if
    given, gets ``state["written"] = True`` once the new folder is in place, so that a
    caller interrupted at the very end can say truthfully whether ``out`` was written.
    """
    out = Path(out)
    protect = list(protect)
    if not checked:
        check_target(out, option=option, overwrite=overwrite, protect=protect)
    target = out.resolve()
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{target.name}.stage-", dir=target.parent))
    except OSError as e:
        raise OutputError(f"{option}: cannot write to {target.parent} ({e.strerror or e})") from None
    try:
        yield stage
        commit_stage(stage, out, command, overwrite=overwrite, option=option, protect=protect,
                     config_toml=config_toml, extra=extra)
        if state is not None:
            state["written"] = True
    except BaseException:
        if state is not None and not stage.exists() and read_manifest(target) is not None:
            state["written"] = True  # interrupted after the rename: the new folder is in place
        _remove(stage)
        raise


def _move_into_place(stage: Path, target: Path):
    if target.exists() and any(target.iterdir()):
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
        try:
            os.replace(target, old / "x")
        except BaseException:
            _remove(old)
            raise
        try:
            os.replace(stage, target)
        except BaseException:
            os.replace(old / "x", target)  # put the earlier output back
            _remove(old)
            raise
        try:
            _remove(old)
        except BaseException:  # Ctrl-C while removing the earlier output: finish removing it
            _remove(old)
            raise
    else:
        os.replace(stage, target)  # over a missing or empty folder


def commit_stage(stage: Path | str, out: Path | str, command: str, *, overwrite: bool = False,
                 option: str = "--out", protect: Iterable[Path | str | None] = (),
                 config_toml: str | None = None, extra: dict | None = None) -> None:
    """Move a staging folder that the caller keeps to resume (``reproduce experiment``'s
    ``.NAME.partial``) into place, as :func:`staged_output` does on success: manifest,
    permissions, the target checked again, the move.  The stage is left as it is on failure."""
    stage = Path(stage)
    write_manifest(stage, command, config_toml, extra)
    _set_permissions(stage)
    check_target(out, option=option, overwrite=overwrite, protect=protect)  # unchanged meanwhile?
    _move_into_place(stage, Path(out).resolve())


def claim_folder(out: Path | str, command: str, settings: dict, option: str = "--out") -> bool:
    """A folder that a command writes in place and resumes (``rig learn``).

    A new or empty folder is claimed (its manifest names ``command`` and ``settings``);
    a folder whose manifest names the same command and settings is resumed.  Anything
    else raises :class:`OutputError`.  Returns True when resuming.
    """
    out, target = _usable(out, option)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{option}: {out} exists and is not a folder; choose a new folder")
    if out.exists() and any(out.iterdir()):
        m = read_manifest(out)
        if m is None:
            raise OutputError(f"{option}: {out} is not empty and was not written by acrolearn; "
                              f"choose a new or empty folder")
        if m.get("command") != command:
            raise OutputError(f"{option}: {out} holds an `acrolearn {m.get('command')}` output, "
                              f"not `acrolearn {command}`; choose a new folder")
        if m.get("settings") != settings:
            keys = sorted(set(m.get("settings") or {}) | set(settings))
            diff = [k for k in keys if (m.get("settings") or {}).get(k) != settings.get(k)]
            raise OutputError(f"{option}: {out} was written by `acrolearn {command}` with other settings "
                              f"({', '.join(diff[:3]) or 'settings'} differ); choose a new folder to start afresh")
        foreign = _foreign(out, m)
        if foreign:
            raise OutputError(f"{option}: {out} holds {foreign[0]!r}, which acrolearn did not write; "
                              f"choose a new folder")
        return True
    try:
        out.mkdir(parents=True, exist_ok=True)
        write_manifest(out, command, extra={"settings": settings})
    except NotADirectoryError:
        raise OutputError(f"{option}: {out}: a parent of it is a file, not a folder") from None
    return False


def write_file_atomic(path: Path | str, data: str | bytes, *, fsync: bool = True) -> None:
    """Write ``data`` to a temporary file beside ``path``, then rename it over ``path``.

    A failure (disk full, file-size limit, Ctrl-C) leaves ``path`` as it was and no
    temporary file behind; the OSError propagates.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.resolve().parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode("utf-8") if isinstance(data, str) else data)
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
