"""The jobs panel against the job queue and a real worker process: a job queued from the page
shows its progress and ends done, its primitive appears with a link to it; a queued job is
cancelled from the page. The worker is ``gpdmp-worker run --service URL --once``.
"""

from __future__ import annotations

import httpx
import pytest

from gpdmp.worker.local import start_worker

DONE_TIMEOUT_MS = 120_000  # a short PoWER run from the demonstration, worker start included


def _queue(page, length: str, init: str, max_rollouts: str = "150") -> int:
    """Fill and submit the page's job form -> the new job's id (from the page's answer)."""
    page.fill("#job-length", length)
    page.select_option("#job-init", init)
    page.fill("#job-seed", "0")
    page.fill("#job-max-rollouts", max_rollouts)
    page.get_by_role("button", name="Queue job").click()  # the status says "queueing..." now
    page.wait_for_selector("#job-form-status:has-text('queued job')")
    job_id = int(page.inner_text("#job-form-status").split()[-1])
    page.wait_for_selector(f"#jobs tr[data-job-id='{job_id}']")
    return job_id


def test_job_from_the_page_is_cancelled_or_runs_to_done(live_server, open_page, tmp_path):
    url = live_server()
    page, console = open_page(url + "/ui/")
    page.wait_for_selector("body[data-ready=true]")
    assert page.locator("#jobs-panel").is_visible()

    cancelled = _queue(page, "0.40", "demonstration")
    row = page.locator(f"#jobs tr[data-job-id='{cancelled}']")
    assert row.get_attribute("data-status") == "queued"
    page.get_by_role("button", name=f"cancel job {cancelled}").click()
    page.wait_for_selector(f"#jobs tr[data-job-id='{cancelled}'][data-status='cancelled']")
    assert httpx.get(f"{url}/jobs/{cancelled}").json()["status"] == "cancelled"

    job_id = _queue(page, "0.37", "demonstration")
    worker = start_worker(url, "browser-worker", tmp_path / "worker.log", "--once")
    try:
        page.wait_for_selector(f"#jobs tr[data-job-id='{job_id}'][data-status='done']",
                               timeout=DONE_TIMEOUT_MS)
        assert worker.wait(timeout=30) == 0
    finally:
        if worker.poll() is None:
            worker.kill()
            worker.wait()
    # As the page gets it: the queue's list (which may thin long learning curves).
    job = next(j for j in httpx.get(f"{url}/jobs").json()["items"] if j["id"] == job_id)
    row = page.locator(f"#jobs tr[data-job-id='{job_id}']")
    # Rollouts against the job's cap.
    assert row.locator("td.rollouts").inner_text() == f"{job['progress']['rollouts']} / 150"
    assert int(row.locator("td.rollouts .count").inner_text()) == job["progress"]["rollouts"] > 0
    assert float(row.locator("td.best").inner_text()) == pytest.approx(
        job["progress"]["best"], abs=5e-4)
    page.get_by_role("button", name=f"learning curve of job {job_id}").click()
    curve = page.evaluate("gpdmp.plotData('job-curve')")
    assert curve["data"][0] == [c["rollout"] for c in job["progress"]["curve"]]
    assert curve["data"][2] == [c["best"] for c in job["progress"]["curve"]]
    # The stored primitive shows up (the page follows the model version) linked to its job.
    page.wait_for_selector(f"#primitives a[data-job='{job_id}']")
    assert page.locator("#primitives tbody tr").count() == 1

    # A newer job that failed at once, with a long error: no learning curve of its own.
    failed = httpx.post(f"{url}/jobs", json={"task": {"length": 0.41},
                                             "init": "demonstration"}).json()["id"]
    lease = httpx.post(f"{url}/jobs/claim", json={"worker": "a-browser-test"}).json()
    httpx.post(f"{url}/jobs/{failed}/fail", json={
        "lease_token": lease["lease_token"], "retryable": False,
        "error": "RuntimeError: the robot's arm controller is not responding " * 3,
    }).raise_for_status()
    page.reload()
    page.wait_for_selector(f"#jobs tr[data-job-id='{failed}'][data-status='failed']")
    # At 1280 px the whole table fits, its actions included (the error is cut, with a title).
    table, wrap = page.evaluate("""() => [document.querySelector('#jobs').scrollWidth,
        document.querySelector('#jobs').parentElement.clientWidth]""")
    assert table <= wrap
    assert page.locator(f"#jobs tr[data-job-id='{job_id}'] td.actions button").is_visible()
    # With no job chosen, the curve is the newest job's that has one: the done job's.
    curve = page.evaluate("gpdmp.plotData('job-curve')")
    assert curve["data"][0] == [c["rollout"] for c in job["progress"]["curve"]]
    assert console.errors == [], (tmp_path / "worker.log").read_text()
