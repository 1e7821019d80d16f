"""Tournaments: the recent play rate is `matches_per_s` (it read as metres per second).

Revision ID: 0003
Revises: 0002
Created: 2026-12-16
"""

from __future__ import annotations

from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # batch mode: SQLite before 3.25 cannot rename a column in place; the copy keeps the rows
    with op.batch_alter_table("tournaments") as batch:
        batch.alter_column("rate_mps", new_column_name="matches_per_s")


def downgrade() -> None:
    with op.batch_alter_table("tournaments") as batch:
        batch.alter_column("matches_per_s", new_column_name="rate_mps")
