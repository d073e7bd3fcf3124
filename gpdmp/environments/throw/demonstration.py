"""The throw demonstration (``assets/throw_demonstration.csv``, made by
``assets/make_throw_demonstration.py``) and its DMP imitation: a job's starting policy with
``init: "demonstration"``.

30 kernels, not ball-in-cup's 55: the throw lasts 0.8 s, not 2.4 s, so 30 kernels are still
denser in time (37.5 per second against 23) and PoWER explores 60 weights instead of 110.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gpdmp import assets
from gpdmp.dmp import DMP, imitate
from gpdmp.environments.throw.environment import DIMS

DEMONSTRATION = assets.path("throw_demonstration.csv")
N_KERNELS = 30


def load_demonstration(path: Path = DEMONSTRATION) -> tuple[np.ndarray, np.ndarray]:
    """Time stamps ``[T]`` (s) and hand positions ``[T, 2]`` (x, z in m) of a demonstration."""
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    return data[:, 0], data[:, 1:3]


def imitate_demonstration(path: Path = DEMONSTRATION, dt: float = 0.002) -> DMP:
    """The DMP imitating the demonstration (core default fit), one step per sim step."""
    t, pos = load_demonstration(path)
    return imitate(t, pos, dims=DIMS, n_kernels=N_KERNELS, dt=dt)
