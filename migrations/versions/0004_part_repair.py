"""Store what the mesh repair did to each part (parts.repair_json).

A JSON object (``graspdb.parts.repair.RepairReport.to_json``): the operations, the
open and non-manifold edges of the input, the Hausdorff distance between the
input and the repaired surface (both directions, with the sampling step) and
the volumes before and after. Parts stored before this revision keep NULL
(their repair was recorded only as text in ``parts.repaired``).

Revision ID: 0004_part_repair
Revises: 0003_part_source_bytes
Create Date: 2026-12-16
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004_part_repair"
down_revision = "0003_part_source_bytes"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("parts") as batch:
        batch.add_column(sa.Column("repair_json", sa.Text(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("parts") as batch:
        batch.drop_column("repair_json")
