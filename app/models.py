"""The database models of KVRes's domain (DESIGN.md "Domain"), SQLAlchemy 2 typed.

::

    Rig ─┬─ ArmModel
         ├─ CameraModelSet ── CameraModel (full/half × left/right, model text + provenance)
         └─ Dataset ── Pose ── Detection ─┬─ Residual (one)
                 ├── DatasetModelSet       ├─ Review ── ReviewEvent (every change kept)
                 └── ReviewPolicy          └─ Adjudication (every one kept)
    User ── UserSession (one per login; deleting it ends the login)
    Job ─┬─ JobLog                   AuditEvent (append-only: who did what, when)
         └─ JobFailure (one per failed item, with its reason)

Per-pose writes are idempotent through unique constraints (a pose key per dataset; one
detection per pose, model set and fiducial; one current review per reviewer and detection),
so a job resumed after a restart writes nothing twice. The schema changes only through the
migrations in ``app/migrations/``.
"""

from __future__ import annotations

import datetime as dt
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    SmallInteger,
    String,
    Text,
    UniqueConstraint,
    false,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

__all__ = [
    "Adjudication",
    "ArmModel",
    "AuditEvent",
    "Base",
    "CameraModel",
    "CameraModelSet",
    "DataVersion",
    "Dataset",
    "DatasetModelSet",
    "Detection",
    "Job",
    "JobFailure",
    "JobLog",
    "Pose",
    "Residual",
    "Review",
    "ReviewEvent",
    "ReviewPolicy",
    "ReviewWithdrawal",
    "Rig",
    "User",
    "UserSession",
    "utcnow",
]

JSONDict = dict[str, Any]


def utcnow() -> dt.datetime:
    """The current time, UTC, timezone-aware."""
    return dt.datetime.now(dt.UTC)


NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    """The declarative base; constraint names are fixed so that migrations can name them."""

    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map = {  # noqa: RUF012 - SQLAlchemy's own class attribute
        JSONDict: JSON,
        dt.datetime: DateTime(timezone=True),
    }


class User(Base):
    """A person who logs in: ``role`` is ``reviewer``, ``lead`` (adjudicates) or ``admin``."""

    __tablename__ = "user"

    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    password_hash: Mapped[str] = mapped_column(String(255))
    role: Mapped[str] = mapped_column(String(16), default="reviewer")
    is_active: Mapped[bool] = mapped_column(Boolean, default=True)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    #: Jobs this user may have queued or running at once (None: the server's default).
    max_active_jobs: Mapped[int | None] = mapped_column(Integer)


