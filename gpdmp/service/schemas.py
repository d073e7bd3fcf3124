"""Request and response bodies of the API (pydantic); NaN and infinity are refused everywhere."""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
import types
from typing import (
    TYPE_CHECKING,
    Annotated,
    Any,
    Literal,
    Union,
    get_args,
    get_origin,
    get_type_hints,
)

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PrivateAttr,
    StringConstraints,
    create_model,
    field_validator,
    model_validator,
)

from gpdmp.constants import (
    MAX_JOB_ROLLOUTS,
    MAX_ROLLOUTS,
    JobInit,
    JobKind,
    JobStart,
    JobStatus,
    Method,
)
from gpdmp.selection import SelectionSettings
from gpdmp.service.types import (
    AliasName,
    DbInt,
    DimensionName,
    ParameterName,
    SkillName,
    encodable_json,
    safe_text,
)

Source = Literal["demonstration", "learned", "manual"]
# Query parameters of GET /predict beside the task's own: no task parameter may take these names.
PREDICT_OPTIONS = frozenset({"skill", "method", "version", "alias", "include"})
# strict: "0.37" or true are not numbers here (lax mode would convert them).
Finite = Annotated[float, Field(allow_inf_nan=False, strict=True)]

# Limits of a skill definition. Each bounds the memory or CPU that one request can cost:
TASK_ABS_MAX = 1e9  # |task value|: keeps the task normalisation and its powers finite
MAX_TASK_SIZE = 16  # P, components of the task vector
MAX_BASIS = 1000  # J at max_order for P (design matrices [K, J], QR cost K J^2)
MAX_DIMS = 16  # D
MAX_KERNELS = 1000  # N
MAX_STEPS = 100_000  # duration / dt + 1
MAX_KERNEL_STEPS = 250_000  # N x steps: the cached rollout map is 3 x steps x (N + 2) floats (6 MB)
MAX_TRAJECTORY_VALUES = 200_000  # (D + 1) x steps numbers in an include=trajectory answer (4 MB)
DEFAULT_MAX_ABS_WEIGHT = 1e6
# Upper bound of a skill's max_abs_weight: K N w^2 stays far from overflow in every criterion.
MAX_ABS_WEIGHT_LIMIT = 1e12
TaskValue = Annotated[Finite, Field(ge=-TASK_ABS_MAX, le=TASK_ABS_MAX)]
Bounds = Annotated[list[TaskValue], Field(min_length=2, max_length=2)]
Positive = Annotated[Finite, Field(gt=0)]
Coordinate = Annotated[Finite, Field(ge=-1e6, le=1e6)]  # a start or goal (metres or radians)


# More unknown fields than this in one object are refused in one error (see Strict).
MAX_UNKNOWN_FIELDS = 20


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _few_unknown_fields(cls, data: Any) -> Any:
        # extra="forbid" makes one error per unknown key: 100,000 of them (a 930 KB body)
        # took seconds of the event loop to list (FastAPI validates bodies there) and a 9.8 MB
        # answer (issue 19). Beyond MAX_UNKNOWN_FIELDS they are refused in one error.
        if isinstance(data, dict) and len(data) > len(cls.model_fields) + MAX_UNKNOWN_FIELDS:
            known = {name for name, f in cls.model_fields.items()} | {
                f.alias for f in cls.model_fields.values() if f.alias}
            unknown = [key for key in data if key not in known]
            if len(unknown) > MAX_UNKNOWN_FIELDS:
                first = ", ".join(repr(str(key)[:40]) for key in unknown[:5])
                raise ValueError(f"{len(unknown)} unknown fields (at most "
                                 f"{MAX_UNKNOWN_FIELDS} are listed one by one): {first}, ...")
        return data


# ---- skills -------------------------------------------------------------------------------------

