"""the review queue's rank stored per detection, indexes for the queue's filters

Revision ID: 0003_i17_queue_rank
Revises: 0002_i15_orientation
Create Date: 2026-12-19 23:05:00.000000
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003_i17_queue_rank"
down_revision: str | None = "0002_i15_orientation"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # Plain ADD COLUMN, not a batch (copy-and-move) table: on SQLite dropping the old detection
    # table would cascade to its residuals and reviews.
    op.add_column(
        "detection",
        sa.Column("suspicion_tier", sa.SmallInteger(), nullable=False, server_default="3"),
    )
    op.add_column(
        "detection",
        sa.Column("suspicion_key", sa.Float(), nullable=False, server_default="1e300"),
    )
    op.add_column(
        "detection",
        sa.Column("near_boundary", sa.Boolean(), nullable=False, server_default=sa.false()),
    )
    op.add_column(
        "detection",
        sa.Column("verdict_count", sa.Integer(), nullable=False, server_default="0"),
    )
    op.create_index("ix_detection_queue", "detection", ["suspicion_tier", "suspicion_key", "id"])
    op.create_index(
        "ix_detection_model_set_queue",
        "detection",
        ["model_set_id", "suspicion_tier", "suspicion_key", "id"],
    )
    op.create_index("ix_pose_sol", "pose", ["sol"])
    op.create_index("ix_pose_resolution", "pose", ["resolution"])
    op.create_index("ix_pose_data_set", "pose", ["data_set"])
    # The rank of the rows already there (it reads the shipped acceptance rule, in Python);
    # ``detection.queued`` comes with 0004.
    from app.services.suspicion import backfill_suspicion

    backfill_suspicion(op.get_bind(), queued=False)


def downgrade() -> None:
    op.drop_index("ix_pose_data_set", table_name="pose")
    op.drop_index("ix_pose_resolution", table_name="pose")
    op.drop_index("ix_pose_sol", table_name="pose")
    op.drop_index("ix_detection_model_set_queue", table_name="detection")
    op.drop_index("ix_detection_queue", table_name="detection")
    # DROP COLUMN itself (SQLite >= 3.35), not a batch copy: that would cascade as above.
    for column in ("verdict_count", "near_boundary", "suspicion_key", "suspicion_tier"):
        op.execute(f"ALTER TABLE detection DROP COLUMN {column}")
