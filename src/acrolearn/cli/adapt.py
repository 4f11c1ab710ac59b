"""``acrolearn robustness --adapt EPISODE``: the plant changes at EPISODE and the learners keep
learning; the recovery time K of each (:mod:`acrolearn.experiments.adaptation`)."""

from __future__ import annotations

import json

from acrolearn.cli.common import _check_out, _err, _fault, _once, _Saved, _staged, command_errors
from acrolearn.config.errors import ConfigError

#: the learners of the adaptation experiment by default: the paper's, the general one, the adaptive one
DEFAULT_LEARNERS = ("ico", "ico-physical", "ico-adaptive")
#: episodes of learning on the changed plant by default (--adapt-episodes)
ADAPT_EPISODES = 100
#: runs of each learner by default (--train-runs): docs/general-learner.md's measurement
ADAPT_RUNS = 10
#: the sweep's options that --adapt does not use (it scores the learners by their learning curves)
SWEEP_ONLY = (("--seeds", "seeds"), ("--seconds", "seconds"), ("--last-seconds", "last_seconds"),
              ("--start-set", "start_set"))


def add_options(rb, episodes) -> None:
    """The options of the adaptation mode on the ``robustness`` parser (``episodes``: the episode domain)."""
    rb.add_argument("--adapt", type=episodes, metavar="EPISODE",
                    help="change the plant after EPISODE episodes of nominal training and keep learning; report "
                         "the recovery time K (perturbations m2, servo, d1, delay; see docs/general-learner.md)")
    rb.add_argument("--adapt-episodes", type=episodes,
                    help=f"with --adapt: episodes of learning on the changed plant (default {ADAPT_EPISODES})")
    rb.add_argument("--learner", action="append", metavar="PRESET",
                    help=f"with --adapt: the learners' presets (default {', '.join(DEFAULT_LEARNERS)})")


def _configs(args) -> list:
    from acrolearn.config.presets import load_preset

    if args.paper_policy or args.physical_policy or args.robust_policy:
        raise ConfigError("--adapt: trains its learners (--learner); --paper-policy, --physical-policy and "
                          "--robust-policy are not used with it")
    if args.train_episodes is not None:
        raise ConfigError("--train-episodes: not with --adapt (the nominal training lasts --adapt episodes)")
    if args.db is not None:
        raise ConfigError("--db: --adapt writes no database rows; its result goes to --out")
    for option, name in SWEEP_ONLY:
        if getattr(args, name, None) is not None:
            raise ConfigError(f"{option}: not with --adapt (it scores the learners by their learning curves, not by "
                              f"closed-loop runs from a set of starts)")
    if args.adapt_episodes is None:
        args.adapt_episodes = ADAPT_EPISODES
    if args.train_runs is None:
        args.train_runs = ADAPT_RUNS
    if args.train_runs < 2:
        raise ConfigError(f"--train-runs: must be >= 2 with --adapt (K's interval is a bootstrap over runs, and the "
                          f"reference from scratch has as many; default {ADAPT_RUNS}), got {args.train_runs}")
    _once("--learner", args.learner)
    _once("--perturbation", args.perturbation)
    cfgs = []
    for p in args.learner or DEFAULT_LEARNERS:
        try:
            cfgs.append(load_preset(p, {"run.runs": args.train_runs}))
        except ConfigError as e:  # the line names the option (it said "preset:")
            raise ConfigError(f"--learner: {str(e).removeprefix('preset: ')}") from None
    return cfgs


def cmd_adapt(args) -> int:
    from acrolearn.experiments.adaptation import check_changes, k_text, run
    from acrolearn.outputs import OutputError
    from acrolearn.provenance import provenance

    try:
        cfgs = _configs(args)
        changes = check_changes(args.perturbation)
        _check_out(args.out, overwrite=args.overwrite)  # before training
    except (ConfigError, OutputError) as e:
        return _err(str(e), 2)
    saved = _Saved(args.out, lambda items: "")
    results = {}
    try:
        with _staged(args.out, "robustness", overwrite=args.overwrite, state=saved.state) as stage:
            for cfg in cfgs:
                results[cfg.name] = {**run(cfg, changes, at=args.adapt, after=args.adapt_episodes,
                                           workers=args.workers), "config": cfg.to_toml()}
            if stage is not None:
                doc = {**provenance(), "adapt": args.adapt, "adapt_episodes": args.adapt_episodes,
                       "runs": args.train_runs, "learners": results}
                (stage / "adaptation.json").write_text(json.dumps(doc, indent=1) + "\n")
    except command_errors() as e:
        return _fault(e, saved)
    if args.json:
        print(json.dumps({k: {p: c["recovery"] for p, c in v["changes"].items()} for k, v in results.items()}))
        return 0
    for name, res in results.items():
        nom = res["nominal_final_lc30"]
        print(f"{name}: nominal final LC30 {nom['mean']:.3f} ({res['runs']} runs, change after episode {res['at']})")
        for p, c in res["changes"].items():
            rec = c["recovery"]
            print(f"  {p} {c['level']:g} {c['unit']}: K {k_text(rec)}; reference {rec['reference']:.3f}, "
                  f"final LC30 after {c['final_lc30_after']['mean']:.3f}")
    return 0
