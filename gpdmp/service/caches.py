"""The service's caches, one object per application (``app.state.caches``), passed explicitly.

Every cache is keyed by database ids (skill, primitive, model version), so it belongs to one
database: two applications in one process (tests, or two databases served side by side) each
own theirs instead of sharing module-level state that one of them would have to clear.

Only the app and the routes see this bag; the domain functions take the one cache they use
(the spec cache, the stack cache, the predictor cache), so no module below the routes imports
this one.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from gpdmp.service.config import Settings
from gpdmp.service.fitting import StackCache
from gpdmp.service.prediction import PredictorCache
from gpdmp.service.skills import SpecCache


class Caches:
    """Skill specs, primitive stacks and fitted predictors of one application's database."""

    def __init__(self, stack_bytes: int = 256 * 2**20, predictor_bytes: int = 256 * 2**20
                 ) -> None:
        self.specs = SpecCache()
        self.stacks = StackCache(max_bytes=stack_bytes)
        # The baselines are fitted on the stacks of the same database.
        self.predictors = PredictorCache(self.stacks, max_bytes=predictor_bytes)

    @classmethod
    def from_settings(cls, settings: Settings) -> Caches:
        return cls(stack_bytes=settings.stack_cache_bytes,
                   predictor_bytes=settings.predictor_cache_bytes)


async def _get_caches(request: Request) -> Caches:
    # async: a sync dependency would cost a thread-pool hop per request for an attribute read.
    return request.app.state.caches


AppCaches = Annotated[Caches, Depends(_get_caches)]
