"""a covering index for the dashboard's counts; data versions for the figures kept in memory

Revision ID: 0005_i17s_summary_versions
Revises: 0004_i17q_queue_count
Create Date: 2026-12-20 01:45:00.000000

The summary counts every detection of a dataset and model set; with ``ix_detection_pair`` the
database reads them from the index alone, not from the (wide) detection rows. Creating the
index fills it from the rows already there. ``data_version`` starts both counters at random
values.
"""

from __future__ import annotations

import secrets
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005_i17s_summary_versions"
down_revision: str | None = "0004_i17q_queue_count"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_DETECTION = [
    "model_set_id",
    "pose_id",
    "ok",
    "auto_verdict",
    "consensus",
    "verdict_count",
    "near_boundary",
    "suspicion_tier",
]


def upgrade() -> None:
    op.create_index("ix_detection_pair", "detection", _DETECTION)
    table = op.create_table(
        "data_version",
        sa.Column("name", sa.String(length=32), nullable=False),
        sa.Column("value", sa.BigInteger(), nullable=False),
        sa.PrimaryKeyConstraint("name", name=op.f("pk_data_version")),
    )
    # A random start: figures kept in memory for a database made again at the same URL must
    # not be taken for this one's.
    op.bulk_insert(
        table,
        [{"name": name, "value": secrets.randbelow(2**40)} for name in ("detections", "reviews")],
    )


def downgrade() -> None:
    op.drop_table("data_version")
    op.drop_index("ix_detection_pair", table_name="detection")
