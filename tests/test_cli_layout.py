"""The command line's package: small modules, `reproduce all` as direct calls of the command
functions (each with the namespace its echoed command line parses to), parent parsers that keep
one command's defaults out of another's."""

import argparse
from pathlib import Path

import pytest

from acrolearn.cli import make_parser
from acrolearn.cli.reproduce import _all_steps

CLI = Path(__file__).resolve().parents[1] / "src" / "acrolearn" / "cli"


def test_no_module_of_the_cli_over_400_lines():
    sizes = {p.name: len(p.read_text().splitlines()) for p in CLI.glob("*.py")}
    assert len(sizes) >= 10 and max(sizes.values()) <= 400, sizes


@pytest.mark.parametrize("extra", [[], ["--overwrite"], ["--workers", "3"], ["--overwrite", "--workers", "2"]])
def test_reproduce_all_steps_are_their_command_lines(extra, tmp_path):
    parser = make_parser()
    args = parser.parse_args(["reproduce", "all", "--db", str(tmp_path / "r.duckdb"), "--out",
                              str(tmp_path / "rep"), "--runs", "2", *extra])
    steps = _all_steps(args)
    assert [" ".join(a[:2]) for a, _ in steps] == [
        "reproduce simulation", "reproduce simulation", "study run", "study run", "reproduce smc",
        "reproduce rotation", "robustness --db", "reproduce experiment", "report --db"]
    for argv, ns in steps:
        assert isinstance(ns, argparse.Namespace)
        assert vars(make_parser().parse_args(argv)) == vars(ns), argv
    outs = [ns.out for _, ns in steps if hasattr(ns, "out")]
    assert outs[-1] == str(tmp_path / "rep") and all(o.startswith(str(tmp_path / "rep-parts")) for o in outs[:-1])
    assert [ns.actuator for _, ns in steps[:4]] == ["paper", "physical", "paper", "physical"]


def test_parent_parsers_keep_each_commands_defaults():
    p = make_parser()
    assert p.parse_args(["reproduce", "smc"]).actuator == "both"
    assert p.parse_args(["compare", "smc"]).actuator == "paper"
    assert p.parse_args(["train"]).db is None and p.parse_args(["study", "run", "mass"]).db == "results.duckdb"
    assert p.parse_args(["report"]).out == "report" and p.parse_args(["train"]).out is None
    assert p.parse_args(["reproduce", "experiment"]).out == "experiment"
