"""benchmarks/bench_robust.py: the paired difference to the nominal level, and its bad input."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("_bench_robust", ROOT / "benchmarks" / "bench_robust.py")
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)


def _rows(nominal, level, name="imu", level_name="1"):
    """Rows as robustness.run gives them: nominal[r][j] and level[r][j], run r from start j."""
    out = []
    for lev_name, grid in (("nominal", nominal), (level_name, level)):
        for r, row in enumerate(grid):
            for j, x in enumerate(row):
                out.append({"controller": "c", "perturbation": name, "level_name": lev_name, "run": r,
                            "start": f"s{j}", "score": float(x)})
    return out


def test_paired_to_nominal_is_the_mean_run_difference_with_an_interval_over_runs():
    rng = np.random.default_rng(3)
    nominal = rng.normal(-2.0, 1.5, (10, 13))  # runs differ a lot ...
    level = nominal - 0.5 + rng.normal(0.0, 0.01, (10, 13))  # ... the level costs each run 0.5
    d = bench.paired_to_nominal(_rows(nominal, level))["c"]["imu"]["1"]
    assert d["mean"] == pytest.approx(float((level - nominal).mean()))
    assert d["runs"] == 10 and d["starts"] == 13
    # paired: the interval is about the 0.5 of the difference, not the runs' spread of 1.5
    assert d["ci_low"] < -0.5 < d["ci_high"] and d["ci_high"] - d["ci_low"] < 0.05


def test_paired_to_nominal_leaves_out_the_nominal_level_and_keeps_each_level():
    nominal = np.zeros((2, 3))
    rows = _rows(nominal, nominal + 1.0) + [
        {**r, "level_name": "5"} for r in _rows(nominal, nominal + 2.0) if r["level_name"] == "1"]
    d = bench.paired_to_nominal(rows)["c"]["imu"]
    assert set(d) == {"1", "5"}
    assert d["1"]["mean"] == pytest.approx(1.0) and d["5"]["mean"] == pytest.approx(2.0)


@pytest.mark.parametrize("learner", ["nolabel", "=folder", "label="])
def test_sweep_refuses_a_learner_without_label_and_folder_in_one_line(learner):
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_robust.py"), "sweep", learner],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines()[-1].endswith(f"a learner is LABEL=RUN_FOLDER, got {learner!r}")


def test_sweep_names_a_missing_run_folder_in_one_line(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_robust.py"), "sweep",
                        f"x={tmp_path / 'missing'}"], capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines() == [f"bench_robust.py: error: policy: {tmp_path / 'missing'} does not exist"]