class TaskParameter(Strict):
    """One task parameter of a skill, e.g. the string length in metres."""

    name: ParameterName
    unit: Annotated[str, safe_text(16)] = ""
    size: int = Field(default=1, ge=1, le=MAX_TASK_SIZE, strict=True,
                      description="1 = scalar, >1 = vector")
    description: Annotated[str, safe_text(500)] = ""
    nominal: Bounds | None = Field(
        default=None,
        description="Nominal range: where the skill is expected to work (informational; "
        "predict reports it).",
    )
    limits: Bounds | None = Field(
        default=None, description="Hard input limits: tasks outside them are refused (422)."
    )

    @field_validator("nominal", "limits")
    @classmethod
    def _ordered(cls, value: list[float] | None) -> list[float] | None:
        if value is not None and not value[0] < value[1]:
            raise ValueError("lower bound must be below upper bound")
        return value

    @model_validator(mode="after")
    def _nominal_inside_limits(self) -> TaskParameter:
        if self.nominal and self.limits and not (
            self.limits[0] <= self.nominal[0] and self.nominal[1] <= self.limits[1]
        ):
            raise ValueError("nominal range must lie inside the limits")
        return self


class DMPDefinition(Strict):
    """gpdmp.dmp.DMPConfig as a dict, with the service's limits (stated in OpenAPI)."""

    dims: list[DimensionName] = Field(min_length=1, max_length=MAX_DIMS)
    duration: Annotated[Positive, Field(ge=0.01, le=3600.0)] = Field(description="T, seconds")
    start: list[Coordinate] = Field(max_length=MAX_DIMS)
    goal: list[Coordinate] = Field(max_length=MAX_DIMS)
    n_kernels: int = Field(default=55, ge=2, le=MAX_KERNELS, strict=True)
    dt: Annotated[Positive, Field(ge=1e-4, le=1.0)] = Field(default=0.002, description="s")
    alpha_x: Annotated[Positive, Field(le=1000.0)] = 25.0
    beta_x: Annotated[Positive, Field(le=1000.0)] = 6.25
    alpha_z: Annotated[Positive, Field(le=100.0)] = 4.605170185988092
    width_factor: Annotated[Positive, Field(le=10.0)] = 2.0 / 3.0
    min_amplitude: Annotated[Finite, Field(ge=0.0, le=1e3)] = 1e-3

    @model_validator(mode="after")
    def _consistent(self) -> DMPDefinition:
        if len(set(self.dims)) != len(self.dims):
            raise ValueError("dims: dimension names must be unique")
        if len(self.start) != len(self.dims) or len(self.goal) != len(self.dims):
            raise ValueError("start and goal need one value per dimension")
        if self.dt > self.duration:
            raise ValueError("dt must not exceed duration")
        steps = round(self.duration / self.dt) + 1
        for what, value, limit in (
                ("duration / dt + 1 (steps)", steps, MAX_STEPS),
                ("n_kernels x steps", self.n_kernels * steps, MAX_KERNEL_STEPS),
                ("(dims + 1) x steps (trajectory values)", (len(self.dims) + 1) * steps,
                 MAX_TRAJECTORY_VALUES)):
            if value > limit:
                raise ValueError(f"{what} is {value}, above the limit {limit}")
        return self


PeakLimit = Annotated[Finite, Field(gt=0, le=1e9)]
Extent = Annotated[list[Coordinate], Field(min_length=2, max_length=2)]


class SafetyDefinition(Strict):
    """The robot's limits per DMP dimension (gpdmp.safety.RobotLimits): every policy of the
    skill is checked against them (GET /predict reports it, a worker never executes a policy
    outside them)."""

    description: Annotated[str, safe_text(2000)] = Field(
        default="", description="where the limits come from and their margins")
    velocity: dict[DimensionName, PeakLimit] = Field(
        max_length=MAX_DIMS, description="per dimension the largest |velocity|, m/s")
    acceleration: dict[DimensionName, PeakLimit] = Field(
        max_length=MAX_DIMS, description="per dimension the largest |acceleration|, m/s^2")
    jerk: dict[DimensionName, PeakLimit] = Field(
        max_length=MAX_DIMS, description="per dimension the largest |jerk|, m/s^3")
    workspace: dict[DimensionName, Extent] = Field(
        max_length=MAX_DIMS, description="per dimension the box [lo, hi] positions stay in, m")

    @field_validator("workspace")
    @classmethod
    def _ordered(cls, value: dict[str, list[float]]) -> dict[str, list[float]]:
        for axis, (lo, hi) in value.items():
            if not lo < hi:
                raise ValueError(f"{axis}: lower bound must be below upper bound")
        return value


