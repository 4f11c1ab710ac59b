"""Bad input gets exit 2, one line naming the field, no traceback and nothing written.

The cases are generated from the declared domains (:mod:`acrolearn.config.domains`): every config
field, every numeric option of every subcommand (found by walking the argparse parser), and
corrupt model files under every command that reads one.  All in-process.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import math
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from acrolearn.cli import main, make_parser
from acrolearn.config import plants
from acrolearn.config import presets as P
from acrolearn.config import rig as RS
from acrolearn.config import schema as C
from acrolearn.config.domains import Domain, domains
from acrolearn.config.errors import ConfigError

HERE = Path(__file__).parent

# section -> (dataclass, --set items that select it)
CONFIG_CLASSES = [
    ("plant", plants.SimPlant, []),
    ("plant", plants.RigPlant, ["plant.kind=rig"]),
    ("plant", plants.CustomPlant, ["plant.kind=custom"]),
    ("actuator", C.ActuatorParams, []),
    ("grid", C.GridParams, []),
    ("task", C.TaskParams, []),
    ("learner", C.LearnerParams, []),
    ("run", C.RunParams, []),
]


def toml_value(v) -> str:
    """A value as TOML text for ``--set section.field=TEXT``."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    return "[" + ", ".join(toml_value(x) for x in v) + "]"


def field_cases():
    for section, klass, select in CONFIG_CLASSES:
        for name, dom in domains(klass).items():
            if section == "plant" and name == "kind":
                continue  # the plant's kind picks the class (tested in test_plant_kind)
            cases = [(lab, toml_value(v)) for lab, v in dom.outside()]
            if dom.kind == "float" and not dom.inf:
                cases.append(("overflow", "1e400"))  # TOML reads it as inf
            for lab, text in cases:
                yield pytest.param(select, f"{section}.{name}", text, id=f"{klass.__name__}.{name}-{lab}")


def assert_refused(code, capsys, tmp_path, name):
    cap = capsys.readouterr()
    err = cap.err
    assert code == 2, (code, err)
    assert err.count("\n") == 1 and err.startswith("acrolearn: error: "), err
    assert name in err, err
    assert "Traceback" not in err + cap.out
    assert list(tmp_path.iterdir()) == [] or all(p.name in KEEP for p in tmp_path.iterdir()), \
        sorted(p.name for p in tmp_path.iterdir())


KEEP = {"model.npz", "run"}  # inputs the corrupt-model tests put there


@pytest.mark.parametrize("select, key, text", list(field_cases()))
def test_every_config_field_refuses_values_outside_its_domain(select, key, text, tmp_path, capsys):
    # short runs, so that a value wrongly accepted fails fast (later --set items win)
    argv = ["train", "--preset", "ico", "--set", "run.runs=1", "--set", "run.episodes=1", "--set",
            "run.episode_seconds=1", "--quiet", "--no-greedy", "--workers", "1", "--out", str(tmp_path / "out")]
    for s in select:
        argv += ["--set", s]
    argv += ["--set", f"{key}={text}"]
    assert_refused(main(argv), capsys, tmp_path, key)


def test_the_generated_cases_cover_every_field():
    ids = {p.values[1] for p in field_cases()}
    for section, klass, _ in CONFIG_CLASSES:
        for name in domains(klass):
            if name != "kind":
                assert f"{section}.{name}" in ids
    # every config field declares a domain, and every size has an upper limit
    for _, klass, _ in CONFIG_CLASSES:
        import dataclasses

        assert {f.name for f in dataclasses.fields(klass)} == set(domains(klass)), klass
        for name, dom in domains(klass).items():
            if dom.kind == "int" and not dom.choices:
                assert dom.hi is not None, f"{klass.__name__}.{name} has no upper limit"


def test_plant_kind(tmp_path, capsys):
    for bad in ('"nope"', "5"):
        assert_refused(main(["train", "--set", f"plant.kind={bad}", "--out", str(tmp_path / "o")]), capsys, tmp_path,
                       "plant.kind")


