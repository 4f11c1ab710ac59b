"""acrolearn: learning-based energy control of underactuated pendulums.

Implements and extends Dostal, Bespalko and Duecker, "Experimental Study on
Reinforcement Learning-based Control of an Acrobot".

``import acrolearn`` has no side effects and imports none of the optional libraries
(numba, gymnasium, matplotlib, duckdb, pyarrow): each module imports what it needs.  The
Gymnasium environments ``acrolearn/AcrobotEnergy-v0`` and ``acrolearn/AcrobotRotation-v0``
are registered by ``import acrolearn.envs`` (or :func:`acrolearn.envs.register_envs`);
``gymnasium.make("acrolearn.envs:acrolearn/AcrobotEnergy-v0")`` imports it for you.
"""

from .provenance import __version__

__all__ = ["__version__"]
