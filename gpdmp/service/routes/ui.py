"""The dashboard (/ui, static files) and the API docs page (/docs) with locally served assets.

Both are plain files: the page holds no data and reads everything through the public JSON API
with the user's token, so they stay readable without a token (like /openapi.json). Swagger UI's
script and style are vendored (service/static/vendor) because FastAPI's default /docs loads them
from a CDN and renders an empty page offline; the page starts it from static/docs.js, not an
inline script, so its Content-Security-Policy needs no 'unsafe-inline' (gpdmp.service.headers).
"""

from __future__ import annotations

from html import escape
from importlib.resources import files
from pathlib import Path

from fastapi import APIRouter, FastAPI
from fastapi.responses import HTMLResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles

STATIC_DIR = Path(str(files("gpdmp.service") / "static"))
UI_PATH = "/ui"
DOCS_PATH = "/docs"
_SWAGGER = f"{UI_PATH}/vendor/swagger-ui"

router = APIRouter(include_in_schema=False)


@router.get("/")
@router.get(UI_PATH)
def to_dashboard() -> RedirectResponse:
    return RedirectResponse(f"{UI_PATH}/")


def docs_page(openapi_url: str, title: str) -> HTMLResponse:
    return HTMLResponse(f"""<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{escape(title)} - API docs</title>
<link rel="stylesheet" href="{_SWAGGER}/swagger-ui.css">
<link rel="icon" href="{_SWAGGER}/favicon-32x32.png">
</head>
<body data-openapi="{escape(openapi_url)}">
<div id="swagger-ui"></div>
<script src="{_SWAGGER}/swagger-ui-bundle.js"></script>
<script src="{UI_PATH}/docs.js"></script>
</body>
</html>
""")


def install(app: FastAPI) -> set[str]:
    """Add the docs page, the redirects and the static files to ``app``; return their paths,
    each exact, for the token middleware to leave open."""

    @app.get(DOCS_PATH, include_in_schema=False)
    def _docs() -> HTMLResponse:
        return docs_page(app.openapi_url or "/openapi.json", app.title)

    app.include_router(router)
    app.mount(UI_PATH, StaticFiles(directory=STATIC_DIR, html=True), name="ui")
    files = {f"{UI_PATH}/{p.relative_to(STATIC_DIR).as_posix()}"
             for p in STATIC_DIR.rglob("*") if p.is_file()}
    return {"/", UI_PATH, f"{UI_PATH}/", DOCS_PATH, *files}
