"""`acrolearn export --c`: the C header gives exactly TabularPolicy's states and actions.

A small C driver, compiled with the system's C compiler against each exported header,
reads samples (random, exactly on and one ulp beside every cell boundary, outside the
grid, theta wrapped many times) and whole step sequences from stdin and prints the
encoded state, the action and the new elbow setpoint; the Python reference is acrolearn's
own `mdp.grid.wrap_angle` / `state_index` / `mdp.encoding.encode` and a `TabularPolicy` run on the
same observations.
"""

import math
import os
import platform
import shutil
import struct
import subprocess
import sys

import numpy as np
import pytest

from acrolearn.cli import main
from acrolearn.config.presets import load_preset
from acrolearn.control.tabular import TabularPolicy
from acrolearn.learning.model import TabularModel
from acrolearn.learning.modelfile import load_model, save_model
from acrolearn.mdp.encoding import E_D, E_N, E_TERM, E_UMAX, E_UMIN, encode, encoded_states, encoder_array
from acrolearn.mdp.grid import DTH, DV, NTH, NV, TWO_PI, VMIN, grid_array, state_index, wrap_angle
from acrolearn.sim.closedloop import Observation, Plant

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
if CC is None and os.environ.get("ACROLEARN_REQUIRE_CC"):  # CI (.ci/run): no compiler fails these tests
    CC = "cc"
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on PATH to compile the header")
TRAIN = ["--runs", "1", "--episodes", "2", "--episode-seconds", "10", "--no-greedy", "--quiet"]

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "policy.h"

/* S theta theta_d u m   -> state action          (the bare lookup)
   R u                   -> controller reset
   T theta theta_d u c   -> action new_setpoint   (one controller step, then the elbow command)
   X                     -> controller restarted */
int main(void)
{
    char op[4];
    double th, om, u, c;
    int m;
    P_controller ctl;
    P_controller_reset(&ctl, P_U_START);
    while (scanf("%3s", op) == 1) {
        if (op[0] == 'S' && scanf("%lf %lf %lf %d", &th, &om, &u, &m) == 4) {
            printf("%ld %d\n", (long)P_state(th, om, u, m), P_policy_action(th, om, u, m));
        } else if (op[0] == 'R' && scanf("%lf", &u) == 1) {
            P_controller_reset(&ctl, u);
        } else if (op[0] == 'T' && scanf("%lf %lf %lf %lf", &th, &om, &u, &c) == 4) {
            int a = P_controller_step(&ctl, th, om, u);
            printf("%d %.17g\n", a, P_elbow_setpoint(a, c));
        } else if (op[0] == 'X') {
            P_controller_restarted(&ctl);
        } else {
            return 3;
        }
    }
    return 0;
}
"""


def _cflags():
    flags = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2"]
    try:  # contract multiply-adds into FMAs where the CPU has them: the header must not care
        if platform.machine() in ("x86_64", "AMD64") and " fma" in open("/proc/cpuinfo").read():
            flags += ["-mfma", "-ffp-contract=fast"]
    except OSError:
        pass
    return flags


def compile_driver(header, tmp_path, prefix="acrolearn_"):
    src = tmp_path / "driver.c"
    text = DRIVER.replace('"policy.h"', f'"{header.name}"')
    text = text.replace("P_U_START", prefix.upper() + "U_START").replace("P_", prefix)
    src.write_text(text)
    exe = tmp_path / "driver"
    r = subprocess.run([CC, *_cflags(), "-I", str(header.parent), str(src), "-o", str(exe), "-lm"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return exe


def run_driver(exe, lines):
    r = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return r.stdout.splitlines()


def cli(*args):
    return subprocess.run([sys.executable, "-m", "acrolearn", *args], capture_output=True, text=True, timeout=300)


# ----------------------------------------------------------------------------- models
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Short trainings of the paper's learner (ico) and the general one (ico-physical)."""
    root = tmp_path_factory.mktemp("trained")
    out = {}
    for preset in ("ico", "ico-physical"):
        r = cli("train", "--preset", preset, *TRAIN, "--out", str(root / preset))
        assert r.returncode == 0, r.stderr
        out[preset] = root / preset / "models" / "run-000.npz"
    return out


