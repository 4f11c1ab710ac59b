"""``acrolearn simulate|evaluate|robustness|tune``: one controller in closed loop, a learned policy's
greedy score, every controller under plant changes, the classical controllers' gains."""

from __future__ import annotations

import json
import math

from acrolearn.cli.common import (
    _check_out,
    _check_step,
    _err,
    _fault,
    _once,
    _open_store,
    _overrides,
    _Saved,
    _staged,
    actuator_option,
    command_errors,
    db_option,
    json_option,
    out_options,
    resolve_config,
    set_option,
    workers_option,
)
from acrolearn.config.errors import ConfigError


def _check_target(cfg, what="--h-target"):
    """An energy target the grid can hold: the speed at the bottom must stay inside it."""
    if cfg.task.kind != "energy":
        return
    h = cfg.target_value
    vmax = cfg.grid.thetad_max
    if math.sqrt(2 * h) >= vmax:
        a = cfg.energy_coefficient
        raise ConfigError(f"{what}: H_d = {h / a:.3g} alpha needs theta_d = {math.sqrt(2 * h):.2f} rad/s at the "
                          f"bottom, outside the grid's range +-{vmax:g} rad/s "
                          f"(allowed: H_d < {vmax**2 / 2 / a:.3g} alpha)")


def _check_steps(seconds, cfg, what="--seconds"):
    """A closed-loop run of ``seconds`` records every step: at most MAX_STEPS_PER_EPISODE of them."""
    from acrolearn.config.schema import MAX_STEPS_PER_EPISODE

    if seconds / cfg.run.dt > MAX_STEPS_PER_EPISODE:
        raise ConfigError(f"{what}: {seconds:g} s at run.dt = {cfg.run.dt:g} s is {seconds / cfg.run.dt:.4g} steps; "
                          f"allowed at most {MAX_STEPS_PER_EPISODE:,} (MAX_STEPS_PER_EPISODE)")


