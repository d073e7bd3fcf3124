"""The requirements of the core plus some extras, read from pyproject.toml, one per line.

The Dockerfile installs them in a layer of their own before it copies the sources, so that
the dependency layer is rebuilt only when pyproject.toml changes::

    python deploy/requirements.py service,postgres > requirements.txt

Self-references (``gpdmp[service,postgres,worker]`` in ``all``) are resolved. Standard library
only: it runs before anything is installed.
"""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"


def requirements(extras: list[str], pyproject: Path = PYPROJECT) -> list[str]:
    """The core's requirements, then those of every extra in ``extras`` (and of the extras
    they name), each once, in order."""
    project = tomllib.loads(pyproject.read_text())["project"]
    optional = project["optional-dependencies"]
    found = list(project["dependencies"])
    todo, seen = list(extras), set()
    while todo:
        extra = todo.pop(0)
        if extra in seen:
            continue
        if extra not in optional:
            raise SystemExit(f"requirements.py: no extra {extra!r} in {pyproject.name} "
                             f"(has {', '.join(sorted(optional))})")
        seen.add(extra)
        for requirement in optional[extra]:
            if requirement.startswith(project["name"] + "["):
                todo += requirement[len(project["name"]) + 1:-1].split(",")
            elif requirement not in found:
                found.append(requirement)
    return found


if __name__ == "__main__":
    wanted = [e.strip() for arg in sys.argv[1:] for e in arg.split(",") if e.strip()]
    print("\n".join(requirements(wanted)))
