"""param leaves

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-22 09:40:00

The values inside runs' parameters by dotted path (``config.max_pushes``), for indexed filters
into parameters; filled from the parameters already recorded.
"""

from __future__ import annotations

import json

import sqlalchemy as sa
from alembic import op

from jenga_core.store.leaves import leaves

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "param_leaves",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("path", sa.String(length=400), nullable=False),
        sa.Column("value", sa.String(length=2000), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"]),
        sa.PrimaryKeyConstraint("run_id", "path"),
    )
    op.create_index("ix_param_leaves_path_value", "param_leaves", ["path", "value"], unique=False)
    conn = op.get_bind()
    table = sa.table("param_leaves", sa.column("run_id"), sa.column("path"), sa.column("value"))
    rows = []
    for run_id, key, text in conn.execute(sa.text("SELECT run_id, key, value FROM params WHERE value LIKE '{%'")):
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            continue
        rows += [{"run_id": run_id, "path": p, "value": v} for p, v in leaves({key: value}).items()]
        if len(rows) >= 10_000:
            op.bulk_insert(table, rows)
            rows = []
    if rows:
        op.bulk_insert(table, rows)


def downgrade() -> None:
    op.drop_index("ix_param_leaves_path_value", table_name="param_leaves")
    op.drop_table("param_leaves")
