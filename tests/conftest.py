import pytest

from acrolearn.config import SimPlant, RigPlant
from acrolearn.plant import plant_array


@pytest.fixture(scope="session")
def sim_params():
    return SimPlant().resolve()


@pytest.fixture(scope="session")
def rig_params():
    return RigPlant().resolve()


@pytest.fixture(scope="session")
def P_sim(sim_params):
    return plant_array(sim_params)


def small_cfg(preset="ico", **over):
    """A short configuration for tests (short episodes, few runs)."""
    from acrolearn.config import load_preset

    base = {"run.episodes": 4, "run.episode_seconds": 20.0, "run.runs": 2, "run.record_episodes": [1, -1]}
    base.update(over)
    return load_preset(preset, base)
