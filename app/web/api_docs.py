"""The API documentation page, served from the vendored Swagger UI (works offline).

``/docs`` reads ``/openapi.json``; its script and style come from the vendored
``app/web/static/vendor/swagger-ui`` and the page's own ``app/web/static/js/api_docs.js``,
nothing inline and nothing from a CDN. There is no ReDoc page: ReDoc's bundle always fetches
its logo from a CDN.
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
