"""The throw environment plugin: what the entry point ``throw`` of the group
``gpdmp.environments`` names (pyproject.toml), registered like any lab's plugin."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from gpdmp import assets
from gpdmp.dmp import DMP
from gpdmp.environments.throw.demonstration import imitate_demonstration
from gpdmp.environments.throw.environment import ThrowEnvironment
from gpdmp.worker.environment import EnvironmentPlugin

# The skill definition the service creates at start-up (gpdmp.service.skills): its task limits
# are the only bounds of a throw task (the scene checks only what it cannot model).
DEFINITION = json.loads(assets.path("skills", "throw.json").read_text())


def label(task: Mapping[str, Any]) -> str:
    """File-name stem of a task: ``d120cm_h15cm`` for ``{"distance": 1.2, "height": 0.15}``."""
    return f"d{float(task['distance']) * 100:.0f}cm_h{float(task['height']) * 100:.0f}cm"


def figures(environment: ThrowEnvironment, initial: DMP, learned: Any, directory: Path,
            stem: str) -> Sequence[Path]:
    """The hand and ball paths of the initial and the learned policy (``--plot``)."""
    from gpdmp.environments.throw import plots  # matplotlib only when figures are asked for

    return plots.primitive_figures(environment, initial, learned, directory, stem)


plugin = EnvironmentPlugin(make=ThrowEnvironment, demonstration=imitate_demonstration,
                           definition=DEFINITION, label=label, figures=figures)
