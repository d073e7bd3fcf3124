"""The campaign panel against a campaign driven through the API by hand (the workers' own
endpoints, no worker process): the chosen tasks at their step numbers, the coverage after each
step, the rollouts per step by kind (stacked), a table row per step with its reason."""

from __future__ import annotations

import httpx

from gpdmp import streams
from tests.browser.conftest import seed_weights


def _drive(url: str) -> dict:
    """A fixed campaign: learn 0.37 (done), validate v1 (valid up to 0.37), learn 0.36
    (queued) -> the campaign."""
    from gpdmp.environments.ball_in_cup.demonstration import imitate_demonstration

    base = imitate_demonstration().weights
    with httpx.Client(base_url=url, timeout=30) as http:
        campaign = http.post("/campaigns", json={
            "range": {"length": [0.36, 0.38]}, "plan": "fixed", "trials": 4,
            "tasks": [{"length": 0.37}, {"length": 0.36}]}).json()
        lease = http.post("/jobs/claim", json={"worker": "hand", "kinds": ["learn"]}).json()
        http.post(f"/jobs/{lease['job']['id']}/complete", json={
            "lease_token": lease["lease_token"], "weights": seed_weights(base, 0.37),
            "progress": {"rollouts": 30, "check_rollouts": 12}}).raise_for_status()
        lease = http.post("/jobs/claim", json={"worker": "hand", "kinds": ["validate"]}).json()
        params = lease["job"]["params"]
        http.post("/model/validity", json={
            "version": params["version"], "method": params["method"],
            "seed": streams.stream(streams.Purpose.HELDOUT, 0), "job_id": lease["job"]["id"],
            "lease_token": lease["lease_token"],
            "results": [{"task": t, "trials": 4, "successes": 4 if t["length"] <= 0.37 else 1}
                        for t in params["tasks"]]}).raise_for_status()
        return http.get(f"/campaigns/{campaign['id']}").json()


def test_campaign_panel_shows_steps_coverage_and_rollouts(live_server, open_page):
    url = live_server()
    campaign = _drive(url)
    assert [s["kind"] for s in campaign["steps"]] == ["learn", "validate", "learn"]
    page, console = open_page(url + "/ui/")
    page.wait_for_selector("body[data-ready=true]")
    assert page.locator("#campaigns-panel").is_visible()
    page.wait_for_selector("#campaign-steps tbody tr:nth-child(3)")
    tasks = page.evaluate("window.gpdmp.plotData('campaign-tasks')")
    assert tasks["data"][1] == [[0.37, 0.36], [1, 3]]  # learned tasks at their step numbers
    coverage = campaign["coverage"]["length"]
    cells = tasks["cells"]
    assert [c["y"] for c in cells] == [2]  # after the validation (none before; 3 is queued)
    assert abs(cells[0]["x"] - sum(coverage) / 2) < 1e-9
    assert abs(cells[0]["w"] - (coverage[1] - coverage[0])) < 1e-9
    rollouts = page.evaluate("window.gpdmp.plotData('campaign-rollouts')")
    validation = 16 * 4  # the planner's 16 candidates, 4 trials each
    assert rollouts["data"][0] == [1, 2, 3]
    assert rollouts["data"][1] == [42, validation, 0]  # stacked: every kind
    assert rollouts["data"][2] == [12, validation, 0]  # stop tests and validation
    assert rollouts["data"][3] == [0, validation, 0]   # validation
    assert "fixed plan task 2 of 2" in page.inner_text("#campaign-steps tbody tr:nth-child(3)")
    assert "running" in page.inner_text("#campaign-note")
    assert console.errors == []
