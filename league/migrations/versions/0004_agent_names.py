"""Agent names belong to someone: `agent_names`, back-filled from the agents already stored.

Each name's owner is the owner of its earliest agent (None, the operator, for agents
registered from the command line); the built-in teams' names are marked `builtin`, owned by
no one. A bundle stored under the version `builtin` (a user could upload `scripted@builtin`
and shadow the built-in team) keeps its rows under the version `was_builtin_<id>`, which no
manifest can spell, so the version names only built-ins from now on.

Also `uploads`, one row per bundle a user uploaded and the league registered (the
uploads-per-day quota counts them; deleting an agent keeps its row), back-filled from the
agents users own.

Revision ID: 0004
Revises: 0003
Created: 2026-12-17
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None

# the built-in teams at this revision (a migration does not read code that may change later;
# built-ins added since are registered, and their names marked, each time the league opens)
BUILTIN_NAMES = ("still", "random", "scripted", "chase")
BUILTIN_VERSION = "builtin"
RENAMED = "was_builtin_"

agents = sa.table(
    "agents",
    sa.column("id", sa.Integer()),
    sa.column("name", sa.String()),
    sa.column("version", sa.String()),
    sa.column("kind", sa.String()),
    sa.column("sha256", sa.String()),
    sa.column("owner_id", sa.Integer()),
    sa.column("created_at", sa.DateTime(timezone=True)),
)


def upgrade() -> None:
    names = op.create_table(
        "agent_names",
        sa.Column("name", sa.String(length=64), nullable=False),
        sa.Column("owner_id", sa.Integer(), nullable=True),
        sa.Column("builtin", sa.Boolean(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("transferred_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(
            ["owner_id"], ["users.id"], name=op.f("fk_agent_names_owner_id_users")
        ),
        sa.PrimaryKeyConstraint("name", name=op.f("pk_agent_names")),
    )
    op.create_index(op.f("ix_agent_names_owner_id"), "agent_names", ["owner_id"])
    bind = op.get_bind()
    impostors = bind.execute(
        sa.select(agents.c.id).where(
            agents.c.version == BUILTIN_VERSION, agents.c.sha256.is_not(None)
        )
    ).scalars()
    for agent_id in list(impostors):
        bind.execute(
            agents.update().where(agents.c.id == agent_id).values(version=f"{RENAMED}{agent_id}")
        )
    rows = bind.execute(
        sa.select(agents.c.name, agents.c.kind, agents.c.owner_id, agents.c.created_at).order_by(
            agents.c.created_at, agents.c.id
        )
    ).all()
    first: dict[str, dict] = {}
    for name, kind, owner_id, created_at in rows:
        builtin = name in BUILTIN_NAMES or kind == "builtin"
        if name not in first:  # the earliest agent of a name owns it
            first[name] = {"name": name, "owner_id": owner_id, "builtin": builtin,
                           "created_at": created_at, "transferred_at": None}  # fmt: skip
        if builtin:  # a built-in's name is no one's, whoever uploaded under it first
            first[name] |= {"owner_id": None, "builtin": True}
    if first:
        op.bulk_insert(names, list(first.values()))
    uploads = op.create_table(
        "uploads",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("user_id", sa.Integer(), nullable=False),
        sa.Column("sha256", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["user_id"], ["users.id"], name=op.f("fk_uploads_user_id_users"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_uploads")),
    )
    op.create_index(op.f("ix_uploads_user_id"), "uploads", ["user_id"])
    op.create_index(op.f("ix_uploads_created_at"), "uploads", ["created_at"])
    owned = bind.execute(
        sa.select(agents.c.owner_id, agents.c.sha256, agents.c.created_at).where(
            agents.c.owner_id.is_not(None), agents.c.sha256.is_not(None)
        )
    ).all()
    if owned:
        op.bulk_insert(uploads, [{"user_id": u, "sha256": h, "created_at": t}
                                 for u, h, t in owned])  # fmt: skip


def downgrade() -> None:
    op.drop_index(op.f("ix_uploads_created_at"), table_name="uploads")
    op.drop_index(op.f("ix_uploads_user_id"), table_name="uploads")
    op.drop_table("uploads")
    bind = op.get_bind()
    renamed = bind.execute(
        sa.select(agents.c.id, agents.c.name).where(
            agents.c.version.startswith(RENAMED, autoescape=True)
        )
    ).all()
    for agent_id, name in renamed:
        taken = bind.execute(
            sa.select(agents.c.id).where(agents.c.name == name, agents.c.version == BUILTIN_VERSION)
        ).first()
        if taken is None:
            bind.execute(
                agents.update().where(agents.c.id == agent_id).values(version=BUILTIN_VERSION)
            )
    op.drop_index(op.f("ix_agent_names_owner_id"), table_name="agent_names")
    op.drop_table("agent_names")