def random_model(path, cfg, seed):
    """A model file of ``cfg`` whose greedy policy is random (every action in every region)."""
    ns, na = encoded_states(cfg), len(cfg.actuator.actions)
    model = TabularModel(ns, na)
    model.policy[:] = np.random.default_rng(seed).integers(0, na, ns)
    save_model(path, model, cfg, {"run": 0, "seed": seed})
    return path


GENERAL = {"grid.dtheta_deg": 7.5, "grid.dthetad": 0.3, "grid.thetad_max": 4.5, "learner.elbow_cells": 7,
           "learner.elbow_memory": "last_action", "learner.hold_steps": 3,
           "actuator.actions": ["a1", "a2", "a3", "a4", "a5"], "actuator.angle_step_deg": 7.0}


# ----------------------------------------------------------------------------- samples
def _around(x):
    return [np.nextafter(x, -np.inf), x, np.nextafter(x, np.inf)]


def _ordered(x):
    i = struct.unpack("<q", struct.pack("<d", x))[0]
    return i if i >= 0 else -(i & 0x7FFFFFFFFFFFFFFF)


def _from_ordered(i):
    return struct.unpack("<d", struct.pack("<q", i if i >= 0 else (-i) | -0x8000000000000000))[0]


def first_double(cell, j, lo, hi):
    """The smallest double x in [lo, hi] with cell(x) >= j (cell non-decreasing): Python's own boundary."""
    a, b = _ordered(lo), _ordered(hi)
    while a < b:
        mid = (a + b) // 2
        if cell(_from_ordered(mid)) >= j:
            b = mid
        else:
            a = mid + 1
    return _from_ordered(a)


def python_boundaries(cfg):
    """Where acrolearn's Python steps from one cell to the next, found by bisection over the doubles."""
    G, E = grid_array(cfg.grid), encoder_array(cfg)
    nth, nv, n, d = int(G[NTH]), int(G[NV]), int(E[E_N]), int(E[E_D])
    th_cell = lambda th: state_index(th, 0.01, G) // nv  # noqa: E731
    om_cell = lambda om: (lambda s: nv if s >= nth * nv else s % nv)(state_index(0.01, om, G))  # noqa: E731
    u_cell = lambda u: encode(0, u, 0, E) // d  # noqa: E731
    out = [[first_double(th_cell, j, 0.0, np.nextafter(TWO_PI, 0)) for j in range(1, nth)],
           [first_double(om_cell, j, G[VMIN], -G[VMIN] + 1) for j in range(1, nv + 1)],
           [first_double(u_cell, j, E[E_UMIN], E[E_UMAX]) for j in range(1, n)]]
    return [[y for x in xs for y in _around(x)] for xs in out]


def samples(cfg, rng, n_random=3000):
    """(theta, theta_d, u, m): random, on and beside every boundary, outside, wrapped."""
    G, E = grid_array(cfg.grid), encoder_array(cfg)
    nth, nv, n, d = int(G[NTH]), int(G[NV]), int(E[E_N]), int(E[E_D])
    umin, umax = E[E_UMIN], E[E_UMAX]
    thetas = [0.0, -0.0, TWO_PI, -TWO_PI, -1e-300, 1e-300, -5e-324, 5e-324, 1e6, -1e6, 123456.789, -4e9, 3 * TWO_PI,
              1e15, -1e15, 1e16, -1e16]
    for k in range(nth + 1):
        thetas += _around(k * G[DTH])
        thetas += _around(k * (TWO_PI / nth))
        thetas += [k * G[DTH] + j * TWO_PI for j in (-3, -1, 1, 5)]
    thetas += _around(TWO_PI)
    speeds = [0.0, -0.0, -cfg.grid.thetad_max, cfg.grid.thetad_max, 1e300, -1e300, 1e9, -1e9]
    for j in range(-1, nv + 2):
        speeds += _around(G[VMIN] + j * G[DV])
        speeds += _around(-cfg.grid.thetad_max + j * cfg.grid.dthetad)
    elbows = [umin, umax, math.pi, umin - 1.0, umax + 1.0, -1e9, 1e9]
    for k in range(n + 1):
        elbows += _around(umin + k * (umax - umin) / n)
        elbows += _around(umin + (umax - umin) * k / n)
    exact = python_boundaries(cfg)
    thetas += exact[0] + [x + TWO_PI * j for x in exact[0][::3] for j in (-2, 3)]
    speeds += exact[1]
    elbows += exact[2]
    thetas, speeds, elbows = (np.array(v, dtype=float) for v in (thetas, speeds, elbows))
    rows = []
    # every boundary value against random partners, then random points
    for th in thetas:
        rows += [(th, rng.uniform(-6, 6), rng.uniform(umin, umax), rng.integers(0, d)) for _ in range(3)]
    for om in speeds:
        rows += [(rng.uniform(-7, 14), om, rng.uniform(umin, umax), rng.integers(0, d)) for _ in range(3)]
    for u in elbows:
        rows += [(rng.uniform(0, TWO_PI), rng.uniform(-5, 5), u, rng.integers(0, d)) for _ in range(3)]
    for _ in range(500):
        rows.append((rng.choice(thetas), rng.choice(speeds), rng.choice(elbows), rng.integers(0, d)))
    for _ in range(n_random):
        rows.append((rng.uniform(-20, 20), rng.uniform(-1.2, 1.2) * cfg.grid.thetad_max,
                     rng.uniform(umin - 0.2, umax + 0.2), rng.integers(0, d)))
    return [(float(a), float(b), float(c), int(m)) for a, b, c, m in rows]


