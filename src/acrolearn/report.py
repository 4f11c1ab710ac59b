"""A static HTML report (no server needed) of a results database or of one training folder.

``build_db_report(store, out)`` draws every figure of the paper's simulation study from the
database, tabulates final LC30 mean +- sigma per configuration, and checks each claim of
``claims.toml`` against the data (the verdict rule is stated on the page).
``build_run_report(run_dir, out)`` does the same for one ``acrolearn train --out`` folder.
Figures are PNG (shown) and SVG (linked) with provenance metadata; the page records the
acrolearn version, the git commit and the configuration of everything on it.
"""

from __future__ import annotations

import datetime as _dt
import html
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import outputs, plots
from .analysis import final_lc30
from .config import Config
from .engine import REC_FIELDS
from .provenance import provenance

_E = REC_FIELDS.index("energy")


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


# ----------------------------------------------------------------------------- data sources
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


def run_dir_data(run_dir: Path) -> ConfigData:
    """A ``train --out`` folder: config.toml, metrics.parquet, trajectories.parquet, models/."""
    import pyarrow.parquet as pq

    from .artifacts import load_model
    from .store import config_id

    run_dir = Path(run_dir)
    need = [run_dir / "config.toml", run_dir / "metrics.parquet"]
    for p in need:
        if not p.is_file():
            raise ReportInputError(f"--run: {run_dir} is not an acrolearn training folder (missing {p.name})")
    try:
        cfg = Config.from_toml(need[0].read_text())
        m = pq.read_table(need[1]).to_pydict()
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
        t = pq.read_table(tp).to_pydict()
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
        return load_model(p)[0].v

    return ConfigData(cfg.name, cfg, config_id(cfg), mat("mean_reward"), mat("mean_energy"), mat("grid_exits"),
                      runs, lambda run: traj.get(run, {}), vals)


# ----------------------------------------------------------------------------- figures
def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "-", s).strip("-").lower()


class _Figures:
    def __init__(self, out: Path, source: str):
        self.dir = out / "figures"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.source = source
        self.items: list[tuple[str, str, str]] = []

    def save(self, fig, name: str, caption: str, meta: dict) -> str:
        """Queue a figure (written by :meth:`flush`); returns its HTML."""
        base = self.dir / _slug(name)
        self.items.append((fig, base, {"title": caption, "source": self.source, **meta}))
        return self._html(base.name, caption)

    def flush(self, workers: int | None = None):
        """Write every queued figure (PNG + SVG), on several processes when there are many."""
        from ._parallel import parallel_map, resolve_workers

        jobs, self.items = self.items, []
        if resolve_workers(workers) <= 1 or len(jobs) < 8:
            for job in jobs:
                _save_job(job)
            return
        import pickle

        parallel_map(_save_blob, [pickle.dumps(j) for j in jobs], workers, chunksize=1)

    @staticmethod
    def _html(stem: str, caption: str) -> str:
        c = html.escape(caption)
        return (f'<figure><img src="figures/{stem}.png" alt="{c}" loading="lazy">'
                f'<figcaption>{c} <a href="figures/{stem}.svg">SVG</a></figcaption></figure>')


def _save_job(job):
    fig, base, meta = job
    plots.save_figure(fig, base, meta)


def _save_blob(blob: bytes):
    import pickle

    _save_job(pickle.loads(blob))


