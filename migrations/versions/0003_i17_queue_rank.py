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
    with op.batch_alter_table("detection", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("suspicion_tier", sa.SmallInteger(), nullable=False, server_default="3")
        )
        batch_op.add_column(
            sa.Column("suspicion_key", sa.Float(), nullable=False, server_default="1e300")
        )
        batch_op.add_column(
            sa.Column("near_boundary", sa.Boolean(), nullable=False, server_default=sa.false())
        )
        batch_op.add_column(
            sa.Column("verdict_count", sa.Integer(), nullable=False, server_default="0")
        )
        batch_op.create_index(
            "ix_detection_queue", ["suspicion_tier", "suspicion_key", "id"], unique=False
        )
        batch_op.create_index(
            "ix_detection_model_set_queue",
            ["model_set_id", "suspicion_tier", "suspicion_key", "id"],
            unique=False,
        )
    with op.batch_alter_table("pose", schema=None) as batch_op:
        batch_op.create_index("ix_pose_sol", ["sol"], unique=False)
        batch_op.create_index("ix_pose_resolution", ["resolution"], unique=False)
        batch_op.create_index("ix_pose_data_set", ["data_set"], unique=False)
    # The rank of the rows already there (it reads the shipped acceptance rule, in Python).
    from app.services.suspicion import backfill_suspicion

    backfill_suspicion(op.get_bind())


def downgrade() -> None:
    with op.batch_alter_table("pose", schema=None) as batch_op:
        batch_op.drop_index("ix_pose_data_set")
        batch_op.drop_index("ix_pose_resolution")
        batch_op.drop_index("ix_pose_sol")
    with op.batch_alter_table("detection", schema=None) as batch_op:
        batch_op.drop_index("ix_detection_model_set_queue")
        batch_op.drop_index("ix_detection_queue")
        batch_op.drop_column("verdict_count")
        batch_op.drop_column("near_boundary")
        batch_op.drop_column("suspicion_key")
        batch_op.drop_column("suspicion_tier")
