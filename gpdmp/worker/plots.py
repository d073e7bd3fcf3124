"""PNG figures of learning, for any skill: the learning curve of a primitive, and the figures its
environment plugin adds (``EnvironmentPlugin.figures``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gpdmp.worker.tasks import task_text  # noqa: E402

if TYPE_CHECKING:
    from gpdmp.dmp import DMP
    from gpdmp.worker.environment import Environment, EnvironmentPlugin
    from gpdmp.worker.learn import Learned


def learning_curves(curves: Sequence[Sequence[tuple[int, float, float]]], path: str | Path,
                    labels: Sequence[str] | None = None, title: str = "PoWER learning curve"
                    ) -> Path:
    """Plot return and best return so far against rollouts, one line pair per curve.

    ``curves`` holds rows (rollout, return, best so far) as in the primitive JSON.
    """
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, curve in enumerate(curves):
        c = np.asarray(curve, dtype=float).reshape(-1, 3)
        label = labels[i] if labels else None
        line, = ax.plot(c[:, 0], c[:, 2], lw=1.8, label=label)
        ax.plot(c[:, 0], c[:, 1], ".", ms=3, color=line.get_color(), alpha=0.5)
    ax.set_xlabel("rollout (11 initial included)")
    ax.set_ylabel("return; dots: each rollout, line: best so far")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title)
    if labels:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save(fig, path)


def primitive_figures(plugin: EnvironmentPlugin, environment: Environment, initial: DMP,
                      learned: Learned, directory: str | Path) -> list[Path]:
    """The figures of one learned primitive (``--plot``): its learning curve, then the
    plugin's own (``plugin.figures``), named ``<kind>_<plugin.label(task)>_seed<seed>.png``."""
    directory = Path(directory)
    stem = f"{plugin.label(learned.task)}_seed{learned.seed}"
    paths = [learning_curves([learned.curve], directory / f"learning_curve_{stem}.png",
                             title=f"PoWER at {task_text(learned.task)}")]
    if plugin.figures is not None:
        paths += plugin.figures(environment, initial, learned, directory, stem)
    return paths


def save(fig, path: str | Path) -> Path:
    """Write ``fig`` to ``path`` (its folder created) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
