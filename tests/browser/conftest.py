"""Browser tests: headless Chromium (Debian's package) driven by Playwright, against a real
uvicorn on a temporary SQLite file seeded over HTTP.

Without a startable Chromium the tests skip locally but FAIL in CI (``CI=true``): `.ci/run`
installs the package, so a missing browser there is a broken setup, not a reason to pass.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

CHROMIUM = os.environ.get("GPDMP_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
REPO = Path(__file__).resolve().parents[2]
SCREENSHOTS = REPO / "out" / "browser"
# The seeded database: string lengths (m) of stored primitives; one more is retracted.
LENGTHS = (0.33, 0.34, 0.37, 0.40, 0.43)
RETRACTED = 0.35


def _unavailable(reason: str):
    if IN_CI:
        pytest.fail(f"browser tests cannot run in CI: {reason} (.ci/run installs chromium)")
    pytest.skip(f"browser tests need Chromium: {reason}")


# Module scope, not session: Playwright's sync API keeps an asyncio loop running in the main
# thread while it is open, and later tests that call asyncio.run (tests/service/test_load.py)
# would find it there.
@pytest.fixture(scope="module")
def browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        _unavailable(f"playwright is not installed ({exc}); pip install -e '.[test]'")
    if not Path(CHROMIUM).exists():
        _unavailable(f"{CHROMIUM} does not exist; apt-get install chromium")
    with sync_playwright() as playwright:
        try:
            chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        except Exception as exc:  # any launch failure means "no browser"
            _unavailable(f"{CHROMIUM} did not start: {exc}")
        yield chromium
        chromium.close()


class Console:
    """Console errors and uncaught exceptions of a page, as they arrive."""

    def __init__(self, page) -> None:
        self.errors: list[str] = []
        page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: self.errors.append(f"uncaught: {e}"))


@pytest.fixture
def open_page(browser):
    """``open_page(url, width=1280, height=800)`` -> (page, console); the context is closed
    after the test."""
    contexts = []

    def open_(url: str, width: int = 1280, height: int = 800):
        context = browser.new_context(viewport={"width": width, "height": height})
        contexts.append(context)
        page = context.new_page()
        page.set_default_timeout(15_000)
        console = Console(page)
        page.goto(url)
        return page, console

    yield open_
    for context in contexts:
        context.close()


def seed_weights(base: np.ndarray, length: float) -> dict[str, list[float]]:
    """A plausible database without learning: the imitated demonstration's weights [2, N],
    scaled and tilted smoothly with the string length (m), quadratically in y, linearly in z."""
    s = np.linspace(-1.0, 1.0, base.shape[1])
    dl = length - 0.37
    y = base[0] * (1.0 + 1.5 * dl + 20.0 * dl**2) + 2e4 * dl * s
    z = base[1] * (1.0 - 1.0 * dl)
    return {"y": y.tolist(), "z": z.tolist()}


def seed(url: str, token: str | None = None) -> dict:
    """Store LENGTHS and RETRACTED (then retract it) over HTTP -> what was stored."""
    from gpdmp.environments.ball_in_cup.demonstration import imitate_demonstration

    base = imitate_demonstration().weights
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    with httpx.Client(base_url=url, headers=headers, timeout=30) as http:
        for i, length in enumerate((*LENGTHS, RETRACTED)):
            body = {"task": {"length": length}, "weights": seed_weights(base, length),
                    "source": "learned", "reward": round(0.90 + 0.01 * i, 3), "rollouts": 20 + i}
            response = http.post("/primitives", json=body)
            assert response.status_code == 201, response.text
            retracted_id = response.json()["primitive"]["id"]
        response = http.delete(f"/primitives/{retracted_id}", params={"reason": "bad rollout"})
        assert response.status_code == 200, response.text
    return {"retracted_id": retracted_id, "lengths": LENGTHS, "retracted": RETRACTED}


@pytest.fixture(scope="module")
def seeded(serve, tmp_path_factory) -> Iterator[tuple[str, dict]]:
    """(URL, seed info) of a server on a fresh SQLite file holding the seeded primitives."""
    path = tmp_path_factory.mktemp("browser") / "gpdmp.sqlite3"
    with serve(f"sqlite:///{path}") as url:
        yield url, seed(url)


@pytest.fixture(scope="session")
def seed_database():
    """`seed` for tests that start their own server (e.g. with a token)."""
    return seed


@pytest.fixture(scope="session")
def screenshots() -> Path:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    return SCREENSHOTS
