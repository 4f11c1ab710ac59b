"""`reproduce simulation --decide [--max-runs N] [--results DIR]`: the claims decided after the pilot.

After the pilot (``--runs``, the paper's 10 per configuration) the claims are decided on
its runs; with ``--decide`` Stein's two-stage design (:mod:`acrolearn.analysis.design`) fixes
from the pilot how many runs each configuration needs (at most ``--max-runs``), the study
runner trains the missing ones (new seeds; a stopped run resumes like every study) and the
claims are decided again on all runs.  ``--results DIR`` writes DIR/simulation-ACTUATOR/
(:mod:`acrolearn.report.results`).
"""

from __future__ import annotations

import time
from pathlib import Path

from acrolearn.cli.common import STOPPED, _err, _first_line, _open_store, _overrides, _stopped

__all__ = ["apart_folder", "check_results", "decide_and_record", "results_folder", "write_apart"]


def _results_root(args) -> Path | None:
    """``--results DIR`` as a path; an empty DIR is refused (it would write into the working directory)."""
    from acrolearn.outputs import OutputError

    text = getattr(args, "results", None)
    if text is None:
        return None
    if not str(text).strip():
        raise OutputError("--results: must be a folder name, got an empty string")
    return Path(text)


def results_folder(args) -> Path | None:
    root = _results_root(args)
    return None if root is None else root / f"simulation-{args.actuator}"


def check_results(args, folder: Path | None, out=None) -> None:
    """Check ``folder`` (``--results DIR/NAME``) before any work, and that it and ``--out`` (``out``)
    neither are one folder nor hold one another: the second written would replace or break the first."""
    from acrolearn.cli.common import _check_out
    from acrolearn.outputs import OutputError

    if folder is not None and out is not None:
        f, o = Path(folder).resolve(), Path(out).resolve()
        if f == o or o in f.parents or f in o.parents:
            how = "are one folder" if f == o else "lie one inside the other"
            raise OutputError(f"--results: {folder} and --out {out} {how}; choose folders apart")
    _check_out(folder, overwrite=args.overwrite, option="--results", protect=[args.db])


def _claim_data(store, names, actuator, runs, overrides=None):
    from acrolearn.analysis.metrics import comparison_samples
    from acrolearn.report.results import collect

    data, rows = collect(store, names, actuator, runs, overrides)
    comparison = store.comparison(actuator)
    claim_data = dict(data)
    if comparison is not None:
        claim_data["compare"] = comparison_samples(comparison["rows"])
    return data, rows, claim_data


def _more_runs(store, names, actuator, runs: dict[str, int], overrides, max_batch: int = 5):
    """A plan of the study runner that brings each label to ``runs[label]`` runs (only the missing
    ones), and each episode-length label's companion with the reward after 60 s
    (:func:`acrolearn.report.results.after_companions`) to as many."""
    from acrolearn.experiments.studies import Plan, Task, config_id, get_study, study_members
    from acrolearn.report.results import after_companions

    top = max(runs.values())
    configs = {}
    for n in names:
        for lab, cfg in study_members(get_study(n), actuator, top, overrides):
            configs.setdefault(config_id(cfg), (lab, cfg))
    for lab, cfg in after_companions(actuator, top, overrides):
        configs.setdefault(config_id(cfg), (lab, cfg))
    tasks, total, done = [], 0, 0
    for cid, (lab, cfg) in configs.items():
        want = runs.get(lab, 0)
        have = store.done_runs(cid)
        missing = [r for r in range(want) if r not in have]
        total, done = total + want, done + want - len(missing)
        tasks += [Task(cid, lab, cfg, missing[i:i + max_batch]) for i in range(0, len(missing), max_batch)]
    tasks.sort(key=lambda t: -t.cost)
    return Plan(studies=[], configs=configs, tasks=tasks, runs_total=total, runs_done=done)


def _train(store, args, names, runs: dict[str, int]) -> tuple[dict, tuple]:
    """Train what ``runs`` asks for (the missing runs only), then collect: (stats, claim data)."""
    from acrolearn._parallel import default_workers
    from acrolearn.experiments.studies import execute

    ov = _overrides(args.set)
    plan = _more_runs(store, names, args.actuator, runs, ov)
    stats = execute(store, plan, backend=args.backend, workers=args.workers or default_workers(),
                    address=args.address)
    return {**stats, "runs_total": plan.runs_total}, _claim_data(store, names, args.actuator, runs, ov)


