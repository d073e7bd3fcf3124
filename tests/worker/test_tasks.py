"""Tasks on the worker's command line: NAME=VALUE options, grids, the skill's limits."""

from typing import Any

import pytest

from gpdmp.environments.ball_in_cup.plugin import DEFINITION as BALL_IN_CUP
from gpdmp.worker.tasks import check_task, grid_tasks, parse_grid, parse_task, task_text

PLANE = {"name": "throw", "parameters": [
    {"name": "distance", "unit": "m", "limits": [0.5, 3.0], "nominal": [1.0, 2.0]},
    {"name": "height", "unit": "m", "limits": [0.0, 1.0]}]}
VECTOR = {"name": "place", "parameters": [{"name": "p", "size": 3, "limits": [-1, 1]}]}


def test_parse_task():
    assert parse_task([], length=0.37) == {"length": 0.37}
    assert parse_task(["distance=1.2", "height=0.3"]) == {"distance": 1.2, "height": 0.3}
    assert parse_task(["p=0.1,0.2,-0.3"]) == {"p": [0.1, 0.2, -0.3]}


@pytest.mark.parametrize("items, length, message", [
    ([], None, "give the task"),
    (["distance"], None, "NAME=NUMBER"),
    (["=1"], None, "NAME=NUMBER"),
    (["distance=far"], None, "must be a number"),
    (["distance=nan"], None, "finite"),
    (["height=1", "height=2"], None, "given twice"),
    (["length=0.4"], 0.37, "given twice"),
])
def test_parse_task_refuses(items, length, message):
    with pytest.raises(ValueError, match=message):
        parse_task(items, length)


def test_check_task_takes_the_skills_limits():
    check_task(BALL_IN_CUP, {"length": 0.2})
    check_task(BALL_IN_CUP, {"length": 0.6})
    check_task(PLANE, {"distance": 1.2, "height": 0.3})
    check_task(VECTOR, {"p": [0.1, 0.2, 0.3]})
    cases: list[tuple[dict[str, Any], str]] = [
        ({"length": 0.61}, r"outside the limits \[0.2, 0.6\] m"),
        ({"length": 0.1}, "outside the limits"),
        ({}, "'length' is required"),
        ({"length": 0.4, "width": 1}, "'width' is not a task parameter"),
        ({"length": [0.4]}, "expected a number"),
        ({"length": True}, "finite number")]
    for task, message in cases:
        with pytest.raises(ValueError, match=message):
            check_task(BALL_IN_CUP, task)
    with pytest.raises(ValueError, match="a list of 3 numbers"):
        check_task(VECTOR, {"p": [0.1, 0.2]})
    with pytest.raises(ValueError, match="'p' = 2 is outside"):
        check_task(VECTOR, {"p": [0.1, 2.0, 0.3]})


def test_the_default_grid_of_ball_in_cup_is_its_nominal_range_in_centimetres():
    tasks = grid_tasks(BALL_IN_CUP, {}, 15)
    assert [t["length"] for t in tasks] == [round(0.30 + 0.01 * i, 6) for i in range(16)]


def test_a_grid_of_the_task_plane_is_every_combination_in_parameter_order():
    tasks = grid_tasks(PLANE, parse_grid(["height=0,0.5", "distance=1:2:0.5"]), 15)
    assert tasks == [{"distance": d, "height": h} for d in (1.0, 1.5, 2.0) for h in (0.0, 0.5)]
    assert list(tasks[0]) == ["distance", "height"]
    defaulted = grid_tasks(PLANE, {"height": [0.5]}, 4)  # distance: its nominal range
    assert [t["distance"] for t in defaulted] == [1.0, 1.25, 1.5, 1.75, 2.0]
    assert [t["height"] for t in grid_tasks(PLANE, {"distance": [1.0]}, 2)] == [0.0, 0.5, 1.0]


@pytest.mark.parametrize("definition, grid, message", [
    (PLANE, ["width=1,2"], "not a task parameter"),
    (VECTOR, [], "a vector"),
    ({"name": "free", "parameters": [{"name": "q"}]}, [], "no nominal range"),
    (PLANE, ["distance=0:3:0.01", "height=0:1:0.01"], "more than 1000"),
])
def test_bad_grids_are_refused(definition, grid, message):
    with pytest.raises(ValueError, match=message):
        grid_tasks(definition, parse_grid(grid), 15)


def test_parse_grid_refuses_malformed_options():
    for items, message in [(["distance"], "NAME=START:STOP:STEP"),
                           (["distance=1", "distance=2"], "given twice"),
                           (["distance=2:1:0.5"], "--grid distance")]:
        with pytest.raises(ValueError, match=message):
            parse_grid(items)


def test_task_text():
    assert task_text({"length": 0.37}) == "length = 0.37"
    assert task_text({"distance": 1.2, "height": 0.3}) == "distance = 1.2, height = 0.3"