@pytest.mark.parametrize("over", [
    {"plant.d1": 0}, {"plant.d2": 0.0}, {"run.seed": 0}, {"learner.epsilon": 0}, {"learner.epsilon": 1},
    {"task.start_theta_deg": 0}, {"task.start_theta_deg": 180}, {"task.terminal_penalty": 0},
    {"actuator.accel_limit": math.inf}, {"learner.epsilon_decay": 0}, {"task.metric_after_s": 0},
    {"run.record_episodes": []}, {"run.seed": C.SEED_MAX - 9}, {"run.episodes": C.MAX_EPISODES},
    {"learner.hold_steps": 1000}, {"actuator.u_min_deg": 0, "actuator.u_max_deg": 360},
])
def test_values_on_the_boundary_are_accepted(over):
    cfg = P.load_preset("ico", over)
    for k, v in over.items():
        s, f = k.split(".")
        got = getattr(getattr(cfg, s), f)
        assert (tuple(v) if isinstance(v, list) else v) == got


def test_domain_is_checked_also_when_built_in_python():
    with pytest.raises(ConfigError, match=r"run.seed: must be an integer in \[0, 9223372036854775807\]"):
        C.RunParams(seed=2**63)
    with pytest.raises(ConfigError, match="learner.gamma"):
        C.LearnerParams(gamma=math.nan)
    with pytest.raises(ConfigError, match="plant.J1: must be a finite number > 0, got inf"):
        plants.SimPlant(m1=1e300, l1=1e5)  # J1 = m1 l1^2 is inf
    with pytest.raises(ConfigError, match="plant: the sim plant's derived parameters are out of range"):
        plants.SimPlant(l1=1e200)  # l1**2 overflows


def test_sizes_are_refused_with_a_named_limit_and_an_estimate():
    with pytest.raises(ConfigError, match=r"grid.dtheta_deg: .* 1.44e\+13 states; allowed at most .* \(MAX_STATES\)"):
        P.load_preset("ico", {"grid.dtheta_deg": 1e-9})
    with pytest.raises(ConfigError, match=r"learner.elbow_cells: .* MiB; allowed at most .*MAX_MODEL_BYTES"):
        P.load_preset("ico", {"learner.elbow_cells": 360, "learner.elbow_memory": "last_action",
                              "actuator.actions": ["a1", "a2", "a3", "a4", "a5"], "grid.dtheta_deg": 2})
    with pytest.raises(ConfigError, match=r"run.episode_seconds: .* \(MAX_STEPS_PER_EPISODE\)"):
        P.load_preset("ico", {"run.dt": 1e-9})
    with pytest.raises(ConfigError, match=r"run.seed: run.seed \+ run.runs - 1"):
        P.load_preset("ico", {"run.seed": C.SEED_MAX})
    with pytest.raises(ConfigError, match=r"run.episode_seconds: must be at least one time step \(run.dt = 1000 s\), "
                                          r"got 2$"):  # named neither dt nor the values
        P.load_preset("ico", {"run.dt": 1000.0, "run.episode_seconds": 2.0})
    # the estimate is the model's arrays, as the learner allocates them
    from acrolearn.learning.model import TabularModel

    m = TabularModel(1441, 2, slots=8)
    have = sum(a.nbytes for a in m.arrays().values()) - m.policy.nbytes - m.v.nbytes + m.v.nbytes * 2 + m._q.nbytes
    assert C.model_bytes(1441, 2, 8) == have


def test_state_count_matches_the_encoder():
    from acrolearn.mdp.encoding import encoded_states

    for p in P.list_presets():
        cfg = P.load_preset(p)
        assert cfg.encoded_states == encoded_states(cfg)


SNAPSHOT_SINCE = "0.1"  # the snapshot holds every field declared up to this version


