"""Provenance of every run: twoterm's commit, the numerical libraries, CPU, BLAS, OS, executor and workers.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-19

runs gains one column per field of ``twoterm_cli.store.provenance.Provenance``
(``package_version`` already held twoterm's version). Runs stored before this
revision keep NULL there, which every reader shows as "unknown": what
produced them was not recorded and is not guessed.
"""

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None

_COLUMNS = [
    ("git_commit", sa.String(64)), ("python_version", sa.String(64)), ("numpy_version", sa.String(64)),
    ("mujoco_version", sa.String(64)), ("robosuite_version", sa.String(64)), ("torch_version", sa.String(64)),
    ("numba_version", sa.String(255)),
    ("libero_versions", sa.Text), ("cpu_model", sa.String(255)), ("cpu_flags", sa.Text), ("numpy_simd", sa.Text),
    ("blas", sa.Text), ("os", sa.String(255)), ("numerics_env", sa.Text), ("executor", sa.String(16)),
    ("workers", sa.Integer),
]


def upgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        for name, type_ in _COLUMNS:
            batch.add_column(sa.Column(name, type_))


def downgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        for name, _ in reversed(_COLUMNS):
            batch.drop_column(name)
