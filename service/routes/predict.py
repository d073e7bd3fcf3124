"""GET /predict: DMP weights (and optionally the trajectory) for a task from a model version."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request, Response

from service.db import ReadSession
from service.errors import invalid
from service.prediction import predict
from service.repository import get_skill, spec_of
from service.schemas import Method, Prediction

router = APIRouter(tags=["predict"])
_RESERVED = {"skill", "method", "version", "include"}


@router.get("/predict", response_model=Prediction, responses={
    404: {"description": "unknown skill or model version"},
    409: {"description": "the skill has no primitives yet"},
})
def predict_weights(
    request: Request,
    session: ReadSession,
    skill: str | None = None,
    method: Method = "model",
    version: Annotated[int | None, Query(ge=1, description="default: current version")] = None,
    include: Literal["trajectory"] | None = None,
) -> Response:
    """Task parameters are query parameters named as in the skill: ``?length=0.40``.

    A vector task parameter is comma-separated: ``?target=0.1,0.2``. ``method`` chooses the
    global model (default) or a baseline fitted on the same primitives (lwr, gpr, nearest).
    """
    row = get_skill(session, skill)
    spec = spec_of(row)
    task: dict[str, float | list[float]] = {}
    for name, raw in request.query_params.items():
        if name in _RESERVED:
            continue
        try:
            values = [float(x) for x in raw.split(",")]
        except ValueError:
            raise invalid(("query", name), "must be a number", raw) from None
        task[name] = values if "," in raw else values[0]
    vector = spec.parse_task(task, ("query",))
    result = predict(session, row, vector, method=method, version=version,
                     trajectory=include == "trajectory")
    # Serialised by pydantic-core directly: jsonable_encoder on 110 floats costs more than the
    # prediction itself.
    return Response(content=result.model_dump_json(
        exclude={"trajectory"} if result.trajectory is None else None),
                    media_type="application/json")
