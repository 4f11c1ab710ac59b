"""The configuration identity (config_id) from field metadata: stored ids never change.

tests/data/config_ids.json pins the ids of every study configuration (the paper's 25 and the
general study's, under both actuators), every preset and a few general-learner variants, computed
by the code before the identity came from field metadata (it kept a hand-made list of the
options added later).  A database written then must keep resuming: its ids must be found again.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import MISSING, fields
from pathlib import Path

import pytest

from acrolearn.config import plants
from acrolearn.config import presets as P
from acrolearn.config import rig as RS
from acrolearn.config import schema as C
from acrolearn.config.domains import IDENTITY, SINCE, choice, flag, int_list, integer, real, str_list
from acrolearn.config.identity import identity_dict
from acrolearn.experiments.studies import list_studies, study_members
from acrolearn.store import config_id

PINNED = json.loads((Path(__file__).parent / "data" / "config_ids.json").read_text())
HINT = ("a configuration's id changed: a stored database would no longer resume; a field added to a "
        "config section must declare since=... (acrolearn.config.domains) so that its default is left out")


def test_the_25_paper_study_configurations_and_the_general_study_keep_their_ids():
    studies = list_studies()
    paper = {lab for st in studies.values() if st.paper for lab in st.configs}
    assert len(paper) == 25
    assert set(PINNED["studies"]) == {f"{n}/{a}" for n in studies for a in ("paper", "physical")}
    seen = set()
    for key, want in PINNED["studies"].items():
        name, act = key.split("/")
        got = {lab: config_id(cfg) for lab, cfg in study_members(studies[name], act, 10)}
        assert got == want, f"{key}: {HINT}"
        seen |= set(got)
    assert paper <= seen
    # the number of runs is not part of the identity: a study rerun with more runs resumes
    for lab, cfg in study_members(studies["mass"], "physical", 3):
        assert config_id(cfg) == PINNED["studies"]["mass/physical"][lab]


def test_every_preset_keeps_its_id_under_each_actuator():
    assert set(PINNED["presets"]) == set(P.list_presets())
    for p, want in PINNED["presets"].items():
        assert config_id(P.load_preset(p)) == want["as-is"], f"{p}: {HINT}"
        for act in ("paper", "physical"):
            assert config_id(P.load_preset(p, {"actuator.model": act})) == want[act], f"{p}/{act}: {HINT}"


def test_general_learner_variants_and_the_rig_keep_their_ids():
    for label, v in PINNED["variants"].items():
        assert config_id(P.load_preset("ico", v["overrides"])) == v["config_id"], f"{label}: {HINT}"
    assert config_id(RS.learn_config(RS.load_settings())) == PINNED["rig_learn_config"]
    # the variants differ from one another and from the ICO
    ids = [v["config_id"] for v in PINNED["variants"].values()] + [PINNED["presets"]["ico"]["as-is"]]
    assert len(set(ids)) == len(ids)


# ----------------------------------------------------------------------------- a new optional field
# One new field per section, of each helper's kind, as a later release would add it.
NEW_FIELDS = {
    "plant": ("later_drag", float, lambda since: real(0.0, ge=0, since=since), 0.5),
    "actuator": ("later_backlash_deg", int, lambda since: integer(0, ge=0, le=10, since=since), 3),
    "grid": ("later_wrap", bool, lambda since: flag(True, since=since), False),
    "task": ("later_shaping", str, lambda since: choice("off", ("off", "potential"), since=since), "potential"),
    "learner": ("later_priors", tuple, lambda since: str_list(("a1",), C.ACTION_NAMES, since=since), ("a2",)),
    "run": ("later_checkpoints", tuple, lambda since: int_list((1, -1), ge=-10, le=10, since=since), (2,)),
}


def with_new_field(cfg: C.Config, section: str, since: str | None, value=MISSING) -> C.Config:
    """``cfg`` with ``section``'s class extended by the field of NEW_FIELDS (at its default unless
    ``value`` is given), the way a later release would add an option."""
    name, typ, make, _ = NEW_FIELDS[section]
    obj = getattr(cfg, section)
    klass = dataclasses.make_dataclass(f"{type(obj).__name__}Later", [(name, typ, make(since))],
                                       bases=(type(obj),), frozen=True)
    kw = {f.name: getattr(obj, f.name) for f in fields(obj) if f.init}
    if value is not MISSING:
        kw[name] = value
    return dataclasses.replace(cfg, **{section: klass(**kw)})


@pytest.mark.parametrize("section", C.SECTIONS)
def test_a_new_optional_field_at_its_default_keeps_every_id(section):
    name, _, _, other = NEW_FIELDS[section]
    for p in P.list_presets():
        for act in ("paper", "physical"):
            cfg = P.load_preset(p, {"actuator.model": act})
            want = PINNED["presets"][p][act]
            later = with_new_field(cfg, section, since="9.9")
            assert name in later.to_dict()[section]  # it is in the stored TOML, just not in the identity
            assert config_id(later) == want, f"{p}/{act}: {section}.{name} at its default changed the id"
            # set to another value it is a new configuration
            changed = with_new_field(cfg, section, since="9.9", value=other)
            assert config_id(changed) != want, f"{p}/{act}: {section}.{name} = {other!r} kept the id"
            # the control: the same field without since= would have changed every id
            plain = with_new_field(cfg, section, since=None)
            assert config_id(plain) != want


def test_since_needs_a_default_and_the_declared_fields():
    with pytest.raises(TypeError, match="needs a default"):
        real(MISSING, gt=0, since="9.9")
    classes = {"plant": list(plants.PLANT_KINDS.values()), "actuator": [C.ActuatorParams], "grid": [C.GridParams],
               "task": [C.TaskParams], "learner": [C.LearnerParams], "run": [C.RunParams]}
    assert set(classes) == set(C.SECTIONS)
    since = {(s, f.name) for s, ks in classes.items() for k in ks for f in fields(k) if SINCE in f.metadata}
    assert since == {("learner", n) for n in ("elbow_cells", "elbow_memory", "hold_steps", "epsilon_decay",
                                              "explore_decisions", "stall_seconds", "stall_energy",
                                              "stall_levels", "stall_explore_restarts")} | {
        ("actuator", "servo_speed")} | {  # domain randomisation (robust training)
        ("learner", n) for n in ("random_m2", "random_d1_min", "random_d1_max", "random_servo", "random_delay_ms",
                                 "random_delay_min_ms")} | {
        ("learner", "forget_episodes")}  # adaptation: counts that forget
    never = {f.name for f in fields(C.Config) if f.metadata.get(IDENTITY) is False} | {
        f"run.{f.name}" for f in fields(C.RunParams) if f.metadata.get(IDENTITY) is False}
    assert never == {"name", "description", "run.runs"}


def test_what_the_identity_holds():
    ico = identity_dict(P.load_preset("ico"))
    assert "name" not in ico and "description" not in ico and "runs" not in ico["run"]
    assert "elbow_cells" not in ico["learner"] and "gamma" in ico["learner"]
    gen = identity_dict(P.load_preset("ico", {"learner.elbow_cells": 3, "name": "x", "run.runs": 2}))
    assert gen["learner"]["elbow_cells"] == 3 and "elbow_memory" not in gen["learner"]
    assert config_id(P.load_preset("ico", {"name": "x", "description": "y", "run.runs": 1})) == \
        PINNED["presets"]["ico"]["as-is"]
    # a since-field set back to its default is the paper's configuration again
    assert config_id(P.load_preset("ico", {"learner.hold_steps": 1, "learner.epsilon_decay": 0})) == \
        PINNED["presets"]["ico"]["as-is"]
