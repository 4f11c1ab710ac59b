"""Robustness of every controller to plant changes it was not trained or tuned for.

Modelled on the DFKI double_pendulum benchmark: each controller is trained or tuned at
the nominal plant and evaluated, not retrained, under one perturbation at a time
(:data:`PERTURBATIONS`, four levels or more each, several start seeds).  The score is
the greedy mean reward per step over the last ``last_seconds`` of a run that starts from
the task's start distribution (:func:`acrolearn.sim.rollout.evaluate`).

``imu``: the controller sees theta and theta_d as the rig's estimator computes them from the
twin's fake-IMU samples of the true state, the twin's IMU noise and bias times the level; level
0 is the ideal measurement every other perturbation uses (the controller is not wrapped).  The
rig's code does the sensing, and the layers forbid this module to import it: :func:`run` takes
it as ``observer`` (``acrolearn.rig.observer.TwinImu()``, which the CLI passes).  It is not in
:data:`COMBINED`: adding it would change the committed ``combined`` scores.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from acrolearn.config.errors import ConfigError, require_name
from acrolearn.config.presets import load_preset
from acrolearn.config.schema import Config
from acrolearn.control.base import Controller
from acrolearn.control.tabular import TabularPolicy
from acrolearn.experiments.scoring import start_set, summarize
from acrolearn.mdp.rewards import energy_and_reward
from acrolearn.sim.closedloop import Observation, Plant
from acrolearn.sim.rollout import evaluate

# name -> (what it changes, unit, levels; the nominal level is the one equal to NOMINAL[name])
PERTURBATIONS = {
    "m2": ("link-2 mass, relative change", "%", (-25.0, -12.5, 0.0, 12.5, 25.0)),
    "d1": ("link-1 damping, multiple of nominal", "x", (0.0, 0.5, 1.0, 2.0, 3.0)),
    "noise": ("Gaussian noise on measured theta [rad] and theta_d [rad/s], sigma", "rad, rad/s",
              (0.0, 0.01, 0.02, 0.05, 0.1)),
    "delay": ("actuation delay", "ms", (0.0, 10.0, 20.0, 30.0, 50.0)),
    # the servo's rate and acceleration limits (actuator.servo_speed); the commanded step is kept
    "servo": ("servo speed, relative change (the commanded angle step kept)", "%", (-25.0, -12.5, 0.0, 12.5, 25.0)),
    "combined": ("every perturbation at its mid level (COMBINED): 0 off, 1 on", "", (0.0, 1.0)),
    # the rig's sensing (acrolearn.rig.observer): 0 is the ideal measurement
    "imu": ("IMU noise and gyro bias through the rig's estimator, multiple of the twin's", "x", (0.0, 1.0, 2.0, 5.0)),
}
NOMINAL = {"m2": 0.0, "d1": 1.0, "noise": 0.0, "delay": 0.0, "servo": 0.0, "combined": 0.0, "imu": 0.0}
# perturbations that need run's ``observer`` (the rig's sensing)
OBSERVED = ("imu",)
# the combination: each perturbation at the middle of its range, on the side that hurts; without
# imu, whose scores need the rig's observer and which would change the committed combined scores
COMBINED = {"m2": -12.5, "d1": 2.0, "noise": 0.02, "delay": 20.0, "servo": -12.5}


@dataclass
class Perturbed(Controller):
    """A controller that sees noisy measurements and whose commands arrive late."""

    inner: Controller
    noise: float = 0.0  # sigma on theta [rad] and theta_d [rad/s]
    delay_steps: int = 0
    seed: int = 0

    @property
    def name(self):
        return self.inner.name

    def reset(self, plant: Plant):
        self.inner.reset(plant)
        self.T = plant.T
        self.rng = np.random.default_rng(self.seed + 7919)
        self.queue = deque([plant.c] * self.delay_steps)

    def restarted(self):
        if hasattr(self.inner, "restarted"):
            self.inner.restarted()

    def command(self, obs: Observation) -> float:
        if self.noise > 0:
            n = self.rng.normal(0.0, self.noise, 2)
            th, om = (obs.theta + n[0]) % (2 * math.pi), obs.theta_d + n[1]
            obs = replace(obs, theta=th, theta_d=om, energy=energy_and_reward(om, math.cos(th), self.T)[0])
        c = self.inner.command(obs)
        if self.delay_steps:
            self.queue.append(c)
            c = self.queue.popleft()
        return c


def levels_of(name: str, level: float) -> dict[str, float]:
    """Perturbation -> level that ``name`` at ``level`` applies (``combined`` at 1: all of COMBINED)."""
    if name not in PERTURBATIONS:
        raise ConfigError(f"--perturbation: unknown perturbation {name!r}; allowed: {', '.join(PERTURBATIONS)}")
    if name == "combined":
        return dict(COMBINED) if level else {}
    return {name: level}


def perturbed_config(cfg: Config, name: str, level: float) -> Config:
    """The plant (and servo) of ``cfg`` under one perturbation; noise and delay leave it as is.

    ``servo``: the rate and acceleration limits times (1 + level/100) (``actuator.servo_speed``),
    the commanded angle step of a1/a2 unchanged."""
    ov = {}
    for p, lev in levels_of(name, level).items():
        if p == "m2":
            ov["plant.m2"] = cfg.plant.m2 * (1 + lev / 100.0)
        elif p == "d1":
            ov["plant.d1"] = cfg.plant.d1 * lev
        elif p == "servo":
            ov["actuator.servo_speed"] = cfg.actuator.servo_speed * (1 + lev / 100.0)
    return cfg.with_overrides(ov) if ov else cfg


def level_name(name: str, level: float) -> str:
    return "nominal" if level == NOMINAL[name] else f"{level:g}"


def _job(spec):
    kind, params, cfg_toml, pert, level, seed, theta0, seconds, last, observer = spec
    cfg = Config.from_toml(cfg_toml)
    pcfg = perturbed_config(cfg, pert, level)
    from acrolearn.control.factory import make_controller

    inner = make_controller(kind, {} if kind == "learned" else params, policy=params, cfg=cfg)
    lv = levels_of(pert, level)
    delay = int(round(lv.get("delay", 0.0) / 1000.0 / cfg.run.dt))
    ctrl = Perturbed(inner, noise=lv.get("noise", 0.0), delay_steps=delay, seed=seed)
    if lv.get("imu", 0.0) != 0.0:  # outermost: the noise and delay act on what the estimator gives
        ctrl = observer(ctrl, lv["imu"], seed)
    return evaluate(ctrl, pcfg, seconds, last_seconds=last, theta0=theta0)


def _policies(kind, params) -> list:
    """The trained runs of a controller: a learned one's policies (one array or a list), else its gains."""
    if kind == "learned" and isinstance(params, (list, tuple)):
        return list(params)
    return [params]