def config_figures(figs: _Figures, d: ConfigData, prefix: str, paper_name: str | None = None) -> list[str]:
    """The paper's ICO figures for one configuration: energy in episodes 1/100/last, the
    value function, the mean energy over runs, the best run's LC with its LC30."""
    out = []
    if not d.lc.size:
        return out
    cfg = d.cfg
    meta = {"config": d.label, "config_id": d.config_id, "config_toml": cfg.to_toml()}
    target = cfg.target_value
    coeff = cfg.energy_coefficient
    best = d.best_run
    name = paper_name or d.label
    recs = d.recordings(best) if d.recordings else {}
    recs = {e: r for e, r in recs.items() if len(r)}
    if recs:
        fig = plots.energy_episodes(recs, target, coeff, title=f"{name}: energy of the first pendulum, best run {best}")
        out.append(figs.save(fig, f"{prefix}-{d.label}-energy-episodes",
                             f"{name}: energy of the first pendulum in episodes {', '.join(map(str, sorted(recs)))} "
                             f"(run {best})", meta))
    v = d.values(best) if d.values else None
    if v is not None and len(v) == cfg.grid.n_states:
        fig = plots.value_function(v, cfg.grid.n_theta, cfg.grid.n_thetad, cfg.grid.thetad_max, coeff, target,
                                   title=f"{name}: value function after {d.lc.shape[1]} policy iterations (run {best})")
        out.append(figs.save(fig, f"{prefix}-{d.label}-value-function",
                             f"{name}: value function obtained from {d.lc.shape[1]} policy iterations, with the "
                             "target-energy curve h = H_d", meta))
    ep = np.arange(1, d.energy.shape[1] + 1)
    fig = plots.mean_energy(ep, d.energy, target, x_label="episode",
                            title=f"{name}: mean energy per episode over {len(d.run_ids)} runs")
    out.append(figs.save(fig, f"{prefix}-{d.label}-mean-energy",
                         f"{name}: energy averaged over {len(d.run_ids)} runs (mean ± σ)", meta))
    i = d.run_ids.index(best)
    fig = plots.best_run_lc(d.lc[i], title=f"{name}: best of {len(d.run_ids)} runs (run {best})")
    out.append(figs.save(fig, f"{prefix}-{d.label}-best-run", f"{name}: best result of {len(d.run_ids)} runs "
                         f"(final LC30 {d.finals[i]:.3f})", meta))
    return out


