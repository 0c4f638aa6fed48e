"""Detections: the review queue (paged), a detection's place in it, one detection, score maps."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query, Response
from pydantic import BaseModel, TypeAdapter

from app.api.deps import (
    CountQuery,
    CurrentUser,
    DetectionDep,
    IdQuery,
    OptionalIdQuery,
    OptionalSolQuery,
    SessionDep,
    SettingsDep,
)
from app.core.errors import AppError
from app.schemas import DetectionOut
from app.services.detections import (
    Cursor,
    MetricRange,
    QueueFilter,
    detection_out,
    detection_outs,
    queue_page,
    queue_position,
    score_map,
)
from app.services.queue_checks import check_queue_filter

router = APIRouter(prefix="/detections", tags=["detections"])

TOTAL_HEADER = "X-Total-Count"
CURSOR_HEADER = "X-Next-Cursor"


class QueuePositionOut(BaseModel):
    """Where a detection stands in the queue of some filters: 0-based ``index`` or -1."""

    detection_id: int
    index: int
    total: int


def queue_filter(
    user: CurrentUser,
    dataset_id: OptionalIdQuery = None,
    model_set_id: OptionalIdQuery = None,
    pose_id: OptionalIdQuery = None,
    rig_id: OptionalIdQuery = None,
    data_set: str | None = None,
    resolution: str | None = None,
    sol_min: OptionalSolQuery = None,
    sol_max: OptionalSolQuery = None,
    residual_min_mm: float | None = None,
    residual_max_mm: float | None = None,
    metric: Annotated[
        list[str] | None, Query(description="'name:low:high', either bound may be empty")
    ] = None,
    queue: bool = False,
    mine_unreviewed: bool = False,
) -> QueueFilter:
    """The queue's filters from the query string, checked (422 naming the field)."""
    try:
        ranges = tuple(MetricRange.parse(text) for text in metric or [])
    except ValueError as exc:
        raise AppError("bad_metric_range", reason=str(exc)) from exc
    check_queue_filter(
        sol_min=sol_min,
        sol_max=sol_max,
        residual_min_mm=residual_min_mm,
        residual_max_mm=residual_max_mm,
        resolution=resolution or None,
        metric_ranges=ranges,
    )
    return QueueFilter(
        dataset_id=dataset_id,
        model_set_id=model_set_id,
        pose_id=pose_id,
        rig_id=rig_id,
        data_set=data_set or None,
        resolution=resolution or None,
        sol_min=sol_min,
        sol_max=sol_max,
        residual_min_mm=residual_min_mm,
        residual_max_mm=residual_max_mm,
        metric_ranges=ranges,
        needs_review=queue,
        unreviewed_by=user.id if mine_unreviewed or queue else None,
    )


QueueFilterDep = Annotated[QueueFilter, Depends(queue_filter)]


_PAGE = TypeAdapter(list[DetectionOut])


@router.get(
    "",
    response_model=list[DetectionOut],
    responses={
        200: {
            "headers": {
                TOTAL_HEADER: {
                    "description": "length of the whole queue (first page only)",
                    "schema": {"type": "integer"},
                },
                CURSOR_HEADER: {
                    "description": "the cursor of the next page (absent on the last)",
                    "schema": {"type": "string"},
                },
            }
        }
    },
)
def read_detections(
    session: SessionDep,
    user: CurrentUser,
    filters: QueueFilterDep,
    cursor: Annotated[
        str | None, Query(description="the X-Next-Cursor of the previous page")
    ] = None,
    offset: CountQuery = 0,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> Response:
    """Detections, most suspect first; ``queue=true`` keeps those that need the user's verdict
    (they lack the verdicts the review policy asks for and the user has not judged them).

    Page with ``cursor``: each page but the last gives the next one's in the ``X-Next-Cursor``
    header; a verdict given meanwhile moves no row of the pages to come. The first page (no
    cursor) has the length of the whole queue in ``X-Total-Count``. ``offset`` still skips
    rows (after the cursor, if any), slower on long queues.
    """
    after = None
    if cursor:
        try:
            after = Cursor.decode(cursor)
        except ValueError:
            raise AppError(
                "bad_filter", field="cursor", rule="must be an X-Next-Cursor", value=cursor
            ) from None
    page = queue_page(
        session=session,
        filters=filters,
        limit=limit,
        cursor=after,
        offset=offset,
        count=after is None,
    )
    headers = {}
    if page.total is not None:
        headers[TOTAL_HEADER] = str(page.total)
    if page.next_cursor is not None:
        headers[CURSOR_HEADER] = page.next_cursor
    rows = detection_outs(session=session, detections=page.detections, user=user)
    # Built and checked once here: returned as a model list, FastAPI would validate it again.
    return Response(_PAGE.dump_json(rows), media_type="application/json", headers=headers)


@router.get("/position")
def read_queue_position(
    session: SessionDep, filters: QueueFilterDep, detection_id: IdQuery
) -> QueuePositionOut:
    """The detection's place in the queue of these filters (-1: not in it)."""
    index, total = queue_position(session=session, filters=filters, detection_id=detection_id)
    return QueuePositionOut(detection_id=detection_id, index=index, total=total)


@router.get("/{detection_id}")
def read_detection(session: SessionDep, user: CurrentUser, detection: DetectionDep) -> DetectionOut:
    return detection_out(session=session, detection=detection, user=user)


@router.get("/{detection_id}/score-maps/{side}")
def read_score_map(
    detection: DetectionDep,
    settings: SettingsDep,
    side: Literal["left", "right"],
    fine: bool = False,
) -> list[list[float]]:
    """The coarse (or fine) score map of one camera (rows = lines of shifts)."""
    values = score_map(detection=detection, side=side, data_dir=settings.data_dir, fine=fine)
    if values is None:
        raise AppError("not_found", what=f"score map {side} of detection", id=detection.id)
    return values
