"""The standing ladder: `agents.ladder` (an agent's owner may keep it off the ladder; every
agent stored so far is on it) and `tournaments.ladder_key` (a ladder's mode and variation
profile, "match/standard"; unique, so there is one ladder of each, however many workers
create it at once; None for every other tournament).

Revision ID: 0006
Revises: 0005
Created: 2026-12-17
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("agents", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("ladder", sa.Boolean(), server_default=sa.true(), nullable=False)
        )
    with op.batch_alter_table("tournaments", schema=None) as batch_op:
        batch_op.add_column(sa.Column("ladder_key", sa.String(length=64), nullable=True))
        batch_op.create_index(batch_op.f("ix_tournaments_ladder_key"), ["ladder_key"], unique=True)


def downgrade() -> None:
    with op.batch_alter_table("tournaments", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_tournaments_ladder_key"))
        batch_op.drop_column("ladder_key")
    with op.batch_alter_table("agents", schema=None) as batch_op:
        batch_op.drop_column("ladder")