def decide_and_record(args, names: list[str], pilot_summary: dict) -> tuple[int, dict | None]:
    """Decide the claims on the pilot, run the design with ``--decide``, write ``--results``: (code, summary)."""
    from acrolearn.analysis import claims as C
    from acrolearn.analysis.design import stein_runs
    from acrolearn.config.schema import ConfigError
    from acrolearn.experiments.studies import BackendError
    from acrolearn.outputs import OutputError
    from acrolearn.report.results import results_files, run_seconds, write_results
    from acrolearn.store import StoreInputError, StoreRuntimeError

    claims = C.claims_of(C.load_claims(), simulation=True)
    t0 = time.perf_counter()
    out: dict = {}
    try:
        store, code = _open_store(args.db)  # one session: the companions, then the design's runs
        if code is not None:
            return code, None
        with store:
            labels = [lab for n in names for lab, _ in store.study_members(n, args.actuator)]
            # the pilot, with the episode-length companions trained on the pilot's runs (reward after 60 s)
            stats, (data, rows, claim_data) = _train(store, args, names, dict.fromkeys(labels, args.runs))
            out["companion_runs_written"] = stats["runs_written"]
            pilot = C.evaluate(claims, claim_data)
            out["pilot"] = C.verdict_counts(pilot)
            files = results_files(args.actuator, "pilot", data, rows, pilot,
                                  wall_seconds=pilot_summary["wall_seconds"], design=None,
                                  run_seconds=run_seconds(store, rows))
            if args.decide:
                design = stein_runs(pilot, args.runs, args.max_runs)
                t1 = time.perf_counter()
                stats, (data, rows, claim_data) = _train(store, args, names, design["runs"])
                decided = C.evaluate(claims, claim_data)
                wall = time.perf_counter() - t1
                design = {**design, "runs_written": stats["runs_written"], "runs_total": stats["runs_total"],
                          "wall_seconds_stage2": wall}
                files = results_files(args.actuator, "decided", data, rows, decided,
                                      wall_seconds=pilot_summary["wall_seconds"] + wall, design=design,
                                      previous=files, run_seconds=run_seconds(store, rows))
                out.update(decided=C.verdict_counts(decided), runs_per_configuration=design["runs"],
                           runs_written=stats["runs_written"], wall_seconds_stage2=wall)
        folder = results_folder(args)
        if folder is not None:
            write_results(folder, files, overwrite=args.overwrite, command="reproduce simulation")
            out["results"] = str(folder)
    except STOPPED as e:
        return _stopped(e, f"every finished run is saved in {args.db}; run the same command to finish"), None
    except (StoreInputError, OutputError, ConfigError) as e:
        return _err(str(e), 2), None
    except (StoreRuntimeError, BackendError, OSError) as e:
        return _err(f"{_first_line(e)}; every finished run is saved in {args.db}; run the same command to finish",
                    1), None
    out["wall_seconds"] = time.perf_counter() - t0
    return 0, out


def apart_folder(args, name: str) -> Path | None:
    """``--results DIR`` of `reproduce rotation|experiment`: DIR/NAME (rotation-ACTUATOR, experiment-twin)."""
    root = _results_root(args)
    return None if root is None else root / name


def write_apart(args, name: str, files, command: str) -> int:
    """Write the claims of a study judged apart (rotation, experiment) to ``--results``; an exit code.
    Each line says what is saved (``--db``, ``--out``), never more."""
    from acrolearn.outputs import OutputError
    from acrolearn.report.results import write_results

    saved = [f"the runs are saved in {args.db}"] if getattr(args, "db", None) else []
    if getattr(args, "out", None) is not None:
        saved.append(f"{args.out} written")
    note = "; ".join(saved) if saved else "the runs are not saved (no --db)"
    try:
        write_results(apart_folder(args, name), files(), overwrite=args.overwrite, command=command)
    except STOPPED as e:
        return _stopped(e, f"{note}; --results not written")
    except OutputError as e:
        return _err(f"{e} ({note}; --results not written)", 2)
    except OSError as e:
        return _err(f"--results: {_first_line(e)} ({note}; --results not written)", 1)
    return 0
