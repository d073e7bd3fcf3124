"""Data files shipped inside the package: the MJCF scene templates (``ball_in_cup.xml``,
``throw.xml``), the synthetic demonstrations (``demonstration.csv``, ``.json``;
``throw_demonstration.csv``, ``.json``) and their generators, and the skill definitions
(``skills/*.json``: ball-in-cup and throw).

Found with ``importlib.resources``, so a wheel installed anywhere reads the same files as the
editable install of the repository.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def path(*parts: str) -> Path:
    """The file or folder ``parts`` below ``gpdmp.assets`` on disk.

    Only real folders are supported (every install of this distribution unpacks it); a zipped
    import would need ``importlib.resources.as_file`` and a temporary copy.
    """
    found = files(__name__).joinpath(*parts)
    if not isinstance(found, Path):
        raise RuntimeError(f"gpdmp.assets is not on a file system: {found!r}")
    return found
