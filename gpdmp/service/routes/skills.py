"""Skills: GET /skills, GET /skills/{name}, POST /skills, DELETE /skills/{name}."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Response
from sqlalchemy import exists, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from gpdmp.service.db import ReadSession, WriteTransaction
from gpdmp.service.errors import conflict, encodable
from gpdmp.service.repository import get_skill
from gpdmp.service.routes import INVALID, WITH_BODY, error
from gpdmp.service.schemas import SkillCreate, SkillOut
from gpdmp.service.skills import create_skill
from gpdmp.service.tables import Job, Primitive, Skill
from gpdmp.service.types import SkillName

router = APIRouter(prefix="/skills", tags=["skills"])
NameInPath = Annotated[SkillName, Path(description="the skill's name")]


def _encodable(value):
    # Rows stored before the edge refused lone surrogates (issue 8) must not make the whole
    # listing unencodable: such text is shown escaped; such a skill can be deleted.
    if isinstance(value, str):
        return encodable(value)
    if isinstance(value, list):
        return [_encodable(v) for v in value]
    if isinstance(value, dict):
        return {encodable(k): _encodable(v) for k, v in value.items()}
    return value


def skill_out(skill: Skill) -> SkillOut:
    return SkillOut(name=skill.name, description=encodable(skill.description),
                    parameters=_encodable(skill.parameters), dmp=_encodable(skill.dmp),
                    selection=_encodable(skill.selection),
                    max_abs_weight=skill.max_abs_weight,
                    current_version=skill.current_version, created_at=skill.created_at)


@router.get("", response_model=list[SkillOut], operation_id="list_skills")
def list_skills(session: ReadSession) -> list[SkillOut]:
    return [skill_out(s) for s in session.scalars(select(Skill).order_by(Skill.name))]


@router.get("/{name}", response_model=SkillOut, operation_id="get_skill",
            responses={**INVALID, **error(404, "unknown skill")})
def read_skill(name: NameInPath, session: ReadSession) -> SkillOut:
    return skill_out(get_skill(session, name))


_SKILL = "#/paths/~1skills~1{name}"
_NAME = {"name": "$response.body#/name"}


@router.post("", status_code=201, response_model=SkillOut, operation_id="add_skill", responses={
    **WITH_BODY, **error(409, "a skill of that name exists"),
    # OpenAPI links: what a client (and the stateful fuzz test) can do with the answer.
    201: {"links": {"ReadSkill": {"operationRef": f"{_SKILL}/get", "parameters": _NAME},
                    "DeleteSkill": {"operationRef": f"{_SKILL}/delete", "parameters": _NAME}}},
})
def add_skill(body: SkillCreate, write: WriteTransaction) -> SkillOut:
    skill = write(lambda session: create_skill(session, body))
    if skill is None:
        raise conflict(f"skill '{body.name}' already exists")
    return skill_out(skill)


def _delete_skill(session: Session, name: str) -> None:
    skill = get_skill(session, name, lock=True)
    if session.scalar(select(exists().where(Primitive.skill_id == skill.id))):
        raise conflict(f"skill '{name}' holds primitives (retracted ones count: they are kept "
                       "for audit); only a skill without primitives can be deleted")
    if session.scalar(select(exists().where(Job.skill_id == skill.id))):
        raise conflict(f"skill '{name}' has learning jobs (ended ones count: they are kept "
                       "with their learning curves); only a skill without jobs can be deleted")
    session.delete(skill)
    try:
        session.commit()
    except IntegrityError as exc:  # another table's row still refers to the skill
        session.rollback()
        raise conflict(f"skill '{name}' is still referred to: {exc.orig}") from None


@router.delete("/{name}", status_code=204, response_class=Response, operation_id="delete_skill",
                responses={**INVALID, **error(404, "unknown skill"), **error(
                    409, "the skill holds primitives or learning jobs (or something else "
                    "refers to it)")})
def delete_skill(name: NameInPath, write: WriteTransaction) -> Response:
    """Remove a skill created by mistake; only while it holds no primitive (retracted
    primitives count: they stay stored for audit)."""
    write(lambda session: _delete_skill(session, name))
    return Response(status_code=204)
