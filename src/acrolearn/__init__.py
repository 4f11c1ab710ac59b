"""acrolearn: learning-based energy control of underactuated pendulums.

Implements and extends Dostal, Bespalko and Duecker, "Experimental Study on
Reinforcement Learning-based Control of an Acrobot".
"""

from .provenance import __version__

__all__ = ["__version__"]
