"""``acrolearn reproduce experiment``: the paper's experimental study (ICO_exp, C_fine, ...) on the
digital twin: curves, figures, summary.

It keeps its resumable stage ``.NAME.partial`` (its manifest marks it as acrolearn's) and moves
it into place under the rules of :mod:`acrolearn.outputs`.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
from pathlib import Path

import numpy as np

from acrolearn.cli.common import (
    _err,
    _open_store,
    _overrides,
    db_option,
    json_option,
    out_options,
    set_option,
    workers_option,
)
from acrolearn.cli.rig_common import EPISODES, EXPERIMENT_SEED, RUNS, _oserror, _signal_code, _sigterm_raises
from acrolearn.config.errors import ConfigError, require_name
from acrolearn.config.overrides import parse_override
from acrolearn.outputs import OutputError


def add_experiment_parser(subparsers):
    """``reproduce experiment``: the paper's experimental study on the twin (under ``reproduce``)."""
    ex = subparsers.add_parser("experiment", help="the paper's experimental study (ICO_exp, C_fine, ...) on the "
                                                  "digital twin: curves, figures, summary", parents=[
        out_options("experiment", "output folder (default: experiment/)",
                    "replace an earlier --out folder of acrolearn's"),
        set_option("rig setting for every experiment, over the experiment's own (learn.set.X.Y: training)"),
        workers_option("processes, one run each (default: all cores)"),
        db_option(help="also record the per-episode results in this results database (DuckDB)"),
        json_option("print the summary as one JSON object")])
    ex.add_argument("--runs", type=RUNS, help="runs per experiment (default 2, as in the paper)")
    ex.add_argument("--episodes", type=EPISODES, help="episodes per run (default: the experiment's, 100)")
    ex.add_argument("--only", metavar="NAME,...", help="only these experiments (default: all)")
    ex.add_argument("--seed", type=EXPERIMENT_SEED, default=0,
                    help="run r uses exploration seed SEED + r, twin seed twin.seed + r")
    ex.add_argument("--config", help="rig settings TOML under every experiment (see docs/rig.md)")
    ex.add_argument("--results", help="write the experimental study's claims decided on these runs as JSON/CSV to "
                    "RESULTS/experiment-twin/ (replaced with --overwrite when acrolearn wrote it)")
    ex.set_defaults(func=cmd_reproduce_experiment)
    return ex


STAGE_COMMAND = "reproduce experiment"
PLAN_FILE = "plan.json"


def _own_stage(stage: Path, study) -> bool:
    """Whether ``stage`` is a staging folder of `reproduce experiment`: its manifest says so and it
    holds nothing but what the command writes there (the plan, one folder per experiment, ...)."""
    from acrolearn.outputs import MANIFEST, read_manifest

    m = read_manifest(stage)
    if m is None or m.get("command") != STAGE_COMMAND or m.get("stage") is not True:
        return False
    known = {MANIFEST, PLAN_FILE, "summary.json", "figures", *study.experiments}
    return all(p.name in known or (p.name.startswith(".") and p.name.endswith(".tmp")) for p in stage.iterdir())


def _check_stage(out: Path, overwrite: bool, db, study) -> Path:
    """The staging folder for ``out`` (``.NAME.partial`` beside it, kept to resume), checked before any work:
    ``out`` must be new, empty or an earlier output of acrolearn's (with ``--overwrite``), the stage one of
    acrolearn's, and neither may hold ``--db``."""
    from acrolearn.outputs import check_target

    target = check_target(out, overwrite=overwrite, protect=[db])
    parent = target.parent
    stage = parent / f".{target.name}.partial"
    if stage.is_symlink() or (stage.exists() and not stage.is_dir()):
        raise OutputError(f"--out: {stage} exists and is not a staging folder of acrolearn's; move it away")
    if stage.exists() and not _own_stage(stage, study):
        raise OutputError(f"--out: {stage} exists and was not written by `acrolearn {STAGE_COMMAND}` (or holds "
                          f"other files); move it away")
    if db is not None and (stage == Path(db).resolve() or stage in Path(db).resolve().parents):
        raise OutputError(f"--db: {db} lies inside the staging folder {stage}; choose another place")
    probe = parent
    while not probe.exists():
        probe = probe.parent
    if not os.access(probe, os.W_OK):
        raise OutputError(f"--out: cannot write to {probe}")
    return stage


