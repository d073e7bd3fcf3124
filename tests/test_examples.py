"""The examples run as a user runs them (``python examples/NAME.py``, a subprocess each), and
the README's core snippet runs as written."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"


def _run(name: str, *args: str, timeout: float = 120) -> str:
    done = subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True,
                          text=True, timeout=timeout, cwd=REPO)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    return done.stdout


def test_every_example_is_tested():
    source = Path(__file__).read_text()
    assert sorted(p.name for p in EXAMPLES.glob("*.py") if f'"{p.name}"' not in source) == []


def test_readme_core_snippet_runs_as_written(capsys):
    readme = (REPO / "README.md").read_text()
    match = re.search(r"The numerical core alone.*?```python\n(.*?)```", readme, re.S)
    assert match, "the README's core snippet moved: update this test"
    namespace: dict = {}
    exec(compile(match.group(1), "README.md", "exec"), namespace)
    assert len(capsys.readouterr().out.strip().strip("()").split(",")) == 2  # an order per dim
    assert namespace["w"].shape == (2, 55)
    assert namespace["trajectory"].pos.shape == (1001, 2)
    assert np.isfinite(namespace["trajectory"].acc).all()


@pytest.mark.slow  # a Python process
def test_core_alone():
    out = _run("core_alone.py")
    assert re.search(r"imitated: weights \(2, 55\), reproduction RMSE 0\.\d+ mm", out)
    assert re.search(r"K = 5: selected orders y = \d, z = \d", out)
    assert "predicted l = 0.45 m: 1001 steps" in out


@pytest.mark.slow
@pytest.mark.e2e  # a service in a subprocess (gpdmp.worker.local), talked to over HTTP
def test_http_client_on_its_own_local_service():
    out = _run("http_client.py")
    assert "created skill example-line" in out
    assert re.search(r"l = 0\.4 m: primitive 4 -> model v4", out)
    assert "model v4: K = 4" in out
    for method in ("model", "lwr", "gpr", "nearest"):
        assert re.search(rf"predict l = 0\.42 m, +{method}: extrapolation True", out)
    assert "predict length=long: 422 ['query', 'length']" in out


@pytest.mark.slow  # a Python process; PoWER on the dry-run robot (~46 rollouts, 1-3 s)
def test_robot_plugin_learns_on_its_dry_run_robot():
    out = _run("robot_plugin.py")
    assert "success False" in out  # the demonstration misses the task's height
    assert re.search(r"learned: converged True after \d+ rollouts", out)


def test_robot_plugin_is_a_plugin_the_worker_loads():
    """As `gpdmp-worker run --environment lab-lift=robot_plugin:plugin` loads it."""
    from gpdmp.worker.environment import parse_specs, plugin_for

    sys.path.insert(0, str(EXAMPLES))
    try:
        plugin = plugin_for("lab-lift", parse_specs(["lab-lift=robot_plugin:plugin"]))
        assert plugin.definition is not None and plugin.definition["name"] == "lab-lift"
        robot = plugin.make()
        start = plugin.demonstration()
        robot.check_config(start.config)
        with pytest.raises(ValueError, match="lab-lift task"):
            robot.check_task({"length": 0.3})
        rollouts = robot.evaluate(start.config, np.stack([start.weights] * 3), {"height": 0.1},
                                  seed=5, indices=np.array([0, 1, 1]))
        assert rollouts.returns.shape == (3,) and rollouts.returns[1] == rollouts.returns[2]
    finally:
        sys.path.remove(str(EXAMPLES))
        sys.modules.pop("robot_plugin", None)
