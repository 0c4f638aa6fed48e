"""whether each detection still needs verdicts, stored, and a reviewer's verdicts indexed:
the review queue's length counted on indexes

Revision ID: 0004_i17q_queue_count
Revises: 0003_i17_queue_rank
Create Date: 2026-12-20 01:45:00.000000
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004_i17q_queue_count"
down_revision: str | None = "0003_i17_queue_rank"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # Plain ADD COLUMN, not a batch copy (which on SQLite would cascade deletes; see 0003).
    op.add_column(
        "detection",
        sa.Column("queued", sa.Boolean(), nullable=False, server_default=sa.false()),
    )
    op.create_index("ix_detection_queued", "detection", ["queued", "model_set_id"])
    op.create_index("ix_review_user", "review", ["user_id", "detection_id"])
    # The flag of the rows already there, from their rank, verdicts and dataset's policy.
    from app.models import Detection
    from app.services.consensus import refresh_queued

    refresh_queued(op.get_bind(), Detection.id > 0)


def downgrade() -> None:
    op.drop_index("ix_review_user", table_name="review")
    op.drop_index("ix_detection_queued", table_name="detection")
    # DROP COLUMN itself (SQLite >= 3.35), not a batch copy: that would cascade as above.
    op.execute("ALTER TABLE detection DROP COLUMN queued")
