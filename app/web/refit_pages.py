"""The HIPS pages: start a refit and follow it (``/refit``), compare model sets (``/compare``).

Both are served by :func:`app.web.pages.add_pages` (login redirect, catalogue, CSRF token); the
page scripts use the JSON API (``/api/v1/datasets/{id}/refit``, ``/compare``, ``/jobs``).
"""

from __future__ import annotations

from fastapi import APIRouter

from app.web.pages import add_pages

__all__ = ["router"]

router = APIRouter(include_in_schema=False)
add_pages(router, refit="/refit", compare="/compare")
