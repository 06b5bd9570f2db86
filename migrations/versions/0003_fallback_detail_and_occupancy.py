"""Per-step fallback detail (held, no_direction) and the predicate_activations table (occupancy).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("steps") as batch:
        batch.add_column(sa.Column("fallback_held", sa.Boolean))
        batch.add_column(sa.Column("no_direction", sa.Boolean))
    op.create_table(
        "predicate_activations",
        sa.Column("episode_id", sa.Integer, sa.ForeignKey("episodes.id", ondelete="CASCADE"), primary_key=True),
        sa.Column("predicate", sa.String(32), primary_key=True),
        sa.Column("margin_m", sa.Float, primary_key=True),
        sa.Column("active_steps", sa.Integer, nullable=False),
    )


def downgrade() -> None:
    op.drop_table("predicate_activations")
    with op.batch_alter_table("steps") as batch:
        batch.drop_column("no_direction")
        batch.drop_column("fallback_held")