def python_lookup(policy, cfg, th, om, u, m):
    """What TabularPolicy does at a decision, on the plant's wrapped theta."""
    G, E = grid_array(cfg.grid), encoder_array(cfg)
    w = wrap_angle(th)
    assert -G[DTH] < w < TWO_PI  # where the Python's cell has a meaning (a subnormal theta stays negative)
    s = int(encode(int(state_index(w, om, G)), u, m, E))
    return s, int(policy[s])


def check_lookup(exe, policy, cfg, rng):
    rows = samples(cfg, rng)
    got = run_driver(exe, [f"S {th!r} {om!r} {u!r} {m}" for th, om, u, m in rows])
    assert len(got) == len(rows)
    want = [python_lookup(policy, cfg, *row) for row in rows]
    bad = [(row, g, w) for row, g, w in zip(rows, got, want, strict=True) if tuple(map(int, g.split())) != w]
    assert not bad, f"{len(bad)} of {len(rows)} differ, e.g. {bad[:5]}"
    E = encoder_array(cfg)
    states = {w[0] for w in want}
    assert int(E[E_TERM]) in states and len(states) > 0.5 * min(len(rows), encoded_states(cfg))
    # where the Python raises (non-finite input) the C gives the terminal state
    odd = [(math.nan, 0.0), (0.0, math.nan), (math.inf, 0.0), (-math.inf, 0.0), (0.0, math.inf), (0.0, -math.inf)]
    got = run_driver(exe, [f"S {th!r} {om!r} 3.0 0" for th, om in odd])
    assert [int(g.split()[0]) for g in got] == [int(E[E_TERM])] * len(odd)
    got = run_driver(exe, [f"S 1.0 0.1 {u!r} {m}" for u in (math.nan, math.inf, -math.inf) for m in (-1, 99)])
    assert all(0 <= int(g.split()[0]) < int(E[E_TERM]) for g in got)


