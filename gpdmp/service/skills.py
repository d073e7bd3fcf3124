"""Skills: definitions from assets/skills/, validation of tasks and weights against a skill, and
the cache of their parsed specs."""

from __future__ import annotations

import datetime as dt
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, TypeVar

import numpy as np
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from gpdmp import assets
from gpdmp.dmp import DMPConfig, WeightsError, parse_weights
from gpdmp.safety import RobotLimits
from gpdmp.selection import SelectionSettings
from gpdmp.service.errors import Invalid
from gpdmp.service.schemas import TASK_ABS_MAX, SkillCreate, TaskParameter
from gpdmp.service.tables import Skill

SKILLS_DIR = assets.path("skills")
T = TypeVar("T")


@dataclass(frozen=True)
class SkillSpec:
    """What the service needs to check and flatten input for one skill (immutable once created)."""

    id: int
    name: str
    params: tuple[TaskParameter, ...]
    config: DMPConfig
    selection: SelectionSettings  # parsed once per skill, used by every refit
    max_abs_weight: float
    created_at: dt.datetime
    limits: RobotLimits | None = None  # the robot's (the definition's "safety"); None: none

    @classmethod
    def of(cls, skill: Skill) -> SkillSpec:
        config = DMPConfig.from_dict(skill.dmp)
        return cls(
            id=skill.id,
            name=skill.name,
            params=tuple(TaskParameter.model_validate(p) for p in skill.parameters),
            config=config,
            selection=SelectionSettings.from_dict(skill.selection),
            max_abs_weight=skill.max_abs_weight,
            created_at=skill.created_at,
            limits=(None if skill.safety is None
                    else RobotLimits.from_dict(skill.safety, config.dims)),
        )

    @property
    def dims(self) -> tuple[str, ...]:
        return self.config.dims

    @property
    def n_kernels(self) -> int:
        return self.config.n_kernels

    @property
    def n_task(self) -> int:
        """P: length of the flattened task vector."""
        return sum(p.size for p in self.params)

    @cached_property
    def _nominal_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Per component of the task vector [P] the declared nominal range (unbounded if none)."""
        lo, hi = [], []
        for p in self.params:
            low, high = p.nominal or (-np.inf, np.inf)
            lo += [low] * p.size
            hi += [high] * p.size
        return np.asarray(lo, float), np.asarray(hi, float)

    @cached_property
    def domain(self) -> np.ndarray | None:
        """The skill's fixed task domain [P, 2] (gpdmp.stats): per component its parameter's
        limits, else its nominal range; None if a parameter declares neither (its refits then
        take the full path on the primitives, gpdmp.service.fitting.stats_domain). Any fixed
        affine map will do: a task outside the domain is normalised beyond [-1, 1]."""
        rows = []
        for p in self.params:
            bounds = p.limits or p.nominal
            if bounds is None:
                return None
            rows += [list(bounds)] * p.size
        out = np.asarray(rows, float)
        out.setflags(write=False)
        return out

    def flatten(self, task: dict[str, Any]) -> list[float]:
        """Task dict (already checked) -> the task vector [P] in parameter order."""
        vector: list[float] = []
        for p in self.params:
            value = task[p.name]
            vector.extend(float(x) for x in (value if isinstance(value, list) else [value]))
        return vector

    def unflatten(self, flat: Sequence[T]) -> dict[str, T | list[T]]:
        """The inverse of flatten for anything with one entry per task component (values,
        bounds): a scalar parameter gets its entry, a vector parameter the list of its entries."""
        out: dict[str, T | list[T]] = {}
        i = 0
        for p in self.params:
            chunk = list(flat[i:i + p.size])
            out[p.name] = chunk[0] if p.size == 1 else chunk
            i += p.size
        return out

    def parse_task(self, task: dict[str, Any], loc: tuple[str | int, ...]) -> np.ndarray:
        """Task dict -> flattened vector [P], or a 422 naming the parameter and the reason."""
        extra = sorted(set(task) - {p.name for p in self.params})
        if extra:
            raise Invalid((*loc, extra[0]), f"unknown task parameter of skill '{self.name}'")
        for p in self.params:
            if p.name not in task:
                raise Invalid((*loc, p.name), "task parameter is required")
            raw = task[p.name]
            items = raw if isinstance(raw, list) else [raw]
            if (p.size == 1 and isinstance(raw, list)) or len(items) != p.size:
                expected = "a number" if p.size == 1 else f"a list of {p.size} numbers"
                raise Invalid((*loc, p.name), f"expected {expected}", raw)
            for x in items:
                if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
                    raise Invalid((*loc, p.name), "must be a finite number", raw)
                if abs(x) > TASK_ABS_MAX:
                    raise Invalid((*loc, p.name), f"|value| above {TASK_ABS_MAX:g}", raw)
                if p.limits and not p.limits[0] <= x <= p.limits[1]:
                    where = f"[{p.limits[0]}, {p.limits[1]}] {p.unit}".rstrip()
                    raise Invalid((*loc, p.name), f"outside the limits {where}", raw)
        return np.asarray(self.flatten(task), dtype=float)

    def task_dict(self, vector: np.ndarray) -> dict[str, float | list[float]]:
        return self.unflatten(vector.tolist())

    def in_nominal_range(self, vector: np.ndarray) -> bool:
        lo, hi = self._nominal_bounds
        return bool(np.all((vector >= lo) & (vector <= hi)))

    def by_dim(self, rows: np.ndarray) -> dict[str, list[float]]:
        """[D, ...] -> {dimension: its row as a list}, e.g. weights [D, N] (parse_weights'
        inverse) or a trajectory's positions transposed."""
        return {d: row.tolist() for d, row in zip(self.dims, rows, strict=True)}

    def parse_weights(self, weights: dict[str, list[float]], loc: tuple[str, ...]) -> np.ndarray:
        """Weights dict -> [D, N] in the skill's dimension order (the core's
        `gpdmp.dmp.parse_weights`), each within the skill's max_abs_weight; else a 422 naming
        the dimension or the weight (schemas.Finite has refused NaN, infinity and overflowing
        numbers already)."""
        try:
            rows = parse_weights(self.config, weights)
        except WeightsError as exc:
            raise Invalid((*loc, *exc.loc), exc.reason, exc.value) from None
        above = np.argwhere(np.abs(rows) > self.max_abs_weight)
        if above.size:
            d, i = (int(k) for k in above[0])
            raise Invalid((*loc, self.dims[d], i), f"|weight| above the skill's max_abs_weight "
                          f"{self.max_abs_weight:g}", float(rows[d, i]))
        return rows


