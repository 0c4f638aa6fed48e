"""The API documentation pages, served from the vendored Swagger UI and ReDoc (works offline).

``/docs`` (Swagger UI) and ``/redoc`` (ReDoc) read ``/openapi.json``; their scripts and styles
come from ``static/vendor`` and the page's own ``static/js/api_docs.js``, nothing inline and
nothing from a CDN.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, Response

from app.web.pages import templates
from kvres_core import __version__

__all__ = ["router"]

router = APIRouter(include_in_schema=False)


@router.get("/docs", response_class=HTMLResponse)
def swagger_ui_page(request: Request) -> Response:
    return templates.TemplateResponse(request, "api_docs.html", {"version": __version__})


@router.get("/redoc", response_class=HTMLResponse)
def redoc_page(request: Request) -> Response:
    return templates.TemplateResponse(request, "redoc.html", {"version": __version__})
