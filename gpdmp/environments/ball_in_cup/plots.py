"""PNG figures of ball-in-cup: cup and ball paths, validity ranges along the string length, the
demonstration and its imitation; and the plugin's figures of a learned primitive."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gpdmp.environments.ball_in_cup.sim.evaluate import Result  # noqa: E402
from gpdmp.worker.plots import save  # noqa: E402

if TYPE_CHECKING:
    from gpdmp.dmp import DMP
    from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment
    from gpdmp.worker.learn import Learned


def trajectories(res: Result, path: str | Path, labels: Sequence[str] | None = None,
                 title: str = "cup and ball") -> Path:
    """Plot rim and ball paths in the y-z plane and against time, for each rollout of ``res``.

    ``res`` must carry traces (``traces=True``).
    """
    if res.ball is None or res.rim is None:
        raise ValueError("trajectories() needs a Result with traces")
    fig, (ax_yz, ax_t) = plt.subplots(1, 2, figsize=(12, 4.5))
    for i in range(res.ball.shape[0]):
        label = labels[i] if labels else f"rollout {i}"
        rim, ball = res.rim[i], res.ball[i]
        line, = ax_yz.plot(rim[:, 1], rim[:, 2], lw=2, label=f"{label}: cup rim")
        ax_yz.plot(ball[:, 1], ball[:, 2], "--", color=line.get_color(), label=f"{label}: ball")
        ax_t.plot(res.t, ball[:, 2] - rim[:, 2], color=line.get_color(),
                  label=f"{label} (return {res.returns[i]:.2f}"
                        f"{', success' if res.successes[i] else ''})")
    ax_yz.set_xlabel("y (m)")
    ax_yz.set_ylabel("z (m)")
    ax_yz.set_aspect("equal", adjustable="datalim")
    ax_yz.legend(fontsize=7)
    ax_yz.set_title(title)
    ax_t.axhline(0, color="k", lw=0.8)
    ax_t.set_xlabel("time (s)")
    ax_t.set_ylabel("ball height above the rim (m)")
    ax_t.legend(fontsize=7)
    for ax in (ax_yz, ax_t):
        ax.grid(alpha=0.3)
    return save(fig, path)



def primitive_figures(env: BallInCupEnvironment, initial: DMP, learned: Learned,
                      directory: str | Path, stem: str) -> list[Path]:
    """The plugin's figures of one learned primitive (``EnvironmentPlugin.figures``): the
    unperturbed cup and ball paths of the initial and the learned policy."""
    weights = np.stack([initial.weights, learned.weights])
    res = env.evaluate(learned.config, weights, learned.task, traces=True)
    length = learned.task["length"]
    return [trajectories(res, Path(directory) / f"trajectories_{stem}.png",
                         labels=["initial", "learned"], title=f"l = {length} m")]


def validity_range(lengths: Sequence[float], n_success: Sequence[int], n_total: int,
                   path: str | Path, trained_at: float | None = None,
                   title: str = "validity range", valid: Sequence[bool] | None = None) -> Path:
    """Bar chart: perturbed successes out of ``n_total`` at each string length (m); red bars
    are the valid lengths (``valid``; default: all ``n_total`` succeeded)."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    lengths_cm = np.asarray(lengths) * 100
    ok = np.asarray(n_success) == n_total if valid is None else np.asarray(valid, dtype=bool)
    ax.bar(lengths_cm, n_success, width=0.8, color=np.where(ok, "tab:red", "tab:gray"))
    if trained_at is not None:
        ax.axvline(trained_at * 100, color="k", ls=":", label="learned at")
        ax.legend(fontsize=8)
    ax.set_xlabel("string length (cm)")
    ax.set_ylabel(f"successes of {n_total} perturbed rollouts")
    ax.set_ylim(0, n_total + 0.5)
    ax.set_title(title + " (red: valid)")
    ax.grid(alpha=0.3, axis="y")
    return save(fig, path)



def demonstration(t: np.ndarray, demo: np.ndarray, t_dmp: np.ndarray, dmp_pos: np.ndarray,
                  path: str | Path) -> Path:
    """Plot the demonstration ``demo [T, 2]`` (y, z in m) and the commanded path of its DMP
    imitation ``dmp_pos [T', 2]`` (the DMP, then the hold) over time."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for d, name in enumerate(("y", "z")):
        line, = ax.plot(t, demo[:, d], lw=2.5, alpha=0.5, label=f"demonstration {name}")
        ax.plot(t_dmp, dmp_pos[:, d], "--", color=line.get_color(),
                label=f"55-kernel DMP {name}, then hold")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("cup rim position (m)")
    ax.set_title("synthetic demonstration at l = 0.37 m and its imitation")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save(fig, path)
