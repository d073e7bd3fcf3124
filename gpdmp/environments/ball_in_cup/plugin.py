"""The ball-in-cup environment plugin: what the entry point ``ball-in-cup`` of the group
``gpdmp.environments`` names (pyproject.toml), registered like any lab's plugin."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from gpdmp import assets
from gpdmp.dmp import DMP
from gpdmp.environments.ball_in_cup.demonstration import imitate_demonstration
from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment
from gpdmp.worker.environment import EnvironmentPlugin

# The skill definition the service creates on migration: its task limits are the only bounds
# of a ball-in-cup task (the scene checks only what it cannot model, in check_task).
DEFINITION = json.loads(assets.path("skills", "ball-in-cup.json").read_text())


def label(task: Mapping[str, Any]) -> str:
    """File-name stem of a task: ``l37cm`` for ``{"length": 0.37}``."""
    return f"l{float(task['length']) * 100:.0f}cm"


def figures(environment: BallInCupEnvironment, initial: DMP, learned: Any, directory: Path,
            stem: str) -> Sequence[Path]:
    """The cup and ball paths of the initial and the learned policy (``--plot``)."""
    # Lazy: matplotlib loads only when a worker is asked for figures.
    from gpdmp.environments.ball_in_cup import plots

    return plots.primitive_figures(environment, initial, learned, directory, stem)


plugin = EnvironmentPlugin(make=BallInCupEnvironment, demonstration=imitate_demonstration,
                           definition=DEFINITION, label=label, figures=figures)
