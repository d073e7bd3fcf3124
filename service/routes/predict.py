"""GET /predict: DMP weights (and optionally the trajectory) for a task from a model version."""

from __future__ import annotations

from typing import get_args

from fastapi import APIRouter, Request, Response
from fastapi.concurrency import run_in_threadpool

from service.db import read_session
from service.errors import invalid
from service.prediction import PREDICTORS, predict
from service.repository import current_skill
from service.schemas import PREDICT_OPTIONS, Method, Prediction

router = APIRouter(tags=["predict"])
METHODS = get_args(Method)


def _query(name: str, description: str, schema: dict) -> dict:
    return {"name": name, "in": "query", "required": False, "description": description,
            "schema": schema}


# The query is parsed by hand (task parameters are named by the skill, so FastAPI cannot declare
# them anyway); declaring the fixed ones here keeps them in the OpenAPI document. Parsing them
# through FastAPI's machinery cost a measurable share of the request.
_PARAMETERS = [
    _query("length", "task parameter of the skill, here ball-in-cup's string length (m); "
           "other skills: their own names, vectors comma-separated", {"type": "number"}),
    _query("skill", "default: ball-in-cup", {"type": "string"}),
    _query("method", "global model or a baseline on the same primitives",
           {"type": "string", "enum": list(METHODS), "default": "model"}),
    _query("version", "model version (default: current)", {"type": "integer", "minimum": 1}),
    _query("include", "'trajectory' adds the DMP rollout (t and one list per dimension)",
           {"type": "string", "enum": ["trajectory"]}),
]


def _task(query) -> dict[str, float | list[float]]:
    """Task parameters from the query string; a comma makes a vector."""
    task: dict[str, float | list[float]] = {}
    for name, raw in query.items():
        if name in PREDICT_OPTIONS:
            continue
        try:
            values = [float(x) for x in raw.split(",")]
        except ValueError:
            raise invalid(("query", name), "must be a number", raw) from None
        task[name] = values if "," in raw else values[0]
    return task


@router.get("/predict", response_model=Prediction, openapi_extra={"parameters": _PARAMETERS},
            responses={404: {"description": "unknown skill or model version"},
                       409: {"description": "the skill has no primitives yet"}})
async def predict_weights(request: Request) -> Response:
    """Weights for a task: ``?length=0.40[&skill=][&method=][&version=][&include=trajectory]``.

    ``extrapolation`` is true when the task lies outside the range of the primitives the model
    version was fitted on. A cached prediction runs on the event loop (no thread-pool hop): its
    only database work is one indexed read of the skill's current version. Anything slower
    (fitting a baseline, a rollout) runs in the thread pool.
    """
    query = request.query_params
    method = query.get("method", "model")
    if method not in METHODS:
        raise invalid(("query", "method"), f"must be one of {list(METHODS)}", method)
    version = None
    if "version" in query:
        raw = query["version"]
        if not raw.isdigit() or int(raw) < 1:
            raise invalid(("query", "version"), "must be an integer >= 1", raw)
        version = int(raw)
    include = query.get("include")
    if include not in (None, "trajectory"):
        raise invalid(("query", "include"), "must be 'trajectory'", include)
    trajectory = include == "trajectory"
    # The session is opened here rather than through the ReadSession dependency: resolving a
    # generator dependency cost ~12 % of /predict's throughput under load (measured), and this
    # is the hot path. /health does the same.
    with read_session(request.app.state.engine) as session:
        spec, current = current_skill(session, query.get("skill"))
        vector = spec.parse_task(_task(query), ("query",))
        number = current if version is None else version
        args = (session, spec, number, vector)
        options = {"method": method, "trajectory": trajectory,
                   "max_gpr": request.app.state.settings.max_gpr_primitives}
        if not trajectory and PREDICTORS.has(spec.id, number, method):
            result = predict(*args, **options)
        else:  # building a predictor (a GPR fit) or a rollout would stall the event loop
            result = await run_in_threadpool(predict, *args, **options)
    # Serialised by pydantic-core directly: jsonable_encoder on 110 floats costs more than the
    # prediction itself.
    return Response(content=result.model_dump_json(
        exclude={"trajectory"} if result.trajectory is None else None),
        media_type="application/json")
