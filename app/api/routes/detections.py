"""Detections: the review queue (paged), a detection's place in it, one detection, score maps."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query, Response
from pydantic import BaseModel, Field, TypeAdapter

from app.analysis_schemas import ScoreMapOut
from app.api.deps import (
    CurrentUser,
    DetectionDep,
    IdQuery,
    SessionDep,
    SettingsDep,
)
from app.core.errors import AppError
from app.schemas import MAX_INT, DetectionOut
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


_Id = Field(None, ge=1, le=MAX_INT)
_Sol = Field(None, ge=-1_000_000, le=1_000_000)


class QueueQuery(BaseModel):
    """The review queue's filters, as query parameters; None (or empty) means no filter.

    Beyond these types, :func:`~app.services.queue_checks.check_queue_filter` refuses an
    inverted range, a negative residual, an unknown resolution or metric (``bad_filter``),
    and a ``metric`` that does not parse is ``bad_metric_range`` (both 422).
    """

    dataset_id: int | None = _Id
    model_set_id: int | None = _Id
    pose_id: int | None = _Id
    rig_id: int | None = _Id
    data_set: str | None = None
    resolution: str | None = Field(None, description="'full' or 'half'")
    sol_min: int | None = _Sol
    sol_max: int | None = _Sol
    residual_min_mm: float | None = None
    residual_max_mm: float | None = None
    metric: list[str] | None = Field(None, description="'name:low:high', either bound may be empty")
    queue: bool = Field(
        False, description="only the detections that need the user's verdict (the review queue)"
    )
    mine_unreviewed: bool = Field(False, description="only those the user has not judged")


class QueuePageQuery(BaseModel):
    """A page of the queue: ``limit`` detections after ``cursor`` (the previous page's
    ``X-Next-Cursor``), skipping ``offset`` more (0-based; slower on long queues)."""

    cursor: str | None = Field(None, description="the X-Next-Cursor of the previous page")
    offset: int = Field(0, ge=0, le=MAX_INT)
    limit: int = Field(100, ge=1, le=1000)


def queue_filter(user: CurrentUser, query: Annotated[QueueQuery, Query()]) -> QueueFilter:
    """The queue's filters from the query string, checked (422 naming the field)."""
    try:
        ranges = tuple(MetricRange.parse(text) for text in query.metric or [])
    except ValueError as exc:
        raise AppError("bad_metric_range", reason=str(exc)) from exc
    check_queue_filter(
        sol_min=query.sol_min,
        sol_max=query.sol_max,
        residual_min_mm=query.residual_min_mm,
        residual_max_mm=query.residual_max_mm,
        resolution=query.resolution or None,
        metric_ranges=ranges,
    )
    return QueueFilter(
        dataset_id=query.dataset_id,
        model_set_id=query.model_set_id,
        pose_id=query.pose_id,
        rig_id=query.rig_id,
        data_set=query.data_set or None,
        resolution=query.resolution or None,
        sol_min=query.sol_min,
        sol_max=query.sol_max,
        residual_min_mm=query.residual_min_mm,
        residual_max_mm=query.residual_max_mm,
        metric_ranges=ranges,
        needs_review=query.queue,
        unreviewed_by=user.id if query.mine_unreviewed or query.queue else None,
    )


QueueFilterDep = Annotated[QueueFilter, Depends(queue_filter)]
QueuePageDep = Annotated[QueuePageQuery, Query()]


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
    page: QueuePageDep,
) -> Response:
    """Detections, most suspect first; ``queue=true`` keeps those that need the user's verdict
    (they lack the verdicts the review policy asks for and the user has not judged them).

    Page with ``cursor``: each page but the last gives the next one's in the ``X-Next-Cursor``
    header; a verdict given meanwhile moves no row of the pages to come. The first page (no
    cursor) has the length of the whole queue in ``X-Total-Count``. ``offset`` still skips
    rows (after the cursor, if any), slower on long queues.
    """
    after = None
    if page.cursor:
        try:
            after = Cursor.decode(page.cursor)
        except ValueError:
            raise AppError(
                "bad_filter", field="cursor", rule="must be an X-Next-Cursor", value=page.cursor
            ) from None
    found = queue_page(
        session=session,
        filters=filters,
        limit=page.limit,
        cursor=after,
        offset=page.offset,
        count=after is None,
    )
    headers = {}
    if found.total is not None:
        headers[TOTAL_HEADER] = str(found.total)
    if found.next_cursor is not None:
        headers[CURSOR_HEADER] = found.next_cursor
    rows = detection_outs(session=session, detections=found.detections, user=user)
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
) -> ScoreMapOut:
    """The coarse (or fine) score map of one camera (rows = lines of shifts)."""
    values = score_map(detection=detection, side=side, data_dir=settings.data_dir, fine=fine)
    if values is None:
        raise AppError("not_found", what=f"score map {side} of detection", id=detection.id)
    return ScoreMapOut(values)
