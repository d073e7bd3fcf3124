"""The dashboard in a real browser against a real server: what it plots is what the API says."""

from __future__ import annotations

import itertools

import httpx
import pytest

UI = "/ui/"


def wait_ready(page) -> None:
    """The page loaded its skill and plotted the first predictions and stored trajectories."""
    page.wait_for_selector("body[data-ready=true]")
    page.wait_for_function("""() => {
        const d = gpdmp.plotData('pred-y');
        return d && d.labels.includes('model') && d.labels.some(l => l && l.startsWith('stored'));
    }""")


def series(page, plot: str, label: str):
    """The data array a plot shows for the series ``label`` (None if it has no such series)."""
    return page.evaluate("""([plot, label]) => {
        const d = gpdmp.plotData(plot);
        const i = d ? d.labels.indexOf(label) : -1;
        return i < 0 ? null : d.data[i];
    }""", [plot, label])


@pytest.fixture
def dashboard(seeded, open_page):
    """(server URL, page showing the seeded database at 1280x800 once ready, its console)."""
    url, _ = seeded
    page, console = open_page(url + UI)
    wait_ready(page)
    return url, page, console


def wait_plotted(page, plot: str, label: str, expected: list) -> None:
    """Until the plot shows ``expected`` for the series ``label``."""
    page.wait_for_function("""([plot, label, expected]) => {
        const d = gpdmp.plotData(plot);
        const i = d ? d.labels.indexOf(label) : -1;
        return i >= 0 && JSON.stringify(d.data[i]) === JSON.stringify(expected);
    }""", arg=[plot, label, expected])


def predicted(url: str, length: float, method: str) -> dict:
    return httpx.get(f"{url}/predict", params={"length": length, "method": method,
                                                "include": "trajectory"}).json()


def test_main_view_shows_primitives_orders_and_no_console_errors(seeded, open_page, screenshots):
    url, info = seeded
    page, console = open_page(url + UI)
    wait_ready(page)
    model = httpx.get(f"{url}/model").json()

    rows = page.locator("#primitives tbody tr")
    assert rows.count() == len(info["lengths"]) + 1
    cells = rows.locator("td:nth-child(2)")
    shown = sorted(float(cells.nth(i).inner_text()) for i in range(rows.count()))
    assert shown == sorted([*info["lengths"], info["retracted"]])
    retracted = page.locator(f"#primitives tr[data-id='{info['retracted_id']}']")
    assert "retracted" in (retracted.get_attribute("class") or "")
    assert "retracted: bad rollout" in retracted.inner_text()
    assert page.locator("#primitives tr.retracted").count() == 1

    expected = ", ".join(f"{d}: {p}" for d, p in model["orders"].items())
    assert page.locator("#model-orders").inner_text() == expected
    for dim in model["orders"]:  # every criterion's cost per order, relative to its minimum
        plotted = page.evaluate(f"gpdmp.plotData('criteria-{dim}')")
        assert plotted["labels"][1:] == list(model["table"])
        for criterion, costs in zip(model["table"], plotted["data"][1:], strict=True):
            values = [model["table"][criterion][dim][str(p)] for p in plotted["data"][0]]
            best = min(v for v in values if v is not None)
            assert costs == [None if v is None else v - best for v in values]
        # Its asinh axis has a tick per decade; the labels drawn never crowd each other.
        labelled = sorted(position for _, _, position in plotted["ticks"][1])
        assert len(labelled) >= 2
        assert min(b - a for a, b in itertools.pairwise(labelled)) >= 14
    history = page.evaluate("gpdmp.plotData('history')")
    assert history["data"][0] == list(range(1, model["version"] + 1))
    # Training range of the current version, marked on the task axis and next to the slider.
    lo, hi = model["task_bounds"]["length"]
    assert f"task bounds {lo:.3f}-{hi:.3f} m (v{model['version']})" in page.inner_text(
        "#ranges-note")

    assert page.evaluate("document.documentElement.scrollWidth") <= 1280
    # Every control has a name a screen reader and a keyboard user can find it by.
    unnamed = page.evaluate("""() => [...document.querySelectorAll('input, select, button')]
        .filter(e => !(e.labels?.length || e.getAttribute('aria-label')
                       || e.getAttribute('aria-labelledby') || e.textContent.trim()))
        .map(e => e.outerHTML)""")
    assert unnamed == []
    page.screenshot(path=str(screenshots / "dashboard.png"))
    assert console.errors == []


