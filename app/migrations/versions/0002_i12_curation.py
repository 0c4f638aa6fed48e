"""curation: review policy, consensus, adjudication, carried-over verdicts, audit history

Revision ID: 0002_i12_curation
Revises: 0001
Create Date: 2026-12-19 19:55:00.000000
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002_i12_curation"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "review_policy",
        sa.Column("dataset_id", sa.Integer(), nullable=False),
        sa.Column("required_verdicts", sa.Integer(), nullable=False),
        sa.Column("review_over_spec", sa.Boolean(), nullable=False),
        sa.Column("review_near_boundary", sa.Boolean(), nullable=False),
        sa.Column("review_all", sa.Boolean(), nullable=False),
        sa.Column("auto_accept_suffices", sa.Boolean(), nullable=False),
        sa.Column("updated_by_id", sa.Integer(), nullable=True),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["dataset_id"],
            ["dataset.id"],
            name=op.f("fk_review_policy_dataset_id_dataset"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["updated_by_id"],
            ["user.id"],
            name=op.f("fk_review_policy_updated_by_id_user"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("dataset_id", name=op.f("pk_review_policy")),
    )
    op.create_table(
        "adjudication",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("detection_id", sa.Integer(), nullable=False),
        sa.Column("user_id", sa.Integer(), nullable=False),
        sa.Column("verdict", sa.String(length=16), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("active", sa.Boolean(), nullable=False),
        sa.Column("carried_from_detection_id", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("reopened_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(
            ["detection_id"],
            ["detection.id"],
            name=op.f("fk_adjudication_detection_id_detection"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["carried_from_detection_id"],
            ["detection.id"],
            name=op.f("fk_adjudication_carried_from_detection_id_detection"),
            ondelete="SET NULL",
        ),
        sa.ForeignKeyConstraint(
            ["user_id"],
            ["user.id"],
            name=op.f("fk_adjudication_user_id_user"),
            ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_adjudication")),
    )
    op.create_index(
        op.f("ix_adjudication_detection_id"), "adjudication", ["detection_id"], unique=False
    )
    op.create_table(
        "audit_event",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("user_id", sa.Integer(), nullable=True),
        sa.Column("username", sa.String(length=64), nullable=False),
        sa.Column("action", sa.String(length=32), nullable=False),
        sa.Column("dataset_id", sa.Integer(), nullable=True),
        sa.Column("detection_id", sa.Integer(), nullable=True),
        sa.Column("detail", sa.JSON(), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_audit_event")),
    )
    op.create_index("ix_audit_event_dataset", "audit_event", ["dataset_id", "id"], unique=False)
    op.create_index(
        op.f("ix_audit_event_detection_id"), "audit_event", ["detection_id"], unique=False
    )
    with op.batch_alter_table("detection", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column(
                "consensus", sa.String(length=24), server_default="unreviewed", nullable=False
            )
        )
        batch_op.create_index(batch_op.f("ix_detection_consensus"), ["consensus"], unique=False)
    with op.batch_alter_table("review", schema=None) as batch_op:
        batch_op.add_column(sa.Column("carried_from_detection_id", sa.Integer(), nullable=True))
        batch_op.create_foreign_key(
            batch_op.f("fk_review_carried_from_detection_id_detection"),
            "detection",
            ["carried_from_detection_id"],
            ["id"],
            ondelete="SET NULL",
        )


def downgrade() -> None:
    with op.batch_alter_table("review", schema=None) as batch_op:
        batch_op.drop_constraint(
            batch_op.f("fk_review_carried_from_detection_id_detection"), type_="foreignkey"
        )
        batch_op.drop_column("carried_from_detection_id")
    with op.batch_alter_table("detection", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_detection_consensus"))
        batch_op.drop_column("consensus")
    op.drop_index(op.f("ix_audit_event_detection_id"), table_name="audit_event")
    op.drop_index("ix_audit_event_dataset", table_name="audit_event")
    op.drop_table("audit_event")
    op.drop_index(op.f("ix_adjudication_detection_id"), table_name="adjudication")
    op.drop_table("adjudication")
    op.drop_table("review_policy")