def check_controller(exe, policy, cfg, rng, steps=2500):
    """The controller against TabularPolicy stepped on the same observations (memory, hold, setpoint)."""
    plant = Plant(cfg)
    pol = TabularPolicy(policy, cfg)
    step = math.radians(cfg.actuator.angle_step_deg)
    umin, umax = math.radians(cfg.actuator.u_min_deg), math.radians(cfg.actuator.u_max_deg)
    G = grid_array(cfg.grid)
    edges_th = [k * G[DTH] for k in range(int(G[NTH]) + 1)]
    edges_om = [G[VMIN] + j * G[DV] for j in range(int(G[NV]) + 1)]
    lines, want = [], []
    u = plant.u
    c = u
    plant.c = c
    pol.reset(plant)
    lines.append(f"R {u!r}")
    for i in range(steps):
        if i % 400 == 399:  # a restart, as evaluate() does after a grid exit
            pol.restarted()
            lines.append("X")
        r = rng.random()
        th = float(rng.choice(edges_th)) if r < 0.2 else rng.uniform(-10, 20)
        om = float(rng.choice(edges_om)) if r > 0.8 else rng.uniform(-1.1, 1.1) * cfg.grid.thetad_max
        # the elbow: steps, stops, sub-threshold jitter and jumps, within (or just beyond) its range
        u = float(min(max(u + rng.choice([-step, step, 0.0, 1e-13, -1e-13, 3e-12, rng.uniform(-0.5, 0.5)]),
                          umin - 0.01), umax + 0.01))
        plant.c = c
        obs = Observation(i * plant.dt, wrap_angle(th), om, u, 0.0, c, 0.0)
        c_new = pol.command(obs)
        want.append((pol.a, c_new))
        lines.append(f"T {th!r} {om!r} {u!r} {c!r}")
        c = c_new if rng.random() < 0.9 else float(rng.uniform(umin - 0.1, umax + 0.1))
    got = run_driver(exe, lines)
    got = [(int(a), float(x)) for a, x in (g.split() for g in got)]
    assert len(got) == len(want)
    bad = [(i, g, w) for i, (g, w) in enumerate(zip(got, want, strict=True)) if g != w]
    assert not bad, f"{len(bad)} of {len(want)} steps differ, e.g. {bad[:5]}"


# ----------------------------------------------------------------------------- tests
@needs_cc
@pytest.mark.parametrize("preset", ["ico", "ico-physical"])
def test_trained_model_header_matches_tabular_policy(trained, tmp_path, preset):
    header = tmp_path / "policy.h"
    r = cli("export", "--c", str(header), str(trained[preset]))
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout and not r.stderr.strip()
    text = header.read_text()
    model, cfg, meta = load_model(trained[preset])
    assert f'name = "{preset}"' in text and "git commit" in text and str(trained[preset]) in text
    assert "static const uint8_t acrolearn_policy_table[ACROLEARN_N_STATES]" in text
    assert "#define ACROLEARN_N_STATES" in text and "#ifndef ACROLEARN_POLICY_H" in text
    exe = compile_driver(header, tmp_path)
    rng = np.random.default_rng(1)
    check_lookup(exe, model.policy, cfg, rng)
    check_controller(exe, model.policy, cfg, rng)


@needs_cc
@pytest.mark.parametrize("preset,over", [("ico", {}), ("ico-physical", {}),
                                         ("ico-physical", GENERAL)],
                         ids=["ico", "ico-physical", "last-action-5-actions-odd-grid"])
def test_random_policy_header_matches_tabular_policy(tmp_path, preset, over):
    """Random policies make every state's action count: a wrong cell shows as a wrong action."""
    cfg = load_preset(preset, over)
    model = random_model(tmp_path / "m.npz", cfg, seed=7)
    header = tmp_path / "pol.h"
    assert main(["export", "--c", str(header), "--prefix", "pend1_", str(model)]) == 0
    policy = load_model(model)[0].policy
    exe = compile_driver(header, tmp_path, prefix="pend1_")
    rng = np.random.default_rng(2)
    check_lookup(exe, policy, cfg, rng)
    check_controller(exe, policy, cfg, rng)


