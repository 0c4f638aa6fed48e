"""plate orientation per detection

Revision ID: 0002_i15_orientation
Revises: 0002_i18_trust
Create Date: 2026-12-19 20:55:00.000000
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002_i15_orientation"
down_revision: str | None = "0002_i18_trust"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "orientation",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("detection_id", sa.Integer(), nullable=False),
        sa.Column("ok", sa.Boolean(), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("observable", sa.Boolean(), nullable=False),
        sa.Column("observability", sa.Text(), nullable=False),
        sa.Column("normal", sa.JSON(), nullable=True),
        sa.Column("kinematic_normal", sa.JSON(), nullable=False),
        sa.Column("angle_rad", sa.Float(), nullable=True),
        sa.Column("azimuth_rad", sa.Float(), nullable=True),
        sa.Column("elevation_rad", sa.Float(), nullable=True),
        sa.Column("stderr_rad", sa.Float(), nullable=True),
        sa.Column("azimuth_stderr_rad", sa.Float(), nullable=True),
        sa.Column("elevation_stderr_rad", sa.Float(), nullable=True),
        sa.Column("view_angle_left_rad", sa.Float(), nullable=True),
        sa.Column("view_angle_right_rad", sa.Float(), nullable=True),
        sa.Column("rms_px", sa.Float(), nullable=True),
        sa.ForeignKeyConstraint(
            ["detection_id"],
            ["detection.id"],
            name=op.f("fk_orientation_detection_id_detection"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_orientation")),
        sa.UniqueConstraint("detection_id", name=op.f("uq_orientation_detection_id")),
    )
    with op.batch_alter_table("orientation", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_orientation_observable"), ["observable"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("orientation", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_orientation_observable"))
    op.drop_table("orientation")