def cmd_reproduce_experiment(args) -> int:
    """``acrolearn reproduce experiment``: check everything, then the runs, then the outputs (docs/rig.md)."""
    import time

    from acrolearn.provenance import provenance
    from acrolearn.rig.experiment import plan
    from acrolearn.rig.study import load_study, parse_only

    t0 = time.perf_counter()
    provenance()  # read (and cached) now: the summary records the code that ran, not a later checkout
    try:
        study = load_study()
        names = parse_only(study, args.only)
        runs = study.runs if args.runs is None else args.runs
        over = _overrides(args.set)
        from acrolearn.config.rig import load_settings

        base = load_settings(args.config)
        the_plan = plan(study, names, runs, args.episodes, args.seed, base, over)
        require_name(args.out, "--out", "a folder name", OutputError)  # as `train --out ""`
        out = Path(args.out)
        stage = _check_stage(out, args.overwrite, args.db, study)
        from acrolearn.cli.decide import apart_folder, check_results

        check_results(args, apart_folder(args, "experiment-twin"), out)
    except (ConfigError, OutputError) as e:
        return _err(str(e), 2)
    store = None
    try:
        with _sigterm_raises():
            store, code = _open_store(args.db or None)
            if code is not None:
                return code
            return _run_experiment(args, study, names, the_plan, out, stage, store, t0)
    except KeyboardInterrupt as e:  # Ctrl-C or SIGTERM: the finished runs stay in the stage
        kept = (f"the finished runs are kept in {stage}; rerun the same command to resume" if stage.exists()
                else "nothing was written")
        return _err(f"interrupted; {kept}", _signal_code(e))
    finally:
        if store is not None:
            store.close()


def _start_stage(stage: Path, text: str):
    """Create the stage (its manifest says whose it is, ``plan.json`` what it holds), or keep it to
    resume when it holds the same plan; a stage of another plan (checked to be acrolearn's) is replaced."""
    import shutil

    from acrolearn.outputs import write_file_atomic, write_manifest

    plan_file = stage / PLAN_FILE
    if stage.exists():
        try:
            same = plan_file.read_text() == text
        except OSError:
            same = False
        if same:
            print(f"resuming from {stage} (runs finished there are kept)", file=sys.stderr)
            return
        shutil.rmtree(stage)  # checked by _check_stage: acrolearn's, holding only what it writes
    stage.mkdir(parents=True)
    write_manifest(stage, STAGE_COMMAND, extra={"stage": True})
    write_file_atomic(plan_file, text)


