"""Arm identity columns, forecast error and inherited steps per episode, the process that owns a run.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-14

- arms: ``workcell_digest`` (content digest of the resolved workcell the arm
  ran), ``max_steps`` (the effective step cap), ``backend`` (the stepping
  path), ``policy_digest`` (checkpoint content hash, empty for scripted
  policies). The full identity stays in ``config_json``; these are for SQL.
- episodes: ``forecast_err_median_m`` / ``forecast_err_p90_m`` (one-step
  error of the filter's forecast while the payload is carried),
  ``inherited_steps`` (steps taken from a shared trunk instead of simulated)
  and ``tightest_contact_m`` (the tightest simultaneous clearance over the
  steps in contact; NULL if never in contact), which tells hazard events
  with contact from those without at any allowance.
- runs: ``pid`` of the process that ran it, so a run whose process died can be
  told from one still running.
"""

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("arms") as batch:
        batch.add_column(sa.Column("workcell_digest", sa.String(64)))
        batch.add_column(sa.Column("max_steps", sa.Integer))
        batch.add_column(sa.Column("backend", sa.String(32)))
        batch.add_column(sa.Column("policy_digest", sa.String(64)))
    with op.batch_alter_table("episodes") as batch:
        batch.add_column(sa.Column("forecast_err_median_m", sa.Float))
        batch.add_column(sa.Column("forecast_err_p90_m", sa.Float))
        batch.add_column(sa.Column("inherited_steps", sa.Integer, nullable=False, server_default="0"))
        batch.add_column(sa.Column("tightest_contact_m", sa.Float))
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("pid", sa.Integer))


def downgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("pid")
    with op.batch_alter_table("episodes") as batch:
        batch.drop_column("tightest_contact_m")
        batch.drop_column("inherited_steps")
        batch.drop_column("forecast_err_p90_m")
        batch.drop_column("forecast_err_median_m")
    with op.batch_alter_table("arms") as batch:
        batch.drop_column("policy_digest")
        batch.drop_column("backend")
        batch.drop_column("max_steps")
        batch.drop_column("workcell_digest")
