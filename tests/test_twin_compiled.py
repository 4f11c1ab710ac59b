"""The twin's compiled physics and IMU model give the same numbers as the plain-Python ones, bit for bit.

The twin (the simulated device) runs its plant step (:func:`acrolearn.rig.twin.physics_step`) and
its IMU sample (:func:`acrolearn.rig.fakes.imu_sample_words`) compiled where numba is installed;
the runtime driving it stays plain Python.  A short seeded session (IMU configured, servo
commands, 4 s of 100 Hz bursts) is run here and in a subprocess with ``ACROLEARN_DISABLE_JIT=1``,
and every raw word and every true state must be equal exactly.
"""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import acrolearn
from acrolearn._jit import JIT_ENABLED
from acrolearn.rig.fakes import _word, imu_sample_words

TICKS = 400  # 4 s at the IMU's 100 Hz


def session() -> dict:
    """IMU bursts and the twin's true state over a short seeded session of servo commands."""
    from acrolearn.config.rig import learn_config, load_settings
    from acrolearn.rig.hal.devices import open_devices

    rs = load_settings().with_overrides({"twin.seed": 7, "twin.start_theta_deg": 25.0})
    dev = open_devices(rs, "twin", learn_config(rs))
    dev.imu.configure()
    m, per = dev.servo.map, rs.imu.period
    angles = [m.neutral, math.radians(60.0), math.radians(175.0), math.radians(90.0), m.neutral]
    words, truth = [], []
    t0 = dev.clock.now()
    for k in range(1, TICKS + 1):
        dev.clock.sleep_until(t0 + k * per)
        if k % 40 == 0:
            dev.servo.set_angle(angles[(k // 40) % len(angles)])
        words.append(list(dev.imu.read().raw))
        truth.append([float(v) for v in dev.twin.truth().values()] + [float(b) for b in dev.twin.bus.bias_gyro])
    dev.close()
    return {"words": words, "truth": truth}


@pytest.mark.skipif(not JIT_ENABLED, reason="numba is not installed: both paths are plain Python")
def test_compiled_twin_equals_plain_python_twin():
    compiled = session()
    env = dict(os.environ, ACROLEARN_DISABLE_JIT="1", PYTHONPATH=str(Path(acrolearn.__file__).parents[1]))
    out = subprocess.run([sys.executable, __file__], env=env, capture_output=True, text=True, check=True, timeout=60)
    plain = json.loads(out.stdout)
    assert len(compiled["words"]) == TICKS
    assert len({tuple(w) for w in compiled["words"]}) > TICKS // 2  # the link swings: the samples change
    assert compiled == plain  # exactly: every word, every state (JSON floats round-trip)


def test_imu_sample_words_is_the_numpy_form():
    """The sample kernel's arithmetic is that of ``acc + bias + noise * draws`` on numpy arrays."""
    rng = np.random.default_rng(3)
    axes, signs = np.array([1, 0, 2]), np.array([-1.0, 1.0, -1.0])  # radial -y, tangential +x, gyro -z
    for _ in range(200):
        th, om, omd = rng.uniform(-7, 7), rng.uniform(-15, 15), rng.uniform(-300, 300)
        r, g, ka, kg, noise_a, noise_g = 0.07, 9.81, 8192 / 9.80665, 32.8 * 180 / math.pi, 0.05, 0.002
        ba, bg, draws, walk = rng.normal(0, 0.1, 3), rng.normal(0, 0.02, 3), rng.standard_normal(9), 1e-4
        # the numpy form (specific force and rate at radius r, noise, bias walk first)
        acc, gyr = np.zeros(3), np.zeros(3)
        acc[1] = -(-r * om * om - g * math.cos(th))
        acc[0] = r * omd + g * math.sin(th)
        gyr[2] = -om
        bg_ref = bg + walk * draws[:3]
        acc = acc + ba + noise_a * draws[3:6]
        gyr = gyr + bg_ref + noise_g * draws[6:]
        want = [_word(a * ka) for a in acc] + [123] + [_word(w * kg) for w in gyr]
        out = np.zeros(7, dtype=np.int64)
        imu_sample_words(th, om, omd, r, g, axes, signs, ba, bg, draws, walk, noise_a, noise_g, ka, kg, 123, out)
        assert out.tolist() == want
        np.testing.assert_array_equal(bg, bg_ref)


if __name__ == "__main__":  # the plain-Python side of the comparison (run with ACROLEARN_DISABLE_JIT=1)
    print(json.dumps(session()))
