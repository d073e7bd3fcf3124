"""Tasks on the worker's command line: ``NAME=VALUE`` options, grids of tasks, and the check of a
task against a skill definition's parameters (the limits the service checks too).

A task is the skill's task dict, e.g. ``{"length": 0.37}`` or ``{"distance": 1.2,
"height": 0.3}``; a vector parameter's value is a list of numbers.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

MAX_GRID = 1_000  # tasks of one validity evaluation (the service's limit)


def parse_number(text: str, what: str) -> float:
    """A finite number, or ValueError naming ``what``."""
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{what} must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{what} must be a finite number, got {text!r}")
    return value


def parse_task(items: Sequence[str], length: float | None = None) -> dict[str, Any]:
    """``--task NAME=VALUE`` options (VALUE a number, or ``a,b,c`` for a vector parameter) and
    the ball-in-cup shorthand ``--length L`` -> the task dict; ValueError if malformed."""
    task: dict[str, Any] = {}
    if length is not None:
        task["length"] = parse_number(str(length), "--length")
    for item in items:
        name, sep, value = item.partition("=")
        if not name or not sep or not value:
            raise ValueError(f"--task expects NAME=NUMBER, got {item!r}")
        if name in task:
            raise ValueError(f"task parameter '{name}' given twice")
        values = [parse_number(v, f"--task {name}") for v in value.split(",")]
        task[name] = values[0] if len(values) == 1 else values
    if not task:
        raise ValueError("give the task: --length L (ball-in-cup) or --task NAME=VALUE "
                         "(repeatable)")
    return task


def parse_values(text: str, what: str) -> list[float]:
    """``START:STOP:STEP`` (inclusive) or a comma list -> distinct finite values; ValueError
    naming ``what`` if not."""
    try:
        if ":" in text:
            start, stop, step = (float(x) for x in text.split(":"))
            if not all(map(math.isfinite, (start, stop, step))) or step <= 0 or stop < start:
                raise ValueError
            count = math.floor((stop - start) / step + 1e-9) + 1
            if count > MAX_GRID:
                raise ValueError
            # Rounded to 1e-6: 0.30 + 3 * 0.01 is not 0.33 in floating point.
            values = [round(start + i * step, 6) for i in range(count)]
        else:
            values = [float(x) for x in text.split(",")]
    except ValueError:
        raise ValueError(f"{what} must be START:STOP:STEP (STEP > 0, STOP >= START, at most "
                         f"{MAX_GRID} values) or a comma list, got {text!r}") from None
    if len(set(values)) != len(values) or not all(map(math.isfinite, values)):
        raise ValueError(f"{what} must be distinct finite numbers, got {text!r}")
    return values


def parse_grid(items: Sequence[str]) -> dict[str, list[float]]:
    """``--grid NAME=VALUES`` options -> parameter name -> its values (:func:`parse_values`)."""
    grid: dict[str, list[float]] = {}
    for item in items:
        name, sep, spec = item.partition("=")
        if not name or not sep:
            raise ValueError(f"--grid expects NAME=START:STOP:STEP or NAME=V1,V2,..., "
                             f"got {item!r}")
        if name in grid:
            raise ValueError(f"--grid {name} given twice")
        grid[name] = parse_values(spec, f"--grid {name}")
    return grid


def parameters(definition: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """The task parameters of a skill definition (``POST /skills`` body or ``GET /skills/{name}``
    answer)."""
    return list(definition.get("parameters") or [])


def check_task(definition: Mapping[str, Any], task: Mapping[str, Any]) -> None:
    """ValueError (one line: the parameter and the reason) unless ``task`` has exactly the
    skill's parameters, each a finite number (a list of ``size`` numbers for a vector parameter)
    within its ``limits``: the service's rules for a task (``gpdmp.service.skills``)."""
    params = parameters(definition)
    known = {p["name"] for p in params}
    for name in task:
        if name not in known:
            raise ValueError(f"'{name}' is not a task parameter of skill "
                             f"'{definition.get('name')}' (it has: {', '.join(sorted(known))})")
    for p in params:
        name, size = p["name"], int(p.get("size", 1))
        if name not in task:
            raise ValueError(f"task parameter '{name}' is required")
        raw = task[name]
        items = raw if isinstance(raw, list | tuple) else [raw]
        if (size == 1) != (not isinstance(raw, list | tuple)) or len(items) != size:
            raise ValueError(f"task parameter '{name}': expected "
                             + ("a number" if size == 1 else f"a list of {size} numbers"))
        for x in items:
            if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
                raise ValueError(f"task parameter '{name}' must be a finite number, got {x!r}")
            limits = p.get("limits")
            if limits and not limits[0] <= x <= limits[1]:
                unit = f" {p['unit']}" if p.get("unit") else ""
                raise ValueError(f"task parameter '{name}' = {x:g} is outside the limits "
                                 f"[{limits[0]}, {limits[1]}]{unit}")


def grid_tasks(definition: Mapping[str, Any], grid: Mapping[str, list[float]],
               steps: int) -> list[dict[str, float]]:
    """Every task of the grid: the product of the values of each parameter, in the
    definition's parameter order. A parameter the grid leaves out takes ``steps`` + 1 evenly
    spaced values over its nominal range (else its limits). ValueError for a vector parameter,
    a name the skill does not have, a parameter with no range to default to, or more than
    ``MAX_GRID`` tasks."""
    params = parameters(definition)
    unknown = sorted(set(grid) - {p["name"] for p in params})
    if unknown:
        raise ValueError(f"--grid {unknown[0]}: not a task parameter of skill "
                         f"'{definition.get('name')}'")
    axes: list[list[float]] = []
    for p in params:
        name = p["name"]
        if int(p.get("size", 1)) != 1:
            raise ValueError(f"task parameter '{name}' is a vector (size {p['size']}): a grid "
                             f"takes scalar parameters only")
        if name in grid:
            axes.append(grid[name])
            continue
        bounds = p.get("nominal") or p.get("limits")
        if not bounds:
            raise ValueError(f"give --grid {name}=...: the parameter declares no nominal range "
                             f"or limits to default to")
        lo, hi = bounds
        axes.append([round(lo + i * (hi - lo) / steps, 6) for i in range(steps + 1)])
    count = math.prod(len(axis) for axis in axes)
    if count > MAX_GRID:
        raise ValueError(f"the grid has {count} tasks, more than {MAX_GRID}")
    names = [p["name"] for p in params]
    return [dict(zip(names, point, strict=True)) for point in itertools.product(*axes)]


def task_text(task: Mapping[str, Any]) -> str:
    """A task for people: ``length = 0.37`` or ``distance = 1.2, height = 0.3``."""
    return ", ".join(f"{name} = {value:g}" if isinstance(value, int | float)
                     else f"{name} = {value}" for name, value in task.items())
