"""`acrolearn rig check|calibrate|learn`: exit codes, one-line errors, the twin end to end, CPython without numba."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from acrolearn.cli.rig import add_rig_parser, main

SHORT = ["--set", "learn.set.run.episode_seconds=4.0", "--set", "learn.set.task.metric_after_s=2.0"]


def run(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_check_twin_passes_everything(capsys):
    code, out, err = run(["rig", "check", "--device", "twin", "--json"], capsys)
    assert code == 0, err
    r = json.loads(out)
    names = [i["name"] for i in r["items"]]
    assert names == ["imu found", "imu configured", "gyro bias and noise", "accelerometer at rest", "sample rate",
                     "servo sweep", "imu axes agree"]
    assert r["ok"] and all(i["ok"] and i["fix"] == "" for i in r["items"])


def test_check_reports_what_to_fix(capsys, tmp_path):
    cfg = tmp_path / "rig.toml"
    cfg.write_text("[imu]\nwho_am_i = [0x70]\n")  # expects an MPU-6500: the twin's chip says 0x68
    code, out, err = run(["rig", "check", "--device", "twin", "--config", str(cfg)], capsys)
    assert code == 1
    assert "[FAIL] imu found: WHO_AM_I = 0x68" in out and "fix: expected 0x70" in out
    code, out, err = run(["rig", "check", "--device", "twin", "--set", "twin.imu_bus_error_rate=0.05",
                          "--set", "imu.i2c_retries=4"], capsys)
    assert code == 1 and "[FAIL] sample rate" in out and "I2C errors" in out


@pytest.mark.parametrize("argv,msg", [
    (["rig", "check", "--set", "imu.gyro_range_dps=300"], "imu.gyro_range_dps: must be one of 250, 500, 1000, 2000"),
    (["rig", "check", "--set", "servo.backend=rpio"], "servo.backend: must be one of pigpio, rpi-hardware-pwm"),
    (["rig", "check", "--set", "imu.nope=1"], "imu.nope: unknown setting"),
    (["rig", "learn", "--out", "x", "--set", "learn.set.learner.gamma=1.5"],
     "learner.gamma: must be a finite number in (0, 1)"),
    (["rig", "learn", "--out", "x", "--episodes", "0"], "--episodes: must be an integer in [1, 1000000]"),
    (["rig", "check", "--device", "arduino"], "argument --device: invalid choice"),
    (["rig", "check", "--config", "/nonexistent/rig.toml"], "--config: cannot read"),
    (["rig", "check", "--device", "pi", "--realtime"], "--realtime: only for --device twin"),
    # a [learn.set] item is named as given (the lines said "nope: unknown setting", "run.episodes: ...")
    (["rig", "check", "--set", "learn.set.nope=1"], "error: learn.set.nope: unknown setting; use section.field"),
    (["rig", "check", "--set", "learn.set.run.episodes=0"], "error: learn.set.run.episodes: must be an integer"),
])
def test_bad_input_one_line_exit_2(argv, msg, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(argv, capsys)
    assert code == 2 and msg in err and err.count("\n") == 1
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("content, msg", [
    (b"\xff\xfe[imu]\n", "is not valid TOML (not UTF-8 text)"),
    (b"x = [\n", "is not valid TOML"),
    (None, "cannot read"),  # a directory
])
def test_unusable_config_file_one_line_exit_2(content, msg, capsys, tmp_path):
    cfg = tmp_path / "rig.toml"
    cfg.mkdir() if content is None else cfg.write_bytes(content)
    code, out, err = run(["rig", "calibrate", "--config", str(cfg)], capsys)
    assert code == 2 and "--config: " in err and str(cfg) in err and msg in err and err.count("\n") == 1, err


def test_pi_device_not_answering_exit_1(capsys):
    code, out, err = run(["rig", "check", "--device", "pi"], capsys)
    assert code == 1 and err.startswith("acrolearn: error: imu:") and err.count("\n") == 1


def test_learn_on_the_twin_prints_episodes_and_resumes(capsys, tmp_path):
    out_dir = tmp_path / "run"
    code, out, err = run(["rig", "learn", "--device", "twin", "--episodes", "2", "--out", str(out_dir), *SHORT], capsys)
    assert code == 0, err
    lines = [ln for ln in out.splitlines() if ln.startswith("episode")]
    assert len(lines) == 2 and "swing-up [0,2] s" in lines[0] and "hold" in lines[0] and "mean H~" in lines[0]
    code, out, err = run(["rig", "learn", "--episodes", "3", "--out", str(out_dir), "--json", *SHORT], capsys)
    assert code == 0
    r = json.loads(out)
    assert r["episodes_run"] == 1 and r["episodes"][0]["episode"] == 3 and "resuming after episode 2" in err
    code, out, err = run(["rig", "learn", "--episodes", "3", "--out", str(out_dir), *SHORT], capsys)
    assert code == 0 and "already holds 3 episodes" in out


def test_calibrate_on_the_twin(capsys, tmp_path):
    code, out, err = run(["rig", "calibrate", "--device", "twin", "--seconds", "8", "--json", "--out", str(tmp_path)],
                         capsys)
    assert code == 0, err
    r = json.loads(out)
    assert r["c_exp"] == pytest.approx(r["c_model_small_swing"], rel=5e-3) and r["paper_c_exp"] == 7.06
    assert (tmp_path / "swing.csv").read_text().startswith("t,theta,theta_d,true_theta,true_theta_d\n")
    code, out, err = run(["rig", "calibrate", "--set", "calibration.start_deg=2"], capsys)
    assert code == 1 and "calibration: no swing" in err


@pytest.mark.parametrize("device", ["twin", "pi"])  # the Pi's devices are not opened: no "imu:" fault
@pytest.mark.parametrize("argv, field", [(["--seconds", "0.001"], "--seconds"),
                                         (["--set", "calibration.seconds=0.19"], "calibration.seconds")])
def test_calibrate_refuses_a_swing_too_short_to_record_before_recording(device, argv, field, capsys, tmp_path):
    # was exit 1 after the recording, naming calibration.seconds for --seconds ("only 0 samples")
    code, out, err = run(["rig", "calibrate", "--device", device, *argv, "--out", str(tmp_path / "cal")], capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith(f"acrolearn: error: {field}: must be at least 0.2 s (20 IMU samples"), err
    assert not (tmp_path / "cal").exists()


def test_run_refuses_seconds_shorter_than_one_control_step(capsys, tmp_path):
    # the line named the derived field run.episode_seconds, not the option given
    policy = tmp_path / "m.npz"
    policy.write_bytes(b"")  # refused before the policy is read
    code, out, err = run(["rig", "run", "--device", "twin", "--policy", str(policy), "--seconds", "0.001",
                          "--out", str(tmp_path / "d")], capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert err == "acrolearn: error: --seconds: must be at least run.dt = 0.1 s (one control step), got 0.001\n"
    assert not (tmp_path / "d").exists()


def test_the_main_cli_runs_rig(capsys):
    from acrolearn.cli import main as acrolearn_main

    assert acrolearn_main(["rig", "check", "--device", "twin", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ok"]
    assert acrolearn_main(["rig", "check", "--set", "servo.gpio=99"]) == 2
    err = capsys.readouterr().err
    assert "servo.gpio: must be an integer in [0, 53], got 99" in err and err.count("\n") == 1


def test_hooks_into_the_main_parser():
    from acrolearn.cli import UsageError, _Parser

    p = _Parser(prog="acrolearn")
    sub = p.add_subparsers(dest="cmd", parser_class=_Parser)
    add_rig_parser(sub, _Parser)
    args = p.parse_args(["rig", "learn", "--device", "twin", "--out", "d", "--episodes", "5"])
    assert args.func.__name__ == "cmd_learn" and args.episodes == 5
    with pytest.raises(UsageError):
        p.parse_args(["rig", "learn", "--device", "twin"])  # --out is required


def test_runtime_runs_on_cpython_without_numba_or_the_training_extras(tmp_path):
    """The Pi's runtime: numba absent (its import fails), everything runs as plain Python; nor does it
    need the training side's pyarrow, duckdb, matplotlib, rich or gymnasium."""
    code = (
        "import sys\n"
        "for m in ('numba', 'pyarrow', 'duckdb', 'matplotlib', 'rich', 'gymnasium'): sys.modules[m] = None\n"
        "import acrolearn._jit as j; assert not j.NUMBA_AVAILABLE and not j.JIT_ENABLED\n"
        "from acrolearn.cli.rig import main\n"
        f"sys.exit(main(['rig', 'learn', '--device', 'twin', '--episodes', '1', '--out', {str(tmp_path / 'r')!r},"
        " '--set', 'learn.set.run.episode_seconds=2.0', '--set', 'learn.set.task.metric_after_s=1.0']))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
    assert p.returncode == 0, p.stderr
    assert "episode   1:" in p.stdout
    assert (tmp_path / "r" / "model.npz").exists()


@pytest.mark.parametrize("wrong,item,fix", [
    ({"gyro_axis": "-z"}, "imu axes agree", "flip imu.gyro_axis"),
    ({"radial_axis": "-x"}, "accelerometer at rest", "at 180 deg flip imu.radial_axis"),
    ({"radial_axis": "+y", "tangential_axis": "+x"}, "accelerometer at rest", "swap imu.radial_axis"),
])
def test_check_catches_a_wrong_axis_mapping(wrong, item, fix):
    """The twin's sensor is mounted as rig-default.toml says; the runtime is told otherwise."""
    from acrolearn.config.rig import learn_config, load_settings, replace_section
    from acrolearn.rig.check import run_check
    from acrolearn.rig.hal.devices import open_devices
    from acrolearn.rig.runtime import RigRuntime

    rs = load_settings()
    cfg = learn_config(rs)
    d = open_devices(rs, "twin", cfg)
    told = replace_section(rs, "imu", **wrong)
    items = {i.name: i for i in run_check(RigRuntime(told, cfg, d))}
    assert not items[item].ok and fix in items[item].fix
    assert items["imu found"].ok and items["servo sweep"].ok


def test_run_a_learned_policy_without_exploring_or_learning(tmp_path, capsys):
    import hashlib

    learned = tmp_path / "learn"
    code, out, err = run(["rig", "learn", "--device", "twin", "--episodes", "2", "--out", str(learned), *SHORT],
                         capsys)
    assert code == 0, err
    model = learned / "model.npz"
    before = hashlib.sha256(model.read_bytes()).hexdigest()
    out_dir = tmp_path / "run"
    code, out, err = run(["rig", "run", "--device", "twin", "--policy", str(model), "--seconds", "6",
                          "--out", str(out_dir), "--json", *SHORT], capsys)
    assert code == 0, err
    summary = json.loads(out)
    recs = [json.loads(line) for line in (out_dir / "steps.jsonl").read_text().splitlines()]
    steps = [r for r in recs if r["type"] == "step"]
    (ep,) = [r for r in recs if r["type"] == "episode"]
    assert len(steps) == 60 and ep["explored"] == 0 and recs[-1]["type"] == "done"
    # the summary is the logged steps' (rounded to 5 decimals there): their mean reward, their
    # exits; each step's reward is -(E - target)^2 of its logged energy, or the exit penalty
    from acrolearn.config.rig import learn_config, load_settings

    target, penalty = summary["target"], learn_config(load_settings()).task.terminal_penalty
    exits = sum(r["r"] == penalty for r in steps)
    assert summary["grid_exits"] == exits
    assert summary["mean_reward"] == pytest.approx(sum(r["r"] for r in steps) / 60, abs=1e-5)
    for r in steps:
        if r["r"] != penalty:
            assert r["r"] == pytest.approx(-(r["E"] - target) ** 2, abs=1e-4 * (1 + abs(r["E"] - target)))
    # the policy decides every step: the logged action is the model's greedy action of the logged state
    from acrolearn.store.artifacts import load_model

    m, _, _ = load_model(model)
    assert all(r["a"] == int(m.policy[r["s"]]) for r in steps)
    assert hashlib.sha256(model.read_bytes()).hexdigest() == before  # nothing learned, nothing written there
    # bad input: one line, exit 2, nothing written
    for argv, field in ((["--policy", str(tmp_path / "nope.npz")], "--policy"),
                        (["--policy", str(model), "--seconds", "0"], "--seconds"),
                        (["--policy", str(model), "--set", "learn.set.learner.elbow_cells=12"], "policy")):
        target = tmp_path / f"bad-{field.strip('-')}"
        code, out, err = run(["rig", "run", "--device", "twin", "--out", str(target), *argv], capsys)
        assert code == 2 and len(err.strip().splitlines()) == 1 and field in err, err
        assert not target.exists()
