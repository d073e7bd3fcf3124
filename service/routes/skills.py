"""Skills: GET /skills, GET /skills/{name}, POST /skills."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy import select

from service.db import ReadSession, WriteTransaction
from service.errors import conflict
from service.models import Skill
from service.repository import get_skill
from service.schemas import SkillCreate, SkillOut
from service.skills import create_skill

router = APIRouter(prefix="/skills", tags=["skills"])


def skill_out(skill: Skill) -> SkillOut:
    return SkillOut(name=skill.name, description=skill.description, task=skill.task,
                    dmp=skill.dmp, selection=skill.selection,
                    current_version=skill.current_version, created_at=skill.created_at)


@router.get("", response_model=list[SkillOut])
def list_skills(session: ReadSession) -> list[SkillOut]:
    return [skill_out(s) for s in session.scalars(select(Skill).order_by(Skill.name))]


@router.get("/{name}", response_model=SkillOut, responses={404: {"description": "unknown skill"}})
def read_skill(name: str, session: ReadSession) -> SkillOut:
    return skill_out(get_skill(session, name))


@router.post("", status_code=201, response_model=SkillOut,
             responses={409: {"description": "a skill of that name exists"}})
def add_skill(body: SkillCreate, write: WriteTransaction) -> SkillOut:
    skill = write(lambda session: create_skill(session, body))
    if skill is None:
        raise conflict(f"skill '{body.name}' already exists")
    return skill_out(skill)