def _without_later_defaults(cfg) -> str:
    """``cfg.to_toml()`` without the lines of fields declared after the snapshot (``since=``
    later than SNAPSHOT_SINCE) that are at their default: an option added later, off, must leave
    every other line of every preset as it was."""
    import dataclasses

    from acrolearn.config.domains import SINCE

    later = set()
    for section in dataclasses.fields(cfg):
        value = getattr(cfg, section.name)
        if not dataclasses.is_dataclass(value):
            continue
        for f in dataclasses.fields(value):
            since = f.metadata.get(SINCE)
            if since is not None and since > SNAPSHOT_SINCE and getattr(value, f.name) == f.default:
                later.add(f.name)
    return "".join(ln for ln in cfg.to_toml().splitlines(keepends=True)
                   if ln.split("=", 1)[0].strip() not in later)


def test_every_preset_resolves_as_before():
    """The resolved config and its identity of every preset, pinned from the code before the domains."""
    from acrolearn.store import config_id

    snap = json.loads((HERE / "data" / "config_snapshots.json").read_text())
    assert set(snap["presets"]) == set(P.list_presets())
    for p, want in snap["presets"].items():
        cfg = P.load_preset(p)
        text = _without_later_defaults(cfg)
        assert hashlib.sha256(text.encode()).hexdigest() == want["toml_sha256"], p
        assert config_id(cfg) == want["config_id"], p
    rs = RS.load_settings()
    assert hashlib.sha256(json.dumps(rs.to_dict(), sort_keys=True).encode()).hexdigest() == \
        snap["rig"]["settings_sha256"]
    lc = RS.learn_config(rs)
    assert hashlib.sha256(_without_later_defaults(lc).encode()).hexdigest() == snap["rig"]["learn_config_toml_sha256"]
    assert config_id(lc) == snap["rig"]["learn_config_id"]


# ----------------------------------------------------------------------------- rig settings
def rig_cases():
    for section, klass in RS.SECTIONS.items():
        for name, dom in domains(klass).items():
            for lab, v in dom.outside():
                yield pytest.param(f"{section}.{name}", v, id=f"{section}.{name}-{lab}")


@pytest.mark.parametrize("key, value", list(rig_cases()))
def test_every_rig_setting_refuses_values_outside_its_domain(key, value):
    with pytest.raises(ConfigError) as e:
        RS.load_settings(overrides={key: value})
    msg = str(e.value)
    assert msg.startswith(key + ":") and "\n" not in msg, msg


def test_rig_settings_declare_every_field():
    import dataclasses

    for klass in (*RS.SECTIONS.values(), RS.LearnSettings):
        assert {f.name for f in dataclasses.fields(klass)} == set(domains(klass)), klass
    for klass in RS.SECTIONS.values():
        for name, dom in domains(klass).items():
            if dom.kind == "int" and not dom.choices:
                assert dom.hi is not None, f"{klass.__name__}.{name} has no upper limit"


# ----------------------------------------------------------------------------- options
def walk(parser, path=()):
    """(command path, action) of every option of every (sub)command."""
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sp in a.choices.items():
                yield from walk(sp, path + (name,))
        elif a.option_strings:
            yield path, a


NUMERIC = [(path, a) for path, a in walk(make_parser())
           if a.type in (int, float) or hasattr(a.type, "domain")]
REQUIRED = {("simulate",): ["--controller", "smc"], ("evaluate",): ["--policy", "MISSING.npz"],
            ("study", "run"): ["grid"], ("reproduce", "simulation"): []}


def option_cases():
    for path, a in NUMERIC:
        opt = a.option_strings[-1]
        cid = " ".join(path + (opt,))
        dom: Domain | None = getattr(a.type, "domain", None)
        if dom is None:
            yield pytest.param(path, opt, None, id=f"{cid}-undeclared", marks=pytest.mark.xfail(
                path[0] == "rig" or path == ("reproduce", "experiment"), strict=True,
                reason="rig CLI (acrolearn.cli.rig): a plain int/float option"))
            continue
        vals = [(lab, v) for lab, v in dom.outside() if not isinstance(v, list)]
        for lab, v in vals:
            text = toml_value(v) if not isinstance(v, str) else v
            yield pytest.param(path, opt, text, id=f"{cid}-{lab}")