def _run_experiment(args, study, names, the_plan, out, stage, store, t0) -> int:
    import time

    from acrolearn.config.rig import from_dict
    from acrolearn.rig.experiment import jobs_for, run_jobs
    from acrolearn.rig.hal.devices import DEVICE_ERRORS
    from acrolearn.rig.safestop import RigInterrupted, RigStop
    from acrolearn.rig.study import experiment_config
    from acrolearn.rig.summary import collect, db_rows, episodes_csv, summarize

    plan_file = stage / PLAN_FILE
    text = json.dumps(the_plan, sort_keys=True)
    try:
        _start_stage(stage, text)
    except OSError as e:
        return _err(f"--out: cannot write {stage} ({e.strerror or e})", 1)
    jobs = jobs_for(study, the_plan, stage)
    from acrolearn._parallel import resolve_workers

    workers = resolve_workers(args.workers)
    print(f"reproduce experiment: {', '.join(names)}; {the_plan['runs']} run(s) each, {len(jobs)} runs on the twin "
          f"(simulated clock), {min(workers, len(jobs))} worker(s); staging in {stage}", file=sys.stderr)
    kept = f"finished runs are kept in {stage}; run the same command to resume"
    try:
        results = run_jobs(jobs, workers)
    except RigInterrupted as e:
        return _err(f"interrupted; the {kept}", _signal_code(e))
    except (RigStop, *DEVICE_ERRORS) as e:
        return _err(f"{e} ({kept})", 1)
    except OSError as e:
        return _err(f"{_oserror(e)} ({kept})", 1)
    except (ConfigError, RuntimeError) as e:
        return _err(f"{str(e).splitlines()[0]} ({kept})", 1)
    run_wall = time.perf_counter() - t0
    grouped = collect(results)
    summ = summarize(study, the_plan, grouped)
    from acrolearn.provenance import provenance

    summary = {**provenance(), "command": "acrolearn reproduce experiment", "device": "twin", "clock": "simulated",
               "runs": the_plan["runs"], "episodes": the_plan["episodes"], "seed": the_plan["seed"],
               "set": dict(parse_override(i) for i in args.set or []), "config_file": args.config,
               "workers": min(workers, len(jobs)), "wall_seconds": None, "experiments": summ}
    try:
        import tomli_w

        from acrolearn.rig.study import paper_curve, split_times
        from acrolearn.viz import rig as F

        for n in names:
            exp = study.experiments[n]
            p = the_plan["experiments"][n]
            d = stage / n
            d.mkdir(exist_ok=True)
            cfg = experiment_config(exp, from_dict(p["rig_settings"]), the_plan["episodes"])
            doc = {"provenance": provenance(),
                   "experiment": {"name": n, "title": exp.title, "description": exp.description,
                                  "paper_states": exp.states, "set": exp.set, "runs": the_plan["runs"],
                                  "seeds": [the_plan["seed"] + r for r in range(the_plan["runs"])],
                                  "swingup_s": [0.0, split_times(p["config"])[0]],
                                  "hold_s": list(split_times(p["config"]))},
                   "rig_settings": p["rig_settings"], "learn_config": p["config"]}
            (d / "config.toml").write_text(tomli_w.dumps(_toml_safe(doc)))
            (d / "episodes.csv").write_text(episodes_csv(n, grouped[n]))
        figs = _figures(F, study, names, grouped, the_plan, stage / "figures", paper_curve)
        summary["figures"] = figs
        if store is not None:
            for n in names:
                exp = study.experiments[n]
                p = the_plan["experiments"][n]
                cfg = experiment_config(exp, from_dict(p["rig_settings"]), the_plan["episodes"])
                from acrolearn.store import config_id

                store.write_experiment(cfg, db_rows(n, config_id(cfg), grouped[n], exp, p["config"]))
            summary["db"] = str(args.db)
        summary["wall_seconds"] = round(time.perf_counter() - t0, 1)
        summary["run_wall_seconds"] = round(run_wall, 1)
        (stage / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n")
        from acrolearn.outputs import commit_stage

        try:
            plan_file.unlink()
            commit_stage(stage, out, STAGE_COMMAND, overwrite=args.overwrite, protect=[args.db],
                         extra={"runs": the_plan["runs"], "episodes": the_plan["episodes"],
                                "seed": the_plan["seed"], "experiments": names})
        except BaseException:
            # still a stage of acrolearn's that the next start resumes
            from acrolearn.outputs import write_file_atomic, write_manifest

            with contextlib.suppress(OSError):
                write_manifest(stage, STAGE_COMMAND, extra={"stage": True})
                write_file_atomic(plan_file, text)
            raise
    except OutputError as e:  # --out changed meanwhile (a file appeared in it)
        return _err(f"{e} (the results are kept in {stage}; run the same command to write them)", 2)
    except Exception as e:  # disk full, a locked database
        return _err(f"writing results failed: {str(e).splitlines()[0]} (the runs are kept in {stage}; run the "
                    f"same command to write them)", 1)
    if getattr(args, "results", None) is not None:
        from acrolearn.cli.decide import apart_folder, write_apart
        from acrolearn.report.results import experiment_files

        files = experiment_files(grouped, summary["wall_seconds"], the_plan["episodes"])
        code = write_apart(args, "experiment-twin", lambda: files, STAGE_COMMAND)
        if code:
            return code
        summary["claims"] = json.loads(files["claims-pilot.json"])["counts"]
        summary["results"] = str(apart_folder(args, "experiment-twin"))
    if args.json:
        print(json.dumps(summary))
        return 0
    if "claims" in summary:
        print("experiment claims: " + ", ".join(f"{v} {k}" for k, v in summary["claims"].items()) + f"; results: "
              f"{summary['results']}")
    for n in names:
        s = summ[n]
        l10 = s["last10"]
        print(f"{n:20s} {s['runs']} x {s['episodes']} episodes of {s['episode_seconds']:g} s, {s['states']} states: "
              f"last 10 swing-up {l10['swingup_reward']['mean']:7.2f}, hold {l10['hold_reward']['mean']:7.2f}, "
              f"hold H~ {l10['hold_energy']['mean']:.2f} "
              f"(target {the_plan['experiments'][n]['config']['task']['target']:g})")
    print(f"wrote {out}/ (summary.json, figures/, one folder per experiment) in {summary['wall_seconds']:.0f} s")
    return 0


def _toml_safe(v):
    if isinstance(v, dict):
        return {str(k): _toml_safe(x) for k, x in v.items() if x is not None}
    if isinstance(v, (list, tuple)):
        return [_toml_safe(x) for x in v]
    return v


def _figures(F, study, names, grouped, the_plan, fig_dir, paper_curve) -> list[str]:
    """The comparison figures of the configurations that ran, and the energy figure of each."""
    from acrolearn.rig.study import split_times

    written = []
    smooth = study.smooth_episodes
    titles = {n: e.title for n, e in study.experiments.items()}
    for fname, spec in study.figures.items():
        members = [m for m in spec.get("members", []) if m in grouped]
        if not members or ("only_with" in spec and not any(m in grouped for m in spec["only_with"])):
            continue
        for phase, field in (("swingup", "swingup_reward"), ("hold", "hold_reward")):
            curves = {m: (grouped[m]["episodes"], grouped[m][field]) for m in members}
            ref = {m: paper_curve(study.experiments[m].paper[phase]) for m in spec.get("members", [])
                   if phase in study.experiments[m].paper}
            wins = {}
            for m in members:
                ts, te = split_times(the_plan["experiments"][m]["config"])
                wins[m] = (0.0, ts) if phase == "swingup" else (ts, te)
            name = "swing-up" if phase == "swingup" else "hold"
            fig = F.phase_curves(curves, phase, windows=wins, reference=ref, titles=titles, smooth=smooth,
                                 title=f"{spec.get('caption', fname)}: mean reward in the {name} phase")
            base = fig_dir / f"{fname}_{phase}"
            F.save_figure(fig, base, {"title": f"{spec.get('caption', fname)}, {name} phase", "source": "twin",
                                      "experiments": members, "runs": the_plan["runs"],
                                      "paper_data": sorted(study.experiments[m].paper[phase] for m in ref)})
            written += [f"figures/{base.name}.png", f"figures/{base.name}.svg"]
    ico = study.experiments.get("ICO_exp")
    for n in names:
        g = grouped[n]
        tgt = float(the_plan["experiments"][n]["config"]["task"]["target"])
        pm = pb = None
        if ico is not None and "energy_mean" in ico.paper:
            pm = paper_curve(ico.paper["energy_mean"])
            pb = paper_curve(ico.paper["energy_band"])
        fig = F.energy_band(g["episodes"], g["hold_energy"], tgt, label="twin, hold-phase mean", paper_mean=pm,
                            paper_band=pb,
                            other={"twin, mean over the whole episode": (g["episodes"],
                                                                         np.nanmean(g["mean_energy"], axis=0))},
                            title=f"{study.experiments[n].title}: scaled energy per episode "
                                  f"(paper: 10 rig runs, c_exp = 7.06)")
        base = fig_dir / f"energy_{n}"
        F.save_figure(fig, base, {"title": f"{n}: scaled energy over runs", "source": "twin", "experiment": n,
                                  "runs": the_plan["runs"], "paper_data": "exp_energy_mean_10runs.csv, "
                                                                          "exp_energy_band_10runs.csv"})
        written += [f"figures/{base.name}.png", f"figures/{base.name}.svg"]
    return written
