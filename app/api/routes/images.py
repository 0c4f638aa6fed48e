"""Images for the review page: pose images as 8-bit PNGs, score-map heat maps, overlays."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Literal

from fastapi import APIRouter, Query, Response

from app.analysis_schemas import OverlaysOut, as_response
from app.api.deps import CurrentUser, DetectionDep, PoseDep, SessionDep, SettingsDep
from app.core.errors import AppError
from app.models import Pose
from app.schemas import file_response
from app.services.detections import score_map
from app.services.images import ImageTooLargeError, crop_png, display_png, heatmap_png
from app.services.overlays import detection_overlays
from kvres_core.errors import KVResError

router = APIRouter(tags=["images"])

_PNG = "image/png"
_CACHE = {"Cache-Control": "private, max-age=3600"}
_PNG_FILE = file_response("a PNG image", _PNG)


def _image_of(pose: Pose, side: str) -> str:
    path = pose.left_image if side == "left" else pose.right_image
    if not path:
        raise AppError("not_found", what=f"{side} image of pose", id=pose.id)
    return path


def _png(pose: Pose, side: str, make: Callable[[], bytes]) -> Response:
    try:
        content = make()
    except ImageTooLargeError as exc:
        raise AppError(
            "image_too_large", side=side, id=pose.id, pixels=exc.pixels, limit=exc.limit
        ) from exc
    except (KVResError, OSError) as exc:
        raise AppError("image_unreadable", side=side, id=pose.id, reason=str(exc)) from exc
    return Response(content, media_type=_PNG, headers=_CACHE)


@router.get("/poses/{pose_id}/images/{side}", response_class=Response, responses=_PNG_FILE)
def read_pose_image(
    pose: PoseDep, settings: SettingsDep, side: Literal["left", "right"]
) -> Response:
    """The pose's camera image, stretched to 8 bits (0.5-99.5 percentiles), as a PNG of at
    most 2048 pixels a side (decoded once, then served from the preview cache)."""
    path = _image_of(pose, side)
    return _png(
        pose,
        side,
        lambda: display_png(
            path, cache_dir=settings.data_dir / "previews", max_pixels=settings.max_image_pixels
        ),
    )


@router.get("/poses/{pose_id}/images/{side}/crop", response_class=Response, responses=_PNG_FILE)
def read_pose_crop(
    pose: PoseDep,
    settings: SettingsDep,
    side: Literal["left", "right"],
    sample: Annotated[float, Query(ge=-1e6, le=1e6)],
    line: Annotated[float, Query(ge=-1e6, le=1e6)],
    half_px: Annotated[int, Query(ge=4, le=256)] = 64,
) -> Response:
    """A full-resolution crop around (``sample``, ``line``), e.g. a detected fiducial."""
    path = _image_of(pose, side)
    return _png(
        pose,
        side,
        lambda: crop_png(
            path,
            cache_dir=settings.data_dir / "previews",
            max_pixels=settings.max_image_pixels,
            sample=sample,
            line=line,
            half_px=half_px,
        ),
    )


@router.get(
    "/detections/{detection_id}/score-maps/{side}/image",
    response_class=Response,
    responses=_PNG_FILE,
)
def read_score_map_image(
    detection: DetectionDep,
    settings: SettingsDep,
    side: Literal["left", "right"],
    fine: bool = False,
) -> Response:
    """The coarse (or, with ``fine=true``, the 0.1 px) score map as a viridis PNG."""
    values = score_map(detection=detection, side=side, data_dir=settings.data_dir, fine=fine)
    if values is None:
        kind = "fine" if fine else "coarse"
        raise AppError("not_found", what=f"{kind} score map {side} of detection", id=detection.id)
    return Response(heatmap_png(values), media_type=_PNG, headers=_CACHE)


@router.get("/detections/{detection_id}/overlays")
def read_overlays(session: SessionDep, user: CurrentUser, detection: DetectionDep) -> OverlaysOut:
    """Predicted and detected template rings per camera, in image pixels (sample, line)."""
    return as_response(OverlaysOut, detection_overlays(session=session, detection=detection))
