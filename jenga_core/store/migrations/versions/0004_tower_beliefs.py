"""tower beliefs

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-23 10:00:00

A game's belief over its tower (P(loose) of each block) before its first push and after each
one, for games that choose their blocks by it. Runs recorded before it chose at random and kept
no such belief: nothing is filled.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "tower_beliefs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("tower_id", sa.Integer(), nullable=False),
        sa.Column("pushes", sa.Integer(), nullable=False),
        sa.Column("loose", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"]),
        sa.ForeignKeyConstraint(["tower_id"], ["towers.id"]),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("tower_id", "pushes"),
    )
    op.create_index(
        "ix_tower_beliefs_run_tower_pushes", "tower_beliefs", ["run_id", "tower_id", "pushes"], unique=False
    )


def downgrade() -> None:
    op.drop_index("ix_tower_beliefs_run_tower_pushes", table_name="tower_beliefs")
    op.drop_table("tower_beliefs")
