"""Parts, grippers, convex pieces, grasps, placements and grasps on the table.

Revision ID: 0001_parts
Revises:
Create Date: 2026-12-13
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001_parts"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "grippers",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=64), nullable=False),
        sa.Column("digest", sa.String(length=64), nullable=False),
        sa.Column("spec_json", sa.Text(), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_grippers")),
        sa.UniqueConstraint("digest", name=op.f("uq_grippers_digest")),
    )
    op.create_table(
        "parts",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=128), nullable=False),
        sa.Column("geometry_sha256", sa.String(length=64), nullable=False),
        sa.Column("file_sha256", sa.String(length=64), nullable=False),
        sa.Column("source_name", sa.String(length=512), nullable=False),
        sa.Column("scale", sa.Float(), nullable=False),
        sa.Column("n_vertices", sa.Integer(), nullable=False),
        sa.Column("vertices", sa.LargeBinary(), nullable=False),
        sa.Column("n_faces", sa.Integer(), nullable=False),
        sa.Column("faces", sa.LargeBinary(), nullable=False),
        sa.Column("volume", sa.Float(), nullable=False),
        sa.Column("com_x", sa.Float(), nullable=False),
        sa.Column("com_y", sa.Float(), nullable=False),
        sa.Column("com_z", sa.Float(), nullable=False),
        sa.Column("inertia", sa.LargeBinary(), nullable=False),
        sa.Column("gripper_id", sa.Integer(), nullable=False),
        sa.Column("params_json", sa.Text(), nullable=False),
        sa.Column("build_key", sa.String(length=64), nullable=False),
        sa.Column("repaired", sa.Text(), nullable=False),
        sa.Column("n_grasps", sa.Integer(), nullable=False),
        sa.Column("n_placements", sa.Integer(), nullable=False),
        sa.Column("build_seconds", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(
            ["gripper_id"], ["grippers.id"], name=op.f("fk_parts_gripper_id_grippers")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_parts")),
        sa.UniqueConstraint("geometry_sha256", name=op.f("uq_parts_geometry_sha256")),
        sa.UniqueConstraint("name", name=op.f("uq_parts_name")),
    )
    op.create_table(
        "convex_pieces",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("part_id", sa.Integer(), nullable=False),
        sa.Column("idx", sa.Integer(), nullable=False),
        sa.Column("n_vertices", sa.Integer(), nullable=False),
        sa.Column("vertices", sa.LargeBinary(), nullable=False),
        sa.Column("n_faces", sa.Integer(), nullable=False),
        sa.Column("faces", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(
            ["part_id"],
            ["parts.id"],
            name=op.f("fk_convex_pieces_part_id_parts"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_convex_pieces")),
        sa.UniqueConstraint("part_id", "idx", name=op.f("uq_convex_pieces_part_id")),
    )
    op.create_index("ix_convex_pieces_part_id", "convex_pieces", ["part_id"])
    op.create_table(
        "grasps",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("part_id", sa.Integer(), nullable=False),
        sa.Column("gripper_id", sa.Integer(), nullable=False),
        sa.Column("idx", sa.Integer(), nullable=False),
        *[sa.Column(f"p{i}_{a}", sa.Float(), nullable=False) for i in (0, 1) for a in "xyz"],
        sa.Column("width", sa.Float(), nullable=False),
        sa.Column("quality", sa.Float(), nullable=False),
        sa.Column("hand_in_part", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(
            ["gripper_id"], ["grippers.id"], name=op.f("fk_grasps_gripper_id_grippers")
        ),
        sa.ForeignKeyConstraint(
            ["part_id"], ["parts.id"], name=op.f("fk_grasps_part_id_parts"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_grasps")),
        sa.UniqueConstraint("part_id", "idx", name=op.f("uq_grasps_part_id")),
    )
    op.create_index("ix_grasps_part_id", "grasps", ["part_id"])
    op.create_table(
        "placements",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("part_id", sa.Integer(), nullable=False),
        sa.Column("idx", sa.Integer(), nullable=False),
        sa.Column("part_in_table", sa.LargeBinary(), nullable=False),
        sa.Column("margin", sa.Float(), nullable=False),
        sa.Column("n_grasps", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(
            ["part_id"],
            ["parts.id"],
            name=op.f("fk_placements_part_id_parts"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_placements")),
        sa.UniqueConstraint("part_id", "idx", name=op.f("uq_placements_part_id")),
    )
    op.create_index("ix_placements_part_id", "placements", ["part_id"])
    op.create_table(
        "placement_grasps",
        sa.Column("placement_id", sa.Integer(), nullable=False),
        sa.Column("grasp_id", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(
            ["grasp_id"],
            ["grasps.id"],
            name=op.f("fk_placement_grasps_grasp_id_grasps"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["placement_id"],
            ["placements.id"],
            name=op.f("fk_placement_grasps_placement_id_placements"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("placement_id", "grasp_id", name=op.f("pk_placement_grasps")),
    )
    op.create_index("ix_placement_grasps_grasp_id", "placement_grasps", ["grasp_id"])


def downgrade() -> None:
    for ix, table in (
        ("ix_placement_grasps_grasp_id", "placement_grasps"),
        ("ix_placements_part_id", "placements"),
        ("ix_grasps_part_id", "grasps"),
        ("ix_convex_pieces_part_id", "convex_pieces"),
    ):
        op.drop_index(ix, table_name=table)
    for table in ("placement_grasps", "placements", "grasps", "convex_pieces", "parts", "grippers"):
        op.drop_table(table)