def validate_definition(body: SkillCreate) -> None:
    """Check the DMP configuration and selection settings with the numerical core too (422).

    The schema (schemas.DMPDefinition, SelectionDefinition) already states and checks every
    limit; this catches a rule of gpdmp's that the schema might not know.
    """
    for field, parse in (("dmp", DMPConfig.from_dict), ("selection", SelectionSettings.from_dict)):
        try:
            parse(getattr(body, field).model_dump())
        except (TypeError, ValueError, KeyError) as exc:
            raise Invalid(("body", field), f"rejected by gpdmp: {exc}") from exc
    if body.safety is not None:
        try:
            RobotLimits.from_dict(body.safety.model_dump(), body.dmp.dims)
        except (TypeError, ValueError, KeyError) as exc:
            raise Invalid(("body", "safety"), f"rejected by gpdmp: {exc}") from exc


def create_skill(session: Session, body: SkillCreate) -> Skill | None:
    """Insert a skill and commit; None if a skill of that name exists, also when another
    writer created it concurrently (the unique name then refuses the insert)."""
    if session.scalar(select(Skill.id).where(Skill.name == body.name)) is not None:
        return None
    validate_definition(body)
    skill = Skill(
        name=body.name,
        description=body.description,
        parameters=[p.model_dump(exclude_none=True) for p in body.parameters],
        dmp=body.dmp.model_dump(),
        selection=body.selection.core().to_dict(),
        max_abs_weight=body.max_abs_weight,
        safety=None if body.safety is None else body.safety.model_dump(),
        current_version=0,
    )
    session.add(skill)
    try:
        session.commit()
    except IntegrityError:
        session.rollback()
        return None
    return skill


class SpecCache:
    """Parsed skill specs by skill id: skills never change after creation.

    A deleted skill's id can be reused on SQLite (by a skill of the same name, even): an entry is
    only used when the name and the creation time match too. A plain dict: a lost race between
    two threads parses the same spec twice, which is harmless.
    """

    def __init__(self) -> None:
        self._specs: dict[int, SkillSpec] = {}

    def cached(self, skill_id: int, name: str, created_at: object) -> SkillSpec | None:
        spec = self._specs.get(skill_id)
        if spec is not None and spec.name == name and spec.created_at == created_at:
            return spec
        return None

    def of(self, skill: Skill) -> SkillSpec:
        spec = self.cached(skill.id, skill.name, skill.created_at)
        if spec is None:
            spec = self._specs[skill.id] = SkillSpec.of(skill)
        return spec


def bundled_definitions() -> list[SkillCreate]:
    return [
        SkillCreate.model_validate(json.loads(path.read_text()))
        for path in sorted(SKILLS_DIR.glob("*.json"))
    ]


def ensure_default_skills(session_factory) -> list[str]:
    """Create the bundled skills that do not exist yet; safe when several processes race."""
    created = []
    for body in bundled_definitions():
        with session_factory() as session:
            if create_skill(session, body) is not None:
                created.append(body.name)
    return created
