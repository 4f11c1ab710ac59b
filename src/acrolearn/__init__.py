"""acrolearn: learning-based energy control of underactuated pendulums.

Implements and extends Dostal, Bespalko and Duecker, "Experimental Study on
Reinforcement Learning-based Control of an Acrobot".

When Gymnasium is installed, importing acrolearn registers the environments
``acrolearn/AcrobotEnergy-v0`` and ``acrolearn/AcrobotRotation-v0`` (see
:mod:`acrolearn.envs`).  They are registered by entry-point strings, so the environment
module (and the compiled plant code) is only imported by ``gymnasium.make``.
"""

from .provenance import __version__

__all__ = ["__version__"]

_ENVS = (
    ("acrolearn/AcrobotEnergy-v0", "acrolearn.envs:AcrobotEnergyEnv"),
    ("acrolearn/AcrobotRotation-v0", "acrolearn.envs:AcrobotRotationEnv"),
)


def _register_envs() -> None:
    try:
        import gymnasium
    except ImportError:  # gymnasium is optional: pip install 'acrolearn[gym]'
        return
    for env_id, entry_point in _ENVS:
        if env_id not in gymnasium.registry:
            # no max_episode_steps: the env truncates itself at run.episode_seconds
            gymnasium.register(id=env_id, entry_point=entry_point)


_register_envs()
