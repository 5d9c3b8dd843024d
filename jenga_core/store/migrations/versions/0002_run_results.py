"""run results and summaries

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-22 09:10:00

A run's result document and its summary metrics, kept in the database. The summaries of runs
already recorded are filled from their rows (samples, pushes, games and mean score, extractions,
the last ELBO, the wall time); their documents lived only in the memory of the lab that ran them,
so none is made up.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

from jenga_core.store.summaries import recorded_summaries

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "run_results",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("document", sa.JSON(), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"]),
        sa.PrimaryKeyConstraint("run_id"),
    )
    op.create_table(
        "run_summaries",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("key", sa.String(length=200), nullable=False),
        sa.Column("value", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"]),
        sa.PrimaryKeyConstraint("run_id", "key"),
    )
    op.create_index("ix_run_summaries_key_value", "run_summaries", ["key", "value"], unique=False)
    conn = op.get_bind()
    rows = [
        {"run_id": run_id, "key": key, "value": value}
        for run_id, summary in recorded_summaries(conn).items()
        for key, value in summary.items()
    ]
    if rows:
        table = sa.table("run_summaries", sa.column("run_id"), sa.column("key"), sa.column("value"))
        op.bulk_insert(table, rows)


def downgrade() -> None:
    op.drop_index("ix_run_summaries_key_value", table_name="run_summaries")
    op.drop_table("run_summaries")
    op.drop_table("run_results")
