"""review withdrawal: first verdicts withdrawn by undo, kept for the audit trail

Revision ID: 0002_i13_review
Revises: 0002_i12_curation
Create Date: 2026-12-19 20:55:00.000000
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002_i13_review"
down_revision: str | None = "0002_i12_curation"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "review_withdrawal",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("review_id", sa.Integer(), nullable=False),
        sa.Column("detection_id", sa.Integer(), nullable=False),
        sa.Column("user_id", sa.Integer(), nullable=False),
        sa.Column("verdict", sa.String(length=16), nullable=False),
        sa.Column("comment", sa.Text(), nullable=False),
        sa.Column("given_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("withdrawn_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["detection_id"],
            ["detection.id"],
            name=op.f("fk_review_withdrawal_detection_id_detection"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["user_id"],
            ["user.id"],
            name=op.f("fk_review_withdrawal_user_id_user"),
            ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_review_withdrawal")),
    )
    with op.batch_alter_table("review_withdrawal", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_review_withdrawal_detection_id"), ["detection_id"], unique=False
        )


def downgrade() -> None:
    with op.batch_alter_table("review_withdrawal", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_review_withdrawal_detection_id"))
    op.drop_table("review_withdrawal")
