"""The model file: a learned tabular model as npz (no pickle), with its config and provenance.

One format, ``acrolearn-tabular-model/1``: the model's arrays (successors, counts, rewards,
values, policy), the config as TOML and a JSON meta block (the grid, the actions, the
state encoder, acrolearn's version and commit).  :func:`save_model` writes it and
:func:`load_model` reads it back (``allow_pickle=False``) after checking every array's
shape and type from the headers, before anything is read into memory.  Training folders
(:mod:`acrolearn.store.artifacts`), the rig's runtime and the controllers
(:meth:`acrolearn.control.tabular.TabularPolicy.from_file`) all use this module.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from acrolearn.config.errors import ConfigError, require_name
from acrolearn.config.schema import Config
from acrolearn.learning.model import TabularModel
from acrolearn.mdp.encoding import encoded_states
from acrolearn.provenance import provenance

MODEL_FORMAT = "acrolearn-tabular-model/1"


def model_meta(cfg: Config) -> dict:
    g = cfg.grid
    return {
        "format": MODEL_FORMAT,
        "n_states": encoded_states(cfg),
        "n_theta": g.n_theta,
        "n_thetad": g.n_thetad,
        "dtheta_deg": g.dtheta_deg,
        "dthetad": g.dthetad,
        "thetad_max": g.thetad_max,
        "actions": list(cfg.actuator.actions),
        "elbow_cells": cfg.learner.elbow_cells,
        "elbow_memory": cfg.learner.elbow_memory,
        "hold_steps": cfg.learner.hold_steps,
    }


# encoder fields of model files written before the general learner existed
_MODEL_META_DEFAULTS = {"elbow_cells": 1, "elbow_memory": "none", "hold_steps": 1}


def save_model(path: Path, model: TabularModel, cfg: Config, extra: dict | None = None):
    """Write a model as npz (no pickle): counts, values, policy, grid, actions, config."""
    meta = {**model_meta(cfg), **provenance(), **(extra or {})}
    arrays = dict(model.arrays())
    np.savez_compressed(
        path,
        meta_json=np.array(json.dumps(meta)),
        config_toml=np.array(cfg.to_toml()),
        **arrays,
    )


_MODEL_ARRAYS = ("succ", "cnt", "nk", "nsa", "rsum", "v", "policy")
_MAX_TEXT_BYTES = 16 * 2**20  # meta_json, config_toml


def _npz_headers(zf) -> dict[str, tuple[tuple, np.dtype]]:
    """Shape and dtype of every array of an npz, read from the headers only (nothing allocated)."""
    out = {}
    for info in zf.infolist():
        if not info.filename.endswith(".npy"):
            continue
        with zf.open(info) as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(f)
            else:
                shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        out[info.filename[:-4]] = (shape, dtype)
    return out


def _read_member(zf, name: str) -> np.ndarray:
    with zf.open(name + ".npy") as f:
        return np.lib.format.read_array(f, allow_pickle=False)


def load_model(path: Path, expect: Config | None = None) -> tuple[TabularModel, Config, dict]:
    """Read a model file; with ``expect``, refuse one whose grid or action set differs.

    Anything wrong with the file (not a zip, truncated, an array missing or of the wrong
    shape or type, sizes that disagree with its config, action indices or successors out
    of range, negative counts) raises :class:`ConfigError` naming the file; the sizes are
    checked from the array headers before anything is read into memory.
    """
    import zipfile
    import zlib

    require_name(path, "policy", "a file name (MODEL.npz)")
    path = Path(path)

    def bad(msg):
        raise ConfigError(f"policy: {path} is not a usable acrolearn model file ({msg})")

    if path.is_dir():
        bad("it is a directory")
    try:
        with zipfile.ZipFile(path) as zf:
            heads = _npz_headers(zf)
            for k in ("meta_json", "config_toml", *_MODEL_ARRAYS):
                if k not in heads:
                    bad(f"no array {k!r}")
            for k in ("meta_json", "config_toml"):
                shape, dt = heads[k]
                if shape != () or dt.kind != "U" or dt.itemsize > _MAX_TEXT_BYTES:
                    bad(f"{k} must be one text string, got shape {shape} dtype {dt}")
            meta = json.loads(str(_read_member(zf, "meta_json")))
            if not isinstance(meta, dict):
                bad("meta_json is not a JSON object")
            try:
                cfg = Config.from_toml(str(_read_member(zf, "config_toml")))
            except ConfigError as e:
                bad(f"its config is not valid: {e}")
            ns, na = encoded_states(cfg), len(cfg.actuator.actions)
            _check_heads(heads, ns, na, bad)
            arrs = {k: _read_member(zf, k) for k in _MODEL_ARRAYS}
    except ConfigError:
        raise
    except FileNotFoundError:
        raise ConfigError(f"policy: {path} does not exist") from None
    except (OSError, zipfile.BadZipFile, zlib.error, EOFError, KeyError, IndexError, ValueError, TypeError,
            UnicodeError, NotImplementedError, RuntimeError) as e:
        bad(f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else 'unreadable'}")
    if meta.get("format") != MODEL_FORMAT:
        raise ConfigError(f"policy: {path} has format {meta.get('format')!r}, expected {MODEL_FORMAT!r}")
    own = model_meta(cfg)
    for k in ("n_states", "actions"):
        if meta.get(k) != own[k]:
            bad(f"meta_json says {k} = {meta.get(k)!r}, its config gives {own[k]!r}")
    _check_values(arrs, ns, na, bad)
    if expect is not None:
        want = model_meta(expect)
        for k in ("n_theta", "n_thetad", "dtheta_deg", "dthetad", "thetad_max", "actions", "elbow_cells",
                  "elbow_memory", "hold_steps", "n_states"):
            have = meta.get(k, _MODEL_META_DEFAULTS.get(k))
            if want[k] != have:
                raise ConfigError(f"policy: {path} was learned with {k} = {have!r}, but the config has {want[k]!r}")
    model = TabularModel.from_arrays(ns, na, arrs)
    return model, cfg, meta


def _check_heads(heads, ns: int, na: int, bad):
    """Shapes and dtypes of the model arrays for ``ns`` states and ``na`` actions."""
    nsa = ns * na
    shape, _ = heads["succ"]
    slots = shape[1] if len(shape) == 2 else -1
    if slots < 1 or slots > 1 << 20:
        bad(f"succ must have shape ({nsa}, slots), got {shape}")
    # cnt and nsa are float weights where the counts forget (learner.forget_episodes)
    want = {"succ": ((nsa, slots), "iu"), "cnt": ((nsa, slots), "iuf"), "nk": ((nsa,), "iu"), "nsa": ((nsa,), "iuf"),
            "rsum": ((nsa,), "f"), "v": ((ns,), "f"), "policy": ((ns,), "iu")}
    for k, (shp, kinds) in want.items():
        shape, dt = heads[k]
        if tuple(shape) != shp or dt.kind not in kinds or dt.itemsize > 8:
            what = "float" if kinds == "f" else "count" if "f" in kinds else "integer"
            bad(f"{k} must be a {what} array of shape {shp} for {ns} states x "
                f"{na} actions, got {dt} {tuple(shape)}")


def _check_values(arrs, ns: int, na: int, bad):
    slots = arrs["succ"].shape[1]
    pol = arrs["policy"]
    if pol.size and (pol.min() < 0 or pol.max() >= na):
        bad(f"policy holds action index {int(pol.min() if pol.min() < 0 else pol.max())}; allowed 0..{na - 1}")
    succ = arrs["succ"]
    if succ.size and (succ.min() < -1 or succ.max() >= ns):
        bad(f"succ holds state {int(succ.min() if succ.min() < -1 else succ.max())}; allowed -1..{ns - 1}")
    for k in ("cnt", "nsa"):
        if arrs[k].size and arrs[k].min() < 0:
            bad(f"{k} holds a negative count")
    nk = arrs["nk"]
    if nk.size and (nk.min() < 0 or nk.max() > slots):
        bad(f"nk must lie in 0..{slots} (the successor slots)")
    for k in ("cnt", "nk", "succ", "nsa"):
        if arrs[k].dtype.kind in "iu" and arrs[k].size and arrs[k].max() > np.iinfo(
                np.int64 if k == "nsa" else np.int32).max:
            bad(f"{k} overflows its integer type")
    for k in ("rsum", "v") + tuple(k for k in ("cnt", "nsa") if arrs[k].dtype.kind == "f"):
        if not np.all(np.isfinite(arrs[k])):
            bad(f"{k} holds a value that is not finite")
