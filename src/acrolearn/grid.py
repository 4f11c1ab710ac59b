"""The state grid (Section REINFORCEMENT LEARNING FRAMEWORK, Table of discretizations).

State index s = i_theta * n_thetad + i_thetad for theta in [0, 2 pi) and theta_d in
[-thetad_max, thetad_max); every theta_d outside that range is the single terminal state
s_T = n_theta * n_thetad.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import njit
from .config import GridParams

DTH = 0  # rad
NTH = 1
DV = 2  # rad/s
VMIN = 3  # rad/s
NV = 4
TERMINAL = 5
GRID_SIZE = 6

TWO_PI = 2.0 * math.pi


def grid_array(g: GridParams) -> np.ndarray:
    out = np.empty(GRID_SIZE)
    out[DTH] = TWO_PI / g.n_theta
    out[NTH] = g.n_theta
    out[DV] = 2 * g.thetad_max / g.n_thetad
    out[VMIN] = -g.thetad_max
    out[NV] = g.n_thetad
    out[TERMINAL] = g.n_theta * g.n_thetad
    return out


@njit
def wrap_angle(th):
    """theta wrapped into [0, 2 pi)."""
    if th >= TWO_PI or th < 0.0:
        th = th - TWO_PI * math.floor(th / TWO_PI)
        if th >= TWO_PI:
            th = 0.0
    return th


@njit
def state_index(th, om, G):
    """Cell index of (theta in [0, 2 pi), theta_d), or the terminal index outside the grid."""
    nv = int(G[NV])
    iv = int(math.floor((om - G[VMIN]) / G[DV]))
    if om < G[VMIN] or iv >= nv or iv < 0:
        return int(G[TERMINAL])
    nth = int(G[NTH])
    it = int(th / G[DTH])
    if it >= nth:
        it = nth - 1
    return it * nv + iv


def cell_centers(g: GridParams) -> tuple[np.ndarray, np.ndarray]:
    """Centres (theta [rad], theta_d [rad/s]) of the grid's cells."""
    th = (np.arange(g.n_theta) + 0.5) * (TWO_PI / g.n_theta)
    v = -g.thetad_max + (np.arange(g.n_thetad) + 0.5) * g.dthetad
    return th, v
