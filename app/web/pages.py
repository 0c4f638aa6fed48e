"""The HTML pages. Each renders a template with what the page needs to start; the page's
script then reads and changes everything through the JSON API under ``/api/v1``.

A page asked for without a login redirects to ``/login?next=...``.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import quote, urlsplit

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from fastapi.templating import Jinja2Templates
from sqlalchemy.orm import Session

from app.api.deps import SessionDep, optional_user
from app.core.security import session_csrf_token
from app.services.catalog import list_datasets, list_model_sets, list_rigs
from kvres_core import __version__
from kvres_core.detection.metrics import METRIC_NAMES

__all__ = ["STATIC_DIR", "TEMPLATES_DIR", "add_pages", "router", "safe_next", "templates"]

# Shipped inside the package (package-data), so an installed wheel serves them as a checkout does.
_WEB = Path(str(resources.files("app.web")))
TEMPLATES_DIR = _WEB / "templates"
STATIC_DIR = _WEB / "static"

templates = Jinja2Templates(directory=TEMPLATES_DIR)  # autoescape on for .html
router = APIRouter(include_in_schema=False)

_NAV = (
    ("dashboard", "/", "Dashboard"),
    ("review", "/review", "Review queue"),
    ("trend", "/trend", "Residual trend"),
    ("scoring", "/scoring", "Scoring"),
    ("adjudication", "/adjudication", "Adjudication"),
    ("refit", "/refit", "HIPS refit"),
    ("compare", "/compare", "Compare sets"),
    ("diagnosis", "/diagnosis", "Diagnosis"),
    ("export", "/export", "Export"),
)


def safe_next(target: str) -> str:
    """``target`` when it is a path on this site, else ``/``.

    Refused: anything not starting with a single ``/``, a backslash anywhere (browsers read
    a backslash as a slash, so ``/`` + backslash + host is another site), control or space
    characters.

    >>> safe_next("/review?dataset=2"), safe_next("//evil.example")
    ('/review?dataset=2', '/')
    """
    if (
        not target.startswith("/")
        or target.startswith("//")
        or "\\" in target
        or any(ch.isspace() or not ch.isprintable() for ch in target)
        or urlsplit(target).netloc
    ):
        return "/"
    return target


def _page(request: Request, session: SessionDep, name: str, page: str, **context: Any) -> Response:
    user = optional_user(request, session)
    if user is None:
        target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
        return RedirectResponse(f"/login?next={quote(target)}", status_code=303)
    rigs = list_rigs(session=session)
    catalog = {
        "rigs": rigs,
        "rig_names": {r.id: r.name for r in rigs},
        "datasets": list_datasets(session=session),
        "model_sets": list_model_sets(session=session),
    }
    return templates.TemplateResponse(
        request,
        name,
        {
            "user": user,
            "csrf_token": session_csrf_token(request.session),
            "nav": _NAV,
            "page": page,
            "version": __version__,
            **catalog,
            **context,
        },
    )


@router.get("/login", response_class=HTMLResponse)
def login_page(request: Request, next: str = "/") -> Response:
    return templates.TemplateResponse(
        request,
        "login.html",
        {
            "csrf_token": session_csrf_token(request.session),
            "next": safe_next(next),
            "version": __version__,
            "nav": (),
        },
    )


def _page_route(page: str) -> Callable[[Request, Session], Response]:
    """The handler of one page: ``templates/<page>.html`` through :func:`_page`."""

    def show(request: Request, session: SessionDep) -> Response:
        return _page(request, session, f"{page}.html", page)

    return show


def add_pages(router: APIRouter, **paths: str) -> None:
    """Serve each page ``name=path`` at ``path`` as the route ``<name>_page``.

    The page is ``templates/<name>.html`` rendered by :func:`_page` (login redirect,
    catalogue, CSRF token) with ``page=name`` (the active tab of the navigation).
    """
    for page, path in paths.items():
        router.add_api_route(
            path,
            _page_route(page),
            methods=["GET"],
            response_class=HTMLResponse,
            name=f"{page}_page",
        )


@router.get("/review", response_class=HTMLResponse, name="review_page")
def review_page(request: Request, session: SessionDep) -> Response:
    """The review queue; the filter form knows the metric names (checked in the page)."""
    return _page(request, session, "review.html", "review", metric_names=METRIC_NAMES)


add_pages(
    router,
    dashboard="/",
    trend="/trend",
    scoring="/scoring",
    export="/export",
    diagnosis="/diagnosis",
    adjudication="/adjudication",
)