def run(controllers: dict[str, tuple[str, object, Config]], perturbations=None, random_starts: int = 5,
        seconds: float = 600.0, last_seconds: float = 300.0, workers: int | None = None,
        fixed_starts: bool = True, observer=None) -> dict:
    """Evaluate every controller under every perturbation level, from every start of the evaluation set.

    controllers: label -> (kind "learned"|"smc"|"pumping"|"pumping+smc", a policy array, a list of them
    (one per trained run) or a gains dict, the nominal config it runs on).  The starts are
    :func:`acrolearn.experiments.scoring.start_set` (``random_starts`` of them from held-out
    seeds; without ``fixed_starts`` only those).  Returns {"scores": label -> perturbation -> level
    name -> mean over runs x starts, "summary": ... -> :func:`acrolearn.experiments.scoring.summarize`,
    "std": the standard deviation over runs x starts, "rows": one per run x start, its ``seed``
    the index run * starts + start}.

    observer: ``observer(controller, level, seed) -> controller``, the sensing of ``imu`` at a level
    > 0 (``acrolearn.rig.observer.TwinImu()``; picklable for the workers).  The default
    perturbations are every one of :data:`PERTURBATIONS`, ``imu`` only where an observer is given;
    ``imu`` asked for without one is a ConfigError.
    """
    from acrolearn._parallel import parallel_map

    perts = list(perturbations or [p for p in PERTURBATIONS if observer is not None or p not in OBSERVED])
    for p in perts:
        if p not in PERTURBATIONS:
            raise ConfigError(f"--perturbation: unknown perturbation {p!r}; allowed: {', '.join(PERTURBATIONS)}")
        if p in OBSERVED and observer is None:
            raise ConfigError(f"--perturbation: {p} needs the rig's sensing "
                              "(observer=acrolearn.rig.observer.TwinImu())")
    specs, keys = [], []
    for label, (kind, params, cfg) in controllers.items():
        text = cfg.to_toml()
        starts = start_set(cfg.task.start_theta_deg, random_starts, fixed_starts)
        for r, par in enumerate(_policies(kind, params)):
            for p in perts:
                for lev in PERTURBATIONS[p][2]:
                    for j, (name, th0) in enumerate(starts):
                        specs.append((kind, par, text, p, lev, j, th0, seconds, last_seconds, observer))
                        keys.append((label, p, lev, r, j, name, len(starts)))
    # one episode per task: the specs run controller by controller, and a sliding-mode episode costs
    # about 3x a learner's, so the default chunks (a quarter of a worker's share) left one worker idle
    # for minutes at the end; an episode's spec pickles in well under a millisecond
    res = parallel_map(_job, specs, workers, chunksize=1)
    rows = [{"controller": k[0], "perturbation": k[1], "level": k[2], "level_name": level_name(k[1], k[2]),
             "seed": k[3] * k[6] + k[4], "run": k[3], "start": k[5], **r} for k, r in zip(keys, res, strict=True)]
    scores: dict = {}
    std: dict = {}
    summary: dict = {}
    for label in controllers:
        scores[label], std[label], summary[label] = {}, {}, {}
        for p in perts:
            scores[label][p], std[label][p], summary[label][p] = {}, {}, {}
            for lev in PERTURBATIONS[p][2]:
                mine = [r for r in rows if r["controller"] == label and r["perturbation"] == p and r["level"] == lev]
                n_runs = max(r["run"] for r in mine) + 1
                grid = [[r for r in mine if r["run"] == k] for k in range(n_runs)]
                sm = summarize([[r["score"] for r in g] for g in grid], [[r["swing_up_s"] for r in g] for g in grid])
                name = level_name(p, lev)
                scores[label][p][name] = sm["mean"]
                std[label][p][name] = float(np.std([r["score"] for r in mine]))
                summary[label][p][name] = sm
    return {"scores": scores, "std": std, "summary": summary, "rows": rows, "random_starts": random_starts,
            "fixed_starts": fixed_starts,
            "seconds": seconds, "last_seconds": last_seconds, "perturbations": {p: PERTURBATIONS[p] for p in perts}}


