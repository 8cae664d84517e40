"""Store how each part's collision geometry departs from its mesh (parts.pieces_*), and
each grasp's pre-grasp clearance (grasps.clearance).

pieces_method: how the convex pieces were made ('hull', 'exact', 'coacd t=...');
pieces_excess / pieces_deficit [m]: the largest distance of the pieces outside the
mesh and of the mesh outside the pieces (graspdb.geometry.decompose.piece_error). Parts stored
before this revision keep NULL: rebuild them (graspdb build --force) to measure.
grasps.clearance [m] per side: the hand opens to width / 2 + clearance before it
closes (graspdb.offers.grasps); grasps stored before keep NULL, read as the old constant
JAW_CLEARANCE (10 mm).

Revision ID: 0005_piece_fidelity
Revises: 0004_part_repair
Create Date: 2026-12-16
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005_piece_fidelity"
down_revision = "0004_part_repair"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("parts") as batch:
        batch.add_column(sa.Column("pieces_method", sa.String(32), nullable=True))
        batch.add_column(sa.Column("pieces_excess", sa.Float(), nullable=True))
        batch.add_column(sa.Column("pieces_deficit", sa.Float(), nullable=True))
    with op.batch_alter_table("grasps") as batch:
        batch.add_column(sa.Column("clearance", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("grasps") as batch:
        batch.drop_column("clearance")
    with op.batch_alter_table("parts") as batch:
        batch.drop_column("pieces_deficit")
        batch.drop_column("pieces_excess")
        batch.drop_column("pieces_method")
