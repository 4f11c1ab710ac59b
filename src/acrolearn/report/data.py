"""The report's inputs as plain data: a results database or one ``train --out`` folder.

Nothing here draws or writes HTML: :class:`ConfigData` holds the arrays the report draws for
one configuration, :func:`experiment_data` the ``experiments`` table per configuration, and
:func:`robustness_results` the ``robustness`` rows in the shape :mod:`acrolearn.experiments.robustness`
draws.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from acrolearn.analysis.curves import final_lc30
from acrolearn.config.schema import SECTIONS, Config, ConfigError
from acrolearn.learning.kernel import REC_FIELDS

__all__ = ["ReportInputError", "ConfigData", "db_config_data", "run_dir_data", "experiment_data",
           "general_data", "robustness_results", "n_states_of", "EXP_FIELDS"]


class ReportInputError(ValueError):
    """The report's input cannot be used (bad input: exit code 2)."""


@dataclass
class ConfigData:
    """Everything the report draws for one configuration."""

    label: str
    cfg: Config
    config_id: str
    lc: np.ndarray  # runs x episodes
    energy: np.ndarray  # runs x episodes, mean h per episode
    exits: np.ndarray  # runs x episodes
    run_ids: list[int]
    recordings: callable = field(repr=False, default=None)  # run -> {episode: array}
    values: callable = field(repr=False, default=None)  # run -> v

    @property
    def finals(self) -> np.ndarray:
        return np.array([final_lc30(x) for x in self.lc]) if self.lc.size else np.zeros(0)

    @property
    def best_run(self) -> int | None:
        if not self.lc.size:
            return None
        return self.run_ids[int(np.argmax(self.finals))]


def n_states_of(cfg: Config) -> int:
    from acrolearn.mdp.encoding import encoded_states

    return int(encoded_states(cfg))


# ----------------------------------------------------------------------------- a database
def db_config_data(store, label: str, cid: str, runs_planned: int | None = None) -> ConfigData:
    cfg = store.config(cid)
    run_ids = store.run_ids(cid, runs_planned)
    lc = store.episode_matrix(cid, "mean_reward", run_ids)
    en = store.episode_matrix(cid, "mean_energy", run_ids)
    ex = store.episode_matrix(cid, "grid_exits", run_ids)

    def recs(run):
        return {e: store.trajectory(cid, run, e) for e in store.recorded_episodes(cid, run)}

    def vals(run):
        return store.value_function(cid, run)[0]

    return ConfigData(label, cfg, cid, lc, en, ex, run_ids, recs, vals)


def general_data(store, studies: list[dict]) -> dict[tuple[str, str], ConfigData]:
    """(label, actuator) -> data of every configuration of study ``general`` that has episodes."""
    data: dict[tuple[str, str], ConfigData] = {}
    for s in studies:
        for label, cid in store.study_members("general", s["actuator"]):
            d = db_config_data(store, label, cid, s["runs_planned"])
            if d.lc.size:
                data[(label, s["actuator"])] = d
    return data


def robustness_results(rows) -> dict:
    """The ``robustness`` table's rows as :func:`acrolearn.experiments.robustness.figures` takes them: mean
    and σ of the score over start seeds per controller, perturbation and level."""
    from acrolearn.experiments.robustness import PERTURBATIONS

    res = {"scores": {}, "std": {}, "last_seconds": rows[0][6], "perturbations": {}}
    acc: dict = {}
    for ctrl, pert, _level, name, _seed, score, _ in rows:
        acc.setdefault((ctrl, pert, name), []).append(score)
        if pert in PERTURBATIONS:
            res["perturbations"][pert] = PERTURBATIONS[pert]
    for (ctrl, pert, name), vals in acc.items():
        res["scores"].setdefault(ctrl, {}).setdefault(pert, {})[name] = float(np.mean(vals))
        res["std"].setdefault(ctrl, {}).setdefault(pert, {})[name] = float(np.std(vals))
    return res


# the fields of the experiments table that the report draws
EXP_FIELDS = ("swingup_reward", "hold_reward", "hold_energy", "mean_energy")