# ----------------------------------------------------------------------------- HTML
_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;
color:#222;line-height:1.45}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:1em 0;font-size:.92em}td,th{border:1px solid #ccc;padding:.3em .6em;
vertical-align:top}th{background:#f3f3f3}td.num{text-align:right;font-variant-numeric:tabular-nums}
figure{display:inline-block;margin:.5em;max-width:48%;vertical-align:top}figure img{max-width:100%;height:auto;
border:1px solid #eee}figcaption{font-size:.85em;color:#555}
.v-reproduced{background:#d9f2d9}.v-partly{background:#fff3c4}.v-not-reproduced{background:#f7d4d4}
.v-no-data{background:#eee}code{font-size:.9em}.prov{font-size:.85em;color:#555}
details pre{background:#f7f7f7;padding:.5em;overflow-x:auto;font-size:.8em}
"""


def _fmt(x, nd=3):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "—"
    if isinstance(x, (set, frozenset)):
        return "{" + ", ".join(sorted(map(str, x))) + "}"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        return f"{x:.{nd}f}"
    return html.escape(str(x))


def _config_table(rows: list[ConfigData], planned: int | None) -> str:
    h = ["<table><tr><th>configuration</th><th>description</th><th>states</th><th>actions</th><th>episodes × s</th>"
         "<th>runs</th><th>final LC30 mean ± σ</th><th>best run</th><th>LC episode 1</th><th>grid exits / episode"
         " (last 30)</th></tr>"]
    for d in rows:
        f = d.finals
        c = d.cfg
        runs = f"{len(d.run_ids)}" + (f"/{planned}" if planned else "")
        lc = f"{f.mean():.3f} ± {f.std():.3f}" if f.size else "—"
        best = f"{f.max():.3f}" if f.size else "—"
        first = f"{np.nanmean(d.lc[:, 0]):.2f}" if d.lc.size else "—"
        exits = f"{np.nanmean(d.exits[:, -30:]):.2f}" if d.exits.size else "—"
        h.append(f"<tr><td><b>{html.escape(d.label)}</b></td><td>{html.escape(c.description)}</td>"
                 f"<td class=num>{n_states_of(c)}</td><td>{html.escape(', '.join(c.actuator.actions))}</td>"
                 f"<td class=num>{c.run.episodes} × {c.run.episode_seconds:g}</td><td class=num>{runs}</td>"
                 f"<td class=num>{lc}</td><td class=num>{best}</td><td class=num>{first}</td>"
                 f"<td class=num>{exits}</td></tr>")
    h.append("</table>")
    return "".join(h)


def _claims_table(results: list[dict]) -> str:
    from .claims import verdict_counts

    counts = verdict_counts(results)
    h = ["<p>" + ", ".join(f"{k}: <b>{v}</b>" for k, v in counts.items()) + "</p>",
         "<table class=claims><tr><th>claim</th><th>the paper says</th><th>checks (measured)</th>"
         "<th>verdict</th></tr>"]
    for r in results:
        checks = []
        for ch in r["checks"]:
            vals = "; ".join(f"{html.escape(k)} = {_fmt(v)}" for k, v in ch["values"].items())
            res = ch["result"]
            mark = "✔" if res is True else ("✘" if res is False else "no data")
            tol = f"<br><small>{html.escape(ch['tolerance'])}</small>" if ch.get("tolerance") else ""
            checks.append(f"<li>{mark} <code>{html.escape(ch['expr'])}</code><br><small>{vals}</small>{tol}</li>")
        v = r["verdict"]
        inc = " (incomplete)" if r.get("incomplete") else ""
        h.append(f"<tr><td><b>{html.escape(r['id'])}</b><br><small>{html.escape(r['section'])}</small></td>"
                 f"<td>{html.escape(r['statement'])}</td><td><ul>{''.join(checks)}</ul></td>"
                 f"<td class='verdict v-{_slug(v)}'>{html.escape(v)}{inc}</td></tr>")
    h.append("</table>")
    return "".join(h)


def _page(title: str, body: list[str], source: str) -> str:
    prov = provenance()
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    head = (f"<!DOCTYPE html><html lang=en><head><meta charset=utf-8><title>{html.escape(title)}</title>"
            f"<meta name=generator content='acrolearn {html.escape(prov['acrolearn_version'])}'>"
            f"<style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>"
            f"<p class=prov>acrolearn {html.escape(prov['acrolearn_version'])}, git commit "
            f"<code>{html.escape(prov['git_commit'])}</code>; source <code>{html.escape(source)}</code>; "
            f"generated {now}.</p>")
    return head + "\n".join(body) + "</body></html>\n"


def _configs_details(rows: list[ConfigData]) -> str:
    parts = ["<details><summary>configurations (resolved TOML)</summary>"]
    for d in rows:
        parts.append(f"<h4>{html.escape(d.label)} <small>config_id {d.config_id}</small></h4>"
                     f"<pre>{html.escape(d.cfg.to_toml())}</pre>")
    parts.append("</details>")
    return "".join(parts)


# paper figures drawn from one configuration each: (label, paper caption)
_PAPER_SINGLE = {"ico": "ICO", "case11": "Case 11 (Fig. best learning curve for case 11)",
                 "m2-4.0": "m2 = 4 kg (Fig. best learning curve after doubling the mass)"}


def _write_atomically(out: Path, fill, *, overwrite: bool = False, protect=(), command: str = "report",
                      config_toml: str | None = None, extra: dict | None = None) -> Path:
    """Build the report in a staging folder beside ``out`` and move it into place.

    ``out`` may be missing, empty, or an earlier acrolearn output (replaced only with
    ``overwrite``); anything else raises :class:`acrolearn.outputs.OutputError` and is
    left untouched, and so is a folder that holds one of ``protect`` (the database or
    training folder the report reads).  An OSError while writing (disk full) removes the
    staging folder and propagates.
    """
    with outputs.staged_output(out, command, overwrite=overwrite, protect=protect, config_toml=config_toml,
                               extra=extra) as stage:
        fill(stage)
    return Path(out) / "index.html"


def build_db_report(store, out: Path, actuators: list[str] | None = None, *, overwrite: bool = False,
                    command: str = "report") -> Path:
    """The whole study report from a results database; returns the path of index.html.

    ``out``: a new or empty folder, or an earlier acrolearn output with ``overwrite``
    (:func:`acrolearn.outputs.check_target`); never a folder that holds the database.
    """
    from . import claims as claims_mod
    from .studies import list_studies

    protect = [store.path]
    outputs.check_target(out, overwrite=overwrite, protect=protect)  # before any work

    defs = list_studies()
    order = {n: i for i, n in enumerate(defs)}
    studies = sorted(store.studies(), key=lambda s: (order.get(s["study"], len(order)), s["study"]))
    if actuators:
        studies = [s for s in studies if s["actuator"] in actuators]
    comparisons = {a: store.comparison(a) for a in (actuators or ("paper", "physical"))}
    comparisons = {a: c for a, c in comparisons.items() if c is not None}
    robust = store.robustness_rows()
    exps = experiment_data(store)
    if not studies and not comparisons and not robust and not exps:
        raise ReportInputError(f"--db: {store.path} holds no study or training yet (run `acrolearn study run` or "
                               "`acrolearn train --db`)")

    def fill(stage: Path):
        figs = _Figures(stage, str(store.path))
        body = []
        acts = sorted({s["actuator"] for s in studies} | set(comparisons))
        claim_list = claims_mod.load_claims()
        toc = ["<ul>"]
        for act in acts:
            toc.append(f"<li><a href='#claims-{act}'>claims, {act} actuator</a></li>")
            for s in studies:
                if s["actuator"] == act:
                    toc.append(f"<li><a href='#{_slug(s['study'] + '-' + act)}'>{html.escape(s['study'])} "
                               f"({act})</a></li>")
        if any(s["study"] == "general" for s in studies):
            toc.append("<li><a href='#general'>the general learner beside the paper's</a></li>")
        if robust:
            toc.append("<li><a href='#robustness'>robustness</a></li>")
        if exps:
            toc.append("<li><a href='#experiments'>the experimental study on the rig's twin</a></li>")
        toc.append("</ul>")
        body.append("".join(toc))
        for act in acts:
            data: dict[str, ConfigData] = {}
            study_labels: dict[str, list[str]] = {}
            sections = []
            for s in [s for s in studies if s["actuator"] == act]:
                name = s["study"]
                members = store.study_members(name, act)
                rows = []
                for label, cid in members:
                    d = data.get(label) if data.get(label) is not None and data[label].config_id == cid else None
                    d = d or db_config_data(store, label, cid, s["runs_planned"])
                    rows.append(d)
                    if name != "train":
                        data[label] = d
                study_labels[name] = [lab for lab, _ in members]
                sec = [f"<h2 id='{_slug(name + '-' + act)}'>{html.escape(s['title'] or name)} — {act} actuator</h2>",
                       f"<p>Study <code>{html.escape(name)}</code>, {s['runs_planned']} runs per configuration "
                       "planned. Final LC30 = mean LC of a run's last 30 episodes; mean ± σ over runs.</p>",
                       _config_table(rows, s["runs_planned"])]
                groups = defs[name].groups if name in defs else {"all": tuple(lab for lab, _ in members)}
                by = {d.label: d for d in rows}
                for gname, labels in groups.items():
                    curves = {lab: by[lab].lc for lab in labels if lab in by and by[lab].lc.size}
                    if not curves:
                        continue
                    fig = plots.lc_bands(curves, f"{gname} ({act})")
                    sec.append(figs.save(fig, f"{act}-{name}-{gname}-lc-bands",
                                         f"{gname}: mean ± σ of LC30 over runs ({act} actuator)",
                                         {"study": name, "actuator": act,
                                          "configs": {lab: by[lab].config_id for lab in curves}}))
                    if name == "episode-length":
                        secs = {lab: by[lab].cfg.run.episode_seconds for lab in curves}
                        fig = plots.lc_bands(curves, f"{gname} at equal learning time ({act})", x="time",
                                             episode_seconds=secs)
                        sec.append(figs.save(fig, f"{act}-{name}-{gname}-lc-bands-time",
                                             f"{gname}: LC30 over learning time ({act} actuator)",
                                             {"study": name, "actuator": act}))
                for lab, paper_name in _PAPER_SINGLE.items():
                    if lab in by and (name != "train") and not (lab == "ico" and name != studies_first(studies, act)):
                        sec.extend(config_figures(figs, by[lab], f"{act}-{name}", f"{paper_name}, {act} actuator"))
                if name == "train":
                    for d in rows:
                        sec.extend(config_figures(figs, d, f"{act}-train", f"{d.label}, {act} actuator"))
                sec.append(_configs_details(rows))
                sections.append("".join(sec))
            claim_data = {lab: {"lc": d.lc, "grid_exits": d.exits} for lab, d in data.items() if d.lc.size}
            if act in comparisons:
                from .compare import aggregate

                cmp_res = comparisons[act]
                claim_data["compare"] = {"metrics": aggregate(cmp_res["rows"])}
                sections.append(_comparison_section(figs, cmp_res, stage))
            results = claims_mod.evaluate(claim_list, claim_data, {k: v for k, v in study_labels.items()
                                                                   if k != "train"})
            body.append(f"<h2 id='claims-{act}'>Claims of the paper's simulation sections — {act} actuator</h2>"
                        f"<p><b>Rule.</b> {html.escape(claims_mod.RULE)} The claims, their metrics and thresholds "
                        "are the committed file <code>acrolearn/claims.toml</code>; no verdict is typed in.</p>"
                        + _claims_table(results))
            (stage / f"claims-{act}.json").write_text(json.dumps(
                {**provenance(), "actuator": act, "source": str(store.path), "claims": results},
                default=_json_default, indent=1))
            body.extend(sections)
        general = [s for s in studies if s["study"] == "general"]
        if general:
            body.append(_general_section(figs, store, general))
        if robust:
            body.append(_robustness_section(figs, robust))
        if exps:
            body.append(_experiment_section(figs, exps))
        figs.flush()
        (stage / "index.html").write_text(_page("acrolearn report: the paper's simulation study", body,
                                                str(store.path)))

    return _write_atomically(out, fill, overwrite=overwrite, protect=protect, command=command,
                             extra={"source": str(store.path)})


def _comparison_section(figs: _Figures, res: dict, stage: Path) -> str:
    from .compare import aggregate
    from .compare import figures as cmp_figures

    act = res["actuator"]
    names = cmp_figures(res, figs.dir, source=figs.source)
    agg = aggregate(res["rows"])
    h = [f"<h2 id='compare-{act}'>Comparison with sliding mode control — {act} actuator</h2>",
         "<p>ICO plant; the learned controller (trained for each H_d from zero energy) and the energy-pumping "
         "baseline start near zero energy (0.02 α), the SMC at 0.7 α, and once at 0.25 α for H_d = 0.75 α "
         "(the paper's failure case). Gains: <code>" + html.escape(json.dumps(res["gains"])) + "</code> (from "
         "<code>presets/controllers.toml</code>, tuned by <code>acrolearn tune</code>). Mean ± σ over start "
         f"phases; steady window: the second half of each {res['seconds']:g} s run.</p>",
         "<table><tr><th>H_d / α</th><th>controller</th><th>RMS (h−H_d)/α</th><th>max |h−H_d|/α</th>"
         "<th>settled ±5 %</th><th>settling [s]</th><th>elbow travel [°/s]</th><th>passages over the top</th>"
         "<th>mean |M_u u̇| [W]</th></tr>"]
    for key in sorted(agg, key=lambda k: (float(k.split("@")[1]), k)):
        d = agg[key]
        ctrl, lev = key.split("@")
        h.append(f"<tr><td class=num>{float(lev):.2f}</td><td>{html.escape(ctrl)}</td>"
                 f"<td class=num>{_fmt(d['rms'])} ± {_fmt(d['rms_std'])}</td><td class=num>{_fmt(d['max_dev'])}</td>"
                 f"<td class=num>{d['settled_share']:.0%}</td><td class=num>{_fmt(d['settling_s'], 0)}</td>"
                 f"<td class=num>{_fmt(d['travel_deg_s'], 0)}</td><td class=num>{_fmt(d['rotations'], 1)}</td>"
                 f"<td class=num>{_fmt(d['abs_power_w'], 2)}</td></tr>")
    h.append("</table>")
    for n in names:
        stem = n[:-4]
        h.append(_Figures._html(stem, stem.replace("-", " ")))
    return "".join(h)


_LEARNERS = {"ico": "paper's learner", "ico-physical": "general learner"}


def _general_section(figs: _Figures, store, studies: list[dict]) -> str:
    """The general learner beside the paper's on both actuator models, and the ablation table
    (study ``general``, run under each actuator)."""
    from .analysis import episodes_to_threshold

    data: dict[tuple[str, str], ConfigData] = {}
    for s in studies:
        for label, cid in store.study_members("general", s["actuator"]):
            d = db_config_data(store, label, cid, s["runs_planned"])
            if d.lc.size:
                data[(label, s["actuator"])] = d
    acts = sorted({a for _, a in data})
    h = ["<h2 id='general'>Beyond the paper: the general learner beside the paper's learner</h2>",
         "<p>Study <code>general</code> (<code>presets/studies.toml</code>), run under each actuator model. "
         "The paper's learner is the ICO; the general learner is <code>ico-physical</code> (elbow cell and "
         "direction in the state, 100 ms decisions, decaying ε; docs/general-learner.md). The ablation switches "
         "one of its ingredients off at a time.</p>"]
    curves = {f"{_LEARNERS[lab]}, {act} actuator": d.lc for (lab, act), d in sorted(data.items())
              if lab in _LEARNERS}
    if curves:
        fig = plots.lc_bands(curves, "Paper's learner and general learner, both actuators")
        h.append(figs.save(fig, "general-learners-lc-bands",
                           "LC30 (mean ± σ over runs) of the paper's learner (ICO) and the general learner "
                           "(ico-physical) under the paper and the physical actuator model",
                           {"study": "general",
                            "configs": {f"{a}/{lab}": d.config_id for (lab, a), d in data.items()}}))
    labels = list(dict.fromkeys(lab for lab, _ in data))
    h.append("<table><tr><th>configuration</th><th>description</th><th>states</th>" + "".join(
        f"<th>final LC30, {a} actuator</th><th>LC30 ≥ −1 at episode</th>" for a in acts) + "</tr>")
    for lab in labels:
        some = next(d for (l2, _), d in data.items() if l2 == lab)
        row = [f"<tr><td><b>{html.escape(lab)}</b></td><td>{html.escape(some.cfg.description)}</td>"
               f"<td class=num>{n_states_of(some.cfg)}</td>"]
        for a in acts:
            d = data.get((lab, a))
            if d is None:
                row.append("<td>—</td><td>—</td>")
                continue
            f = d.finals
            hits = [episodes_to_threshold(x, -1.0) for x in d.lc]
            reached = [x for x in hits if x is not None]
            when = (f"{int(np.median(reached))} (median; {len(reached)} of {len(hits)} runs)" if reached
                    else f"never ({len(hits)} run{'s' * (len(hits) != 1)})")
            row.append(f"<td class=num>{f.mean():.3f} ± {f.std():.3f} ({len(f)} run{'s' * (len(f) != 1)})</td>"
                       f"<td class=num>{when}</td>")
        h.append("".join(row) + "</tr>")
    h.append("</table>")
    return "".join(h)


def n_states_of(cfg: Config) -> int:
    from .encoder import n_states

    return int(n_states(cfg))


def _robustness_section(figs: _Figures, rows) -> str:
    from .robustness import PERTURBATIONS
    from .robustness import figures as rob_figures

    res = {"scores": {}, "std": {}, "last_seconds": rows[0][6], "perturbations": {}}
    acc: dict = {}
    for ctrl, pert, _level, name, _seed, score, _ in rows:
        acc.setdefault((ctrl, pert, name), []).append(score)
        if pert in PERTURBATIONS:
            res["perturbations"][pert] = PERTURBATIONS[pert]
    for (ctrl, pert, name), vals in acc.items():
        res["scores"].setdefault(ctrl, {}).setdefault(pert, {})[name] = float(np.mean(vals))
        res["std"].setdefault(ctrl, {}).setdefault(pert, {})[name] = float(np.std(vals))
    names = rob_figures(res, figs.dir)
    h = ["<h2 id='robustness'>Robustness: every controller under plant changes it was not trained for</h2>",
         f"<p>Score: greedy mean reward per step over the last {res['last_seconds']:g} s, mean over start seeds. "
         "Each controller was trained or tuned at the nominal plant and is not retrained.</p>"]
    for pert in res["perturbations"]:
        what, unit, levels = PERTURBATIONS[pert]
        from .robustness import level_name

        heads = [level_name(pert, lv) for lv in levels]
        h.append(f"<h4>{html.escape(pert)}: {html.escape(what)} [{html.escape(unit)}]</h4><table><tr><th>controller"
                 "</th>" + "".join(f"<th>{html.escape(x)}</th>" for x in heads) + "</tr>")
        for ctrl, per in res["scores"].items():
            if pert in per:
                h.append(f"<tr><td>{html.escape(ctrl)}</td>" + "".join(
                    f"<td class=num>{_fmt(per[pert].get(x))}</td>" for x in heads) + "</tr>")
        h.append("</table>")
    for n in names:
        h.append(_Figures._html(n[:-4], n[:-4].replace("-", " ")))
    return "".join(h)


# ----------------------------------------------------------------------------- experiments
_EXP_FIELDS = ("swingup_reward", "hold_reward", "hold_energy", "mean_energy")
# a configuration the paper did not run, and the paper's measured one it is compared with
_EXP_REFERENCE = {"ICO_exp_general": "ICO_exp"}


def experiment_data(store) -> dict[str, dict]:
    """The ``experiments`` table (``acrolearn reproduce experiment --db``) grouped per configuration.

    Returns label -> {experiment, config_id, cfg, episodes, runs, swingup_s, hold_s, and one
    (runs x episodes) array per field of ``_EXP_FIELDS``}; the label is the experiment's name
    (with the config_id's start when one experiment was stored under several configs).  Empty
    when the table is missing or has no rows.
    """
    if not store.has_table("experiments"):
        return {}
    rows = store.con.execute(
        "SELECT experiment, config_id, run, episode, swingup_end_s, hold_end_s, " + ", ".join(_EXP_FIELDS) +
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
        for k, f in enumerate(_EXP_FIELDS):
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


def _last10(a: np.ndarray) -> str:
    if a.size == 0 or not np.isfinite(a).any():
        return "—"
    per_run = np.nanmean(a[:, -10:], axis=1)
    return f"{per_run.mean():.2f} ± {per_run.std():.2f}"


def _experiment_section(figs: _Figures, exps: dict[str, dict]) -> str:
    """The experimental study on the twin: the paper's figures (swing-up, hold, scaled energy) with
    the twin's curves beside the paper's measured ones, and a table per configuration."""
    from .rig import curves as rig_curves
    from .rig import figures as F
    from .rig.experiment import load_study, paper_curve

    study = load_study()
    known = study.experiments
    ico = known.get("ICO_exp")

    def paper_last10(fname):
        x, y = paper_curve(fname)
        m = x > x.max() - 10
        return float(np.mean(y[m]))

    h = ["<h2 id='experiments'>The experimental study on the rig's digital twin</h2>",
         "<p><code>acrolearn reproduce experiment --db</code> (docs/rig.md, \"The experimental study on the twin\"): "
         "each configuration learns on the rig runtime driving the twin (simulated clock). Swing-up = mean reward "
         "per step of the steps ending in (0, T<sub>s</sub>] s, hold = those ending in (T<sub>s</sub>, episode end]; "
         "H̃ = scaled energy. \"Last 10\": mean ± σ over runs of each run's mean over its last 10 episodes. The "
         "paper's values are its measured rig curves (ICO<sub>exp</sub> and C<sub>coarse,long</sub>; its "
         "configuration figures have no data, so there ICO<sub>exp</sub>'s curves are the reference), dashed in "
         "the figures.</p>",
         "<table><tr><th>configuration</th><th>description</th><th>learner</th><th>states</th><th>runs × episodes"
         "</th><th>swing-up, last 10</th><th>hold, last 10</th><th>hold-phase H̃, last 10</th>"
         "<th>hold-phase H̃ ≥ 0.9 H̃<sub>d</sub> at episode</th><th>paper: swing-up / hold / H̃, last 10</th></tr>"]
    targets = {}
    for label, d in exps.items():
        cfg = d["cfg"]
        tgt = float(cfg.task.target) if cfg is not None else 4.4
        targets[label] = tgt
        first = rig_curves.first_reach(d["episodes"], np.nanmean(d["hold_energy"], axis=0), 0.9 * tgt)
        ref_name = _EXP_REFERENCE.get(d["experiment"], d["experiment"])
        ref = known[ref_name].paper if ref_name in known else {}
        pap = []
        for key in ("swingup", "hold"):
            pap.append(f"{paper_last10(ref[key]):.2f}" if key in ref else "—")
        e_ref = ref.get("energy_mean")  # the paper's 10-run energy curve is ICO_exp's
        pap.append(f"{paper_last10(e_ref):.2f}" if e_ref else "—")
        pap = " / ".join(pap) + (f" ({ref_name}'s)" if ref_name != d["experiment"] and ref else "")
        learner = ("—" if cfg is None else "paper's" if cfg.learner.is_paper_learner else
                   f"general (elbow cells {cfg.learner.elbow_cells}, memory {cfg.learner.elbow_memory}, "
                   f"hold {cfg.learner.hold_steps}, ε decay {cfg.learner.epsilon_decay:g}, "
                   f"exploration 1…{cfg.learner.explore_decisions} decisions)")
        h.append(f"<tr><td><b>{html.escape(label)}</b></td>"
                 f"<td>{html.escape(cfg.description if cfg is not None else '')}</td><td>{html.escape(learner)}</td>"
                 f"<td class=num>{n_states_of(cfg) if cfg is not None else '—'}</td>"
                 f"<td class=num>{len(d['runs'])} × {d['episodes'].size}</td>"
                 f"<td class=num>{_last10(d['swingup_reward'])}</td><td class=num>{_last10(d['hold_reward'])}</td>"
                 f"<td class=num>{_last10(d['hold_energy'])}</td><td class=num>{first if first else 'not reached'}"
                 f"</td><td class=num>{html.escape(pap)}</td></tr>")
    h.append("</table>")
    titles = {lab: (known[d["experiment"]].title if d["experiment"] in known else lab) for lab, d in exps.items()}
    by_exp = {d["experiment"]: lab for lab, d in exps.items()}
    groups = {}
    for fname, spec in study.figures.items():
        members = [by_exp[m] for m in spec.get("members", []) if m in by_exp]
        if members and ("only_with" not in spec or any(m in by_exp for m in spec["only_with"])):
            groups[fname] = (spec.get("caption", fname), members, spec.get("members", []))
    placed = {m for _, ms, _ in groups.values() for m in ms}
    rest = [lab for lab in exps if lab not in placed]
    if rest:
        groups["other"] = ("Other configurations", rest, ["ICO_exp"])
    for fname, (caption, members, spec_members) in groups.items():
        for phase, col in (("swingup", "swingup_reward"), ("hold", "hold_reward")):
            cur = {m: (exps[m]["episodes"], exps[m][col]) for m in members}
            ref = {m: paper_curve(known[m].paper[phase]) for m in spec_members
                   if m in known and phase in known[m].paper}
            wins = {m: exps[m]["swingup_s" if phase == "swingup" else "hold_s"] for m in members}
            name = "swing-up" if phase == "swingup" else "hold"
            fig = F.phase_curves(cur, phase, windows=wins, reference=ref, titles={**titles, **{
                m: known[m].title for m in ref if m in known}}, smooth=study.smooth_episodes,
                title=f"{caption}: mean reward in the {name} phase")
            h.append(figs.save(fig, f"experiment-{fname}-{phase}",
                               f"{caption}: mean reward in the {name} phase, twin beside the paper's rig (dashed)",
                               {"experiments": {m: exps[m]["config_id"] for m in members},
                                "source_table": "experiments",
                                "paper_data": sorted(known[m].paper[phase] for m in ref)}))
    for label, d in exps.items():
        pm = pb = None
        if ico is not None and "energy_mean" in ico.paper:
            pm = paper_curve(ico.paper["energy_mean"])
            pb = paper_curve(ico.paper["energy_band"])
        fig = F.energy_band(d["episodes"], d["hold_energy"], targets[label], label="twin, hold-phase mean",
                            paper_mean=pm, paper_band=pb,
                            other={"twin, mean over the whole episode": (d["episodes"],
                                                                         np.nanmean(d["mean_energy"], axis=0))},
                            title=f"{titles[label]}: scaled energy per episode (paper: 10 rig runs, c_exp = 7.06)")
        h.append(figs.save(fig, f"experiment-energy-{label}",
                           f"{label}: scaled energy per episode, mean ± σ over runs, beside the paper's 10 rig runs",
                           {"experiment": label, "config_id": d["config_id"], "source_table": "experiments"}))
    return "".join(h)


def studies_first(studies: list[dict], act: str) -> str:
    """The study under which the shared ICO's own figures are drawn (the first one listed)."""
    for s in studies:
        if s["actuator"] == act and s["study"] != "train":
            return s["study"]
    return ""


def _json_default(o):
    if isinstance(o, (set, frozenset)):
        return sorted(o)
    if isinstance(o, np.generic):
        return o.item()
    return str(o)


def build_run_report(run_dir: Path, out: Path, *, overwrite: bool = False) -> Path:
    """The report of one ``acrolearn train --out`` folder (never written into or over it)."""
    protect = [Path(run_dir)]
    outputs.check_target(out, overwrite=overwrite, protect=protect)  # before any work
    d = run_dir_data(Path(run_dir))

    def fill(stage: Path):
        figs = _Figures(stage, str(run_dir))
        body = [f"<h2>{html.escape(d.label)} — {d.cfg.actuator.model} actuator</h2>", _config_table([d], None)]
        body.extend(config_figures(figs, d, "run", f"{d.label}, {d.cfg.actuator.model} actuator"))
        fig = plots.lc_bands({d.label: d.lc}, f"{d.label}: LC30 over runs")
        body.append(figs.save(fig, "run-lc-bands", f"{d.label}: mean ± σ of LC30 over {len(d.run_ids)} runs",
                              {"config": d.label, "config_toml": d.cfg.to_toml()}))
        body.append(_configs_details([d]))
        figs.flush()
        (stage / "index.html").write_text(_page(f"acrolearn report: {d.label}", body, str(run_dir)))

    return _write_atomically(out, fill, overwrite=overwrite, protect=protect, config_toml=d.cfg.to_toml(),
                             extra={"source": str(run_dir)})
