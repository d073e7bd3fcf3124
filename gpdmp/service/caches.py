"""The service's caches, one object per application (``app.state.caches``), passed explicitly.

Every cache is keyed by database ids (skill, primitive, model version), so it belongs to one
database: two applications in one process (tests, or two databases served side by side) each
own theirs instead of sharing module-level state that one of them would have to clear.

Only the app and the routes see this bag; the domain functions take the one cache they use
(the spec cache, the stack cache, the predictor cache), so no module below the routes imports
this one.
"""

from __future__ import annotations

import threading
from collections.abc import Hashable
from typing import Annotated

from fastapi import Depends, Request

from gpdmp.service.config import Settings
from gpdmp.service.fitting import StackCache
from gpdmp.service.prediction import PredictorCache
from gpdmp.service.skills import SkillSpec, SpecCache


class CurrentVersions:
    """(spec, current model version) of skills by name as read under one database generation
    (gpdmp.service.responses.GENERATION): a /predict whose answer is not kept, e.g. at a task
    never asked before, then needs no database read at all for the model (its predictor is
    cached by version). The session and the indexed read of the current version were 40 % of
    /predict's samples under load (py-spy). Entries of another generation are never served:
    the first request of a new one starts afresh. Any thread."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._generation: Hashable | None = None
        self._found: dict[str | None, tuple[SkillSpec, int]] = {}

    def get(self, generation: Hashable, name: str | None) -> tuple[SkillSpec, int] | None:
        with self._lock:
            return self._found.get(name) if generation == self._generation else None

    def put(self, generation: Hashable, name: str | None, found: tuple[SkillSpec, int]) -> None:
        with self._lock:
            if generation != self._generation:
                self._generation, self._found = generation, {}
            self._found[name] = found


class Caches:
    """Skill specs, primitive stacks and fitted predictors of one application's database."""

    def __init__(self, stack_bytes: int = 256 * 2**20, predictor_bytes: int = 256 * 2**20,
                 baseline_fit_share: float = 1.0) -> None:
        self.specs = SpecCache()
        self.currents = CurrentVersions()
        self.stacks = StackCache(max_bytes=stack_bytes)
        # The baselines are fitted on the stacks of the same database.
        self.predictors = PredictorCache(self.stacks, max_bytes=predictor_bytes,
                                         fit_share=baseline_fit_share)

    @classmethod
    def from_settings(cls, settings: Settings) -> Caches:
        return cls(stack_bytes=settings.stack_cache_bytes,
                   predictor_bytes=settings.predictor_cache_bytes,
                   baseline_fit_share=settings.baseline_fit_share)


async def _get_caches(request: Request) -> Caches:
    # async: a sync dependency would cost a thread-pool hop per request for an attribute read.
    return request.app.state.caches


AppCaches = Annotated[Caches, Depends(_get_caches)]