def _json_form(hint: Any) -> Any:
    """A core annotation as JSON carries it: a tuple is a JSON array, read as a list (strict
    mode reads nothing else as a list); constraints and unions are kept."""
    origin, args = get_origin(hint), get_args(hint)
    if origin is Annotated:
        return Annotated[(_json_form(args[0]), *hint.__metadata__)]
    if origin is tuple:
        return list[_json_form(args[0])]  # type: ignore[misc]
    if origin in (Union, types.UnionType):
        return Union[tuple(_json_form(a) for a in args)]  # noqa: UP007 (built at run time)
    return hint


class _SettingsJSON(BaseModel):
    """The JSON form of a core settings dataclass: its fields, types, bounds and defaults read
    from the dataclass (pydantic understands its annotations), strictly (no "4" or true for a
    number); after validation the core type is built, so its cross-field rules apply too (their
    ValueError is a 422 at this object)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)
    _core: Any = PrivateAttr(default=None)

    @model_validator(mode="after")
    def _build_core(self) -> _SettingsJSON:
        self._core = SelectionSettings.from_dict(self.model_dump())
        return self

    def core(self) -> SelectionSettings:
        return self._core


def _derived(core: type, name: str, doc: str) -> type[_SettingsJSON]:
    hints = get_type_hints(core, include_extras=True)
    fields: dict[str, Any] = {
        f.name: (_json_form(hints[f.name]),
                 Field(default=f.default, description=f.metadata.get("doc")))
        for f in dataclasses.fields(core)}
    return create_model(name, __base__=_SettingsJSON, __doc__=doc, __module__=__name__,
                        **fields)


if TYPE_CHECKING:  # what the type checker sees of the class built below
    class SelectionDefinition(_SettingsJSON):
        criterion: str = "modified_bic"
        max_order: int = 4
        replicate_scale: list[float] | None = None
else:
    SelectionDefinition = _derived(
        SelectionSettings, "SelectionDefinition",
        "gpdmp.selection.SelectionSettings as JSON: the fields, types, bounds and rules of "
        "the core type itself.")


class SkillCreate(Strict):
    name: SkillName
    description: Annotated[str, safe_text(2000)] = ""
    parameters: list[TaskParameter] = Field(min_length=1, max_length=8)
    dmp: DMPDefinition
    selection: SelectionDefinition = Field(default_factory=SelectionDefinition)
    max_abs_weight: Annotated[Positive, Field(le=MAX_ABS_WEIGHT_LIMIT)] = Field(
        default=DEFAULT_MAX_ABS_WEIGHT, description="largest |weight| a primitive of this "
        "skill may have (422 above); bounds the numbers every fit works with")
    safety: SafetyDefinition | None = Field(
        default=None, description="the robot's limits; none: policies are not checked")

    @field_validator("parameters")
    @classmethod
    def _unique_names(cls, value: list[TaskParameter]) -> list[TaskParameter]:
        names = [p.name for p in value]
        if len(set(names)) != len(names):
            raise ValueError("task parameter names must be unique")
        if PREDICT_OPTIONS & set(names):
            raise ValueError(f"task parameter names {sorted(PREDICT_OPTIONS)} are reserved")
        if sum(p.size for p in value) > MAX_TASK_SIZE:
            raise ValueError(f"at most {MAX_TASK_SIZE} task components (sizes summed)")
        return value

    @model_validator(mode="after")
    def _one_scale_per_dimension(self) -> SkillCreate:
        try:
            self.selection.core().check_dimensions(len(self.dmp.dims))
        except ValueError as exc:
            raise ValueError(f"selection.{exc} (DMP dimensions)") from None
        return self

    @model_validator(mode="after")
    def _basis_size(self) -> SkillCreate:
        n_task = sum(p.size for p in self.parameters)
        basis = math.comb(self.selection.max_order + n_task, n_task)
        if basis > MAX_BASIS:
            raise ValueError(f"selection.max_order {self.selection.max_order} with {n_task} task "
                             f"components gives {basis} basis functions, above {MAX_BASIS}")
        return self

    @model_validator(mode="after")
    def _safety_axes(self) -> SkillCreate:
        if self.safety is not None:
            for name in ("velocity", "acceleration", "jerk", "workspace"):
                if set(getattr(self.safety, name)) != set(self.dmp.dims):
                    raise ValueError(f"safety.{name} must name exactly the DMP dims "
                                     f"{self.dmp.dims}")
        return self


# Rows stored before the edge refused lone surrogates (issue 8) are answered escaped.
Escaped = BeforeValidator(encodable_json)


class SkillOut(BaseModel):
    name: str
    description: Annotated[str, Escaped]
    parameters: Annotated[list[dict[str, Any]], Escaped]
    dmp: Annotated[dict[str, Any], Escaped]
    selection: Annotated[dict[str, Any], Escaped]
    max_abs_weight: float
    safety: Annotated[dict[str, Any], Escaped] | None = Field(
        description="the robot's limits (SafetyDefinition); null: none declared")
    current_version: int
    created_at: dt.datetime


# ---- primitives ---------------------------------------------------------------------------------

class PrimitiveCreate(Strict):
    skill: SkillName | None = Field(default=None,
                                    description="default: the service's default skill")
    task: dict[ParameterName, TaskValue | list[TaskValue]] = Field(
        examples=[{"length": 0.37}], max_length=8)
    weights: dict[DimensionName, Annotated[list[Finite], Field(max_length=MAX_KERNELS)]] = Field(
        max_length=MAX_DIMS, description="per DMP dimension, n_kernels values, each within "
        "the skill's max_abs_weight")
    source: Source = "manual"
    reward: Finite | None = None
    rollouts: Annotated[DbInt, Field(strict=True)] | None = None
    client_ref: Annotated[str, safe_text(128)] | None = Field(
        default=None, description="a reference of the client's own; not interpreted")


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


class AliasSet(Strict):
    version: Annotated[int, Field(ge=1, le=2**31 - 1, strict=True)] = Field(
        description="the model version the alias pins")


class AliasOut(BaseModel):
    skill: str
    alias: str
    version: int = Field(description="the model version it pins")
    retracted: list[int] = Field(
        description="retracted primitives that version was fitted on (retracted after the "
        "alias was set; empty: none)")
    created_at: dt.datetime
    updated_at: dt.datetime


class ModelHistory(BaseModel):
    items: list[ModelVersionSummary]
    next_after: int | None


class SelectionResultOut(BaseModel):
    """gpdmp.selection.SelectionResult.to_dict(dims): the one JSON form of a selection, as
    stored in a model version and served here (null throughout while no primitive is fitted)."""

    criterion: str | None = Field(description="the criterion the orders were chosen by")
    orders: dict[str, int] | None = Field(description="dimension -> the chosen order")
    choices: dict[str, dict[str, int]] | None = Field(
        description="criterion -> dimension -> the order that criterion would choose")
    table: dict[str, dict[str, dict[str, float | None]]] | None = Field(
        description="criterion -> dimension -> order -> cost (null: infinite, the order cannot "
        "be scored, e.g. AICc with K - J - 1 <= 0)")
    noise_scale: dict[str, float | None] | None = Field(
        description="dimension -> the noise scale s of the modified BIC")
    n_samples: int | None = Field(description="K, the primitives the selection was made on")


class ModelOut(SelectionResultOut, ModelVersionSummary):
    primitive_ids: list[int]
    task_bounds: dict[str, list[float] | list[list[float]]] | None
    selection: dict[str, Any] = Field(description="the selection settings it was fitted with")
    model: dict[str, Any] | None = Field(description="PolynomialModel.to_dict(): V, normalisation")


# ---- prediction ---------------------------------------------------------------------------------

class Prediction(BaseModel):
    skill: str
    task: dict[str, float | list[float]]
    weights: dict[str, list[float]]
    orders: dict[str, int] | None
    version: int = Field(description="the model version that predicted")
    extrapolation: bool = Field(description="task outside the bounds of the fitted primitives")
    in_nominal_range: bool = Field(description="task inside the skill's declared nominal range")
    method: Method
    alias: str | None = Field(default=None, description="the alias that named the version")
    within_limits: bool | None = Field(
        default=None, description="the trajectory the weights imply stays within the skill's "
        "robot limits (null: the skill declares none)")
    peaks: dict[str, dict[str, Any]] | None = Field(
        default=None, description="of that trajectory: per dimension the largest |velocity| "
        "(m/s), |acceleration| (m/s^2), |jerk| (m/s^3) and the workspace extent [low, high] "
        "(m); null: the skill declares no limits")
    violations: list[str] = Field(default_factory=list,
                                  description="what exceeds the limits, one line each")
    trajectory: dict[str, list[float]] | None = None


class Health(BaseModel):
    status: Literal["ok", "error"]
    database: str


# ---- learning jobs ------------------------------------------------------------------------------

Seed = Annotated[int, Field(ge=0, lt=2**32, strict=True)]
# What claim hands out (secrets.token_urlsafe); anything else cannot be a lease.
LeaseToken = Annotated[str, StringConstraints(min_length=1, max_length=200,
                                              pattern=r"^[A-Za-z0-9_-]+$")]


class JobCreate(Strict):
    skill: SkillName | None = Field(default=None,
                                    description="default: the service's default skill")
    task: dict[ParameterName, TaskValue | list[TaskValue]] = Field(
        examples=[{"length": 0.40}], max_length=8)
    init: JobStart = Field(
        default="auto", description="starting policy: the global model's prediction (with "
        "`method`), the nearest stored primitive, or the skill's demonstration; `auto`: the "
        "model when the skill has primitives, else the demonstration (resolved at submit; the "
        "job's init says which)")
    method: Method = Field(default="model", description="estimator of /predict when init=model")
    alias: AliasName | None = Field(
        default=None, description="start from the prediction of the model version this alias "
        "pins (init=model or auto)")
    seed: Seed = 0
    max_rollouts: int = Field(default=MAX_ROLLOUTS, ge=1, le=MAX_JOB_ROLLOUTS, strict=True,
                              description="cap on exploration rollouts")

    @model_validator(mode="after")
    def _method_needs_model(self) -> JobCreate:
        if self.init not in ("model", "auto") and self.method != "model":
            raise ValueError("method applies to init='model' only")
        if self.init not in ("model", "auto") and self.alias is not None:
            raise ValueError("alias applies to init='model' only")
        return self


class CurvePoint(Strict):
    # "return" is a Python keyword: the field is return_ here, "return" in JSON.
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, populate_by_name=True)

    rollout: Annotated[DbInt, Field(strict=True)]
    return_: Finite = Field(alias="return")
    best: Finite
    skipped: Annotated[DbInt, Field(strict=True)] | None = Field(
        default=None, description="exploration samples outside the robot's limits skipped so "
        "far (omitted by workers before the safety gate)")


class JobProgress(Strict):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, populate_by_name=True)

    rollouts: Annotated[DbInt, Field(strict=True)] = Field(
        default=0, description="exploration rollouts so far")
    check_rollouts: Annotated[DbInt, Field(strict=True)] = Field(
        default=0, description="rollouts spent on stopping tests so far")
    skipped: Annotated[DbInt, Field(strict=True)] | None = Field(
        default=None, description="policies outside the robot's limits not executed so far "
        "(exploration samples drawn again, stopping tests of a mean outside): no rollouts "
        "(omitted by workers before the safety gate)")
    return_: Finite | None = Field(default=None, alias="return",
                                   description="return of the latest rollout")
    best: Finite | None = None
    curve: list[CurvePoint] = Field(default_factory=list, max_length=MAX_JOB_ROLLOUTS,
                                    description="the learning curve so far")


class JobOut(BaseModel):
    id: int
    skill: str
    kind: JobKind = Field(description="learn a primitive at `task`, or validate a model "
                          "version at `params.tasks` on held-out draws (a campaign's step)")
    task: dict[str, Any]
    params: dict[str, Any] | None = Field(
        description="validate: {version, method, tasks, trials, heldout}: roll out the "
        "version's predictions at each task `trials` times on the environment's held-out "
        "stream `heldout`; null for learn")
    init: JobInit
    method: Method
    alias: str | None = Field(default=None, description="the alias whose version predicts the "
                              "start (init=model)")
    seed: int
    max_rollouts: int
    status: JobStatus
    attempts: int = Field(description="claims so far; a released job does not count one")
    max_attempts: int
    worker: str | None = Field(description="the worker holding (or last holding) the job")
    lease_expires_at: dt.datetime | None
    progress: dict[str, Any] | None
    start_version: int | None = Field(description="model version the starting policy came from")
    earlier_rollouts: int = Field(default=0, description="exploration rollouts of the attempts "
                                  "before this one (reclaimed or released), by their last "
                                  "report; `progress` is this attempt's")
    earlier_check_rollouts: int = Field(default=0, description="stop-test rollouts of the "
                                        "attempts before this one, by their last report")
    primitive_id: int | None = Field(description="the primitive stored when done")
    version: int | None = Field(description="the model version its primitive produced")
    error: str | None
    created_at: dt.datetime
    updated_at: dt.datetime
    finished_at: dt.datetime | None = Field(description="when the job ended (done, failed, dead "
                                            "or cancelled: it changes no more); null before")


class JobPage(BaseModel):
    items: list[JobOut]
    next_after: int | None = Field(description="pass as ?after= for the next page; null at end")


class JobClaim(Strict):
    worker: str = Field(min_length=1, max_length=128, pattern=r"^[\x21-\x7e]+$",
                        description="the worker's name (printable ASCII, no spaces)")
    skills: list[SkillName] | None = Field(default=None, min_length=1, max_length=64,
                                           description="claim only jobs of these skills")
    kinds: list[JobKind] | None = Field(default=None, min_length=1, max_length=2,
                                        description="claim only jobs of these kinds "
                                        "(default: learn only)")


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
    start_version: Annotated[DbInt, Field(strict=True)] | None = None


class HeartbeatAnswer(BaseModel):
    cancelled: bool = Field(description="the job was cancelled: stop and do not complete it")
    lease_expires_at: dt.datetime | None


class JobComplete(Strict):
    lease_token: LeaseToken
    weights: dict[DimensionName, Annotated[list[Finite], Field(max_length=MAX_KERNELS)]] = Field(
        max_length=MAX_DIMS, description="per DMP dimension, n_kernels values, each within "
        "the skill's max_abs_weight")
    reward: Finite | None = None
    progress: JobProgress = Field(description="final rollout counts and the learning curve")


class JobFail(Strict):
    lease_token: LeaseToken
    error: Annotated[str, safe_text(4000)] = Field(min_length=1)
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
# ---- errors -------------------------------------------------------------------------------------

class ErrorMessage(BaseModel):
    """404, 409, 503: what is missing, conflicting or unavailable."""

    detail: str


class FieldError(BaseModel):
    loc: list[str | int] = Field(description="where: body/query/path/header, then the field")
    msg: str = Field(description="the reason")
    type: str
    input: Any = Field(default=None, description="the refused value, if it can be echoed")


class FieldErrors(BaseModel):
    """400 (unparseable body), 413 (body too large), 422 (invalid input)."""

    detail: list[FieldError]
