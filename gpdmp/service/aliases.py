"""Model aliases: names pinning one model version of a skill (MLflow's registry aliases).

Every insert or retraction makes a new model version and ``GET /predict`` follows the newest,
so a robot in use would change behaviour whenever anyone learns anything. An alias
(``production``) pins a version: ``GET /predict?alias=production`` and a job's start predict
with it until the alias is moved or deleted.

A version can be pinned when it exists and none of the primitives it was fitted on has been
retracted since: a retraction says a primitive is wrong, so every version fitted on it is a
*retracted version* here (409). An alias set before the retraction keeps its version (it is a
pin; moving it is the operator's decision) and the answer says so: ``retracted`` lists the
retracted primitives its version was fitted on.
"""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from gpdmp.service.errors import Conflict, NotFound
from gpdmp.service.fitting import members
from gpdmp.service.schemas import AliasOut
from gpdmp.service.skills import SkillSpec
from gpdmp.service.tables import ModelAlias, Primitive, Skill, utcnow


def retracted_members(session: Session, skill_id: int, version: int) -> list[int]:
    """Ids of the primitives model version ``version`` was fitted on that are retracted now."""
    ids = set(members(session, skill_id, version))
    if not ids:
        return []
    # The skill's retracted primitives, then the version's among them: an IN list of every
    # member would pass the databases' bound-parameter limits at 100,000 primitives.
    return [i for i in session.scalars(select(Primitive.id).where(
        Primitive.skill_id == skill_id, Primitive.retracted_at.is_not(None))
        .order_by(Primitive.id)) if i in ids]


def alias_out(session: Session, row: ModelAlias) -> AliasOut:
    return AliasOut(skill=row.skill, alias=row.name, version=row.version,
                    retracted=retracted_members(session, row.skill_id, row.version),
                    created_at=row.created_at, updated_at=row.updated_at)


def _row(session: Session, skill_id: int, name: str) -> ModelAlias | None:
    return session.scalar(select(ModelAlias).where(ModelAlias.skill_id == skill_id,
                                                   ModelAlias.name == name))


def get_alias(session: Session, skill: Skill | SkillSpec, name: str) -> ModelAlias:
    row = _row(session, skill.id, name)
    if row is None:
        raise NotFound(f"alias '{name}' of skill '{skill.name}'")
    return row


def list_aliases(session: Session, skill: Skill) -> list[ModelAlias]:
    return list(session.scalars(select(ModelAlias).where(ModelAlias.skill_id == skill.id)
                                .order_by(ModelAlias.name)))


def set_alias(session: Session, skill: Skill, name: str, version: int) -> tuple[AliasOut, bool]:
    """Point ``name`` at ``version`` and commit (the caller holds the skill's write lock).
    -> (the alias, created). NotFound for a version the skill does not have, Conflict for a
    retracted one (module docstring)."""
    if not 1 <= version <= skill.current_version:
        raise NotFound(f"model version {version} of skill '{skill.name}' (its versions are "
                       f"1..{skill.current_version})" if skill.current_version else
                       f"model version {version} of skill '{skill.name}' (it has none yet: "
                       "POST /primitives first)")
    retracted = retracted_members(session, skill.id, version)
    if retracted:
        raise Conflict(f"model version {version} of skill '{skill.name}' is retracted: it was "
                       f"fitted on retracted primitive(s) {', '.join(map(str, retracted))}; "
                       "pin a version made after the retraction")
    row = _row(session, skill.id, name)
    created = row is None
    if row is None:
        row = ModelAlias(skill_id=skill.id, name=name, version=version)
        session.add(row)
    else:
        row.version, row.updated_at = version, utcnow()
    session.commit()
    session.refresh(row)
    return alias_out(session, row), created


def delete_alias(session: Session, skill: Skill, name: str) -> None:
    session.delete(get_alias(session, skill, name))
    session.commit()
