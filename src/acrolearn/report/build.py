"""The two reports: :func:`build_db_report` (a results database) and :func:`build_run_report`
(one ``acrolearn train --out`` folder).  Each checks its target first, reads its input
(:mod:`.data`), assembles the sections (figures queued, then written together), renders
index.html (:mod:`.html`) and writes the folder through :func:`acrolearn.outputs.staged_output`."""

from __future__ import annotations

from pathlib import Path

from acrolearn import outputs
from acrolearn.report.data import ReportInputError, experiment_data, general_data, run_dir_data
from acrolearn.report.figures import Figures, config_figures
from acrolearn.report.html import page
from acrolearn.report.tables import config_rows, details_rows
from acrolearn.viz import figures as plots

__all__ = ["build_db_report", "build_run_report"]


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


def _toc(acts, studies, *, general: bool, robust: bool, exps: bool) -> tuple[str, dict]:
    from acrolearn.report.study import study_anchor

    per_act = [(act, [(study_anchor(s["study"], act), s["study"]) for s in studies if s["actuator"] == act])
               for act in acts]
    return "toc.html.j2", {"actuators": per_act, "general": general, "robustness": robust, "experiments": exps}


def build_db_report(store, out: Path, actuators: list[str] | None = None, *, overwrite: bool = False,
                    command: str = "report") -> Path:
    """The whole study report from a results database; returns the path of index.html.

    ``out``: a new or empty folder, or an earlier acrolearn output with ``overwrite``
    (:func:`acrolearn.outputs.check_target`); never a folder that holds the database.
    """
    from acrolearn.analysis import claims as claims_mod
    from acrolearn.experiments.studies import list_studies
    from acrolearn.report.experiments import experiment_section
    from acrolearn.report.sections import general_section, robustness_section
    from acrolearn.report.study import actuator_sections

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
        held = sorted({s["actuator"] for s in store.studies()}) if actuators else []
        if held:  # it holds studies, of the other actuator
            raise ReportInputError(f"--actuator: {store.path} holds no study of the {' or '.join(actuators)} "
                                   f"actuator; it holds the {' and '.join(held)} actuator's (give --actuator "
                                   f"{held[0]} or leave --actuator out)")
        raise ReportInputError(f"--db: {store.path} holds no study or training yet (run `acrolearn study run` or "
                               "`acrolearn train --db`)")

    def fill(stage: Path):
        figs = Figures(stage, str(store.path))
        acts = sorted({s["actuator"] for s in studies} | set(comparisons))
        general = [s for s in studies if s["study"] == "general"]
        sections = [_toc(acts, studies, general=bool(general), robust=bool(robust), exps=bool(exps))]
        claim_list = claims_mod.claims_of(claims_mod.load_claims(), simulation=True)
        for act in acts:
            sections.extend(actuator_sections(figs, store, act, studies, defs, comparisons.get(act), claim_list,
                                              stage))
        if general:
            sections.append(general_section(figs, general_data(store, general)))
        if robust:
            sections.append(robustness_section(figs, robust))
        if exps:
            sections.append(experiment_section(figs, exps))
        figs.flush()
        (stage / "index.html").write_text(page("acrolearn report: the paper's simulation study", sections,
                                               str(store.path)))

    return _write_atomically(out, fill, overwrite=overwrite, protect=protect, command=command,
                             extra={"source": str(store.path)})


def build_run_report(run_dir: Path, out: Path, *, overwrite: bool = False) -> Path:
    """The report of one ``acrolearn train --out`` folder (never written into or over it)."""
    protect = [Path(run_dir)]
    outputs.check_target(out, overwrite=overwrite, protect=protect)  # before any work
    d = run_dir_data(Path(run_dir))

    def fill(stage: Path):
        figs = Figures(stage, str(run_dir))
        act = d.cfg.actuator.model
        figures = config_figures(figs, d, "run", f"{d.label}, {act} actuator")
        fig = plots.lc_bands({d.label: d.lc}, f"{d.label}: LC30 over runs")
        figures.append(figs.save(fig, "run-lc-bands", f"{d.label}: mean ± σ of LC30 over {len(d.run_ids)} runs",
                                 {"config": d.label, "config_toml": d.cfg.to_toml()}))
        section = ("run.html.j2", {"label": d.label, "actuator": act, "rows": config_rows([d], None),
                                   "figures": figures, "details": details_rows([d])})
        figs.flush()
        (stage / "index.html").write_text(page(f"acrolearn report: {d.label}", [section], str(run_dir)))

    return _write_atomically(out, fill, overwrite=overwrite, protect=protect, config_toml=d.cfg.to_toml(),
                             extra={"source": str(run_dir)})
