"""The dashboard for skills other than ball-in-cup, created over HTTP as a user would: one with a
two-component task (the prediction panel gets an input per parameter, the primitives and the
validity results a task plane) and one with three DMP axes. What the page shows is what the API
says; nothing of ball-in-cup (``length``, ``y``, ``z``) is assumed."""

from __future__ import annotations

import httpx
import numpy as np
import pytest

N = 8  # kernels: small synthetic skills
TOSS = {
    "name": "toss", "description": "a ball into a basket at (distance, height), synthetic",
    "parameters": [
        {"name": "distance", "unit": "m", "nominal": [1.2, 1.8], "limits": [1.0, 2.0]},
        {"name": "height", "unit": "m", "nominal": [0.1, 0.4], "limits": [0.0, 0.5]}],
    "dmp": {"dims": ["y", "z"], "n_kernels": N, "duration": 1.0, "dt": 0.01,
            "start": [0.0, 0.0], "goal": [0.5, 0.2]},
    "selection": {"max_order": 2},
}
REACH3 = {
    "name": "reach3", "description": "a reach in three axes",
    "parameters": [{"name": "spread", "unit": "rad", "limits": [0.1, 0.9]}],
    "dmp": {"dims": ["x", "y", "z"], "n_kernels": N, "duration": 1.0, "dt": 0.01,
            "start": [0.0, 0.0, 0.0], "goal": [0.3, 0.1, 0.2]},
}
DISTANCES, HEIGHTS = (1.1, 1.5, 1.9), (0.05, 0.25, 0.45)
SPREADS = (0.2, 0.4, 0.6, 0.8)
RETRACTED = (1.5, 0.45)


def _weights(dims: list[str], *task: float) -> dict[str, list[float]]:
    """Smooth in the task (a different blend of two shapes per dimension, quadratic in the first
    task value), plus a little noise seeded by the task, as learned weights have."""
    s = np.linspace(0.0, 1.0, N)
    rng = np.random.default_rng([round(1000 * t) for t in task])
    scale = 1 + sum((j + 1) * 0.5 * t for j, t in enumerate(task)) + 0.3 * task[0] ** 2
    return {d: (20 * np.sin(np.pi * s) * scale + 5 * k * np.cos(np.pi * s) * task[0]
                + rng.normal(scale=0.05, size=N)).tolist() for k, d in enumerate(dims)}


@pytest.fixture(scope="module")
def skills(serve, tmp_path_factory):
    """A server holding TOSS (synthetic, shaped like the built-in throw: 9 primitives on a
    grid, one retracted; a validity evaluation) and REACH3 (4 primitives) -> (URL, TOSS's
    stored primitives)."""
    path = tmp_path_factory.mktemp("skills") / "gpdmp.sqlite3"
    with serve(f"sqlite:///{path}") as url, httpx.Client(base_url=url, timeout=30) as http:
        for definition in (TOSS, REACH3):
            assert http.post("/skills", json=definition).status_code == 201
        for distance in DISTANCES:
            for height in HEIGHTS:
                answer = http.post("/primitives", json={
                    "skill": "toss", "task": {"distance": distance, "height": height},
                    "weights": _weights(["y", "z"], distance, height), "source": "learned",
                    "reward": 0.9})
                assert answer.status_code == 201, answer.text
                if (distance, height) == RETRACTED:
                    retracted = answer.json()["primitive"]["id"]
        assert http.delete(f"/primitives/{retracted}").status_code == 200
        for spread in SPREADS:
            answer = http.post("/primitives", json={
                "skill": "reach3", "task": {"spread": spread},
                "weights": _weights(["x", "y", "z"], spread)})
            assert answer.status_code == 201, answer.text
        version = http.get("/model", params={"skill": "toss"}).json()["version"]
        answer = http.post("/model/validity", json={
            "skill": "toss", "version": version, "method": "model", "seed": 2**40,
            "results": [{"task": {"distance": 1.3, "height": 0.2}, "trials": 5, "successes": 5},
                        {"task": {"distance": 1.7, "height": 0.3}, "trials": 5, "successes": 2}]})
        assert answer.status_code == 201, answer.text
        stored = http.get("/primitives", params={"skill": "toss", "include_retracted": True,
                                                 "limit": 500}).json()["items"]
        yield url, stored