@pytest.mark.parametrize("path, opt, text", list(option_cases()))
def test_every_numeric_option_refuses_values_outside_its_domain(path, opt, text, tmp_path, capsys):
    if text is None:
        pytest.fail(f"{' '.join(path)} {opt} declares no domain")
    argv = [*path, f"{opt}={text}", *REQUIRED.get(path, [])]
    assert_refused(main(argv), capsys, tmp_path, opt)


def test_option_defaults_lie_in_their_domains():
    for path, a in NUMERIC:
        dom = getattr(a.type, "domain", None)
        if dom is not None and a.default is not None:
            assert dom.contains(a.default), (path, a.option_strings)
    assert any(path == ("train",) and "--workers" in a.option_strings for path, a in NUMERIC)


@pytest.mark.parametrize("argv", [
    ["train", "--seed", "0", "--episodes", "1"], ["simulate", "--controller", "smc", "--h0", "0", "--seed", "0"],
    ["evaluate", "--policy", "m.npz", "--last-seconds", "0"], ["robustness", "--train-episodes", "1"],
])
def test_options_on_the_boundary_parse(argv):
    make_parser().parse_args(argv)


def test_zero_is_a_value_not_absence(tmp_path, capsys):
    for argv in (["robustness", "--train-episodes", "0"], ["robustness", "--train-episodes", "-3"],
                 ["compare", "smc", "--episodes", "0"], ["compare", "smc", "--episode-seconds", "0"],
                 ["train", "--runs", "0"], ["train", "--episodes", "0"], ["tune", "--controller", "smc",
                                                                          "--workers", "0"]):
        assert_refused(main(argv + ["--out", str(tmp_path / "o")] if argv[0] != "tune" else argv), capsys, tmp_path,
                       argv[-2])


def test_simulated_seconds_are_limited_by_steps(tmp_path, capsys):
    code = main(["simulate", "--controller", "smc", "--seconds", "90000", "--set", "run.dt=0.001",
                 "--out", str(tmp_path / "o")])
    assert_refused(code, capsys, tmp_path, "--seconds")
    assert "MAX_STEPS_PER_EPISODE" in C.__all__


@pytest.mark.parametrize("argv, opt", [
    # no step: an IndexError from the rollout (compare smc's after the training)
    (["simulate", "--controller", "smc", "--seconds", "0.001"], "--seconds"),
    (["compare", "smc", "--seconds", "0.004", "--runs", "1", "--episodes", "1", "--starts", "1"], "--seconds"),
    # an empty scored window: every score NaN (robustness's after training the learners)
    (["evaluate", "--policy", "MODEL", "--seconds", "0.001", "--last-seconds", "0.001", "--runs", "1"], "--seconds"),
    (["evaluate", "--policy", "MODEL", "--seconds", "2", "--last-seconds", "0", "--runs", "1"], "--last-seconds"),
    (["robustness", "--seconds", "2", "--last-seconds", "0.001", "--seeds", "1"], "--last-seconds"),
    (["robustness", "--seconds", "0.001", "--seeds", "1"], "--seconds"),
], ids=["simulate", "compare", "evaluate-seconds", "evaluate-last", "robustness-last", "robustness-seconds"])
def test_a_run_or_scored_window_shorter_than_one_step_is_refused(argv, opt, trained, tmp_path, capsys):
    argv = [str(trained / "models" / "run-000.npz") if a == "MODEL" else a for a in argv]
    out = [] if argv[0] == "evaluate" else ["--out", str(tmp_path / "o")]
    assert_refused(main([*argv, *out]), capsys, tmp_path, f"{opt}: must be at least run.dt = 0.01 s")


