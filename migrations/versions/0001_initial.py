"""Initial schema: runs, arms, episodes, steps, step_clearances.

Revision ID: 0001
Revises:
Create Date: 2026-12-13
"""

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "runs",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("command", sa.String(64), nullable=False),
        sa.Column("argv", sa.Text, nullable=False),
        sa.Column("started_at", sa.DateTime, nullable=False),
        sa.Column("finished_at", sa.DateTime),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("package_version", sa.String(32), nullable=False),
        sa.Column("host", sa.String(255), nullable=False),
    )
    op.create_table(
        "arms",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("config_hash", sa.String(64), nullable=False, unique=True),
        sa.Column("workcell", sa.String(255), nullable=False),
        sa.Column("policy", sa.String(255), nullable=False),
        sa.Column("predicate", sa.String(32), nullable=False),
        sa.Column("margin_m", sa.Float),
        sa.Column("floor_m", sa.Float),
        sa.Column("fallback", sa.String(32)),
        sa.Column("horizon", sa.Integer, nullable=False),
        sa.Column("noise_kind", sa.String(16), nullable=False),
        sa.Column("noise_sigma_m", sa.Float, nullable=False),
        sa.Column("config_json", sa.Text, nullable=False),
    )
    op.create_table(
        "episodes",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("arm_id", sa.Integer, sa.ForeignKey("arms.id"), nullable=False, index=True),
        sa.Column("run_id", sa.Integer, sa.ForeignKey("runs.id"), nullable=False, index=True),
        sa.Column("seed", sa.Integer, nullable=False),
        sa.Column("status", sa.String(8), nullable=False),
        sa.Column("error", sa.Text),
        sa.Column("success", sa.Boolean),
        sa.Column("steps", sa.Integer, nullable=False),
        sa.Column("interventions", sa.Integer, nullable=False),
        sa.Column("contact_steps", sa.Integer, nullable=False),
        sa.Column("tightest_clearance_m", sa.Float),
        sa.Column("n_modules", sa.Integer, nullable=False),
        sa.Column("wall_s", sa.Float),
        sa.UniqueConstraint("arm_id", "seed", name="uq_episodes_arm_seed"),
    )
    op.create_table(
        "steps",
        sa.Column("episode_id", sa.Integer, sa.ForeignKey("episodes.id", ondelete="CASCADE"), primary_key=True),
        sa.Column("t", sa.Integer, primary_key=True),
        sa.Column("payload_x_m", sa.Float, nullable=False),
        sa.Column("payload_y_m", sa.Float, nullable=False),
        sa.Column("payload_z_m", sa.Float, nullable=False),
        sa.Column("rejected", sa.Boolean, nullable=False),
        sa.Column("fallback", sa.String(32)),
        sa.Column("slack_m", sa.Float),
        sa.Column("contact", sa.Boolean, nullable=False),
        sa.Column("cmd_dx", sa.Float, nullable=False),
        sa.Column("cmd_dy", sa.Float, nullable=False),
        sa.Column("cmd_dz", sa.Float, nullable=False),
        sa.Column("exec_dx", sa.Float, nullable=False),
        sa.Column("exec_dy", sa.Float, nullable=False),
        sa.Column("exec_dz", sa.Float, nullable=False),
    )
    op.create_table(
        "step_clearances",
        sa.Column("episode_id", sa.Integer, sa.ForeignKey("episodes.id", ondelete="CASCADE"), primary_key=True),
        sa.Column("t", sa.Integer, primary_key=True),
        sa.Column("module", sa.Integer, primary_key=True),
        sa.Column("terminal", sa.Integer, primary_key=True),
        sa.Column("true_m", sa.Float, nullable=False),
        sa.Column("seen_m", sa.Float, nullable=False),
    )


def downgrade() -> None:
    for table in ("step_clearances", "steps", "episodes", "arms", "runs"):
        op.drop_table(table)