def series(page, plot: str, label: str):
    """The data array a plot shows for the series ``label`` (None if it has no such series)."""
    return page.evaluate("""([plot, label]) => {
        const d = gpdmp.plotData(plot);
        const i = d ? d.labels.indexOf(label) : -1;
        return i < 0 ? null : d.data[i];
    }""", [plot, label])


def wait_plotted(page, plot: str, label: str, expected: list) -> None:
    page.wait_for_function("""([plot, label, expected]) => {
        const d = gpdmp.plotData(plot);
        const i = d ? d.labels.indexOf(label) : -1;
        return i >= 0 && JSON.stringify(d.data[i]) === JSON.stringify(expected);
    }""", arg=[plot, label, expected])


def _open(open_page, url: str, skill: str):
    page, console = open_page(f"{url}/ui/?skill={skill}")
    page.wait_for_selector(f"body[data-ready=true][data-skill='{skill}']")
    page.wait_for_function("() => gpdmp.plotData('pred-y')?.labels.includes('model')")
    return page, console


def _predicted(url: str, skill: str, **task) -> dict:
    return httpx.get(f"{url}/predict", params={"skill": skill, "method": "model",
                                                "include": "trajectory", **task}).json()


def test_a_two_parameter_task_has_an_input_per_parameter_and_a_task_plane(skills, open_page,
                                                                          screenshots):
    url, stored = skills
    page, console = _open(open_page, url, "toss")
    # One slider and one number box per task parameter, bounded by its limits.
    for name, (lo, hi) in (("distance", (1.0, 2.0)), ("height", (0.0, 0.5))):
        for kind in ("range", "number"):
            box = page.locator(f"#{name}-{kind}")
            assert (float(box.get_attribute("min")), float(box.get_attribute("max"))) == (lo, hi)
    assert page.locator("#length-range").count() == 0
    distance = float(page.input_value("#distance-number"))
    assert distance == 1.5 and float(page.input_value("#height-number")) == 0.25  # nominal mid

    requests = []
    page.on("request", lambda r: requests.append(r.url) if "/predict" in r.url else None)
    page.fill("#height-number", "0.4")
    page.press("#height-number", "Enter")
    expected = _predicted(url, "toss", distance=distance, height=0.4)["trajectory"]
    wait_plotted(page, "pred-y", "model", expected["y"])
    assert series(page, "pred-yz", "model") == [expected["y"], expected["z"]]
    assert any("distance=1.5" in u and "height=0.4" in u for u in requests), requests

    # The table has a column per parameter; the plane shows every primitive where it is.
    heads = page.locator("#primitives thead th").all_inner_texts()
    assert heads[:3] == ["id", "distance (m)", "height (m)"]
    assert page.locator("#primitives tbody tr").count() == len(stored) == 9
    plane = page.evaluate("gpdmp.plotData('task-plane')")
    assert plane["labels"][1:] == ["stored", "retracted", "prediction"]
    kept = [p for p in stored if not p["retracted"]]
    assert sorted(zip(*plane["data"][1], strict=True)) == sorted(
        (p["task"]["distance"], p["task"]["height"]) for p in kept)
    assert plane["data"][2] == [[RETRACTED[0]], [RETRACTED[1]]]
    assert plane["data"][3] == [[distance], [0.4]]  # the prediction's task

    # Along another parameter: the task-axis plot follows the chosen one.
    page.select_option("#task-axis", label="height (m)")
    page.wait_for_function("() => gpdmp.plotData('task').labels[0] === 'height (m)'")
    assert page.evaluate("gpdmp.plotData('task').data[0]") == sorted(
        p["task"]["height"] for p in stored)

    # Validity: where the version was tested, in the task plane.
    page.wait_for_function("() => gpdmp.plotData('validity-plane')?.data[1][0].length === 1")
    validity = page.evaluate("gpdmp.plotData('validity-plane')")
    assert validity["data"][1:] == [[[1.3], [0.2]], [[1.7], [0.3]]]
    # The heat map under the dots: a cell per task, its value successes / trials, as wide as the
    # grid's spacing (0.4 m and 0.1 m here).
    assert [(c["x"], c["y"], c["value"]) for c in validity["cells"]] == [(1.3, 0.2, 1.0),
                                                                         (1.7, 0.3, 0.4)]
    assert validity["cells"][0]["w"] == pytest.approx(0.4)
    assert validity["cells"][0]["h"] == pytest.approx(0.1)
    assert "valid (every trial succeeded) at (1.300, 0.200)" in page.inner_text(
        "#validity-note")

    # A job asks for both parameters.
    page.fill("#job-distance", "1.25")
    page.fill("#job-height", "0.35")
    page.select_option("#job-init", "demonstration")
    page.get_by_role("button", name="Queue job").click()
    page.wait_for_selector("#job-form-status:has-text('queued job')")
    job_id = int(page.inner_text("#job-form-status").split()[-1])
    job = httpx.get(f"{url}/jobs/{job_id}").json()
    assert job["skill"] == "toss" and job["task"] == {"distance": 1.25, "height": 0.35}
    page.wait_for_selector(f"#jobs tr[data-job-id='{job_id}'] button.cancel")
    httpx.post(f"{url}/jobs/{job_id}/cancel")
    # Ended (the service set finished_at): no cancel button any more.
    page.wait_for_selector(f"#jobs tr[data-job-id='{job_id}'][data-status='cancelled']")
    assert page.locator(f"#jobs tr[data-job-id='{job_id}'] button.cancel").count() == 0

    assert page.evaluate("document.documentElement.scrollWidth") <= 1280
    page.screenshot(path=str(screenshots / "task-plane.png"), full_page=True)
    assert console.errors == []