class UserSession(Base):
    """One login: the cookie carries a random token whose SHA-256 is ``token_hash``.

    Logging out, changing the password or an admin's "log out everywhere" deletes rows, and
    the cookie that named them no longer logs anyone in.
    """

    __tablename__ = "user_session"

    id: Mapped[int] = mapped_column(primary_key=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("user.id", ondelete="CASCADE"), index=True)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    last_seen_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class Rig(Base):
    """One arm and the stereo pair watching it (``mera``, ``merb``, a lab rig)."""

    __tablename__ = "rig"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    description: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class ArmModel(Base):
    """An arm model (arm.json text) of a rig; ``digest`` identifies its content."""

    __tablename__ = "arm_model"
    __table_args__ = (UniqueConstraint("rig_id", "digest"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    rig_id: Mapped[int] = mapped_column(ForeignKey("rig.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(128))
    digest: Mapped[str] = mapped_column(String(64))
    arm_json: Mapped[JSONDict]
    provenance: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class CameraModelSet(Base):
    """A named left/right pair of camera models per resolution, versioned per rig and name."""

    __tablename__ = "camera_model_set"
    __table_args__ = (
        UniqueConstraint("rig_id", "name", "version"),
        UniqueConstraint("rig_id", "name", "digest"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    rig_id: Mapped[int] = mapped_column(ForeignKey("rig.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(64))
    version: Mapped[int] = mapped_column(Integer, default=1)
    digest: Mapped[str] = mapped_column(String(64))
    provenance: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)

    models: Mapped[list[CameraModel]] = relationship(
        back_populates="model_set", cascade="all, delete-orphan", order_by="CameraModel.id"
    )


class CameraModel(Base):
    """One camera model of a set: JPL model text, and where it came from."""

    __tablename__ = "camera_model"
    __table_args__ = (UniqueConstraint("model_set_id", "resolution", "camera"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    model_set_id: Mapped[int] = mapped_column(ForeignKey("camera_model_set.id", ondelete="CASCADE"))
    resolution: Mapped[str] = mapped_column(String(8))
    camera: Mapped[str] = mapped_column(String(8))
    model_type: Mapped[str] = mapped_column(String(16))
    model_text: Mapped[str] = mapped_column(Text)
    derived: Mapped[bool] = mapped_column(Boolean, default=False)
    source: Mapped[str] = mapped_column(Text, default="")

    model_set: Mapped[CameraModelSet] = relationship(back_populates="models")


class Dataset(Base):
    """An ingested dataset: a v1 folder or a folder of PDS3 products."""

    __tablename__ = "dataset"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(128), unique=True)
    rig_id: Mapped[int] = mapped_column(ForeignKey("rig.id", ondelete="RESTRICT"))
    arm_model_id: Mapped[int | None] = mapped_column(
        ForeignKey("arm_model.id", ondelete="SET NULL")
    )
    source_format: Mapped[str] = mapped_column(String(16))
    source_path: Mapped[str] = mapped_column(Text)
    description: Mapped[str] = mapped_column(Text, default="")
    spec_mm: Mapped[float] = mapped_column(Float, default=10.0)
    image_width: Mapped[int] = mapped_column(Integer)
    image_height: Mapped[int] = mapped_column(Integer)
    fiducials: Mapped[list[JSONDict]] = mapped_column(JSON, default=list)
    meta_extra: Mapped[JSONDict] = mapped_column(default=dict)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)

    rig: Mapped[Rig] = relationship()


class DatasetModelSet(Base):
    """Which camera model sets a dataset came with (or was processed with)."""

    __tablename__ = "dataset_model_set"

    dataset_id: Mapped[int] = mapped_column(
        ForeignKey("dataset.id", ondelete="CASCADE"), primary_key=True
    )
    model_set_id: Mapped[int] = mapped_column(
        ForeignKey("camera_model_set.id", ondelete="CASCADE"), primary_key=True
    )


class Pose(Base):
    """One arm configuration and the stereo pair taken there (a row of poses.csv)."""

    __tablename__ = "pose"
    __table_args__ = (
        UniqueConstraint("dataset_id", "pose_key"),
        Index("ix_pose_dataset_sol", "dataset_id", "sol"),
        # The review page's filters on poses.
        Index("ix_pose_sol", "sol"),
        Index("ix_pose_resolution", "resolution"),
        Index("ix_pose_data_set", "data_set"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    dataset_id: Mapped[int] = mapped_column(ForeignKey("dataset.id", ondelete="CASCADE"))
    pose_key: Mapped[str] = mapped_column(String(128))
    sol: Mapped[int] = mapped_column(Integer)
    resolution: Mapped[str] = mapped_column(String(8))
    joint_angles_rad: Mapped[list[float]] = mapped_column(JSON)
    left_image: Mapped[str | None] = mapped_column(Text)
    right_image: Mapped[str | None] = mapped_column(Text)
    lmst_h: Mapped[float | None] = mapped_column(Float)
    data_set: Mapped[str | None] = mapped_column(String(64))
    temperature_c: Mapped[float | None] = mapped_column(Float)
    roll_rad: Mapped[float | None] = mapped_column(Float)
    pitch_rad: Mapped[float | None] = mapped_column(Float)
    instrument: Mapped[str | None] = mapped_column(String(64))
    measurements: Mapped[list[JSONDict]] = mapped_column(JSON, default=list)
    extra: Mapped[JSONDict] = mapped_column(default=dict)


class Detection(Base):
    """A fiducial found (or not) in one pose with one camera model set.

    Image positions are (sample, line) in pixels of the pose's resolution; ``None`` where a
    camera has none. ``auto_verdict`` is ``accepted``, ``rejected`` or ``None`` (not judged).
    Score maps are ``.npy`` files in the data folder, paths relative to it. ``consensus`` is
    what its reviews add up to under the dataset's review policy (:mod:`app.services.consensus`),
    recomputed whenever a verdict, an adjudication or the policy changes. ``suspicion_tier``,
    ``suspicion_key`` and ``near_boundary`` are its rank in the review queue, ``verdict_count``
    its number of current reviews (:mod:`app.services.suspicion`); ``queued`` whether it still
    needs verdicts under its dataset's review policy (:mod:`app.services.consensus`).
    """

    __tablename__ = "detection"
    __table_args__ = (
        UniqueConstraint("pose_id", "model_set_id", "fiducial"),
        # The queue, most suspect first, as a whole and per model set.
        Index("ix_detection_queue", "suspicion_tier", "suspicion_key", "id"),
        Index(
            "ix_detection_model_set_queue", "model_set_id", "suspicion_tier", "suspicion_key", "id"
        ),
        # The queue's length, counted on the index alone.
        Index("ix_detection_queued", "queued", "model_set_id"),
        # What the dashboard's counts read of a model set's detections, without their rows.
        Index(
            "ix_detection_pair",
            "model_set_id",
            "pose_id",
            "ok",
            "auto_verdict",
            "consensus",
            "verdict_count",
            "near_boundary",
            "suspicion_tier",
        ),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    pose_id: Mapped[int] = mapped_column(ForeignKey("pose.id", ondelete="CASCADE"))
    model_set_id: Mapped[int] = mapped_column(ForeignKey("camera_model_set.id", ondelete="CASCADE"))
    fiducial: Mapped[str] = mapped_column(String(64))
    job_id: Mapped[int | None] = mapped_column(ForeignKey("job.id", ondelete="SET NULL"))
    ok: Mapped[bool] = mapped_column(Boolean)
    reason: Mapped[str] = mapped_column(Text, default="")
    predicted_left_sample: Mapped[float | None] = mapped_column(Float)
    predicted_left_line: Mapped[float | None] = mapped_column(Float)
    predicted_right_sample: Mapped[float | None] = mapped_column(Float)
    predicted_right_line: Mapped[float | None] = mapped_column(Float)
    detected_left_sample: Mapped[float | None] = mapped_column(Float)
    detected_left_line: Mapped[float | None] = mapped_column(Float)
    detected_right_sample: Mapped[float | None] = mapped_column(Float)
    detected_right_line: Mapped[float | None] = mapped_column(Float)
    score_left: Mapped[float | None] = mapped_column(Float)
    score_right: Mapped[float | None] = mapped_column(Float)
    metrics: Mapped[JSONDict] = mapped_column(default=dict)
    auto_verdict: Mapped[str | None] = mapped_column(String(16))
    score_map_left_path: Mapped[str | None] = mapped_column(Text)
    score_map_right_path: Mapped[str | None] = mapped_column(Text)
    detector_config: Mapped[JSONDict] = mapped_column(default=dict)
    consensus: Mapped[str] = mapped_column(
        String(24), default="unreviewed", server_default="unreviewed", index=True
    )
    suspicion_tier: Mapped[int] = mapped_column(SmallInteger, default=3, server_default="3")
    suspicion_key: Mapped[float] = mapped_column(Float, default=1.0e300, server_default="1e300")
    near_boundary: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    verdict_count: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    queued: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)

    pose: Mapped[Pose] = relationship()
    residual: Mapped[Residual | None] = relationship(
        back_populates="detection", uselist=False, cascade="all, delete-orphan"
    )
    orientation: Mapped[Orientation | None] = relationship(
        back_populates="detection", uselist=False, cascade="all, delete-orphan"
    )


class Residual(Base):
    """The kinematic-vision residual of a detection (rover frame, metres; length in mm)."""

    __tablename__ = "residual"

    id: Mapped[int] = mapped_column(primary_key=True)
    detection_id: Mapped[int] = mapped_column(
        ForeignKey("detection.id", ondelete="CASCADE"), unique=True
    )
    vision_m: Mapped[list[float]] = mapped_column(JSON)
    kinematic_m: Mapped[list[float]] = mapped_column(JSON)
    residual_m: Mapped[list[float]] = mapped_column(JSON)
    residual_mm: Mapped[float] = mapped_column(Float, index=True)
    ray_gap_m: Mapped[float | None] = mapped_column(Float)
    image_residual_left_px: Mapped[list[float] | None] = mapped_column(JSON)
    image_residual_right_px: Mapped[list[float] | None] = mapped_column(JSON)
    over_spec: Mapped[bool] = mapped_column(Boolean)

    detection: Mapped[Detection] = relationship(back_populates="residual")


class Orientation(Base):
    """The plate normal measured from both images of a detection, and its orientation residual.

    Rover frame; angles in radians. ``angle_rad`` is the angle between the measured and the
    kinematic normal, ``azimuth_rad`` / ``elevation_rad`` its parts (measured minus kinematic);
    ``observable`` False (with ``observability`` saying why) when the plate was too face-on,
    too small or the tilt too uncertain; ``ok`` False (with ``reason``) when no normal was
    measured.
    """

    __tablename__ = "orientation"

    id: Mapped[int] = mapped_column(primary_key=True)
    detection_id: Mapped[int] = mapped_column(
        ForeignKey("detection.id", ondelete="CASCADE"), unique=True
    )
    ok: Mapped[bool] = mapped_column(Boolean)
    reason: Mapped[str] = mapped_column(Text, default="")
    observable: Mapped[bool] = mapped_column(Boolean, index=True)
    observability: Mapped[str] = mapped_column(Text, default="")
    normal: Mapped[list[float] | None] = mapped_column(JSON)
    kinematic_normal: Mapped[list[float]] = mapped_column(JSON)
    angle_rad: Mapped[float | None] = mapped_column(Float)
    azimuth_rad: Mapped[float | None] = mapped_column(Float)
    elevation_rad: Mapped[float | None] = mapped_column(Float)
    stderr_rad: Mapped[float | None] = mapped_column(Float)
    azimuth_stderr_rad: Mapped[float | None] = mapped_column(Float)
    elevation_stderr_rad: Mapped[float | None] = mapped_column(Float)
    view_angle_left_rad: Mapped[float | None] = mapped_column(Float)
    view_angle_right_rad: Mapped[float | None] = mapped_column(Float)
    rms_px: Mapped[float | None] = mapped_column(Float)

    detection: Mapped[Detection] = relationship(back_populates="orientation")


class Review(Base):
    """One reviewer's current verdict on one detection (``found``, ``not_found``, ``unsure``).

    ``version`` counts its changes; each change is also a :class:`ReviewEvent`. A verdict
    carried over from another model set's detection of the same pose and image position names
    that detection in ``carried_from_detection_id``.
    """

    __tablename__ = "review"
    __table_args__ = (
        UniqueConstraint("detection_id", "user_id"),
        # A reviewer's verdicts, for the length of "needs my verdict".
        Index("ix_review_user", "user_id", "detection_id"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    detection_id: Mapped[int] = mapped_column(ForeignKey("detection.id", ondelete="CASCADE"))
    user_id: Mapped[int] = mapped_column(ForeignKey("user.id", ondelete="RESTRICT"))
    verdict: Mapped[str] = mapped_column(String(16))
    comment: Mapped[str] = mapped_column(Text, default="")
    version: Mapped[int] = mapped_column(Integer, default=1)
    carried_from_detection_id: Mapped[int | None] = mapped_column(
        ForeignKey("detection.id", ondelete="SET NULL")
    )
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow)

    user: Mapped[User] = relationship()


class ReviewEvent(Base):
    """One change of a review, kept for ever (the audit trail)."""

    __tablename__ = "review_event"

    id: Mapped[int] = mapped_column(primary_key=True)
    review_id: Mapped[int] = mapped_column(ForeignKey("review.id", ondelete="CASCADE"))
    detection_id: Mapped[int] = mapped_column(
        ForeignKey("detection.id", ondelete="CASCADE"), index=True
    )
    user_id: Mapped[int] = mapped_column(ForeignKey("user.id", ondelete="RESTRICT"))
    version: Mapped[int] = mapped_column(Integer)
    verdict: Mapped[str] = mapped_column(String(16))
    comment: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class ReviewPolicy(Base):
    """How much review a dataset's detections need (a dataset without a row has the default).

    ``required_verdicts`` independent verdicts make a consensus; a detection *must* be
    reviewed when ``review_all``, or when it is over the spec (``review_over_spec``) or
    rejected near the acceptance boundary (``review_near_boundary``). For the others, with
    ``auto_accept_suffices``, an automatic acceptance no reviewer contradicted is enough.
    """

    __tablename__ = "review_policy"

    dataset_id: Mapped[int] = mapped_column(
        ForeignKey("dataset.id", ondelete="CASCADE"), primary_key=True
    )
    required_verdicts: Mapped[int] = mapped_column(Integer, default=2)
    review_over_spec: Mapped[bool] = mapped_column(Boolean, default=True)
    review_near_boundary: Mapped[bool] = mapped_column(Boolean, default=True)
    review_all: Mapped[bool] = mapped_column(Boolean, default=False)
    auto_accept_suffices: Mapped[bool] = mapped_column(Boolean, default=True)
    updated_by_id: Mapped[int | None] = mapped_column(ForeignKey("user.id", ondelete="SET NULL"))
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class Adjudication(Base):
    """A lead's settlement of a disputed or unsure detection: a verdict and a reason.

    Every adjudication is kept; the one that stands has ``active``. A reviewer's later change
    of verdict reopens it (``active`` False, ``reopened_at`` set).
    """

    __tablename__ = "adjudication"

    id: Mapped[int] = mapped_column(primary_key=True)
    detection_id: Mapped[int] = mapped_column(
        ForeignKey("detection.id", ondelete="CASCADE"), index=True
    )
    user_id: Mapped[int] = mapped_column(ForeignKey("user.id", ondelete="RESTRICT"))
    verdict: Mapped[str] = mapped_column(String(16))
    reason: Mapped[str] = mapped_column(Text)
    active: Mapped[bool] = mapped_column(Boolean, default=True)
    carried_from_detection_id: Mapped[int | None] = mapped_column(
        ForeignKey("detection.id", ondelete="SET NULL")
    )
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    reopened_at: Mapped[dt.datetime | None]

    user: Mapped[User] = relationship()


class AuditEvent(Base):
    """One entry of the append-only curation history: who did what, when.

    ``action``: ``review``, ``withdraw``, ``carry_over``, ``adjudicate``, ``reopen``, ``policy``,
    ``export``, ``refit``, ``role``. Dataset and detection are plain ids (no foreign keys), so the
    history outlives what it describes; rows are never updated or deleted.
    """

    __tablename__ = "audit_event"
    __table_args__ = (Index("ix_audit_event_dataset", "dataset_id", "id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    user_id: Mapped[int | None] = mapped_column(Integer)
    username: Mapped[str] = mapped_column(String(64), default="")
    action: Mapped[str] = mapped_column(String(32))
    dataset_id: Mapped[int | None] = mapped_column(Integer)
    detection_id: Mapped[int | None] = mapped_column(Integer, index=True)
    detail: Mapped[JSONDict] = mapped_column(default=dict)


class ReviewWithdrawal(Base):
    """A first verdict its reviewer withdrew (undo): kept, since withdrawing deletes the review."""

    __tablename__ = "review_withdrawal"

    id: Mapped[int] = mapped_column(primary_key=True)
    review_id: Mapped[int] = mapped_column(Integer)
    detection_id: Mapped[int] = mapped_column(
        ForeignKey("detection.id", ondelete="CASCADE"), index=True
    )
    user_id: Mapped[int] = mapped_column(ForeignKey("user.id", ondelete="RESTRICT"))
    verdict: Mapped[str] = mapped_column(String(16))
    comment: Mapped[str] = mapped_column(Text, default="")
    given_at: Mapped[dt.datetime]
    withdrawn_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class Job(Base):
    """A unit of background work; this row, not the runner, is the source of truth.

    ``status``: ``queued`` → ``running`` → ``succeeded`` | ``failed`` | ``cancelled``.
    A cancel sets ``cancel_requested``; the runner stops the job at the next item.
    """

    __tablename__ = "job"
    __table_args__ = (Index("ix_job_status", "status"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(32))
    status: Mapped[str] = mapped_column(String(16), default="queued")
    params: Mapped[JSONDict] = mapped_column(default=dict)
    progress_done: Mapped[int] = mapped_column(Integer, default=0)
    progress_total: Mapped[int] = mapped_column(Integer, default=0)
    result: Mapped[JSONDict | None] = mapped_column(JSON)
    error: Mapped[str | None] = mapped_column(Text)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    failure_count: Mapped[int] = mapped_column(Integer, default=0)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    created_by_id: Mapped[int | None] = mapped_column(ForeignKey("user.id", ondelete="SET NULL"))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    started_at: Mapped[dt.datetime | None]
    finished_at: Mapped[dt.datetime | None]
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class JobLog(Base):
    """One log line of a job."""

    __tablename__ = "job_log"

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("job.id", ondelete="CASCADE"), index=True)
    at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    level: Mapped[str] = mapped_column(String(8), default="info")
    message: Mapped[str] = mapped_column(Text)


class JobFailure(Base):
    """One item of a job that failed (a pose, a file), with the reason; one row per item."""

    __tablename__ = "job_failure"
    __table_args__ = (UniqueConstraint("job_id", "item"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("job.id", ondelete="CASCADE"))
    item: Mapped[str] = mapped_column(String(200))
    reason: Mapped[str] = mapped_column(Text)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class DataVersion(Base):
    """A counter that every committed write of one kind of data raises by one.

    ``detections``: datasets, poses, detections, residuals and the links of datasets to model
    sets;
    ``reviews``: reviews, adjudications, review policies, consensus states and user names.
    Figures computed from that data may be kept while the counters they were read under stand
    (:mod:`app.services.versions`).
    """

    __tablename__ = "data_version"

    name: Mapped[str] = mapped_column(String(32), primary_key=True)
    value: Mapped[int] = mapped_column(BigInteger, default=0)
