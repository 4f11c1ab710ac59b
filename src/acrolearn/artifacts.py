"""Plain, standard artifacts of a training: TOML config, Parquet metrics, npz models.

Every artifact records the acrolearn version, the git commit and the config it came
from.  A training's output folder is written into a staging folder beside it and
renamed into place when complete (:func:`acrolearn.outputs.staged_output`), so an
interrupted or failed write leaves nothing half-written.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import outputs as _outputs
from .config import Config, ConfigError
from .encoder import n_states as encoded_states
from .engine import EPISODE_COLUMNS, REC_FIELDS, RunResult
from .learner import TabularModel
from .provenance import provenance

MODEL_FORMAT = "acrolearn-tabular-model/1"


OutputError = _outputs.OutputError  # an output location cannot be used (bad input: exit code 2)


def config_toml_with_provenance(cfg: Config) -> str:
    import tomli_w

    d = {"provenance": provenance(), **cfg.to_dict()}
    return tomli_w.dumps(d)


def finish_out(stage: Path, out: Path, command: str = "?"):
    """Move a complete staging folder into place (for callers not yet on
    :func:`acrolearn.outputs.staged_output`).

    ``out`` is replaced only when it is missing, empty or a folder that acrolearn wrote
    (see :func:`acrolearn.outputs.check_target`); anything else raises
    :class:`OutputError` and is left untouched.  The staging folder gets a manifest and
    normal permissions first.
    """
    out = Path(out)
    _outputs.check_target(out, overwrite=True)
    _outputs.write_manifest(stage, command)
    _outputs._set_permissions(stage)
    _outputs._move_into_place(Path(stage), out.resolve())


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


def load_model(path: Path, expect: Config | None = None) -> tuple[TabularModel, Config, dict]:
    """Read a model file; with ``expect``, refuse one whose grid or action set differs."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta_json"]))
            cfg = Config.from_toml(str(z["config_toml"]))
            arrs = {k: z[k] for k in ("succ", "cnt", "nk", "nsa", "rsum", "v", "policy")}
    except (OSError, KeyError, ValueError) as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(f"policy: {path} is not an acrolearn model file ({e})") from None
    if meta.get("format") != MODEL_FORMAT:
        raise ConfigError(f"policy: {path} has format {meta.get('format')!r}, expected {MODEL_FORMAT!r}")
    if expect is not None:
        want = model_meta(expect)
        for k in ("n_theta", "n_thetad", "dtheta_deg", "dthetad", "thetad_max", "actions", "elbow_cells",
                  "elbow_memory", "hold_steps", "n_states"):
            if want[k] != meta.get(k, _MODEL_META_DEFAULTS.get(k)):
                raise ConfigError(f"policy: {path} was learned with {k} = {meta[k]!r}, but the config has {want[k]!r}")
    model = TabularModel.from_arrays(meta["n_states"], len(meta["actions"]), arrs)
    return model, cfg, meta


def write_parquet(path: Path, columns: dict[str, np.ndarray], cfg: Config):
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({k: np.asarray(v) for k, v in columns.items()})
    meta = {**provenance(), "config_toml": cfg.to_toml()}
    table = table.replace_schema_metadata({k.encode(): str(v).encode() for k, v in meta.items()})
    pq.write_table(table, path)


def episode_table(results: list[RunResult]) -> dict[str, np.ndarray]:
    cols: dict[str, list] = {"run": [], "seed": []}
    for k in EPISODE_COLUMNS:
        cols[k] = []
    for r in results:
        n = len(r.episodes["episode"])
        cols["run"].append(np.full(n, r.run, dtype=np.int64))
        cols["seed"].append(np.full(n, r.seed, dtype=np.int64))
        for k in EPISODE_COLUMNS:
            cols[k].append(r.episodes[k])
    out = {k: np.concatenate(v) for k, v in cols.items()}
    for k in ("episode", "grid_exits", "explored", "pi_iterations"):
        out[k] = out[k].astype(np.int64)
    return out


def trajectory_table(results: list[RunResult]) -> dict[str, np.ndarray]:
    cols: dict[str, list] = {"run": [], "episode": [], **{k: [] for k in REC_FIELDS}}
    for r in results:
        for ep, rec in sorted(r.recordings.items()):
            cols["run"].append(np.full(len(rec), r.run, dtype=np.int64))
            cols["episode"].append(np.full(len(rec), ep, dtype=np.int64))
            for i, k in enumerate(REC_FIELDS):
                cols[k].append(rec[:, i])
    if not cols["run"]:
        return {k: np.zeros(0) for k in cols}
    return {k: np.concatenate(v) for k, v in cols.items()}


def write_run_dir(stage: Path, cfg: Config, results: list[RunResult], summary: dict):
    """Write config.toml, metrics.parquet, trajectories.parquet, models/*.npz, summary.json."""
    stage = Path(stage)
    (stage / "config.toml").write_text(config_toml_with_provenance(cfg))
    write_parquet(stage / "metrics.parquet", episode_table(results), cfg)
    write_parquet(stage / "trajectories.parquet", trajectory_table(results), cfg)
    (stage / "models").mkdir(exist_ok=True)
    for r in results:
        save_model(stage / "models" / f"run-{r.run:03d}.npz", r.model, cfg, {"run": r.run, "seed": r.seed})
    (stage / "summary.json").write_text(json.dumps({**provenance(), **summary}, indent=2) + "\n")