# ----------------------------------------------------------------------------- model files
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    d = tmp_path_factory.mktemp("trained") / "run"
    assert main(["train", "--preset", "ico", "--runs", "1", "--episodes", "2", "--episode-seconds", "5", "--quiet",
                 "--no-greedy", "--workers", "1", "--out", str(d)]) == 0
    return d


def _arrays(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _rewrite(src, dst, change):
    a = _arrays(src)
    change(a)
    with open(dst, "wb") as f:
        np.savez_compressed(f, **a)


def _huge_header(src, dst, key="v", shape=(10**12,)):
    """An npz whose array ``key`` declares ``shape`` (no data): nothing may allocate it."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            if info.filename == key + ".npy":
                buf = io.BytesIO()
                np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": shape})
                zout.writestr(info.filename, buf.getvalue())
            else:
                zout.writestr(info, zin.read(info))


def _meta(change):
    def f(a):
        m = json.loads(str(a["meta_json"]))
        change(m)
        a["meta_json"] = np.array(json.dumps(m))
    return f


def _set(key, fn):
    def f(a):
        a[key] = fn(a[key])
    return f


def _flip(src, dst):
    b = bytearray(Path(src).read_bytes())
    for i in range(200, min(len(b) - 200, 2000), 7):
        b[i] ^= 0xFF
    Path(dst).write_bytes(bytes(b))


def _pop(key):
    return lambda a: a.pop(key)


def _policy_at(i, value):
    def f(a):
        p = a["policy"].copy()
        p[i] = value
        a["policy"] = p
    return f


def _cnt_negative(a):
    c = a["cnt"].copy()
    c[0, 0] = -1
    a["cnt"] = c


def _succ_out(a):
    s = a["succ"].copy()
    s[0, 0] = 10**6
    a["succ"] = s


CORRUPTIONS = {
    "not a zip": lambda s, d: Path(d).write_text("hello, not a model\n"),
    "empty": lambda s, d: Path(d).write_bytes(b""),
    "truncated half": lambda s, d: Path(d).write_bytes(Path(s).read_bytes()[: len(Path(s).read_bytes()) // 2]),
    "truncated tail": lambda s, d: Path(d).write_bytes(Path(s).read_bytes()[:-30]),
    "bytes flipped": _flip,
    "plain npy": lambda s, d: np.save(open(d, "wb"), np.arange(5)),
    "directory": lambda s, d: Path(d).mkdir(),
    "missing policy": lambda s, d: _rewrite(s, d, _pop("policy")),
    "missing meta": lambda s, d: _rewrite(s, d, _pop("meta_json")),
    "policy float": lambda s, d: _rewrite(s, d, _set("policy", lambda p: p.astype(float))),
    "policy short": lambda s, d: _rewrite(s, d, _set("policy", lambda p: p[:-1])),
    "policy 2d": lambda s, d: _rewrite(s, d, _set("policy", lambda p: p.reshape(1, -1))),
    "action out of range": lambda s, d: _rewrite(s, d, _policy_at(0, 7)),
    "action negative": lambda s, d: _rewrite(s, d, _policy_at(3, -1)),
    "count negative": lambda s, d: _rewrite(s, d, _cnt_negative),
    "successor out of range": lambda s, d: _rewrite(s, d, _succ_out),
    "values nan": lambda s, d: _rewrite(s, d, _set("v", lambda v: np.full_like(v, np.nan))),
    "counts short": lambda s, d: _rewrite(s, d, _set("nsa", lambda v: v[:5])),
    "huge declared array": lambda s, d: _huge_header(s, d),
    "huge declared succ": lambda s, d: _huge_header(s, d, "succ", (10**9, 10**6)),
    "meta not json": lambda s, d: _rewrite(s, d, _set("meta_json", lambda m: np.array("{not json"))),
    "meta huge n_states": lambda s, d: _rewrite(s, d, _meta(lambda m: m.update(n_states=10**12))),
    "meta wrong format": lambda s, d: _rewrite(s, d, _meta(lambda m: m.update(format="other/1"))),
    "config invalid": lambda s, d: _rewrite(s, d, _set("config_toml", lambda t: np.array(
        str(t).replace("dtheta_deg = 10.0", "dtheta_deg = 7.0")))),
    "config huge grid": lambda s, d: _rewrite(s, d, _set("config_toml", lambda t: np.array(
        str(t).replace("dtheta_deg = 10.0", "dtheta_deg = 1e-9")))),
    "config not toml": lambda s, d: _rewrite(s, d, _set("config_toml", lambda t: np.array("[[[ nope"))),
    "object array": lambda s, d: _rewrite(s, d, _set("policy", lambda p: np.array([None] * len(p), dtype=object))),
}


def _commands(model: Path, tmp: Path, trained: Path):
    return {
        "evaluate": ["evaluate", "--policy", str(model), "--seconds", "5", "--runs", "1"],
        "simulate": ["simulate", "--controller", "learned", "--policy", str(model), "--seconds", "5",
                     "--out", str(tmp / "sim")],
        "export": ["export", str(model), "--c", str(tmp / "policy.h")],
        "robustness": ["robustness", "--paper-policy", str(model), "--physical-policy", str(model), "--seeds", "1",
                       "--seconds", "5", "--out", str(tmp / "rob")],
        "report": ["report", "--run", str(tmp / "run"), "--out", str(tmp / "rep")],
        "rig run": ["rig", "run", "--policy", str(model), "--seconds", "2", "--out", str(tmp / "rr")],
    }


@pytest.mark.parametrize("corruption", list(CORRUPTIONS))
@pytest.mark.parametrize("command", ["evaluate", "simulate", "export", "robustness", "report", "rig run"])
def test_corrupt_model_files_are_refused(command, corruption, trained, tmp_path, capsys):
    if command == "report" and corruption == "directory":
        pytest.skip("report --run reads models/run-NNN.npz only where it is a file (a figure is left out)")
    src = trained / "models" / "run-000.npz"
    if command == "report":
        shutil.copytree(trained, tmp_path / "run")
        model = tmp_path / "run" / "models" / "run-000.npz"
        model.unlink()
    else:
        model = tmp_path / "model.npz"
    CORRUPTIONS[corruption](src, model)
    before = sorted(p.name for p in tmp_path.iterdir())
    code = main(_commands(model, tmp_path, trained)[command])
    cap = capsys.readouterr()
    assert code == 2, (code, cap.err[-2000:])
    assert cap.err.count("\n") == 1 and cap.err.startswith("acrolearn: error: "), cap.err
    assert str(model) in cap.err or model.name in cap.err, cap.err
    assert "Traceback" not in cap.err + cap.out
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_a_sound_model_still_loads(trained):
    from acrolearn.store.artifacts import load_model

    model, cfg, meta = load_model(trained / "models" / "run-000.npz", expect=P.load_preset("ico"))
    assert model.n_states == cfg.encoded_states == meta["n_states"] == 1441
    assert model.policy.shape == (1441,)


def test_rig_runtime_refuses_a_bad_episode_count(tmp_path, capsys):
    from acrolearn.learning.model import TabularModel
    from acrolearn.store.artifacts import save_model

    cfg = RS.learn_config(RS.load_settings())
    m = TabularModel(cfg.encoded_states, len(cfg.actuator.actions))
    good = tmp_path / "model.npz"
    save_model(good, m, cfg, {"episodes_done": 3})
    assert main(["rig", "run", "--policy", str(good), "--seconds", "0.5", "--out", str(tmp_path / "ok")]) == 0
    capsys.readouterr()
    shutil.rmtree(tmp_path / "ok")
    for bad in ("x", -1, 10**12, True):
        save_model(good, m, cfg, {"episodes_done": bad})
        code = main(["rig", "run", "--policy", str(good), "--seconds", "0.5", "--out", str(tmp_path / "r")])
        assert_refused(code, capsys, tmp_path, "episodes_done")
