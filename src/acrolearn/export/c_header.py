"""A learned policy as a C header, for a microcontroller without Python.

``acrolearn export --c policy.h MODEL.npz`` writes one self-contained C99 header: the
greedy action of every encoded state as a ``static const`` table, the grid's and the
encoder's constants as ``#define`` s, and ``static inline`` functions that map a
measurement to the same state and action as :class:`acrolearn.control.tabular.TabularPolicy`:

- ``<prefix>policy_action(theta, theta_d, u, m)``: one lookup (state in, action out);
- ``<prefix>controller_reset`` / ``<prefix>controller_step``: the whole policy as the
  simulator runs it, elbow memory and held decisions included;
- ``<prefix>elbow_setpoint(action, setpoint)``: the action's new elbow setpoint
  (``dynamics.actuators.apply_action``).

Exactness.  The C evaluates the same IEEE-754 double expressions in the same order as
``mdp.grid.wrap_angle``, ``mdp.grid.state_index``, ``mdp.encoding.encode``,
``mdp.encoding.memory_after`` and ``dynamics.actuators.apply_action``, with every constant
written as a hexadecimal float literal of the very double the Python uses (read from
``grid_array``, ``encoder_array`` and ``actuator_array``), so it finds the same cell on and
next to every cell boundary.
The one product that C compilers may fuse with a subtraction into an FMA (the wrap of
theta) goes through a ``volatile`` temporary.  The header refuses (``#error``) a compiler
whose ``double`` is not IEEE binary64 or that evaluates doubles in extended precision
(``FLT_EVAL_METHOD == 2``, the x87).  Where the Python raises (a non-finite theta or
theta_d) or has no meaning (theta beyond about 1e15 rad, a memory value out of range) the
C returns the terminal state, or memory 0, instead.

Pure Python: no numba, no compiler.  This module checks the paths, reads the model
(:func:`load_policy`) and writes the file (:func:`export_c`); the text is
:mod:`acrolearn.export.c_text`, the C source :mod:`acrolearn.export.c_template`.
"""

from __future__ import annotations

import hashlib
import os
import zipfile
import zlib
from pathlib import Path

import numpy as np

from acrolearn.config.errors import ConfigError, require_name
from acrolearn.config.schema import Config
from acrolearn.export.c_text import DEFAULT_PREFIX, MARKER, c_header, check_prefix
from acrolearn.learning.modelfile import load_model
from acrolearn.mdp.encoding import (
    encoded_states,
)
from acrolearn.outputs import check_writable, write_file_atomic

__all__ = ["DEFAULT_PREFIX", "c_header", "check_output", "check_prefix", "export_c", "load_policy",
           "written_by_export"]


# ----------------------------------------------------------------------------- checks
def check_output(path, field: str = "--c") -> Path:
    """The output file's path: its folder must exist and be writable, and it must not be a folder."""
    p = Path(path)
    require_name(path, field, "the path of a file to write, e.g. policy.h")
    if str(path) in (".", "..") or p.is_dir():
        raise ConfigError(f"{field}: {path} is a directory; give the path of a file to write, e.g. policy.h")
    parent = p.resolve().parent
    for q in (parent, *parent.parents):
        if q.exists():
            if not q.is_dir():
                raise ConfigError(f"{field}: {path}: {q} is a file, not a folder")
            break
    if not parent.is_dir():
        raise ConfigError(f"{field}: the folder {parent} does not exist; create it or choose another path")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{field}: cannot write to the folder {parent} (permission denied); choose another path")
    check_writable(parent, field)  # a read-only file system, /proc: the permission test passes for root
    return p


def written_by_export(path) -> bool:
    """Whether ``path`` is a regular file whose first line is that of a header export_c wrote."""
    p = Path(path)
    if not p.is_file():
        return False
    try:
        with open(p, "rb") as f:
            first = f.read(4096).split(b"\n", 1)[0].decode("utf-8")
    except (OSError, UnicodeDecodeError):
        return False
    return first.startswith("/* ") and MARKER in first


def load_policy(path) -> tuple[np.ndarray, Config, dict, str]:
    """Read MODEL.npz: ``(policy, config, meta, config_toml)``; ConfigError naming MODEL if unusable."""
    p = Path(path)
    what = "an acrolearn model file (MODEL.npz, e.g. runs/ico/models/run-000.npz from `acrolearn train --out`)"
    require_name(path, "MODEL", f"the name of {what}")
    if not p.exists():
        raise ConfigError(f"MODEL: {path} does not exist; expected {what}")
    if p.is_dir():
        raise ConfigError(f"MODEL: {path} is a directory; expected {what}")
    try:
        model, cfg, meta = load_model(p)
        with np.load(p, allow_pickle=False) as z:
            toml_text = str(z["config_toml"])
    except ConfigError as e:
        msg = str(e)
        if msg.startswith("policy: "):
            msg = msg[len("policy: "):]
        raise ConfigError(f"MODEL: {msg}") from None
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
        raise ConfigError(f"MODEL: {path} is not {what} ({type(e).__name__}: {e})") from None
    policy = np.asarray(model.policy)
    ns, na = encoded_states(cfg), len(cfg.actuator.actions)
    if policy.shape != (ns,) or not np.issubdtype(policy.dtype, np.integer):
        raise ConfigError(f"MODEL: {path} holds a policy of shape {policy.shape}, its config's state encoder has "
                          f"{ns} states")
    if policy.size and (policy.min() < 0 or policy.max() >= na):
        bad = int(policy.max() if policy.max() >= na else policy.min())
        raise ConfigError(f"MODEL: {path} holds action index {bad}; allowed 0..{na - 1} "
                          f"(actions {', '.join(cfg.actuator.actions)})")
    return policy.astype(np.int64), cfg, meta, toml_text


# ----------------------------------------------------------------------------- writing
def export_c(model, out, prefix: str = DEFAULT_PREFIX, overwrite: bool = False) -> dict:
    """Check everything, then write the header of ``model`` (MODEL.npz) to ``out``.

    Bad input raises ConfigError (naming the field) before anything is written; a failure
    while writing raises OSError and leaves nothing behind.  Returns a small summary.
    """
    check_prefix(prefix)
    out = check_output(out)
    if out.exists() and Path(model).exists() and out.resolve() == Path(model).resolve():
        raise ConfigError(f"--c: {out} is the model file itself; choose another path, e.g. policy.h")
    if out.exists() or out.is_symlink():
        if not written_by_export(out):
            raise ConfigError(f"--c: {out} exists and is not a header written by `acrolearn export --c`; "
                              f"it is left as it is: choose another path")
        if not overwrite:
            raise ConfigError(f"--c: {out} exists; pass --overwrite to replace it, or choose another path")
    policy, cfg, meta, toml_text = load_policy(model)
    sha = hashlib.sha256(Path(model).read_bytes()).hexdigest()
    text = c_header(policy, cfg, meta, prefix, source=str(model), config_toml=toml_text, source_sha256=sha,
                    out_name=out.name)
    write_file_atomic(out, text)
    return {"out": str(out), "model": str(model), "format": "c", "prefix": prefix, "n_states": int(policy.size),
            "n_actions": len(cfg.actuator.actions), "bytes": len(text.encode())}