def figures(result: dict, out_dir) -> list[str]:
    """One figure per perturbation: score against level, a curve per controller (with the 95 %
    interval of :func:`run`'s summary where the result has one, else +- the standard deviation)."""
    from pathlib import Path

    from matplotlib.figure import Figure

    from acrolearn.viz.figures import save_figure

    out_dir = Path(out_dir)
    names = []
    for p, (what, unit, levels) in result["perturbations"].items():
        fig = Figure(figsize=(7.0, 4.2), dpi=100)
        ax = fig.subplots()
        for label, per in result["scores"].items():
            y = [per[p][level_name(p, lev)] for lev in levels]
            if "summary" in result:
                sm = [result["summary"][label][p][level_name(p, lev)] for lev in levels]
                e = [[v - s["ci_low"] for v, s in zip(y, sm, strict=True)],
                     [s["ci_high"] - v for v, s in zip(y, sm, strict=True)]]
            else:
                e = [result["std"][label][p][level_name(p, lev)] for lev in levels]
            ax.errorbar(levels, y, yerr=e, marker="o", capsize=3, label=label)
        ax.axvline(NOMINAL[p], color="0.5", ls=":", lw=1)
        ax.set_xlabel(f"{what} [{unit}]" if unit else what)
        ax.set_ylabel(f"score: mean reward per step, last {result['last_seconds']:g} s")
        ax.set_title(f"Robustness: {p}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
        fig.tight_layout()
        save_figure(fig, out_dir / f"robustness-{p}", {"title": f"robustness {p}", "source": "acrolearn robustness"})
        names.append(f"robustness-{p}.png")
    return names


def load_policies(path) -> tuple[list, Config]:
    """The policies of ``path``: one MODEL.npz, or a training folder (``acrolearn train --out``:
    every ``models/run-*.npz``, which must share one config); with that config."""
    from pathlib import Path

    require_name(path, "policy", "a file or folder name (MODEL.npz or a training folder)")
    path = Path(path)
    files = sorted((path / "models").glob("run-*.npz")) if path.is_dir() else [path]
    if not files:
        raise ConfigError(f"policy: {path} holds no models/run-*.npz")
    pols = [TabularPolicy.from_file(f) for f in files]
    cfg = pols[0].cfg
    for f, pol in zip(files, pols, strict=True):
        if pol.cfg.to_toml() != cfg.to_toml():
            raise ConfigError(f"policy: {f} was learned with another config than {files[0]}")
    return [pol.policy for pol in pols], cfg


LEARNERS = (("paper learner (paper actuator)", "ico"), ("new learner (physical actuator)", "ico-physical"),
            ("robust learner (physical actuator)", "ico-robust"))
#: the command-line option that gives each of LEARNERS' policies (named in a refusal)
POLICY_OPTIONS = ("--paper-policy", "--physical-policy", "--robust-policy")


def default_controllers(paper_policy=None, physical_policy=None, train_runs: int = 1, overrides=None,
                        workers=None, robust_policy=None) -> dict:
    """The controllers of the comparison, at the nominal ICO plant.

    paper_policy / physical_policy / robust_policy: a MODEL.npz or a training folder (every run's
    policy, :func:`load_policies`); when not given, the paper's learner (``ico``, paper actuator),
    the general learner (``ico-physical``) and the robust one (``ico-robust``) are trained here
    (``train_runs`` runs, every run's policy is used).
    """
    from acrolearn.control.factory import load_gains
    from acrolearn.learning.train import train

    out = {}
    given = {}  # every policy file is read (and refused) before any learner is trained
    for (label, preset), path, option in zip(LEARNERS, (paper_policy, physical_policy, robust_policy),
                                             POLICY_OPTIONS, strict=True):
        if path is not None:
            try:
                pols, pcfg = load_policies(path)
            except ConfigError as e:  # which of the three options it was
                raise ConfigError(f"{option}: {str(e).removeprefix('policy: ')}") from None
            want = load_preset(preset).actuator.model
            if pcfg.actuator.model != want:  # else its scores would be labelled with the other actuator
                raise ConfigError(f"{option}: must be a policy of the {want} actuator ({label}), got {path}, "
                                  f"learned on the {pcfg.actuator.model} actuator")
            given[label] = ("learned", pols, pcfg)
    for label, preset in LEARNERS:
        if label in given:
            out[label] = given[label]
            continue
        try:
            cfg = load_preset(preset, {"run.runs": train_runs, **(overrides or {})})
        except ConfigError:
            continue  # a preset this version does not have
        out[label] = ("learned", [r.model.policy.copy() for r in train(cfg, workers=workers)], cfg)
    phys = load_preset("ico", {"actuator.model": "physical"})
    gains = load_gains("physical", target="ico")  # tuned at the nominal plant's H_d = 1.3 alpha
    out["energy pumping (physical actuator)"] = ("pumping", gains["pumping"], phys)
    out["sliding mode (physical actuator)"] = ("smc", gains["smc"], phys)
    # the SMC regulates around the target orbit (the paper starts it at 0.7 alpha); from
    # rest it needs a swing-up: composed with the pumping law, which hands over at 10 %
    out["pumping + sliding mode (physical actuator)"] = (
        "pumping+smc", {"pumping": gains["pumping"], "smc": gains["smc"], "band": 0.1}, phys)
    return out