def cmd_simulate(args) -> int:
    import numpy as np

    from acrolearn.control.factory import load_gains, make_controller
    from acrolearn.control.tabular import TabularPolicy
    from acrolearn.outputs import OutputError
    from acrolearn.sim.metrics import metrics
    from acrolearn.sim.rollout import simulate

    try:
        given = _overrides(args.set)
        for k in ("task.target", "task.target_unit"):  # --h-target (default 1.3) would replace them unseen
            if k in given:
                raise ConfigError(f"--set {k}: simulate takes the energy target from --h-target (H_d / alpha, "
                                  "default 1.3); give --h-target instead")
        given = given.get("task.kind")  # checked before the preset: its target unit would be named
        if (kind := given or resolve_config(args.preset, args.set, None).task.kind) == "rotation":
            where = "--set task.kind" if given else f"--preset {args.preset}"
            raise ConfigError(f"{where}: simulate runs an energy task, its target H_d set by --h-target; "
                              f"a {kind} task (task.kind = {kind!r}) is not supported")
        ov = {"task.target": args.h_target, "task.target_unit": "alpha"}
        if args.actuator:
            ov["actuator.model"] = args.actuator
        cfg = resolve_config(args.preset, args.set, ov)
        _check_target(cfg)
        if args.seconds <= 0:
            raise ConfigError(f"--seconds: must be > 0, got {args.seconds}")
        _check_step(cfg.run.dt, seconds=args.seconds)
        _check_steps(args.seconds, cfg)
        if args.h0 < 0:
            raise ConfigError(f"--h0: must be >= 0 (in units of alpha), got {args.h0}")
        if args.policy is not None and args.controller != "learned":
            raise ConfigError(f"--policy: only with --controller learned (the {args.controller} controller has "
                              "gains, no policy)")
        if args.controller == "learned":
            if not args.policy:
                raise ConfigError("--policy: the learned controller needs --policy MODEL.npz")
            ctrl = TabularPolicy.from_file(args.policy, cfg)
        else:
            gains = load_gains(cfg.actuator.model)
            ctrl = make_controller(args.controller, gains[args.controller])
        _check_out(args.out, overwrite=args.overwrite, protect=[args.policy])
    except (ConfigError, OutputError) as e:
        return _err(str(e), 2)
    a = cfg.energy_coefficient
    saved = _Saved(args.out, None)  # no database: "written" or "nothing written"
    try:
        with _staged(args.out, "simulate", overwrite=args.overwrite, protect=[args.policy],
                     config_toml=cfg.to_toml(), state=saved.state) as stage:
            rng = np.random.default_rng(args.seed)
            tr = simulate(ctrl, cfg, args.seconds, h0=args.h0 * a, rng=rng)
            m = metrics(tr, cfg.target_value, a, args.seconds / 2)
            summary = {"controller": args.controller, "actuator": cfg.actuator.model,
                       "h_target_over_alpha": args.h_target, "h0_over_alpha": args.h0, "seconds": args.seconds,
                       "seed": args.seed, **m}
            if stage is not None:
                _write_simulation(stage, args, cfg, tr, summary)
    except command_errors() as e:
        return _fault(e, saved)
    if args.json:
        print(json.dumps(summary))
    else:
        print(", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in summary.items()))
    return 0


def _write_simulation(stage, args, cfg, tr, summary):
    """config.toml, trajectory.parquet, energy and phase figures, metrics.json of `simulate --out`."""
    import numpy as np

    from acrolearn.control.orbit import orbit_period, target_trajectory
    from acrolearn.provenance import provenance
    from acrolearn.store.artifacts import config_toml_with_provenance, write_parquet
    from acrolearn.viz import figures as plots

    a = cfg.energy_coefficient
    (stage / "config.toml").write_text(config_toml_with_provenance(cfg))
    write_parquet(stage / "trajectory.parquet", tr, cfg)
    meta = {"config_toml": cfg.to_toml(), "controller": args.controller}
    plots.save_figure(plots.controller_energy({args.controller: tr}, cfg.target_value, a,
                                              title=f"{args.controller}: H_d = {args.h_target} α"),
                      stage / "energy", meta)
    T = orbit_period(cfg.target_value, a)
    orbit = target_trajectory(np.linspace(0, T, 400), cfg.target_value, a)
    plots.save_figure(plots.phase_portrait({args.controller: tr}, orbit, last_seconds=min(50, args.seconds)),
                      stage / "phase", meta)
    (stage / "metrics.json").write_text(json.dumps({**provenance(), **summary}, indent=2) + "\n")


def cmd_evaluate(args) -> int:
    import numpy as np

    from acrolearn.control.tabular import TabularPolicy
    from acrolearn.sim.rollout import evaluate

    if args.seconds <= 0 or args.runs < 1:
        return _err("--seconds: must be > 0; --runs: must be >= 1", 2)
    if args.last_seconds is not None and args.last_seconds > args.seconds:
        return _err(f"--last-seconds: must be <= --seconds ({args.seconds:g}), got {args.last_seconds:g}", 2)
    last = min(300.0, args.seconds) if args.last_seconds is None else args.last_seconds  # default: the last 300 s
    try:
        pol = TabularPolicy.from_file(args.policy)
        cfg = pol.cfg
        if args.set:  # a changed plant; the grid, actions and state encoder must stay the model's
            cfg = cfg.with_overrides(_overrides(args.set))
            pol = TabularPolicy.from_file(args.policy, cfg)
        _check_step(cfg.run.dt, seconds=args.seconds, last_seconds=last)
        _check_steps(args.seconds, cfg)
    except ConfigError as e:
        return _err(str(e), 2)
    rows = [evaluate(pol, cfg, args.seconds, np.random.default_rng(s), last_seconds=last)
            for s in range(args.runs)]
    out = {"policy": str(args.policy), "config": cfg.name, "actuator": cfg.actuator.model, "runs": args.runs,
           "seconds": args.seconds, "last_seconds": rows[0]["last_seconds"]}
    for k in ("score", "rms", "grid_exits"):
        vals = np.array([r[k] for r in rows], dtype=float)
        out[k] = float(vals.mean())
        out[k + "_std"] = float(vals.std())
    out["per_start"] = rows
    if args.json:
        print(json.dumps(out))
    else:
        print(f"greedy score (mean reward per step, last {out['last_seconds']:g} s): {out['score']:.4f} ± "
              f"{out['score_std']:.4f}; RMS {out['rms']:.4f}; grid exits {out['grid_exits']:.1f} "
              f"({args.runs} starts)")
    return 0


#: the sweep's defaults of the options that `robustness --adapt` does not take or defaults otherwise (None
#: on the parser, so that --adapt can tell an option given from its default)
SWEEP_DEFAULTS = {"train_runs": 1, "seeds": 5, "seconds": 600.0, "start_set": "full"}


def cmd_robustness(args) -> int:
    from acrolearn.config.presets import load_preset
    from acrolearn.experiments.robustness import PERTURBATIONS, default_controllers, figures, run
    from acrolearn.outputs import OutputError
    from acrolearn.provenance import provenance
    from acrolearn.rig.observer import TwinImu

    if getattr(args, "adapt", None) is not None:  # the plant changes while learning: acrolearn.cli.adapt
        from acrolearn.cli.adapt import cmd_adapt

        return cmd_adapt(args)
    for option, value in (("--adapt-episodes", getattr(args, "adapt_episodes", None)),
                          ("--learner", getattr(args, "learner", None))):
        if value is not None:  # else the sweep would run, for hours, without what was asked
            return _err(f"{option}: only with --adapt EPISODE (the plant changes while the learners keep learning)", 2)
    if None not in (args.paper_policy, args.physical_policy, args.robust_policy):  # no learner is trained here
        for option, value in (("--train-episodes", args.train_episodes), ("--train-runs", args.train_runs)):
            if value is not None:  # else ignored
                return _err(f"{option}: only when a learner is trained here; --paper-policy, --physical-policy "
                            f"and --robust-policy give every learner's policy", 2)
    args.train_runs = SWEEP_DEFAULTS["train_runs"] if args.train_runs is None else args.train_runs
    args.seeds = SWEEP_DEFAULTS["seeds"] if args.seeds is None else args.seeds
    args.seconds = SWEEP_DEFAULTS["seconds"] if args.seconds is None else args.seconds
    args.start_set = SWEEP_DEFAULTS["start_set"] if args.start_set is None else args.start_set
    protect = [args.db, args.paper_policy, args.physical_policy, args.robust_policy]
    try:
        _once("--perturbation", args.perturbation)
        for p in args.perturbation or []:
            if p not in PERTURBATIONS:
                raise ConfigError(f"--perturbation: unknown perturbation {p!r}; allowed: {', '.join(PERTURBATIONS)}")
        if args.seeds < 1 or args.seconds <= 0:
            raise ConfigError("--seeds: must be >= 1; --seconds: must be > 0")
        if args.last_seconds is not None and args.last_seconds > args.seconds:
            raise ConfigError(f"--last-seconds: must be <= --seconds ({args.seconds:g}), got {args.last_seconds:g}")
        _check_step(load_preset("ico").run.dt, seconds=args.seconds, last_seconds=args.last_seconds)  # the learners' dt
        ov = {}
        if args.train_episodes is not None:
            ov["run.episodes"] = args.train_episodes
        _check_out(args.out, overwrite=args.overwrite, protect=protect)  # before training the learners
    except (ConfigError, OutputError) as e:
        return _err(str(e), 2)
    saved = _Saved(args.out, lambda items: f"the robustness rows are saved in {args.db}")

    store = None
    try:
        ctrls = default_controllers(args.paper_policy, args.physical_policy, train_runs=args.train_runs, overrides=ov,
                                    workers=args.workers, robust_policy=args.robust_policy)
        store, code = _open_store(args.db)
        if code is not None:
            return code
        with _staged(args.out, "robustness", overwrite=args.overwrite, protect=protect, state=saved.state) as stage:
            res = run(ctrls, args.perturbation, random_starts=args.seeds, seconds=args.seconds,
                      last_seconds=min(300.0 if args.last_seconds is None else args.last_seconds, args.seconds),
                      workers=args.workers, fixed_starts=args.start_set == "full", observer=TwinImu())
            summary = {**provenance(), "random_starts": args.seeds, "seconds": args.seconds,
                       "last_seconds": res["last_seconds"], "scores": res["scores"], "summary": res["summary"]}
            if store is not None:
                with store:
                    store.write_robustness(res)
                    saved.items.append(True)
            if stage is not None:
                summary["figures"] = figures(res, stage)
                (stage / "robustness.json").write_text(json.dumps({**summary, "std": res["std"], "rows": res["rows"]},
                                                                  indent=1) + "\n")
    except command_errors() as e:  # a policy file that does not fit: its line alone, exit 2
        return _fault(e, saved)
    finally:
        if store is not None:
            store.close()
    if args.json:
        print(json.dumps(res["scores"]))
    else:
        for label, per in res["scores"].items():
            print(label)
            for p, levels in per.items():
                sm = res["summary"][label][p]
                print(f"  {p:8s} " + "  ".join(f"{k}: {v:.3f} [{sm[k]['ci_low']:.3f}, {sm[k]['ci_high']:.3f}] "
                                               f"worst {sm[k]['worst_run']:.3f} up {sm[k]['swing_up']:.0%}"
                                               for k, v in levels.items()))
    return 0


def _levels(text: str) -> tuple[float, ...]:
    """``--levels 0.75,1.0``: energy targets H_d / alpha, each in (0, 2)."""
    try:
        out = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise ConfigError(f"--levels: a comma-separated list of H_d / alpha values in (0, 2); got {text!r}") from None
    if not out or any(not (0.0 < x < 2.0) for x in out):
        raise ConfigError(f"--levels: each H_d / alpha must lie in (0, 2); got {text!r}")
    _once("--levels", out)  # a level given twice would weigh twice in the score
    return out


def cmd_tune(args) -> int:
    from acrolearn.experiments.comparison import tune

    try:
        levels = _levels(args.levels) if args.levels is not None else None
        res = tune(args.controller, args.actuator, workers=args.workers, **({"levels": levels} if levels else {}))
    except ConfigError as e:
        return _err(str(e), 2)
    if args.json:
        print(json.dumps(res))
        return 0
    block = args.controller if not args.levels else f"{args.controller}-ico"
    print(f"[{block}.{args.actuator}]  # acrolearn tune --controller {args.controller} "
          f"--actuator {args.actuator}" + (f" --levels {args.levels}" if args.levels else ""))
    for k, v in res["best"].items():
        print(f"{k} = {v}")
    print(f"score = {res['best_score']:.4f}\nworst = {res['table'][0]['worst']:.4f}")
    return 0


def add_parser(sub) -> None:
    from acrolearn.config.domains import H0, SIM_SECONDS, WINDOW_SECONDS, arg_type
    from acrolearn.config.schema import RunParams, TaskParams

    runs, episodes, seed = (arg_type((RunParams, k)) for k in ("runs", "episodes", "seed"))
    sm = sub.add_parser("simulate", help="run one controller in closed loop and record the trajectory",
                        parents=[actuator_option(), set_option(),
                                 out_options(help="folder: trajectory.parquet, energy/phase figures, metrics.json"),
                                 json_option()])
    sm.add_argument("--controller", required=True, choices=["learned", "smc", "pumping"])
    sm.add_argument("--policy", help="MODEL.npz of a training (for --controller learned)")
    sm.add_argument("--preset", default="ico")
    sm.add_argument("--h-target", type=arg_type((TaskParams, "target")), default=1.3,
                    help="H_d in units of alpha (default 1.3)")
    sm.add_argument("--h0", type=arg_type(H0), default=0.02, help="start energy in units of alpha")
    sm.add_argument("--seconds", type=arg_type(SIM_SECONDS), default=300.0)
    sm.add_argument("--seed", type=seed, default=0, help="start phase seed")
    sm.set_defaults(func=cmd_simulate)

    ev = sub.add_parser("evaluate", help="greedy evaluation of a learned policy (no exploration)",
                        parents=[set_option("evaluate on a changed plant"), json_option()])
    ev.add_argument("--policy", required=True, help="MODEL.npz of a training")
    ev.add_argument("--seconds", type=arg_type(SIM_SECONDS), default=1000.0)
    ev.add_argument("--last-seconds", type=arg_type(WINDOW_SECONDS),
                    help="the scored window at the end [s] (default: the last 300 s, or the whole run if shorter)")
    ev.add_argument("--runs", type=runs, default=3, help="start seeds 0..N-1 (theta from the start distribution)")
    ev.set_defaults(func=cmd_evaluate)

    rb = sub.add_parser("robustness", help="every controller under plant changes it was not trained for",
                        parents=[out_options(), db_option(), workers_option(), json_option()])
    rb.add_argument("--perturbation", action="append",
                    help="only these (m2, d1, noise, delay, servo, combined, imu: the twin's IMU noise and bias "
                         "through the rig's estimator)")
    rb.add_argument("--paper-policy", help="MODEL.npz or training folder of the paper's learner (default: train)")
    rb.add_argument("--physical-policy", help="MODEL.npz or training folder of the new learner (default: train)")
    rb.add_argument("--robust-policy", help="MODEL.npz or training folder of ico-robust (default: train)")
    rb.add_argument("--train-episodes", type=episodes, help="episodes when a learner is trained here")
    rb.add_argument("--train-runs", type=runs, help="runs when a learner is trained here (default 1; with --adapt "
                                                     "10, and at least 2: K's interval is over runs)")
    rb.add_argument("--seeds", type=runs,
                    help="random starts from held-out seeds, beside the 11 fixed starts (default 5)")
    rb.add_argument("--start-set", choices=["full", "random"],
                    help="full: the fixed starts (theta0 0, +-1, +-3, +-6, +-10, +-20 deg) and the random ones; "
                         "random: the random ones only (default full)")
    rb.add_argument("--seconds", type=arg_type(SIM_SECONDS), help="each start's closed-loop run [s] (default 600)")
    rb.add_argument("--last-seconds", type=arg_type(WINDOW_SECONDS),
                    help="the scored window at the end [s] (default: the last 300 s, or the whole run if shorter)")
    from acrolearn.cli.adapt import add_options

    add_options(rb, episodes)
    rb.set_defaults(func=cmd_robustness)

    tu = sub.add_parser("tune", help="grid-search the gains of a classical controller (presets/controllers.toml)",
                        parents=[actuator_option("paper"), workers_option(), json_option()])
    tu.add_argument("--controller", required=True, choices=["smc", "pumping"])
    tu.add_argument("--levels", help="H_d / alpha values to tune for, comma-separated (default 0.75,1.0,1.2, "
                                     "the comparison's; 1.3 is the ICO's target, used by `robustness`)")
    tu.set_defaults(func=cmd_tune)
