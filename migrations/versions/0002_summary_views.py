"""Views: episode_pair_clearance (tightest clearance per module pair) and arm_summary.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13
"""

from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

PAIR_VIEW = """
CREATE VIEW episode_pair_clearance AS
SELECT e.id AS episode_id, e.arm_id AS arm_id, e.seed AS seed, p.module AS module,
       MIN(p.pair_m) AS tightest_m
FROM episodes e
JOIN (SELECT episode_id, t, module, MAX(true_m) AS pair_m
      FROM step_clearances GROUP BY episode_id, t, module) p
  ON p.episode_id = e.id
GROUP BY e.id, e.arm_id, e.seed, p.module
"""

# Hazard at the default 20 mm allowance: an episode is a hazard iff its tightest
# simultaneous clearance (min over steps and pairs of the larger clearance) is <= 20 mm.
SUMMARY_VIEW = """
CREATE VIEW arm_summary AS
SELECT a.id AS arm_id, a.config_hash, a.workcell, a.policy, a.predicate, a.margin_m, a.floor_m,
       a.fallback, a.horizon, a.noise_kind, a.noise_sigma_m,
       COUNT(e.id) AS episodes,
       AVG(CASE WHEN e.success THEN 1.0 ELSE 0.0 END) AS success_rate,
       AVG(CASE WHEN e.tightest_clearance_m <= 0.020 THEN 1.0 ELSE 0.0 END) AS hazard_rate,
       CAST(SUM(e.interventions) AS FLOAT) / NULLIF(SUM(e.steps), 0) AS intervention_rate
FROM arms a
LEFT JOIN episodes e ON e.arm_id = a.id AND e.status = 'ok'
GROUP BY a.id, a.config_hash, a.workcell, a.policy, a.predicate, a.margin_m, a.floor_m,
         a.fallback, a.horizon, a.noise_kind, a.noise_sigma_m
"""


def upgrade() -> None:
    op.execute(PAIR_VIEW)
    op.execute(SUMMARY_VIEW)


def downgrade() -> None:
    op.execute("DROP VIEW arm_summary")
    op.execute("DROP VIEW episode_pair_clearance")
