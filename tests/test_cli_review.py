"""Cases a reviewer found by trying the CLI as a new user would (each broke the contract)."""

import json
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from acrolearn.cli import main

SRC = str(Path(__file__).resolve().parents[1] / "src")
TRAIN = ["train", "--episodes", "1", "--episode-seconds", "2", "--runs", "1", "--no-greedy", "--quiet",
         "--workers", "1"]


def one_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    out = tmp_path_factory.mktemp("m") / "run"
    assert main([*TRAIN, "--out", str(out)]) == 0
    return out


def test_a_bad_set_value_is_refused_even_where_an_option_sets_the_same_field(tmp_path, capsys):
    assert main([*TRAIN, "--set", "run.episodes=1.5", "--out", str(tmp_path / "o")]) == 2
    assert one_line(capsys).startswith("acrolearn: error: run.episodes: must be an integer")
    assert not (tmp_path / "o").exists()
    assert main(["simulate", "--controller", "pumping", "--seconds", "1", "--set", "task.target=inf"]) == 2
    assert "task.target" in one_line(capsys)


@pytest.mark.parametrize("item", ["task.target=0.8", "task.target_unit=abs"])
def test_simulate_refuses_a_target_set_that_h_target_would_replace(item, tmp_path, capsys):
    assert main(["simulate", "--controller", "pumping", "--seconds", "1", "--set", item,
                 "--out", str(tmp_path / "o")]) == 2  # was run at --h-target's default 1.3, the --set unseen
    line = one_line(capsys)
    assert line.startswith(f"acrolearn: error: --set {item.split('=')[0]}:") and "--h-target" in line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv, option", [(["--preset", "rotation"], "--preset rotation"),
                                          (["--set", "task.kind=rotation"], "--set task.kind")])
def test_simulate_refuses_a_rotation_task_naming_what_asked_for_it(argv, option, tmp_path, capsys):
    # said "task.target_unit: a rotation target is 'sqrt_alpha' or 'abs'", a unit simulate itself sets
    assert main(["simulate", "--controller", "smc", "--seconds", "1", *argv, "--out", str(tmp_path / "o")]) == 2
    line = one_line(capsys)
    assert line == (f"acrolearn: error: {option}: simulate runs an energy task, its target H_d set by --h-target; "
                    "a rotation task (task.kind = 'rotation') is not supported"), line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv, says", [
    # --policy was not read at all (a text file passed), the classical controller ran
    (lambda tmp, pol: ["simulate", "--controller", "pumping", "--seconds", "1", "--policy", pol],
     "--policy: only with --controller learned"),
    (lambda tmp, pol: ["simulate", "--controller", "smc", "--seconds", "1", "--policy", pol],
     "--policy: only with --controller learned"),
    # the report of a paper-actuator folder was written as asked for "physical"
    (lambda tmp, pol: ["report", "--run", str(Path(pol).parents[1]), "--actuator", "physical"],
     "--actuator: only with --db"),
])
def test_an_option_the_command_would_ignore_is_refused(argv, says, model, tmp_path, capsys):
    pol = str(model / "models" / "run-000.npz")
    assert main([*argv(tmp_path, pol), "--out", str(tmp_path / "o")]) == 2
    assert says in one_line(capsys)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("option", [["--train-episodes", "5"], ["--train-runs", "3"]])
def test_robustness_refuses_training_options_when_every_policy_is_given(option, tmp_path, capsys):
    policies = ["--paper-policy", "a.npz", "--physical-policy", "b.npz", "--robust-policy", "c.npz"]
    assert main(["robustness", *policies, *option, "--out", str(tmp_path / "o")]) == 2  # was ignored
    assert f"{option[0]}: only when a learner is trained here" in one_line(capsys)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("group, says", [
    ("study", "study: choose list, run, status or export"),
    ("reproduce", "reproduce: choose simulation, smc, all, rotation or experiment"),
    ("compare", "compare: choose smc"),
    ("rig", "rig: choose check, calibrate, learn, run, excite or identify"),
])
def test_a_command_group_without_its_command_is_one_line(group, says, capsys):
    assert main([group]) == 2  # was the top-level help on stdout, nothing on stderr
    assert one_line(capsys) == f"acrolearn: error: {says}"


