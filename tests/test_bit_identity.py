"""Bit-identity of training: the hashes of learning curves, counts, values and policies of
the configurations in ``benchmarks/hashes.py`` (both actuators, both learners, coarse and
fine grids, exact and iterative evaluation, the rotation task; 2 runs each) are pinned in
``tests/data/bit_identity.json``; a change that moves code must leave every one of them as
it was.

The pinned values are of the compiled (numba) path on the machine fingerprint stored with
them (the compiled code follows the host CPU's features); where the fingerprint differs the
comparison is skipped (pin again at the reference commit: ``python benchmarks/hashes.py
--write``).  The plain-Python path (SuperLU instead of the band LU, so equal to rounding,
not bitwise) is compared with the compiled one in tests/test_engine.py
(test_compiled_and_plain_python_paths_agree) and tests/test_learner.py.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from acrolearn._jit import JIT_ENABLED

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("_acrolearn_hashes", ROOT / "benchmarks" / "hashes.py")
H = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(H)
PINNED = json.loads(H.PINNED.read_text())

pytestmark = pytest.mark.skipif(not JIT_ENABLED, reason="the pinned hashes are of the compiled path")


def test_the_pinned_set_is_the_harness_set():
    # a configuration added to, changed in or dropped from the harness needs new pins
    assert PINNED["configs"] == {k: list(v) for k, v in H.CONFIGS.items()}
    assert PINNED["settings"] == H.SHORT
    assert len(H.CONFIGS) >= 8
    models = {o.get("actuator.model", "physical" if p.startswith("ico-physical") else "paper")
              for p, o in H.CONFIGS.values()}
    assert models == {"paper", "physical"}
    assert {p for p, _ in H.CONFIGS.values()} >= {"ico", "ico-physical", "case8", "case6"}


@pytest.mark.parametrize("name", list(H.CONFIGS))
def test_training_is_bit_identical_to_the_pinned_hashes(name):
    if PINNED["fingerprint"] != H.fingerprint():
        pytest.skip(f"hashes pinned on {PINNED['fingerprint']}, this machine is {H.fingerprint()}")
    got = H.config_hashes(name)
    want = PINNED["hashes"][name]
    assert len(got) == len(want) == H.SHORT["run.runs"]
    for r, (g, w) in enumerate(zip(got, want, strict=True)):
        differ = sorted(k for k in set(g) | set(w) if g.get(k) != w.get(k))
        assert not differ, f"{name} run {r}: {differ} changed"


def test_the_hash_sees_a_one_ulp_change():
    """The hash is of the arrays' bytes: a value one ulp away, or a changed dtype, differs."""
    import numpy as np

    a = np.linspace(-3.0, -1.0, 7)
    b = a.copy()
    b[3] = np.nextafter(b[3], 0.0)
    assert H._sha(a) != H._sha(b)
    assert H._sha(a) != H._sha(a.astype(np.float32))
    assert H._sha(a) == H._sha(a.copy())
