"""The one table of API errors: each has a code, an HTTP status and a message.

Services raise :class:`AppError` with a code (and format arguments); the app turns it into
``{"detail": message, "code": code}`` with the status of the table, so that every message and
status is written once, here, and tests can assert the exact ``detail``.

>>> AppError("not_found", what="dataset", id=3).detail
'dataset 3 not found'
"""

from __future__ import annotations

from typing import Any, NamedTuple

from fastapi import Request
from fastapi.responses import JSONResponse

__all__ = ["ERRORS", "AppError", "ErrorSpec", "app_error_handler"]


class ErrorSpec(NamedTuple):
    status: int
    message: str


ERRORS: dict[str, ErrorSpec] = {
    "not_authenticated": ErrorSpec(401, "not logged in"),
    "bad_credentials": ErrorSpec(401, "wrong username or password"),
    "csrf_failed": ErrorSpec(403, "missing or wrong CSRF token"),
    "forbidden": ErrorSpec(403, "{action} needs the admin role"),
    "forbidden_lead": ErrorSpec(403, "{action} needs the lead or admin role"),
    "forbidden_edit": ErrorSpec(403, "only its creator or an admin may change {what} {id}"),
    "forbidden_files": ErrorSpec(
        403, "the files of {what} {id} are for its creator, leads and admins (blind review)"
    ),
    "not_found": ErrorSpec(404, "{what} {id} not found"),
    "user_exists": ErrorSpec(409, "user {username!r} already exists"),
    "review_changed": ErrorSpec(
        409, "your review of detection {id} is at version {current}, not {version}: it changed"
    ),
    "job_not_cancellable": ErrorSpec(
        409, "job {id} is {status}, only queued or running jobs can be cancelled"
    ),
    "job_not_retryable": ErrorSpec(
        409,
        "job {id} is {status}, only failed or cancelled jobs (or ones with failed items) can be "
        "retried",
    ),
    "image_unreadable": ErrorSpec(422, "the {side} image of pose {id} cannot be read: {reason}"),
    "bad_metric_range": ErrorSpec(422, "{reason}"),
    "bad_filter": ErrorSpec(422, "filter {field} {rule}, got {value!r}"),
    "bad_folder": ErrorSpec(422, "{path!r} is not a folder"),
    "bad_job_kind": ErrorSpec(422, "job kind {kind!r} is unknown, expected one of {kinds}"),
    "bad_job_params": ErrorSpec(422, "{kind} job parameter {field}: {reason}"),
    "model_set_not_in_dataset": ErrorSpec(
        422, "model set {model_set_id} does not belong to dataset {dataset_id}"
    ),
    "refit_too_few": ErrorSpec(
        409,
        "too few accepted detections to refit: {count} in the window, at least {need} needed "
        "for the {size} parameters per camera of subset {subset!r}",
    ),
    "refit_bad_option": ErrorSpec(422, "{reason}"),
    "not_adjudicable": ErrorSpec(
        409,
        "detection {id} is {state}; only disputed or unsure detections (or adjudicated ones, "
        "again) can be adjudicated",
    ),
    "bad_policy": ErrorSpec(422, "{reason}"),
    "bad_adjudication": ErrorSpec(422, "{reason}"),
    "bad_input": ErrorSpec(422, "{reason}"),
    "login_throttled": ErrorSpec(
        429, "too many failed logins for this {what}; try again in {retry_after_s} s"
    ),
    "bad_password": ErrorSpec(403, "the current password is wrong"),
    "server_busy": ErrorSpec(503, "the server is busy; try again in {retry_after_s} s"),
    "job_quota": ErrorSpec(
        429,
        "{username!r} already has {active} jobs queued or running, the limit is {limit}; "
        "wait for one to finish",
    ),
    "image_too_large": ErrorSpec(
        422, "the {side} image of pose {id} has {pixels} pixels, over the limit of {limit}"
    ),
}


class AppError(Exception):
    """An expected failure of a request: a code of :data:`ERRORS` and its arguments."""

    def __init__(self, code: str, **args: Any) -> None:
        spec = ERRORS[code]
        self.code = code
        self.status = spec.status
        self.detail = spec.message.format(**args)
        self.retry_after_s: int | None = args.get("retry_after_s")
        super().__init__(self.detail)


async def app_error_handler(request: Request, exc: Exception) -> JSONResponse:
    """Render an :class:`AppError` as ``{"detail", "code"}`` with its status."""
    if not isinstance(exc, AppError):  # pragma: no cover - registered for AppError only
        raise exc
    headers = {"WWW-Authenticate": "Session"} if exc.status == 401 else {}
    if exc.retry_after_s is not None:
        headers["Retry-After"] = str(exc.retry_after_s)
    return JSONResponse(
        {"detail": exc.detail, "code": exc.code}, status_code=exc.status, headers=headers
    )