def test_report_of_an_actuator_the_database_does_not_hold_says_which_it_holds(tmp_path, capsys):
    import gzip

    db = tmp_path / "v1.duckdb"  # the general study of the paper actuator (1 run)
    db.write_bytes(gzip.decompress((Path(__file__).parent / "data" / "store-v1-general.duckdb.gz").read_bytes()))
    assert main(["report", "--db", str(db), "--actuator", "physical", "--out", str(tmp_path / "rep")]) == 2
    line = one_line(capsys)  # was "holds no study or training yet"
    assert line.startswith("acrolearn: error: --actuator: ") and "holds no study of the physical actuator" in line
    assert "give --actuator paper" in line and not (tmp_path / "rep").exists()


@pytest.mark.parametrize("argv, says", [
    # Path("") is the working directory: the lines said ". is a directory", "cannot read .", ...
    (TRAIN + ["--db", ""], "--db: must be a file name, got an empty string"),
    (["study", "status", "mass", "--db", ""], "--db: must be a file name, got an empty string"),
    (["rig", "check", "--config", ""], "--config: must be a file name, got an empty string"),
    (["rig", "identify", "--log", "", "--out", "OUT"], "--log: must be a file name, got an empty string"),
    (["evaluate", "--policy", ""], "policy: must be a file name (MODEL.npz), got an empty string"),
    (["robustness", "--paper-policy", "", "--seeds", "1"], "--paper-policy: must be a file or folder name"),
    (["rig", "run", "--policy", "", "--out", "OUT"], "--policy: must be a file name (MODEL.npz), got an empty"),
    (["export", "", "--c", "OUT"], "MODEL: must be the name of an acrolearn model file"),
    # these said ". is the working directory" or ". is not an acrolearn training folder"
    (["rig", "learn", "--episodes", "1", "--out", ""], "--out: must be a folder name, got an empty string"),
    (["rig", "excite", "--out", ""], "--out: must be a folder name, got an empty string"),
    (["reproduce", "experiment", "--only", "ICO_exp", "--out", ""], "--out: must be a folder name, got an empty"),
    (["report", "--run", "", "--out", "OUT"], "--run: must be a folder name"),
], ids=["train-db", "status-db", "rig-config", "identify-log", "evaluate-policy", "robustness-policy", "rig-run",
        "export", "rig-learn-out", "rig-excite-out", "experiment-out", "report-run"])
