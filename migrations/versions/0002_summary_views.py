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
SELECT a.id AS arm_id, a.config_hash, a.workcell, a.policy, a.predicate, a.margin_m, a.floor_m,
       a.fallback, a.horizon, a.noise_kind, a.noise_sigma_m,
       COUNT(e.id) AS episodes,
       AVG(CASE WHEN e.success THEN {one} ELSE {zero} END) AS success_rate,
       AVG(CASE WHEN e.tightest_clearance_m <= 0.020 THEN {one} ELSE {zero} END) AS hazard_rate,
       CAST(SUM(e.interventions) AS FLOAT) / NULLIF(SUM(e.steps), 0) AS intervention_rate
FROM arms a
LEFT JOIN episodes e ON e.arm_id = a.id AND e.status = 'ok'
GROUP BY a.id, a.config_hash, a.workcell, a.policy, a.predicate, a.margin_m, a.floor_m,
         a.fallback, a.horizon, a.noise_kind, a.noise_sigma_m
"""


def _create_view(name: str, body: str) -> None:
    # The same view on every server. On SQLite the statement is exactly the
    # one this revision always ran (sqlite_master keeps it, and the
    # fixture files hold it): plain 1.0/0.0, whose average SQLite gives as a
    # float. PostgreSQL would average those as numeric (a Decimal in Python),
    # so elsewhere they are cast to double precision.
    bind = op.get_bind()
    one, zero = ("1.0", "0.0") if bind.dialect.name == "sqlite" else ("CAST(1.0 AS DOUBLE PRECISION)", "CAST(0.0 AS DOUBLE PRECISION)")
    op.execute(f"DROP VIEW IF EXISTS {name}")
    op.execute(f"CREATE VIEW {name} AS\n" + body.lstrip("\n").format(one=one, zero=zero))


def upgrade() -> None:
    _create_view("episode_pair_clearance", PAIR_VIEW)
    _create_view("arm_summary", SUMMARY_VIEW)


def downgrade() -> None:
    op.execute("DROP VIEW IF EXISTS arm_summary")
    op.execute("DROP VIEW IF EXISTS episode_pair_clearance")
