"""The one interface between the worker and its robot: environments, found by skill name.

The queue, the learner (``gpdmp.worker.learn.learn``) and the service never touch a simulator
directly; they see an :class:`Environment` that rolls out P weight sets at a task
and reports returns and successes, plus the validity test. The MuJoCo ball-in-a-cup
(``gpdmp.environments.ball_in_cup.environment.BallInCupEnvironment``) is the built-in one,
registered for the skill ``ball-in-cup``. A lab plugs in its own robot or simulator without touching
the worker loop by publishing an entry point in the group ``gpdmp.environments`` named after its
skill, whose object is a callable returning an :class:`EnvironmentPlugin`::

    [project.entry-points."gpdmp.environments"]
    pouring = "mylab.pouring:plugin"

or, for one run, ``gpdmp-worker run --environment pouring=mylab.pouring:plugin``.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Protocol

import numpy as np

from gpdmp.constants import DEFAULT_SKILL
from gpdmp.dmp import DMP, DMPConfig

ENTRY_POINT_GROUP = "gpdmp.environments"


class Rollouts(Protocol):
    returns: np.ndarray    # [P] >= 0 (eq. 28 for ball-in-cup)
    successes: np.ndarray  # [P] bool


class Environment(Protocol):
    """What ``gpdmp.worker.learn.learn`` needs of a robot or simulator.

    ``value`` is the job's task as the environment takes it (``EnvironmentPlugin.task_value``;
    ball-in-cup: the string length in m). The learner rolls out its exploration on stream
    ``seed``, its stopping test on stream
    ``gpdmp.environments.ball_in_cup.environment.STOP_STREAM_BASE + seed`` (each draw once) and the
    final check unperturbed; a real robot may ignore the streams (its perturbations are real).
    Optional: a simulator's ``evaluator.n_unstable`` (rollouts it could not simulate) and
    ``level.name`` are reported when present.
    """

    def check_config(self, config: DMPConfig) -> None:
        """Raise ValueError unless primitives of ``config`` can drive this environment."""

    def evaluate(self, config: DMPConfig, weights: np.ndarray, value: float, *,
                 seed: int | None = None, indices: np.ndarray | None = None) -> Rollouts:
        """Roll out weights ``[P, D, N]``; ``seed`` None = unperturbed, else rollout i gets
        perturbation ``indices[i]`` of stream ``seed``."""

    def close(self) -> None:
        """Release the environment (thread pools, a robot connection)."""


@dataclass(frozen=True)
class EnvironmentPlugin:
    """How the worker runs jobs of one skill.

    Attributes
    ----------
    make : callable
        Creates the environment (once per worker process; it is reused across jobs).
    demonstration : callable
        The skill's demonstrated policy as a DMP (a job's ``init: "demonstration"``).
    task_value : callable
        A job's task dict -> the value the environment and the learner take.
    """

    make: Callable[[], Environment]
    demonstration: Callable[[], DMP]
    task_value: Callable[[Mapping[str, Any]], float]


def ball_in_cup() -> EnvironmentPlugin:
    """The built-in MuJoCo ball-in-a-cup (string length l in m)."""
    from gpdmp.environments.ball_in_cup.environment import BallInCupEnvironment
    from gpdmp.worker.learn import imitate_demonstration

    return EnvironmentPlugin(make=BallInCupEnvironment, demonstration=imitate_demonstration,
                             task_value=lambda task: float(task["length"]))


BUILTIN: dict[str, Callable[[], EnvironmentPlugin]] = {DEFAULT_SKILL: ball_in_cup}


def load_object(spec: str) -> Any:
    """``"package.module:attribute"`` -> the attribute (ValueError with the reason if not)."""
    module_name, _, attribute = spec.partition(":")
    if not module_name or not attribute:
        raise ValueError(f"expected 'module:attribute', got {spec!r}")
    try:
        return getattr(importlib.import_module(module_name), attribute)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"cannot load {spec!r}: {exc}") from None


def available(extra: Mapping[str, str] | None = None) -> dict[str, Callable[[], Any]]:
    """Skill name -> plugin factory: built-ins, then installed entry points, then ``extra``
    (name -> "module:attribute"), each later one overriding an earlier one of that name."""
    found: dict[str, Callable[[], Any]] = dict(BUILTIN)
    for point in entry_points(group=ENTRY_POINT_GROUP):
        found[point.name] = point.load
    for name, spec in (extra or {}).items():
        found[name] = functools.partial(load_object, spec)
    return found


class Environments:
    """The environments of one worker process, created on first use and reused."""

    def __init__(self, factories: Mapping[str, Callable[[], Any]]) -> None:
        self._factories = dict(factories)
        self._plugins: dict[str, EnvironmentPlugin] = {}
        self._made: dict[str, Environment] = {}

    @property
    def skills(self) -> list[str]:
        return sorted(self._factories)

    def plugin(self, skill: str) -> EnvironmentPlugin:
        if skill not in self._plugins:
            if skill not in self._factories:
                raise KeyError(f"no environment for skill '{skill}' in this worker")
            plugin = self._factories[skill]()
            # An entry point may name the plugin factory or the plugin itself.
            self._plugins[skill] = plugin() if callable(plugin) else plugin
        return self._plugins[skill]

    def get(self, skill: str) -> Environment:
        if skill not in self._made:
            self._made[skill] = self.plugin(skill).make()
        return self._made[skill]

    def close(self) -> None:
        for environment in self._made.values():
            environment.close()
        self._made.clear()