def test_three_axes_get_a_plot_each_and_the_path_of_the_first_two(skills, open_page):
    url, _ = skills
    page, console = _open(open_page, url, "reach3")
    assert page.locator("#axis-controls").is_hidden()  # one task parameter: nothing to choose
    assert page.locator("#plot-task-plane").is_hidden()
    spread = float(page.input_value("#spread-number"))
    expected = _predicted(url, "reach3", spread=spread)["trajectory"]
    for dim in ("x", "y", "z"):
        wait_plotted(page, f"pred-{dim}", "model", expected[dim])
    assert series(page, "pred-xy", "model") == [expected["x"], expected["y"]]
    assert page.locator("#prediction-plots .plot").count() == 4
    model = httpx.get(f"{url}/model", params={"skill": "reach3"}).json()
    assert page.locator("#model-orders").inner_text() == ", ".join(
        f"{d}: {p}" for d, p in model["orders"].items())
    for dim in ("x", "y", "z"):
        assert page.evaluate(f"gpdmp.plotData('criteria-{dim}')") is not None

    # Switching to ball-in-cup (no primitives here) leaves no plot of reach3's x behind.
    page.select_option("#skill", "ball-in-cup")
    page.wait_for_selector("body[data-skill='ball-in-cup']")
    assert page.locator("#length-range").count() == 1 and page.locator("#spread-range").count() == 0
    assert page.evaluate("gpdmp.plotData('pred-x')") is None
    assert console.errors == []


def test_methods_and_job_options_come_from_the_openapi_document(skills, open_page):
    url, _ = skills
    page, console = _open(open_page, url, "toss")
    document = httpx.get(f"{url}/openapi.json").json()
    method = next(p for p in document["paths"]["/predict"]["get"]["parameters"]
                  if p["name"] == "method")
    methods = method["schema"]["enum"]
    boxes = page.locator("#methods input[name=method]")
    assert [boxes.nth(i).get_attribute("value") for i in range(boxes.count())] == methods
    options = page.locator("#job-method option")
    assert [options.nth(i).get_attribute("value") for i in range(options.count())] == methods
    inits = document["components"]["schemas"]["JobCreate"]["properties"]["init"]["enum"]
    options = page.locator("#job-init option")
    assert [options.nth(i).get_attribute("value") for i in range(options.count())] == inits
    # Every method is plotted, the default one (the global model) drawn last, on top.
    labels = page.evaluate("gpdmp.plotData('pred-y').labels")
    drawn = [label for label in labels if label in methods]
    assert sorted(drawn) == sorted(methods) and drawn[-1] == method["schema"]["default"]
    assert console.errors == []