@needs_cc
def test_two_headers_in_one_program_and_an_unused_include(tmp_path):
    """Prefixes keep two policies apart; including the header alone compiles without a warning."""
    a = random_model(tmp_path / "a.npz", load_preset("ico"), 1)
    b = random_model(tmp_path / "b.npz", load_preset("ico-physical"), 2)
    assert main(["export", "--c", str(tmp_path / "a.h"), "--prefix", "left_", str(a)]) == 0
    assert main(["export", "--c", str(tmp_path / "b.h"), "--prefix", "right_", str(b)]) == 0
    src = tmp_path / "two.c"
    src.write_text('#include "a.h"\n#include "b.h"\n#include "a.h"\n#include <stdio.h>\n'
                   "int main(void) { right_controller c; right_controller_reset(&c, RIGHT_U_START);\n"
                   "  printf(\"%d %d\\n\", left_policy_action(1.0, 0.5, 0.0, 0),\n"
                   "         right_controller_step(&c, 1.0, 0.5, 3.0));\n"
                   "  return 0; }\n")
    (tmp_path / "unused.c").write_text('#include "a.h"\n')
    flags = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror"]
    r = subprocess.run([CC, *flags, "-c", str(tmp_path / "unused.c"), "-o", str(tmp_path / "unused.o")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([CC, *flags, str(src), "-o", str(tmp_path / "two"), "-lm"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = subprocess.run([str(tmp_path / "two")], capture_output=True, text=True).stdout.split()
    pa = load_model(a)[0].policy
    pb_cfg = load_preset("ico-physical")
    pb = load_model(b)[0].policy
    G, E = grid_array(pb_cfg.grid), encoder_array(pb_cfg)
    assert int(out[0]) == pa[state_index(1.0, 0.5, grid_array(load_preset("ico").grid))]
    assert int(out[1]) == pb[encode(state_index(1.0, 0.5, G), 3.0, 0, E)]


def _one_line(err):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("acrolearn: error: "), err
    return lines[0]


@pytest.mark.parametrize("case,field", [
    ("missing", "MODEL"), ("folder", "MODEL"), ("text", "MODEL"), ("npz", "MODEL"), ("truncated", "MODEL"),
    ("prefix", "--prefix"), ("prefix_", "--prefix"), ("out_dir", "--c"), ("out_parent", "--c"), ("no_format", "--c"),
    ("out_is_model", "--c"), ("bad_action", "MODEL"),
    ("out_empty", "--c"), ("out_proc", "--c"),  # were "--c:  is a directory" and exit 1 after the work
])
def test_bad_input_one_line_exit_2_nothing_written(trained, tmp_path, capsys, case, field):
    model = trained["ico"]
    work = tmp_path / "w"
    work.mkdir()
    out = work / "policy.h"
    args = ["export", "--c", str(out), str(model)]
    if case == "missing":
        args[-1] = str(tmp_path / "nope.npz")
    elif case == "folder":
        args[-1] = str(tmp_path)
    elif case == "text":
        (tmp_path / "x.npz").write_text("hello")
        args[-1] = str(tmp_path / "x.npz")
    elif case == "npz":
        np.savez(tmp_path / "other.npz", a=np.arange(3))
        args[-1] = str(tmp_path / "other.npz")
    elif case == "truncated":
        (tmp_path / "cut.npz").write_bytes(model.read_bytes()[:3000])
        args[-1] = str(tmp_path / "cut.npz")
    elif case == "prefix":
        args += ["--prefix", "1bad"]
    elif case == "prefix_":
        args += ["--prefix", "_acro"]
    elif case == "out_dir":
        args[2] = str(work)
    elif case == "out_parent":
        args[2] = str(work / "nosuch" / "policy.h")
    elif case == "out_empty":
        args[2] = ""
    elif case == "out_proc":
        if not os.path.ismount("/proc"):
            pytest.skip("no /proc")
        args[2] = "/proc/policy.h"
    elif case == "no_format":
        args = ["export", str(model)]
    elif case == "bad_action":
        cfg = load_preset("ico")
        m = TabularModel(encoded_states(cfg), 2)
        m.policy[7] = 5
        save_model(tmp_path / "bad.npz", m, cfg)
        args[-1] = str(tmp_path / "bad.npz")
    elif case == "out_is_model":
        shutil.copy(model, work / "m.npz")
        args = ["export", "--c", str(work / "m.npz"), str(work / "m.npz")]
        before = (work / "m.npz").read_bytes()
    assert main(args) == 2
    line = _one_line(capsys.readouterr().err)
    assert field in line, line
    if case == "out_is_model":
        assert [x.name for x in work.iterdir()] == ["m.npz"] and (work / "m.npz").read_bytes() == before
    else:
        assert list(work.iterdir()) == []
    if case.startswith("prefix"):
        assert "letter" in line and "digits" in line
    if case in ("missing", "npz", "text", "truncated"):
        assert "acrolearn model file" in line or "format" in line
    if case == "bad_action":
        assert "action index 5" in line and "allowed 0..1" in line
    if case == "out_empty":
        assert "got an empty string" in line
    if case == "out_proc":
        assert "--c: cannot write to /proc" in line


def test_bad_input_through_the_console_and_overwrite(trained, tmp_path):
    r = cli("export", "--c", str(tmp_path), str(trained["ico"]))
    assert r.returncode == 2 and "--c" in _one_line(r.stderr) and "directory" in r.stderr
    assert list(tmp_path.iterdir()) == []
    out = tmp_path / "p.h"
    out.write_text("old")
    r = cli("export", "--c", str(out), "--overwrite", str(trained["ico"]))  # a file export did not write is kept
    assert r.returncode == 2 and "not a header written by" in _one_line(r.stderr) and out.read_text() == "old"
    out.unlink()
    assert main(["export", "--c", str(out), str(trained["ico"])]) == 0
    r = cli("export", "--c", str(out), str(trained["ico"]))  # an earlier header is kept without --overwrite
    assert r.returncode == 2 and "--overwrite" in _one_line(r.stderr)
    assert main(["export", "--c", str(out), "--overwrite", str(trained["ico"])]) == 0
    assert out.read_text().startswith("/* p.h: a learned acrolearn policy")
    assert sorted(x.name for x in tmp_path.iterdir()) == ["p.h"]


def test_disk_full_is_one_line_exit_1_and_leaves_nothing(trained, tmp_path, capsys, monkeypatch):
    import errno

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    assert main(["export", "--c", str(tmp_path / "p.h"), str(trained["ico"])]) == 1
    line = _one_line(capsys.readouterr().err)
    assert "--c" in line and "No space left" in line
    assert list(tmp_path.iterdir()) == []


def test_header_text_without_a_compiler(tmp_path):
    """What the header holds (checked even where no C compiler exists)."""
    from acrolearn.export.c_header import c_header, check_prefix

    cfg = load_preset("ico-physical", {"description": "a */ comment end, a /* comment start, a back\\slash"})
    model = random_model(tmp_path / "m.npz", cfg, 3)
    assert main(["export", "--c", str(tmp_path / "h.h"), str(model)]) == 0
    text = (tmp_path / "h.h").read_text()
    head, body = text.split("*/", 1)
    assert "a * / comment end, a / * comment start, a back\\\\slash" in head  # as TOML writes it
    assert str(model) in head and "sha256 " in head and "tomli" not in head
    if CC:  # the comment is one comment: the header compiles on its own without a warning
        r = subprocess.run([CC, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-fsyntax-only", "-x", "c",
                            str(tmp_path / "h.h")], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    for name in ("N_THETA 36", "N_THETAD 40", "ELBOW_CELLS 12", "MEMORY_VALUES 2", "HOLD_STEPS 10",
                 "N_STATES 34561", "TERMINAL_STATE 34560", "N_ACTIONS 2"):
        k, v = name.split()
        assert any(ln.startswith(f"#define ACROLEARN_{k} ") and ln.split()[2] == v for ln in body.splitlines()), name
    assert "#define ACROLEARN_MEMORY ACROLEARN_MEMORY_DIRECTION" in " ".join(body.split())
    assert "static inline int acrolearn_policy_action(double theta, double theta_d, double u, int m)" in body
    assert "static inline double acrolearn_elbow_setpoint(int a, double c)" in body
    assert "static const uint8_t acrolearn_action_codes[ACROLEARN_N_ACTIONS] = {1, 2};" in body
    assert "malloc" not in body and "#include <math.h>" in body
    big = c_header(np.zeros(1441, dtype=np.int64) + 300, load_preset("ico"), {}, prefix="x_")
    assert "static const uint16_t x_policy_table[X_N_STATES]" in big
    for bad in ("", "9a", "a-b", "a b", "_x", "ä_"):
        with pytest.raises(ValueError, match="--prefix"):
            check_prefix(bad)


def test_a_policy_with_the_stall_bit_is_refused(tmp_path):
    """The header has no stall bit (learner.stall_seconds): such a policy is refused in one line."""
    model = random_model(tmp_path / "m.npz", load_preset("ico-physical-stall"), 1)
    r = cli("export", "--c", str(tmp_path / "p.h"), str(model))
    assert r.returncode == 2 and "learner.stall_seconds" in r.stderr and r.stderr.count("\n") == 1
    assert not (tmp_path / "p.h").exists()
