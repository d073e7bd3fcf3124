"""Skills: GET /skills, GET /skills/{name}, POST /skills, DELETE /skills/{name}; a skill's
model aliases: GET /skills/{name}/aliases, GET, PUT and DELETE /skills/{name}/aliases/{alias}."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Response
from fastapi.responses import JSONResponse
from pydantic import TypeAdapter
from sqlalchemy import exists, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from gpdmp.service import aliases
from gpdmp.service.auth import ADMIN, READ, needs
from gpdmp.service.db import ReadSession, WriteTransaction
from gpdmp.service.errors import Conflict
from gpdmp.service.repository import get_skill
from gpdmp.service.routes import INVALID, WITH_BODY, error, validated
from gpdmp.service.schemas import AliasOut, AliasSet, SkillCreate, SkillOut
from gpdmp.service.skills import create_skill
from gpdmp.service.tables import Job, Primitive, Skill
from gpdmp.service.types import AliasName, SkillName

router = APIRouter(prefix="/skills", tags=["skills"])
NameInPath = Annotated[SkillName, Path(description="the skill's name")]
AliasInPath = Annotated[AliasName, Path(description="the alias, e.g. production")]
_SKILLS = TypeAdapter(list[SkillOut])


@router.get("", response_model=list[SkillOut], operation_id="list_skills",
            openapi_extra=needs(READ))
def list_skills(session: ReadSession) -> Response:
    return validated([SkillOut.model_validate(s, from_attributes=True)
                      for s in session.scalars(select(Skill).order_by(Skill.name))], _SKILLS)


@router.get("/{name}", response_model=SkillOut, operation_id="get_skill", openapi_extra=needs(READ),
            responses={**INVALID, **error(404, "unknown skill")})
def read_skill(name: NameInPath, session: ReadSession) -> Response:
    return validated(SkillOut.model_validate(get_skill(session, name), from_attributes=True))


_SKILL = "#/paths/~1skills~1{name}"
_NAME = {"name": "$response.body#/name"}


@router.post("", status_code=201, response_model=SkillOut, operation_id="add_skill",
             openapi_extra=needs(ADMIN), responses={
    **WITH_BODY, **error(409, "a skill of that name exists"),
    # OpenAPI links: what a client (and the stateful fuzz test) can do with the answer.
    201: {"links": {"ReadSkill": {"operationRef": f"{_SKILL}/get", "parameters": _NAME},
                    "DeleteSkill": {"operationRef": f"{_SKILL}/delete", "parameters": _NAME}}},
})
def add_skill(body: SkillCreate, write: WriteTransaction) -> SkillOut:
    skill = write(lambda session: create_skill(session, body))
    if skill is None:
        raise Conflict(f"skill '{body.name}' already exists")
    return SkillOut.model_validate(skill, from_attributes=True)


def _delete_skill(session: Session, name: str) -> None:
    skill = get_skill(session, name, lock=True)
    if session.scalar(select(exists().where(Primitive.skill_id == skill.id))):
        raise Conflict(f"skill '{name}' holds primitives (retracted ones count: they are kept "
                       "for audit); only a skill without primitives can be deleted")
    if session.scalar(select(exists().where(Job.skill_id == skill.id))):
        raise Conflict(f"skill '{name}' has learning jobs (ended ones count: they are kept "
                       "with their learning curves); only a skill without jobs can be deleted")
    session.delete(skill)
    try:
        session.commit()
    except IntegrityError as exc:  # another table's row still refers to the skill
        session.rollback()
        raise Conflict(f"skill '{name}' is still referred to: {exc.orig}") from None


@router.delete("/{name}", status_code=204, response_class=Response, operation_id="delete_skill",
               openapi_extra=needs(ADMIN),
                responses={**INVALID, **error(404, "unknown skill"), **error(
                    409, "the skill holds primitives or learning jobs (or something else "
                    "refers to it)")})
def delete_skill(name: NameInPath, write: WriteTransaction) -> Response:
    """Remove a skill created by mistake; only while it holds no primitive (retracted
    primitives count: they stay stored for audit)."""
    write(lambda session: _delete_skill(session, name))
    return Response(status_code=204)


# ---- model aliases (gpdmp.service.aliases) ------------------------------------------------

@router.get("/{name}/aliases", response_model=list[AliasOut], operation_id="list_aliases",
            openapi_extra=needs(READ), tags=["aliases"],
            responses={**INVALID, **error(404, "unknown skill")})
def list_aliases(name: NameInPath, session: ReadSession) -> list[AliasOut]:
    """The skill's aliases by name, each with the model version it pins."""
    return [aliases.alias_out(session, row)
            for row in aliases.list_aliases(session, get_skill(session, name))]


@router.get("/{name}/aliases/{alias}", response_model=AliasOut, operation_id="get_alias",
            openapi_extra=needs(READ), tags=["aliases"],
            responses={**INVALID, **error(404, "unknown skill or alias")})
def read_alias(name: NameInPath, alias: AliasInPath, session: ReadSession) -> AliasOut:
    return aliases.alias_out(session, aliases.get_alias(session, get_skill(session, name), alias))


@router.put("/{name}/aliases/{alias}", response_model=AliasOut, operation_id="set_alias",
            openapi_extra=needs(ADMIN), tags=["aliases"], responses={
                **WITH_BODY, 201: {"model": AliasOut, "description": "the alias was created"},
                **error(404, "unknown skill or model version"),
                **error(409, "the version is retracted (fitted on a retracted primitive)")})
def put_alias(name: NameInPath, alias: AliasInPath, body: AliasSet,
              write: WriteTransaction) -> JSONResponse:
    """Pin ``alias`` to model version ``version`` (created, or moved: 200); ``GET
    /predict?alias=`` then predicts with that version whatever is learned meanwhile."""
    out, created = write(lambda session: aliases.set_alias(
        session, get_skill(session, name, lock=True), alias, body.version))
    return JSONResponse(status_code=201 if created else 200, content=out.model_dump(mode="json"))


@router.delete("/{name}/aliases/{alias}", status_code=204, response_class=Response,
               operation_id="delete_alias", openapi_extra=needs(ADMIN), tags=["aliases"],
               responses={**INVALID, **error(404, "unknown skill or alias")})
def delete_alias(name: NameInPath, alias: AliasInPath, write: WriteTransaction) -> Response:
    write(lambda session: aliases.delete_alias(session, get_skill(session, name, lock=True),
                                               alias))
    return Response(status_code=204)
