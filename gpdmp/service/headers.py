"""Security headers on every answer: a Content-Security-Policy, ``nosniff``, no framing.

The dashboard (/ui) and the API docs (/docs) load only files of this service (Swagger UI and
uPlot are vendored: service/static/vendor) and call only its API, so their policy allows
exactly 'self' (images also ``data:``: Swagger UI's icons are data URIs) and no inline script:
the docs page starts Swagger UI from a file (static/docs.js), not an inline script. Every other
answer is JSON and gets ``default-src 'none'``. ``frame-ancestors 'none'`` and
``X-Frame-Options: DENY`` (for browsers without CSP level 2) keep every page out of frames
(clickjacking the dashboard's cancel buttons).
"""

from __future__ import annotations

PAGE_POLICY = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
               "connect-src 'self'; font-src 'self'; form-action 'self'; base-uri 'none'; "
               "frame-ancestors 'none'")
API_POLICY = "default-src 'none'; frame-ancestors 'none'"
_COMMON = [(b"x-content-type-options", b"nosniff"), (b"x-frame-options", b"DENY"),
           (b"referrer-policy", b"no-referrer")]
_NAMES = {b"content-security-policy", *(name for name, _ in _COMMON)}


class SecurityHeaders:
    """Adds the headers to every HTTP answer; ``page_prefixes``: paths served as pages."""

    def __init__(self, app, page_prefixes: tuple[str, ...]) -> None:
        self.app = app
        self.page_prefixes = page_prefixes
        self._page = [(b"content-security-policy", PAGE_POLICY.encode()), *_COMMON]
        self._api = [(b"content-security-policy", API_POLICY.encode()), *_COMMON]

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        extra = self._page if scope["path"].startswith(self.page_prefixes) else self._api

        async def send_with_headers(message) -> None:
            if message["type"] == "http.response.start":
                message = {**message, "headers": [
                    *(h for h in message.get("headers", ()) if h[0].lower() not in _NAMES),
                    *extra]}
            await send(message)

        await self.app(scope, receive, send_with_headers)