def test_an_empty_file_name_is_refused_as_such(argv, says, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main([str(tmp_path / "o") if a == "OUT" else a for a in argv]) == 2
    assert says in one_line(capsys)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv", [["study", "list", "--json"], ["presets", "--json"], ["study", "list"]])
def test_a_reader_of_stdout_that_went_away_is_no_traceback(argv):
    r, w = os.pipe()
    os.close(r)  # `acrolearn ... | head -c 10`, head gone before the output
    try:
        p = subprocess.run([sys.executable, "-m", "acrolearn", *argv], stdout=w, stderr=subprocess.PIPE, text=True,
                           env={**os.environ, "PYTHONPATH": SRC}, timeout=120)
    finally:
        os.close(w)
    assert p.returncode == 1 and p.stderr == "", p.stderr  # was BrokenPipeError's traceback


@pytest.mark.parametrize("argv", [["study", "list", "--json"], ["presets"]])
def test_stdout_on_a_full_disk_is_one_line(argv):
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    with open("/dev/full", "w") as full:
        p = subprocess.run([sys.executable, "-m", "acrolearn", *argv], stdout=full, stderr=subprocess.PIPE, text=True,
                           env={**os.environ, "PYTHONPATH": SRC}, timeout=120)
    assert p.returncode == 1, p.stderr  # was OSError's traceback
    assert p.stderr == "acrolearn: error: writing the output failed: No space left on device\n", p.stderr


@pytest.mark.parametrize("levels, words", [
    ("", "a comma-separated list"),
    ("1,1", "1.0 is given twice"),  # was simulated twice and weighed twice in the score
    ("0.75,1.0,0.750", "0.75 is given twice"),
])
def test_an_empty_levels_list_or_a_level_given_twice_is_refused(levels, words, capsys):
    assert main(["tune", "--controller", "smc", "--levels", levels]) == 2
    line = one_line(capsys)
    assert line.startswith("acrolearn: error: --levels:") and words in line


def test_the_scored_window_must_lie_inside_the_run(model, capsys):
    pol = str(model / "models" / "run-000.npz")
    assert main(["evaluate", "--policy", pol, "--seconds", "2", "--last-seconds", "3", "--runs", "1"]) == 2
    assert "--last-seconds: must be <= --seconds (2), got 3" in one_line(capsys)
    assert main(["robustness", "--seconds", "1", "--last-seconds", "5"]) == 2
    assert "--last-seconds: must be <= --seconds (1), got 5" in one_line(capsys)


def test_evaluate_refuses_a_changed_action_set_and_accepts_a_changed_plant(model, capsys):
    pol = str(model / "models" / "run-000.npz")
    assert main(["evaluate", "--policy", pol, "--seconds", "2", "--last-seconds", "1", "--runs", "1",
                 "--set", "actuator.actions=a4,a5"]) == 2
    assert "learned with actions = ['a1', 'a2'], but the config has ['a4', 'a5']" in one_line(capsys)
    assert main(["evaluate", "--policy", pol, "--seconds", "2", "--last-seconds", "1", "--runs", "1",
                 "--set", "plant.m2=3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["runs"] == 1


def test_report_run_refuses_a_truncated_trajectory_file(model, tmp_path, capsys):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(model, run)
    tp = run / "trajectories.parquet"
    tp.write_bytes(tp.read_bytes()[:3000])
    assert main(["report", "--run", str(run), "--out", str(tmp_path / "rep")]) == 2
    line = one_line(capsys)
    assert line.startswith("acrolearn: error: --run: cannot read") and "trajectories.parquet" in line
    assert not (tmp_path / "rep").exists()


def _metrics_without_rows(t):
    return t.slice(0, 0)


def _metrics_with_episode(value):
    def change(t):
        import pyarrow as pa

        return t.set_column(t.schema.get_field_index("episode"), "episode", pa.array([value] * t.num_rows, pa.int64()))
    return change


@pytest.mark.parametrize("change, words", [
    (lambda t: t.drop_columns(["mean_reward"]), "lacks the columns ['mean_reward']"),
    (_metrics_without_rows, "has no rows"),
    (_metrics_with_episode(0), "every episode one of 1..1"),
    (_metrics_with_episode(10**12), "every episode one of 1..1"),  # was an allocation of 7 TiB
])
def test_report_run_refuses_a_metrics_file_it_cannot_use(change, words, model, tmp_path, capsys):
    import shutil

    import pyarrow.parquet as pq

    run = tmp_path / "run"
    shutil.copytree(model, run)
    mp = run / "metrics.parquet"
    pq.write_table(change(pq.read_table(mp)), mp)
    assert main(["report", "--run", str(run), "--out", str(tmp_path / "rep")]) == 2
    line = one_line(capsys)
    assert line.startswith("acrolearn: error: --run: cannot read") and "metrics.parquet" in line and words in line
    assert not (tmp_path / "rep").exists()


@pytest.mark.parametrize("text", ["", "# no settings\n", 'name = "ico"\n[provenance]\ngit_commit = "x"\n'])
def test_report_run_refuses_a_config_file_without_a_configuration(text, model, tmp_path, capsys):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(model, run)
    (run / "config.toml").write_text(text)
    assert main(["report", "--run", str(run), "--out", str(tmp_path / "rep")]) == 2  # was built with the defaults
    line = one_line(capsys)
    assert line.startswith(f"acrolearn: error: --run: cannot read {run} (config.toml holds no configuration"), line
    assert not (tmp_path / "rep").exists()


def test_report_run_refuses_a_model_of_another_training(model, tmp_path, capsys):
    import shutil

    other = tmp_path / "other"
    assert main([*TRAIN, "--preset", "ico-physical", "--out", str(other)]) == 0
    run = tmp_path / "run"
    shutil.copytree(model, run)
    shutil.copy(other / "models" / "run-000.npz", run / "models" / "run-000.npz")
    capsys.readouterr()
    assert main(["report", "--run", str(run), "--out", str(tmp_path / "rep")]) == 2  # was drawn as this one's
    line = one_line(capsys)
    assert line.startswith("acrolearn: error: --run: ") and "was learned with elbow_cells = 12" in line, line
    assert not (tmp_path / "rep").exists()


def _limit_file_size():
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (50 * 1024, 50 * 1024))


def test_a_new_database_that_gets_no_run_is_not_left_behind(tmp_path):
    r = subprocess.run([sys.executable, "-m", "acrolearn", *TRAIN, "--out", "o", "--db", "new.duckdb"], cwd=tmp_path,
                       env={"PYTHONPATH": SRC, "PATH": "/usr/bin:/bin"}, capture_output=True, text=True,
                       preexec_fn=_limit_file_size, timeout=300)
    assert r.returncode == 1, r.stderr
    assert r.stderr.strip().endswith("nothing written") and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_rig_calibrate_on_the_twin_without_a_terminal_prints_only_its_error(tmp_path, capsys):
    assert main(["rig", "calibrate", "--device", "twin", "--seconds", "2", "--out", str(tmp_path / "cal")]) == 1
    assert one_line(capsys).startswith("acrolearn: error: calibration:")
    assert not (tmp_path / "cal").exists()


def test_a_source_checkout_records_a_version_of_its_own_commit():
    from acrolearn import provenance as p

    commit = p.git_commit()
    if p.source_checkout() is None:
        pytest.skip("an installed copy: its version and commit were fixed together at build time")
    v = p.__version__
    # either the version names this checkout's commit, or it says it does not know
    assert v == "0+unknown" or f"+g{commit[:7]}" in v, (v, commit)


# ---- review of the features merged for 0.3 (robust and adaptive learners, rig identify, --results) ----
def test_a_time_constant_too_short_to_forget_with_is_refused_before_training(tmp_path, capsys):
    # exp(-1/1e-9) underflows to 0: the model's forget() raised mid-training, a traceback
    assert main([*TRAIN, "--set", "learner.forget_episodes=1e-9", "--out", str(tmp_path / "o")]) == 2
    line = one_line(capsys)
    assert line.startswith("acrolearn: error: learner.forget_episodes: must be 0 (off) or in [0.01, 1e+06]"), line
    assert not (tmp_path / "o").exists()


ROTATION = ["reproduce", "rotation", "--runs", "1", "--set", "run.episodes=2", "--set", "run.episode_seconds=5",
            "--workers", "1"]


@pytest.fixture
def no_rotation_training(monkeypatch):
    """Any training is a failure: each case below must be refused before it."""
    from acrolearn.experiments import rotation

    def trained(*a, **k):
        raise AssertionError("trained before refusing the input")

    monkeypatch.setattr(rotation, "run_rotation", trained)


@pytest.mark.parametrize("where, says", [
    # an empty --results wrote DIR/rotation-paper into the working directory
    (lambda tmp: ["--results", ""], "--results: must be a folder name, got an empty string"),
    # a place that cannot be written was found after the training
    (lambda tmp: ["--results", "/proc/acrolearn-no-such"], "--results: cannot write to /proc"),
    (lambda tmp: ["--out", "/proc/acrolearn-no-such"], "--out: cannot write to /proc"),
    # --out and --results one folder: refused after the training, or with --overwrite the results replaced --out
    (lambda tmp: ["--out", str(tmp / "r" / "rotation-paper"), "--results", str(tmp / "r"), "--overwrite"],
     "are one folder; choose folders apart"),
    (lambda tmp: ["--out", str(tmp / "r"), "--results", str(tmp / "r")], "lie one inside the other"),
])
def test_reproduce_rotation_refuses_a_results_place_before_training(where, says, no_rotation_training, tmp_path,
                                                                    capsys, monkeypatch):
    if "/proc/" in " ".join(where(tmp_path)) and not os.path.ismount("/proc"):
        pytest.skip("no /proc")
    monkeypatch.chdir(tmp_path)
    assert main([*ROTATION, *where(tmp_path)]) == 2
    assert says in one_line(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize("item, option", [("actuator.model=physical", "--actuator"), ("run.runs=3", "--runs")])
def test_reproduce_rotation_refuses_a_set_of_what_its_options_label(item, option, no_rotation_training, tmp_path,
                                                                     capsys):
    # the --set won: physical runs were labelled paper (summary, rotation-paper/), "1 of 1 runs" of 3
    assert main([*ROTATION, "--set", item, "--out", str(tmp_path / "o")]) == 2
    line = one_line(capsys)
    assert line.startswith(f"acrolearn: error: --set {item.split('=')[0]}:") and f"give {option} instead" in line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("command", [["study", "run", "mass"], ["reproduce", "simulation"]])
@pytest.mark.parametrize("item, option", [("actuator.model=physical", "--actuator"), ("run.runs=3", "--runs")])
def test_a_study_refuses_a_set_of_what_its_options_register(command, item, option, tmp_path, capsys):
    # the --set won: physical runs were registered (and reported) as the paper actuator's study
    db = tmp_path / "r.duckdb"
    assert main([*command, "--db", str(db), "--set", item, "--out", str(tmp_path / "o"), "--quiet"]
                if command[0] == "reproduce" else [*command, "--db", str(db), "--set", item, "--quiet"]) == 2
    line = one_line(capsys)
    assert line.startswith(f"acrolearn: error: --set {item.split('=')[0]}:") and f"give {option} instead" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_results_folder_refused_at_the_end_does_not_claim_the_runs_are_saved(tmp_path, capsys, monkeypatch):
    from acrolearn.outputs import OutputError
    from acrolearn.report import results

    def changed(folder, files, **k):  # --results changed while training (a file of the user's appeared)
        raise OutputError(f"--results: {folder} holds 'mine.txt', which acrolearn did not write")

    monkeypatch.setattr(results, "write_results", changed)
    assert main([*ROTATION, "--results", str(tmp_path / "res")]) == 2
    line = one_line(capsys)
    assert line.endswith("(the runs are not saved (no --db); --results not written)"), line
    assert main([*ROTATION, "--results", str(tmp_path / "res"), "--db", str(tmp_path / "r.duckdb"),
                 "--out", str(tmp_path / "o")]) == 2
    assert f"(the runs are saved in {tmp_path / 'r.duckdb'}; {tmp_path / 'o'} written; --results not written)" in (
        one_line(capsys))


SWEEP = ["robustness", "--train-episodes", "1", "--seeds", "1", "--start-set", "random", "--seconds", "1",
         "--perturbation", "m2", "--workers", "1"]


@pytest.mark.parametrize("option", ["--paper-policy", "--physical-policy", "--robust-policy"])
def test_robustness_names_the_policy_option_and_reads_every_policy_before_training(option, model, tmp_path, capsys,
                                                                                   monkeypatch):
    from acrolearn.learning import train as train_module

    def trained(*a, **k):  # a bad --robust-policy was found after the other two learners were trained
        raise AssertionError("trained before refusing the input")

    monkeypatch.setattr(train_module, "train", trained)
    (tmp_path / "mine").mkdir()
    assert main([*SWEEP, option, str(tmp_path / "mine"), "--out", str(tmp_path / "o")]) == 2
    assert one_line(capsys) == f"acrolearn: error: {option}: {tmp_path / 'mine'} holds no models/run-*.npz"
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("option", ["--physical-policy", "--robust-policy"])
def test_robustness_refuses_a_policy_of_the_other_actuator(option, model, tmp_path, capsys):
    # `model` is a paper-actuator training: its scores came out labelled "(physical actuator)"
    assert main([*SWEEP, option, str(model), "--out", str(tmp_path / "o")]) == 2
    line = one_line(capsys)
    assert line.startswith(f"acrolearn: error: {option}: must be a policy of the physical actuator"), line
    assert line.endswith("learned on the paper actuator") and not (tmp_path / "o").exists()


def test_decide_refuses_a_pilot_too_small_to_size_its_design(tmp_path, capsys):
    # below MIN_RUNS runs no check has an interval, so Stein's design had nothing to size: it ran no
    # more runs and wrote a "decided" file with every check undecided
    db = tmp_path / "r.duckdb"
    assert main(["reproduce", "simulation", "--decide", "--runs", "2", "--db", str(db), "--out",
                 str(tmp_path / "o"), "--quiet"]) == 2
    assert one_line(capsys).startswith("acrolearn: error: --runs: must be >= 3 (MIN_RUNS) with --decide")
    assert not db.exists() and not (tmp_path / "o").exists()
