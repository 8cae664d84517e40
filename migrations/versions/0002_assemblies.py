"""Assemblies: part pairs, their candidates (accepted and rejected) and candidate grasps.

Revision ID: 0002_assemblies
Revises: 0001_parts
Create Date: 2026-12-13
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002_assemblies"
down_revision = "0001_parts"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "assemblies",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("part_a_id", sa.Integer(), nullable=False),
        sa.Column("part_b_id", sa.Integer(), nullable=False),
        sa.Column("relative", sa.LargeBinary(), nullable=False),
        sa.Column("key", sa.String(length=64), nullable=False),
        sa.Column("params_json", sa.Text(), nullable=False),
        sa.Column("penetration", sa.Float(), nullable=False),
        sa.Column("n_candidates", sa.Integer(), nullable=False),
        sa.Column("n_accepted", sa.Integer(), nullable=False),
        sa.Column("build_seconds", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(
            ["part_a_id"],
            ["parts.id"],
            name=op.f("fk_assemblies_part_a_id_parts"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["part_b_id"],
            ["parts.id"],
            name=op.f("fk_assemblies_part_b_id_parts"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_assemblies")),
        sa.UniqueConstraint("key", name=op.f("uq_assemblies_key")),
    )
    op.create_index("ix_assemblies_part_a_id", "assemblies", ["part_a_id"])
    op.create_index("ix_assemblies_part_b_id", "assemblies", ["part_b_id"])
    op.create_table(
        "assembly_candidates",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("assembly_id", sa.Integer(), nullable=False),
        sa.Column("idx", sa.Integer(), nullable=False),
        sa.Column("base", sa.String(length=1), nullable=False),
        sa.Column("placement_id", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("dir_x", sa.Float(), nullable=False),
        sa.Column("dir_y", sa.Float(), nullable=False),
        sa.Column("dir_z", sa.Float(), nullable=False),
        sa.Column("retract_distance", sa.Float(), nullable=False),
        sa.Column("score", sa.Float(), nullable=False),
        sa.Column("base_pose", sa.LargeBinary(), nullable=False),
        sa.Column("assembled_pose", sa.LargeBinary(), nullable=False),
        sa.Column("retracted_pose", sa.LargeBinary(), nullable=False),
        sa.Column("n_other_grasps", sa.Integer(), nullable=False),
        sa.Column("n_base_grasps", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(
            ["assembly_id"],
            ["assemblies.id"],
            name=op.f("fk_assembly_candidates_assembly_id_assemblies"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["placement_id"],
            ["placements.id"],
            name=op.f("fk_assembly_candidates_placement_id_placements"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_assembly_candidates")),
        sa.UniqueConstraint("assembly_id", "idx", name=op.f("uq_assembly_candidates_assembly_id")),
    )
    op.create_index("ix_assembly_candidates_assembly_id", "assembly_candidates", ["assembly_id"])
    op.create_table(
        "candidate_grasps",
        sa.Column("candidate_id", sa.Integer(), nullable=False),
        sa.Column("role", sa.String(length=8), nullable=False),
        sa.Column("grasp_id", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(
            ["candidate_id"],
            ["assembly_candidates.id"],
            name=op.f("fk_candidate_grasps_candidate_id_assembly_candidates"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["grasp_id"],
            ["grasps.id"],
            name=op.f("fk_candidate_grasps_grasp_id_grasps"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint(
            "candidate_id", "role", "grasp_id", name=op.f("pk_candidate_grasps")
        ),
    )
    op.create_index("ix_candidate_grasps_grasp_id", "candidate_grasps", ["grasp_id"])


def downgrade() -> None:
    op.drop_index("ix_candidate_grasps_grasp_id", table_name="candidate_grasps")
    op.drop_table("candidate_grasps")
    op.drop_index("ix_assembly_candidates_assembly_id", table_name="assembly_candidates")
    op.drop_table("assembly_candidates")
    op.drop_index("ix_assemblies_part_b_id", table_name="assemblies")
    op.drop_index("ix_assemblies_part_a_id", table_name="assemblies")
    op.drop_table("assemblies")
