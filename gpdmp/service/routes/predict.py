"""GET /predict: DMP weights (and optionally the trajectory) for a task from a model version."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from pydantic import TypeAdapter, ValidationError

from gpdmp.constants import METHODS
from gpdmp.service.aliases import get_alias
from gpdmp.service.auth import READ, needs
from gpdmp.service.db import read_session
from gpdmp.service.errors import Invalid
from gpdmp.service.limits import remaining_s
from gpdmp.service.prediction import predict
from gpdmp.service.repository import current_skill
from gpdmp.service.responses import GENERATION
from gpdmp.service.routes import INVALID, RETRY_AFTER, error
from gpdmp.service.schemas import PREDICT_OPTIONS, TASK_ABS_MAX, Prediction
from gpdmp.service.types import DB_INT_MAX, AliasName, SkillName, VersionNumber, query_number

router = APIRouter(tags=["predict"])


def _query(name: str, description: str, schema: dict) -> dict:
    return {"name": name, "in": "query", "required": False, "description": description,
            "schema": schema}


# The query is parsed by hand (task parameters are named by the skill, so FastAPI cannot declare
# them anyway); declaring the fixed ones here keeps them in the OpenAPI document. Parsing them
# through FastAPI's machinery cost a measurable share of the request.
_PARAMETERS = [
    _query("length", "task parameter of the skill, here ball-in-cup's string length (m); "
           "other skills: their own names (throw: distance and height), vectors "
           "comma-separated",
           {"type": "number", "minimum": -TASK_ABS_MAX, "maximum": TASK_ABS_MAX}),
    _query("skill", "default: ball-in-cup", TypeAdapter(SkillName).json_schema()),
    # The dashboard reads the methods from this enum (gpdmp.constants.METHODS).
    _query("method", "global model or a baseline on the same primitives",
           {"type": "string", "enum": list(METHODS), "default": "model"}),
    _query("version", "model version (default: current)",
           {"type": "integer", "minimum": 1, "maximum": DB_INT_MAX}),
    _query("alias", "predict with the model version this alias pins (PUT "
           "/skills/{name}/aliases/{alias}); not with version",
           TypeAdapter(AliasName).json_schema()),
    _query("include", "'trajectory' adds the DMP rollout (t and one list per dimension)",
           {"type": "string", "enum": ["trajectory"]}),
]


def _checked(adapter: TypeAdapter, name: str, raw: str):
    """A query value through the same pydantic type a declared parameter would have."""
    try:
        return adapter.validate_strings(raw)
    except ValidationError as exc:
        raise Invalid(("query", name), exc.errors()[0]["msg"], raw) from None


_VERSION = TypeAdapter(VersionNumber)
_SKILL = TypeAdapter(SkillName)
_ALIAS = TypeAdapter(AliasName)


def _task(query) -> dict[str, float | list[float]]:
    """Task parameters from the query string; a comma makes a vector."""
    task: dict[str, float | list[float]] = {}
    for name, raw in query.items():
        if name in PREDICT_OPTIONS:
            continue
        values = [query_number(name, x) for x in raw.split(",")]
        task[name] = values if "," in raw else values[0]
    return task


# 422 declared by hand: FastAPI adds its default only to routes with declared parameters.
@router.get("/predict", response_model=Prediction,
            openapi_extra={**needs(READ), "parameters": _PARAMETERS},
            operation_id="predict",
            responses={**INVALID, **error(404, "unknown skill, model version or alias"),
                       **error(409, "the skill has no primitives yet (or too many for gpr)"),
                       **error(503, "overloaded, or the baseline of this version is still "
                               "being fitted; retry", headers=RETRY_AFTER)})
def predict_weights(request: Request) -> Response:
    """Weights for a task: ``?length=0.40[&skill=][&method=][&version=|&alias=]
    [&include=trajectory]``.

    ``extrapolation`` is true when the task lies outside the bounds of the primitives the model
    version was fitted on; ``within_limits`` and ``peaks`` judge the trajectory the weights
    imply against the skill's robot limits (gpdmp.safety). Sync, so it runs in the thread pool
    like every endpoint that reads the database: a pool checkout on the event loop could freeze
    the server (issue 8).
    """
    query = request.query_params
    method = query.get("method", "model")
    if method not in METHODS:
        raise Invalid(("query", "method"), f"must be one of {list(METHODS)}", method)
    version = _checked(_VERSION, "version", query["version"]) if "version" in query else None
    skill = _checked(_SKILL, "skill", query["skill"]) if "skill" in query else None
    alias = _checked(_ALIAS, "alias", query["alias"]) if "alias" in query else None
    if alias is not None and version is not None:
        raise Invalid(("query", "alias"), "give version or alias, not both", alias)
    include = query.get("include")
    if include not in (None, "trajectory"):
        raise Invalid(("query", "include"), "must be 'trajectory'", include)
    trajectory = include == "trajectory"
    # The session is opened here rather than through the ReadSession dependency: resolving a
    # generator dependency cost ~12 % of /predict's throughput under load (measured), and this
    # is the hot path. /health does the same.
    # A session connects at its first query: one whose model predictor is cached and whose
    # skill was read under this generation (gpdmp.service.caches.CurrentVersions) never does.
    generation = request.scope.get("state", {}).get(GENERATION)
    with read_session(request.app.state.engine) as session:
        caches = request.app.state.caches  # not a dependency either, for the same reason
        found = None if generation is None else caches.currents.get(generation, skill)
        if found is None:
            found = current_skill(session, caches.specs, skill)
            if generation is not None:
                caches.currents.put(generation, skill, found)
        spec, current = found
        vector = spec.parse_task(_task(query), ("query",))
        if alias is not None:
            number = get_alias(session, spec, alias).version
        else:
            number = current if version is None else version
        engine = request.app.state.engine
        # A baseline's fit runs in the cache's own threads; this one waits for it at most
        # until the request's deadline (gpdmp.service.limits.Admission), then 503.
        result = predict(session, caches.predictors, spec, number, vector, method=method,
                         trajectory=trajectory, alias=alias,
                         max_gpr=request.app.state.settings.max_gpr_primitives,
                         wait_s=remaining_s(request.scope.get("state", {})),
                         open_session=lambda: read_session(engine))
    # Serialised by pydantic-core directly: jsonable_encoder on 110 floats costs more than the
    # prediction itself.
    return Response(content=result.model_dump_json(
        exclude={"trajectory"} if result.trajectory is None else None),
        media_type="application/json")