def test_slider_and_number_box_change_the_plotted_prediction(dashboard):
    url, page, console = dashboard
    start = float(page.input_value("#length-number"))
    before = series(page, "pred-y", "model")
    assert before == predicted(url, start, "model")["trajectory"]["y"]

    page.focus("#length-range")  # keyboard: 20 steps of 1 mm
    for _ in range(20):
        page.keyboard.press("ArrowRight")
    moved = round(start + 0.020, 3)
    assert float(page.input_value("#length-number")) == moved
    expected = predicted(url, moved, "model")["trajectory"]
    assert expected["y"] != before
    wait_plotted(page, "pred-y", "model", expected["y"])
    assert series(page, "pred-yz", "model") == [expected["y"], expected["z"]]

    # Debounced: a burst of 50 slider moves (one script, no gaps) costs one round of requests,
    # one per method, not one per move.
    requests = []
    page.on("request", lambda r: requests.append(r.url) if "/predict" in r.url else None)
    page.evaluate("""() => {
        const range = document.querySelector('#length-range');
        for (let i = 0; i < 50; i++) {
            range.value = String(Number(range.value) - 0.001);
            range.dispatchEvent(new Event('input', {bubbles: true}));
        }
    }""")
    back = round(moved - 0.050, 3)
    assert float(page.input_value("#length-number")) == back
    wait_plotted(page, "pred-y", "model", predicted(url, back, "model")["trajectory"]["y"])
    page.wait_for_timeout(500)  # a late second round would show up here
    assert len(requests) == 4, requests
    assert all(f"length={back}" in u for u in requests), requests

    page.fill("#length-number", "0.5")  # outside the task bounds: extrapolation flagged
    page.press("#length-number", "Enter")
    page.wait_for_selector("#extrapolation-flag")
    page.wait_for_function("""() => {
        const row = document.querySelector("#prediction-summary tr[data-method=model]");
        return row && row.querySelector("td.flag");
    }""")
    assert page.input_value("#length-range") == "0.5"
    wait_plotted(page, "pred-z", "model", predicted(url, 0.5, "model")["trajectory"]["z"])
    assert console.errors == []


def test_switching_method_changes_the_plotted_prediction(dashboard):
    url, page, console = dashboard
    length = float(page.input_value("#length-number"))
    model_y = series(page, "pred-y", "model")
    for method in ("model", "gpr", "nearest"):
        page.get_by_role("checkbox", name={"model": "global model"}.get(method, method)).uncheck()
    page.wait_for_function("""() => {
        const labels = gpdmp.plotData('pred-y').labels;
        return !labels.includes('model') && labels.includes('lwr');
    }""")
    lwr_y = series(page, "pred-y", "lwr")
    assert lwr_y == predicted(url, length, "lwr")["trajectory"]["y"]
    assert lwr_y != model_y
    assert page.locator("#prediction-summary tbody tr").count() == 1
    assert console.errors == []


def test_validity_evaluations_show_as_bars_along_the_task_axis(seeded, open_page):
    url, _ = seeded
    version = httpx.get(f"{url}/model").json()["version"]
    # 0.40: not run (its prediction outside the robot's limits): not valid, drawn at 0
    results = [{"task": {"length": 0.36}, "trials": 10, "successes": 10},
               {"task": {"length": 0.38}, "trials": 10, "successes": 4},
               {"task": {"length": 0.40}, "trials": 0, "successes": 0, "unsafe": "too fast"}]
    answer = httpx.post(f"{url}/model/validity", json={
        "version": version, "method": "model", "seed": 2**40 + 2000, "results": results})
    assert answer.status_code == 201, answer.text
    page, console = open_page(url + UI)
    wait_ready(page)
    page.wait_for_function("() => gpdmp.plotData('validity')?.data[0].length === 3")
    plotted = page.evaluate("gpdmp.plotData('validity')")
    assert plotted["labels"][1:] == ["valid", "not valid"]
    assert plotted["data"] == [[0.36, 0.38, 0.40], [1.0, None, None], [None, 0.4, 0.0]]
    assert "valid (every trial succeeded) at 0.360" in page.inner_text("#validity-note")
    overview = page.evaluate("gpdmp.plotData('validity-versions')")  # (task, version) dots
    assert overview["data"][1:] == [[[0.36], [version]], [[0.38, 0.40], [version, version]]]
    # Its version axis labels the versions shown, not round numbers around them.
    assert [label for _, label, _ in overview["ticks"][1]] == [f"v{version}"]
    assert console.errors == []


def test_token_prompt_appears_and_the_token_stays_out_of_urls(live_server, seed_database,
                                                              open_page):
    token = "s3cret-token"
    url = live_server(api_token=token)
    seed_database(url, token)
    urls = []
    page, console = open_page(url + UI)
    page.on("request", lambda r: urls.append(r.url))
    dialog = page.locator("#token-dialog")
    dialog.wait_for(state="visible")
    page.get_by_role("textbox", name="Token").fill("wrong")
    page.keyboard.press("Enter")
    page.wait_for_selector("#token-message:has-text('refused')")
    page.get_by_role("textbox", name="Token").fill(token)
    page.get_by_role("button", name="Use token").click()
    wait_ready(page)
    assert not dialog.is_visible()
    assert page.locator("#primitives tbody tr").count() == 6
    assert page.evaluate("sessionStorage.getItem('gpdmp-api-token')") == token
    # Only the unauthenticated requests failed (the browser logs each 401 as an error).
    assert console.errors and all("401" in e for e in console.errors), console.errors
    page.reload()  # kept for the tab: no second prompt
    wait_ready(page)
    assert not dialog.is_visible()
    assert not [u for u in urls if token in u]
    # The bootstrap token: scope admin, every action offered.
    assert page.inner_text("#identity") == "token GPDMP_API_TOKEN \u00b7 scope admin"
    assert page.locator("#job-form button[type=submit]").is_enabled()


