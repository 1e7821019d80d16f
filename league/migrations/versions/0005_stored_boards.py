"""Leaderboards as stored results: `boards`, one row per scope (the whole league, or one
tournament), written by the tournament worker's board keeper (`league.boards`) and read by
the web service, which never fits ratings in a request. Empty at first: the keeper fits the
boards of the matches already stored when it starts.

Revision ID: 0005
Revises: 0004
Created: 2026-12-17
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "boards",
        sa.Column("scope", sa.String(length=32), nullable=False),
        sa.Column("tournament_id", sa.Integer(), nullable=True),
        sa.Column("version", sa.String(length=200), nullable=False),
        sa.Column("matches", sa.Integer(), nullable=False),
        sa.Column("intervals", sa.String(length=16), nullable=False),
        sa.Column("rows", sa.JSON(), nullable=False),
        sa.Column("head_to_head", sa.JSON(), nullable=False),
        sa.Column("pairings", sa.JSON(), nullable=False),
        sa.Column("fitted_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("fit_s", sa.Float(), nullable=False),
        sa.Column("bootstrap_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(
            ["tournament_id"],
            ["tournaments.id"],
            name=op.f("fk_boards_tournament_id_tournaments"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("scope", name=op.f("pk_boards")),
    )
    op.create_index(op.f("ix_boards_tournament_id"), "boards", ["tournament_id"])


def downgrade() -> None:
    op.drop_index(op.f("ix_boards_tournament_id"), table_name="boards")
    op.drop_table("boards")
