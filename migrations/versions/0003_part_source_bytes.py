"""Keep each part's mesh file as given (parts.source_bytes).

Plans of tasks that name stored parts then point at the original file, with
the original sha256. Parts stored before this revision keep NULL (their mesh
is exported from the stored vertices and faces instead).

Revision ID: 0003_part_source_bytes
Revises: 0002_assemblies
Create Date: 2026-12-13
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003_part_source_bytes"
down_revision = "0002_assemblies"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("parts") as batch:
        batch.add_column(sa.Column("source_bytes", sa.LargeBinary(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("parts") as batch:
        batch.drop_column("source_bytes")