def test_a_read_token_sees_everything_and_may_change_nothing(live_server, seed_database,
                                                             open_page, tmp_path):
    """A read-scoped token (gpdmp-service token create --scope read): the page shows its name
    and scope, disables the job form and offers no cancel; /docs shows Authorize (the bearer
    scheme) and, like the dashboard, loads under its Content-Security-Policy without errors."""
    from gpdmp.service import tokens
    from gpdmp.service.db import make_engine, write_session

    admin = "s3cret-token"
    url = live_server(api_token=admin)  # its database: live0.sqlite3 (tests/conftest.py)
    seed_database(url, admin)
    engine = make_engine(f"sqlite:///{tmp_path / 'live0.sqlite3'}")
    try:
        with write_session(engine) as session:
            reader = tokens.create(session, "viewer", "read")
    finally:
        engine.dispose()
    queued = httpx.post(f"{url}/jobs", json={"task": {"length": 0.4}, "init": "demonstration"},
                        headers={"Authorization": f"Bearer {admin}"})
    assert queued.status_code == 202, queued.text
    page, console = open_page(url + UI)
    page.get_by_role("textbox", name="Token").fill(reader)
    page.get_by_role("button", name="Use token").click()
    wait_ready(page)
    page.wait_for_selector("body[data-scope=read]")
    assert page.inner_text("#identity") == "token viewer \u00b7 scope read"
    assert page.locator("#primitives tbody tr").count() == 6  # reads work
    job = page.locator(f"#jobs tr[data-job-id='{queued.json()['id']}']")
    job.wait_for()
    assert job.get_attribute("data-status") == "queued"
    assert job.locator("button.cancel").count() == 0  # no cancel for a read token
    assert page.locator("#job-form button[type=submit]").is_disabled()
    assert "needs scope write" in page.inner_text("#job-form-status")
    assert all("401" in e for e in console.errors), console.errors  # only the first requests

    docs, docs_console = open_page(url + "/docs")
    docs.wait_for_selector(".swagger-ui .info .title")
    docs.get_by_role("button", name="Authorize").first.click()
    docs.wait_for_selector(".auth-container input")  # the bearer scheme's token box
    assert docs_console.errors == []  # no Content-Security-Policy violation either


def test_narrow_screen_keeps_every_panel_inside_the_viewport(seeded, open_page):
    url, _ = seeded
    page, console = open_page(url + UI, width=390, height=844)
    wait_ready(page)
    assert page.evaluate("document.documentElement.scrollWidth") <= 390
    # Wide tables scroll inside their own box, and show it: a table cut off at the right has
    # the shadow of .table-wrap there (an overlay scrollbar is hidden until touched).
    for selector in ("#length-range", "#length-number", "#plot-pred-y", "#task-panel .table-wrap",
                     "#model-panel .table-wrap", "#history-panel .table-wrap"):
        box = page.locator(selector).bounding_box()
        assert box["x"] >= 0 and box["x"] + box["width"] <= 390, selector
    wraps = page.evaluate("""() => [...document.querySelectorAll('.table-wrap')]
        .filter(w => w.offsetParent !== null)
        .map(w => [w.scrollWidth > w.clientWidth, getComputedStyle(w).overflowX,
                   getComputedStyle(w).backgroundImage.split('radial-gradient').length - 1])""")
    assert any(cut for cut, _, _ in wraps)  # the primitives' table at least
    assert all(overflow == "auto" and shadows == 2 for cut, overflow, shadows in wraps if cut)
    assert console.errors == []


def test_docs_page_renders_offline_from_local_assets(seeded, open_page):
    url, _ = seeded
    page, console = open_page("about:blank")
    requested = []
    page.on("request", lambda r: requested.append(r.url))
    page.goto(url + "/docs")
    page.wait_for_selector(".swagger-ui .info .title")
    assert "gpdmp primitive database" in page.inner_text(".swagger-ui .info .title")
    assert page.locator(".opblock-summary-path[data-path='/model/validity']").count() >= 1
    assert requested and all(u.startswith(url) for u in requested), requested
    assert console.errors == []


def test_empty_database_loads_without_errors(live_server, open_page):
    url = live_server()
    page, console = open_page(url + UI)
    page.wait_for_selector("body[data-ready=true]")
    assert "no model version yet" in page.inner_text("#prediction-summary")
    assert "No model version yet" in page.inner_text("#model-summary")
    assert page.locator("#primitives tbody tr").count() == 0
    assert console.errors == []
