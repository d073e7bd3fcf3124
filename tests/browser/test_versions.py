"""The dashboard's versions and safety gate in a real browser: aliases beside the version
history, any old version opened in every panel and downloaded as JSON, a primitive downloaded,
and every prediction's verdict against the robot's limits as the API gives it."""

from __future__ import annotations

import json

import httpx

from tests.browser.test_dashboard import UI, wait_ready


def test_aliases_old_versions_downloads_and_the_safety_verdict(seeded, open_page, tmp_path):
    url, info = seeded
    put = httpx.put(f"{url}/skills/ball-in-cup/aliases/production", json={"version": 5})
    assert put.status_code == 201, put.text
    current = httpx.get(f"{url}/model").json()["version"]
    page, console = open_page(url + UI)
    wait_ready(page)
    assert "production → v5" in page.inner_text("#aliases-note")
    assert page.inner_text("#history tr[data-version='5'] td.aliases") == "production"

    # The safety verdict per method is the API's, at the page's task.
    length = float(page.input_value("#length-number"))
    api = httpx.get(f"{url}/predict", params={"length": length}).json()
    cell = page.locator("#prediction-summary tr[data-method=model] td").nth(5)
    assert cell.inner_text() == ("yes" if api["within_limits"] else f"NO: {api['violations'][0]}")
    peaks = page.inner_text("#prediction-summary tr[data-method=model] td.peaks")
    assert f"|v| {max(api['peaks']['velocity'].values()):.3g} m/s" in peaks

    page.get_by_role("button", name="open version 3").click()
    page.wait_for_selector("#pinned-note:not([hidden])")
    page.wait_for_function("""() => document.querySelector('#model-summary').textContent
        .startsWith('Version 3')""")
    page.wait_for_function("""() => {
        const row = document.querySelector('#prediction-summary tr[data-method=model]');
        return row && row.children[1].textContent === 'v3';
    }""")
    with page.expect_download() as caught:
        page.get_by_role("button", name="download version 3 as JSON").click()
    saved = tmp_path / "v3.json"
    caught.value.save_as(saved)
    assert json.loads(saved.read_text()) == httpx.get(f"{url}/model",
                                                      params={"version": 3}).json()
    with page.expect_download() as caught:
        name = f"download primitive {info['retracted_id']} as JSON"
        page.get_by_role("button", name=name).click()
    caught.value.save_as(saved)
    assert json.loads(saved.read_text())["retracted"] is True

    page.get_by_role("button", name="back to the current version").click()
    page.wait_for_selector("#pinned-note[hidden]", state="attached")
    page.wait_for_function(f"""() => document.querySelector('#model-summary').textContent
        .startsWith('Version {current}')""")
    assert console.errors == []
