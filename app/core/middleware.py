"""ASGI middleware of the app: security headers, the secure cookie flag, a concurrency limit.

:class:`SecurityHeadersMiddleware` adds a strict Content-Security-Policy (scripts, styles and
images from this server only; no inline script; no framing), ``X-Frame-Options``,
``Referrer-Policy`` and ``nosniff`` to every response, and marks the cookies it sets
``Secure`` when the request came over HTTPS (or always, when configured).

:class:`ConcurrencyLimitMiddleware` lets ``limit`` requests run at once; a request that
finds no free slot within ``queue_timeout_s`` is answered 503 with ``Retry-After`` at once,
so a burst is queued briefly or refused quickly, never left to time out on the database pool.
"""

from __future__ import annotations

import asyncio
import json
import math

from starlette.datastructures import MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.core.errors import ERRORS

__all__ = ["CONTENT_SECURITY_POLICY", "ConcurrencyLimitMiddleware", "SecurityHeadersMiddleware"]

CONTENT_SECURITY_POLICY = "; ".join(
    (
        "default-src 'self'",
        "script-src 'self'",
        "style-src 'self'",
        "img-src 'self' data: blob:",
        "connect-src 'self'",
        "object-src 'none'",
        "base-uri 'none'",
        "form-action 'self'",
        "frame-ancestors 'none'",
    )
)

_HEADERS = {
    "Content-Security-Policy": CONTENT_SECURITY_POLICY,
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "same-origin",
    "X-Content-Type-Options": "nosniff",
}

# The API docs (Swagger UI, vendored under app/web/static/vendor) set style attributes from
# script: their page alone may use inline styles; scripts still come only from this server.
_DOCS_PATHS = frozenset({"/docs", "/docs/oauth2-redirect"})
_DOCS_POLICY = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; "
    "frame-ancestors 'none'"
)


class SecurityHeadersMiddleware:
    """Security headers on every HTTP response; ``Secure`` cookies over HTTPS.

    ``cookie_secure``: True always, False never, None when the request's scheme is https.
    """

    def __init__(self, app: ASGIApp, *, cookie_secure: bool | None = None) -> None:
        self.app = app
        self.cookie_secure = cookie_secure

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        secure = self.cookie_secure
        if secure is None:
            secure = scope.get("scheme") == "https"
        docs = scope.get("path") in _DOCS_PATHS

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                for name, value in _HEADERS.items():
                    headers.setdefault(name, value)
                if docs:
                    headers["Content-Security-Policy"] = _DOCS_POLICY
                if secure:
                    _mark_cookies_secure(headers)
            await send(message)

        await self.app(scope, receive, send_with_headers)


def _mark_cookies_secure(headers: MutableHeaders) -> None:
    cookies = headers.getlist("set-cookie")
    if not cookies:
        return
    del headers["set-cookie"]
    for cookie in cookies:
        flags = {part.strip().lower() for part in cookie.split(";")[1:]}
        headers.append("set-cookie", cookie if "secure" in flags else f"{cookie}; Secure")


class ConcurrencyLimitMiddleware:
    """At most ``limit`` HTTP requests at once (static files excepted); 503 after a wait."""

    def __init__(
        self,
        app: ASGIApp,
        *,
        limit: int,
        queue_timeout_s: float,
        exempt_prefixes: tuple[str, ...] = ("/static/",),
    ) -> None:
        if limit < 1:
            raise ValueError(f"limit must be at least 1, got {limit!r}")
        self.app = app
        self.limit = limit
        self.queue_timeout_s = queue_timeout_s
        self.exempt_prefixes = exempt_prefixes
        self._slots: asyncio.Semaphore | None = None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope.get("path", "").startswith(self.exempt_prefixes):
            await self.app(scope, receive, send)
            return
        if self._slots is None:  # made in the server's event loop
            self._slots = asyncio.Semaphore(self.limit)
        try:
            await asyncio.wait_for(self._slots.acquire(), timeout=self.queue_timeout_s)
        except TimeoutError:
            await _busy(send, retry_after_s=max(1, math.ceil(self.queue_timeout_s)))
            return
        try:
            await self.app(scope, receive, send)
        finally:
            self._slots.release()


async def _busy(send: Send, *, retry_after_s: int) -> None:
    body = json.dumps(
        {
            "detail": ERRORS["server_busy"].message.format(retry_after_s=retry_after_s),
            "code": "server_busy",
        }
    ).encode()
    await send(
        {
            "type": "http.response.start",
            "status": 503,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"retry-after", str(retry_after_s).encode()),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})
