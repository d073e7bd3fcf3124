"""The ball-in-cup demonstration (``assets/demonstration.csv``, made by
``assets/make_demonstration.py``) and its 55-kernel DMP imitation: a job's starting policy with
``init: "demonstration"``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gpdmp import assets
from gpdmp.dmp import DMP, imitate
from gpdmp.environments.ball_in_cup.environment import DIMS

DEMONSTRATION = assets.path("demonstration.csv")
N_KERNELS = 55


def load_demonstration(path: Path = DEMONSTRATION) -> tuple[np.ndarray, np.ndarray]:
    """Time stamps ``[T]`` (s) and cup positions ``[T, 2]`` (y, z in m) of a demonstration CSV."""
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    return data[:, 0], data[:, 1:3]


def imitate_demonstration(path: Path = DEMONSTRATION, dt: float = 0.002) -> DMP:
    """The 55-kernel DMP imitating the demonstration (core default fit), one step per sim step."""
    t, pos = load_demonstration(path)
    return imitate(t, pos, dims=DIMS, n_kernels=N_KERNELS, dt=dt)
