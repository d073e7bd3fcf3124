"""Request and response bodies of the API (pydantic); NaN and infinity are refused everywhere."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

Source = Literal["demonstration", "learned", "manual"]
Method = Literal["model", "lwr", "gpr", "nearest"]
SLUG = r"^[a-z0-9][a-z0-9_-]{0,63}$"
# Query parameters of GET /predict beside the task's own: no task parameter may take these names.
PREDICT_OPTIONS = frozenset({"skill", "method", "version", "include"})
# strict: "0.37" or true are not numbers here (lax mode would convert them).
Finite = Annotated[float, Field(allow_inf_nan=False, strict=True)]
Bounds = Annotated[list[Finite], Field(min_length=2, max_length=2)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


# ---- skills -------------------------------------------------------------------------------------

class TaskParameter(Strict):
    """One task parameter of a skill, e.g. the string length in metres."""

    name: str = Field(pattern=r"^[a-z][a-z0-9_]{0,31}$")
    unit: str = Field(default="", max_length=16)
    size: int = Field(default=1, ge=1, le=16, description="1 = scalar, >1 = vector")
    description: str = Field(default="", max_length=500)
    valid: Bounds | None = Field(
        default=None,
        description="Range the skill is expected to work in (informational; predict reports it).",
    )
    range: Bounds | None = Field(
        default=None, description="Hard input range: tasks outside it are refused (422)."
    )

    @field_validator("valid", "range")
    @classmethod
    def _ordered(cls, value: list[float] | None) -> list[float] | None:
        if value is not None and not value[0] < value[1]:
            raise ValueError("lower bound must be below upper bound")
        return value

    @model_validator(mode="after")
    def _valid_inside_range(self) -> TaskParameter:
        if self.valid and self.range and not (
            self.range[0] <= self.valid[0] and self.valid[1] <= self.range[1]
        ):
            raise ValueError("valid range must lie inside the hard range")
        return self


class SkillCreate(Strict):
    name: str = Field(pattern=SLUG)
    description: str = Field(default="", max_length=2000)
    task: list[TaskParameter] = Field(min_length=1, max_length=8)
    dmp: dict[str, Any] = Field(description="gpdmp.dmp.DMPConfig as a dict (dims, n_kernels...)")
    selection: dict[str, Any] = Field(
        default_factory=dict, description="gpdmp.selection.SelectionSettings as a dict"
    )

    @field_validator("task")
    @classmethod
    def _unique_names(cls, value: list[TaskParameter]) -> list[TaskParameter]:
        names = [p.name for p in value]
        if len(set(names)) != len(names):
            raise ValueError("task parameter names must be unique")
        if PREDICT_OPTIONS & set(names):
            raise ValueError(f"task parameter names {sorted(PREDICT_OPTIONS)} are reserved")
        return value


class SkillOut(BaseModel):
    name: str
    description: str
    task: list[dict[str, Any]]
    dmp: dict[str, Any]
    selection: dict[str, Any]
    current_version: int
    created_at: dt.datetime


# ---- primitives ---------------------------------------------------------------------------------

class PrimitiveCreate(Strict):
    skill: str | None = Field(default=None, description="default: the service's default skill")
    task: dict[str, Finite | list[Finite]] = Field(examples=[{"length": 0.37}])
    weights: dict[str, list[Finite]] = Field(description="per DMP dimension, n_kernels values")
    source: Source = "manual"
    reward: Finite | None = None
    rollouts: int | None = Field(default=None, ge=0, strict=True)
    client_ref: str | None = Field(default=None, max_length=128,
                                   description="a reference of the client's own; not interpreted")


class PrimitiveOut(BaseModel):
    id: int
    skill: str
    task: dict[str, Any]
    weights: dict[str, list[float]]
    source: str
    reward: float | None
    rollouts: int | None
    job_id: int | None = Field(description="the learning job that produced it, if any")
    client_ref: str | None
    created_at: dt.datetime
    retracted: bool
    retracted_at: dt.datetime | None
    retracted_reason: str | None


class PrimitivePage(BaseModel):
    items: list[PrimitiveOut]
    next_after: int | None = Field(description="pass as ?after= for the next page; null at end")


class ModelVersionSummary(BaseModel):
    skill: str
    version: int
    cause: Literal["insert", "retract"]
    primitive_id: int = Field(description="the primitive inserted or retracted")
    n_primitives: int
    orders: dict[str, int] | None
    created_at: dt.datetime


class PrimitiveWrite(BaseModel):
    """Answer of an insert or a retraction: the primitive and the model version it produced."""

    primitive: PrimitiveOut
    model_version: ModelVersionSummary | None


class ModelHistory(BaseModel):
    items: list[ModelVersionSummary]
    next_after: int | None


class ModelOut(ModelVersionSummary):
    primitive_ids: list[int]
    criterion: str | None
    table: dict[str, dict[str, dict[str, float | None]]] | None = Field(
        description="criterion -> dimension -> order -> value (null: undefined, e.g. det 0)"
    )
    noise_scale: dict[str, float | None] | None
    task_bounds: dict[str, list[float] | list[list[float]]] | None
    settings: dict[str, Any]
    model: dict[str, Any] | None = Field(description="PolynomialModel.to_dict(): V, normalisation")


# ---- prediction ---------------------------------------------------------------------------------

class Prediction(BaseModel):
    skill: str
    task: dict[str, float | list[float]]
    weights: dict[str, list[float]]
    orders: dict[str, int] | None
    model_version: int
    extrapolation: bool = Field(description="task outside the range of the fitted primitives")
    in_valid_range: bool = Field(description="task inside the skill's declared valid range")
    method: Method
    trajectory: dict[str, list[float]] | None = None


class Health(BaseModel):
    status: Literal["ok", "error"]
    database: str


# ---- learning jobs ------------------------------------------------------------------------------

JobStatus = Literal["queued", "running", "done", "failed", "dead", "cancelled"]
JobInit = Literal["model", "nearest", "demonstration"]
MAX_JOB_ROLLOUTS = 10_000
Seed = Annotated[int, Field(ge=0, lt=2**32, strict=True)]
LeaseToken = Annotated[str, Field(min_length=1, max_length=200)]


class JobCreate(Strict):
    skill: str | None = Field(default=None, description="default: the service's default skill")
    task: dict[str, Finite | list[Finite]] = Field(examples=[{"length": 0.40}])
    init: JobInit = Field(
        default="model", description="starting policy: the global model's prediction (with "
        "`method`), the nearest stored primitive, or the skill's demonstration")
    method: Method = Field(default="model", description="estimator of /predict when init=model")
    seed: Seed = 0
    max_rollouts: int = Field(default=400, ge=1, le=MAX_JOB_ROLLOUTS, strict=True,
                              description="cap on exploration rollouts")

    @model_validator(mode="after")
    def _method_needs_model(self) -> JobCreate:
        if self.init != "model" and self.method != "model":
            raise ValueError("method applies to init='model' only")
        return self


class CurvePoint(Strict):
    # "return" is a Python keyword: the field is return_ here, "return" in JSON.
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, populate_by_name=True)

    rollout: int = Field(ge=0, strict=True)
    return_: Finite = Field(alias="return")
    best: Finite


class JobProgress(Strict):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, populate_by_name=True)

    rollouts: int = Field(default=0, ge=0, strict=True, description="exploration rollouts so far")
    check_rollouts: int = Field(default=0, ge=0, strict=True,
                                description="rollouts spent on stopping tests so far")
    return_: Finite | None = Field(default=None, alias="return",
                                   description="return of the latest rollout")
    best: Finite | None = None
    curve: list[CurvePoint] = Field(default_factory=list, max_length=MAX_JOB_ROLLOUTS,
                                    description="the learning curve so far")


class JobOut(BaseModel):
    id: int
    skill: str
    task: dict[str, Any]
    init: JobInit
    method: Method
    seed: int
    max_rollouts: int
    status: JobStatus
    attempts: int = Field(description="claims so far; a released job does not count one")
    max_attempts: int
    worker: str | None = Field(description="the worker holding (or last holding) the job")
    lease_expires_at: dt.datetime | None
    progress: dict[str, Any] | None
    start_version: int | None = Field(description="model version the starting policy came from")
    primitive_id: int | None = Field(description="the primitive stored when done")
    model_version: int | None = Field(description="the model version its primitive produced")
    error: str | None
    created_at: dt.datetime
    updated_at: dt.datetime
    finished_at: dt.datetime | None


class JobPage(BaseModel):
    items: list[JobOut]
    next_after: int | None = Field(description="pass as ?after= for the next page; null at end")


class JobClaim(Strict):
    worker: str = Field(min_length=1, max_length=128, pattern=r"^[\x21-\x7e]+$",
                        description="the worker's name (printable ASCII, no spaces)")
    skills: list[str] | None = Field(default=None, min_length=1, max_length=64,
                                     description="claim only jobs of these skills")


class Lease(BaseModel):
    """A claimed job and the lease that proves its holder: send ``lease_token`` with every
    heartbeat, complete and fail; heartbeat before ``lease_expires_at``."""

    job: JobOut
    lease_token: str
    lease_expires_at: dt.datetime
    lease_seconds: float


class JobHeartbeat(Strict):
    lease_token: LeaseToken
    progress: JobProgress | None = None
    start_version: int | None = Field(default=None, ge=0, strict=True)


class HeartbeatAnswer(BaseModel):
    cancelled: bool = Field(description="the job was cancelled: stop and do not complete it")
    lease_expires_at: dt.datetime | None


class JobComplete(Strict):
    lease_token: LeaseToken
    weights: dict[str, list[Finite]] = Field(description="per DMP dimension, n_kernels values")
    reward: Finite | None = None
    progress: JobProgress = Field(description="final rollout counts and the learning curve")


class JobFail(Strict):
    lease_token: LeaseToken
    error: str = Field(min_length=1, max_length=4000)
    retryable: bool = True
    release: bool = Field(default=False, description="hand the job back (e.g. the worker is "
                          "shutting down): queued again, and this attempt does not count")
    progress: JobProgress | None = Field(default=None, description="rollouts and learning "
                                         "curve of the failed attempt")


class JobDone(BaseModel):
    """Answer of a completion: the job, the stored primitive and the model version it made."""

    job: JobOut
    primitive: PrimitiveOut
    model_version: ModelVersionSummary
