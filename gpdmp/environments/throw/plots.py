"""PNG figures of the throw: hand and ball paths with the basket, and heat maps of held-out
success rates over the task plane (the experiment's)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from gpdmp.environments.throw.sim.evaluate import Result  # noqa: E402
from gpdmp.environments.throw.sim.scene import ThrowSpec  # noqa: E402
from gpdmp.worker.plots import save  # noqa: E402

if TYPE_CHECKING:
    from gpdmp.dmp import DMP
    from gpdmp.environments.throw.environment import ThrowEnvironment
    from gpdmp.worker.learn import Learned


def _basket(ax, rim: tuple[float, float], spec: ThrowSpec) -> None:
    """The basket's walls and floor (x-z section) on ``ax``."""
    d, h = rim
    w, hw, depth = spec.wall, spec.half_width, spec.depth
    for x0, z0, width, height in ((d - hw - w, h - depth - w, w, depth + w),
                                  (d + hw, h - depth - w, w, depth + w),
                                  (d - hw - w, h - depth - w, 2 * (hw + w), w)):
        ax.add_patch(Rectangle((x0, z0), width, height, color="saddlebrown"))


def trajectories(res: Result, rim: tuple[float, float], spec: ThrowSpec, path: str | Path,
                 labels: Sequence[str] | None = None, title: str = "throw") -> Path:
    """Hand and ball paths in the x-z plane for each rollout of ``res`` (with traces)."""
    if res.ball is None or res.hand is None:
        raise ValueError("trajectories() needs a Result with traces")
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for i in range(res.ball.shape[0]):
        label = labels[i] if labels else f"rollout {i}"
        k = int(res.release[i])
        line, = ax.plot(res.hand[i, :, 0], res.hand[i, :, 1], lw=2, label=f"{label}: hand")
        ax.plot(res.ball[i, k:, 0], res.ball[i, k:, 1], "--", color=line.get_color(),
                label=f"{label}: ball (return {res.returns[i]:.2f}"
                      f"{', success' if res.successes[i] else ''})")
        ax.plot(*res.ball[i, k], "o", color=line.get_color(), ms=4)
    _basket(ax, rim, spec)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title + " (dot: release)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return save(fig, path)


def primitive_figures(env: ThrowEnvironment, initial: DMP, learned: Learned,
                      directory: str | Path, stem: str) -> list[Path]:
    """The plugin's figures of one learned primitive: unperturbed throws of the initial and the
    learned policy."""
    weights = np.stack([initial.weights, learned.weights])
    res = env.evaluate(learned.config, weights, learned.task, traces=True)
    rim = (float(learned.task["distance"]), float(learned.task["height"]))
    return [trajectories(res, rim, env.evaluator.spec, Path(directory) / f"throw_{stem}.png",
                         labels=["initial", "learned"],
                         title=f"basket at distance {rim[0]} m, height {rim[1]} m")]


def heat_maps(distances: Sequence[float], heights: Sequence[float],
              rates: dict[str, np.ndarray], learned: Sequence[tuple[float, float]],
              path: str | Path, title: str, valid_rate: float) -> Path:
    """One panel per method: held-out success rate ``rates[method] [H, D]`` on the grid
    (heights x distances, m), cells at or above ``valid_rate`` outlined, learned tasks marked."""
    names = list(rates)
    # The colour bar gets its own narrow column: save()'s tight_layout keeps it off the panels.
    fig, axes = plt.subplots(1, len(names) + 1, figsize=(4.2 * len(names) + 0.8, 3.8),
                             gridspec_kw={"width_ratios": [1] * len(names) + [0.06]})
    image = None
    for ax, name in zip(axes[:-1], names, strict=True):
        r = np.asarray(rates[name])
        image = ax.imshow(r, origin="lower", cmap="RdYlGn", vmin=0, vmax=1, aspect="auto",
                          extent=(-0.5, len(distances) - 0.5, -0.5, len(heights) - 0.5))
        for (i, j), value in np.ndenumerate(r):
            ax.text(j, i, f"{value:.2f}", ha="center", va="center", fontsize=8,
                    fontweight="bold" if value >= valid_rate else "normal")
        step_d = distances[1] - distances[0] if len(distances) > 1 else 1.0
        step_h = heights[1] - heights[0] if len(heights) > 1 else 1.0
        for d, h in learned:
            ax.plot((d - distances[0]) / step_d, (h - heights[0]) / step_h, "kx", ms=10, mew=2)
        ax.set_xticks(range(len(distances)), [f"{d:g}" for d in distances])
        ax.set_yticks(range(len(heights)), [f"{h:g}" for h in heights])
        ax.set_xlabel("distance (m)")
        ax.set_title(f"{name}: mean {r.mean():.2f}, valid {int((r >= valid_rate).sum())}"
                     f"/{r.size}", fontsize=10)
    axes[0].set_ylabel("height (m)")
    fig.suptitle(title + " (x: learned tasks; bold: valid)", fontsize=10)
    if image is not None:
        fig.colorbar(image, cax=axes[-1], label="held-out success rate")
    return save(fig, path)