def experiment_data(store) -> dict[str, dict]:
    """The ``experiments`` table (``acrolearn reproduce experiment --db``) grouped per configuration.

    Returns label -> {experiment, config_id, cfg, episodes, runs, swingup_s, hold_s, and one
    (runs x episodes) array per field of ``EXP_FIELDS``}; the label is the experiment's name
    (with the config_id's start when one experiment was stored under several configs).  Empty
    when the table is missing or has no rows.
    """
    if not store.has_table("experiments"):
        return {}
    rows = store.con.execute(
        "SELECT experiment, config_id, run, episode, swingup_end_s, hold_end_s, " + ", ".join(EXP_FIELDS) +
        " FROM experiments ORDER BY experiment, config_id, run, episode").fetchall()
    groups: dict[tuple[str, str], list] = {}
    for r in rows:
        groups.setdefault((r[0], r[1]), []).append(r)
    names = [n for n, _ in groups]
    out = {}
    for (name, cid), rr in groups.items():
        label = name if names.count(name) == 1 else f"{name} ({cid[:8]})"
        eps = sorted({r[3] for r in rr})
        runs = sorted({r[2] for r in rr})
        ei = {e: j for j, e in enumerate(eps)}
        ri = {x: i for i, x in enumerate(runs)}
        d = {"experiment": name, "config_id": cid, "episodes": np.array(eps), "runs": runs,
             "swingup_s": (0.0, float(rr[0][4])), "hold_s": (float(rr[0][4]), float(rr[0][5]))}
        for k, f in enumerate(EXP_FIELDS):
            a = np.full((len(runs), len(eps)), np.nan)
            for r in rr:
                if r[6 + k] is not None:
                    a[ri[r[2]], ei[r[3]]] = r[6 + k]
            d[f] = a
        try:
            d["cfg"] = store.config(cid)
        except KeyError:
            d["cfg"] = None
        out[label] = d
    return out


# ----------------------------------------------------------------------------- a training folder
_METRIC_COLUMNS = ("mean_reward", "mean_energy", "grid_exits")  # of metrics.parquet, per run and episode


def run_dir_data(run_dir: Path) -> ConfigData:
    """A ``train --out`` folder: config.toml, metrics.parquet, trajectories.parquet, models/."""
    import pyarrow.parquet as pq

    from acrolearn.learning.modelfile import load_model
    from acrolearn.store import config_id

    run_dir = Path(run_dir)
    need = [run_dir / "config.toml", run_dir / "metrics.parquet"]
    for p in need:
        if not p.is_file():
            raise ReportInputError(f"--run: {run_dir} is not an acrolearn training folder (missing {p.name})")
    try:
        text = need[0].read_text()
        cfg = Config.from_toml(text)
        if not set(tomllib.loads(text)) & set(SECTIONS):  # empty: the default config would be reported
            raise ValueError(f"{need[0].name} holds no configuration (none of the tables {', '.join(SECTIONS)})")
        m = pq.read_table(need[1]).to_pydict()
        if lacks := sorted({"run", "episode", *_METRIC_COLUMNS} - set(m)):
            raise ValueError(f"{need[1].name} lacks the columns {lacks}")
        if not m["run"]:
            raise ValueError(f"{need[1].name} has no rows")
        if not all(isinstance(r, int) for r in m["run"]) or not all(
                isinstance(e, int) and 1 <= e <= cfg.run.episodes for e in m["episode"]):
            raise ValueError(f"{need[1].name}: every run must be an integer and every episode one of "
                             f"1..{cfg.run.episodes} (run.episodes of its config.toml)")
    except Exception as e:
        raise ReportInputError(f"--run: cannot read {run_dir} ({str(e).splitlines()[0]})") from None
    runs = sorted(set(m["run"]))
    n_ep = max(m["episode"])

    def mat(col):
        out = np.full((len(runs), n_ep), np.nan)
        idx = {r: i for i, r in enumerate(runs)}
        for r, e, v in zip(m["run"], m["episode"], m[col], strict=True):
            out[idx[r], e - 1] = v
        return out

    traj = {}
    tp = run_dir / "trajectories.parquet"
    if tp.is_file():
        try:
            t = pq.read_table(tp).to_pydict()
            if t.get("run") and not set(REC_FIELDS) <= set(t):
                raise ValueError(f"{tp.name} lacks the columns {sorted(set(REC_FIELDS) - set(t))}")
        except Exception as e:  # truncated, not Parquet, other columns: bad input, one line
            raise ReportInputError(f"--run: cannot read {tp} ({str(e).splitlines()[0]})") from None
        if t.get("run"):
            cols = np.column_stack([np.asarray(t[k], dtype=float) for k in REC_FIELDS])
            run_a = np.asarray(t["run"])
            ep_a = np.asarray(t["episode"])
            for r in set(t["run"]):
                traj[r] = {int(e): cols[(run_a == r) & (ep_a == e)] for e in sorted(set(ep_a[run_a == r]))}

    def vals(run):
        p = run_dir / "models" / f"run-{run:03d}.npz"
        if not p.is_file():
            return None
        try:  # the folder's own config: a model of another training gave a figure of other states
            return load_model(p, expect=cfg)[0].v
        except ConfigError as e:
            raise ReportInputError(f"--run: {str(e).removeprefix('policy: ')}") from None

    return ConfigData(cfg.name, cfg, config_id(cfg), *(mat(c) for c in _METRIC_COLUMNS),
                      runs, lambda run: traj.get(run, {}), vals)
