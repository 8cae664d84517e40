"""Grasps per gripper: a part holds one grasp set for each gripper it was built for.

New table ``grasp_sets`` (part, gripper, the set's build key and parameters, grasp count,
build time), one per (part, gripper). ``grasps`` belong to a set (``grasp_set_id``, its
``idx`` unique within the set) instead of carrying a gripper; ``parts`` keep what does
not depend on the gripper (mesh, convex pieces, placements) and lose ``gripper_id`` and
``n_grasps``; ``placements.n_grasps`` goes (the count depends on the gripper: it is the
number of the placement's ``placement_grasps`` of that gripper's set). ``assemblies``
gain ``gripper_id``: a pair holds candidates for each gripper.

Upgrade: every part's grasps become its one set (id = the part's id, with the part's
build key, parameters and counts); each assembly takes the gripper of its part A. The
part rows' build key is not the new part-level key, so the next ``graspdb build`` of a
part rebuilds it once.
Downgrade: each part keeps the set built first; the other sets (their grasps, placement
grasps and the other grippers' assemblies) are deleted.

Revision ID: 0006_grasp_sets
Revises: 0005_piece_fidelity
Create Date: 2026-12-16
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0006_grasp_sets"
down_revision = "0005_piece_fidelity"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "grasp_sets",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("part_id", sa.Integer(), nullable=False),
        sa.Column("gripper_id", sa.Integer(), nullable=False),
        sa.Column("build_key", sa.String(length=64), nullable=False),
        sa.Column("params_json", sa.Text(), nullable=False),
        sa.Column("n_grasps", sa.Integer(), nullable=False),
        sa.Column("build_seconds", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(
            ["gripper_id"], ["grippers.id"], name=op.f("fk_grasp_sets_gripper_id_grippers")
        ),
        sa.ForeignKeyConstraint(
            ["part_id"], ["parts.id"], name=op.f("fk_grasp_sets_part_id_parts"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_grasp_sets")),
        sa.UniqueConstraint("part_id", "gripper_id", name=op.f("uq_grasp_sets_part_id")),
    )
    op.execute(
        "INSERT INTO grasp_sets (id, part_id, gripper_id, build_key, params_json, n_grasps, "
        "build_seconds) SELECT id, id, gripper_id, build_key, params_json, n_grasps, "
        "build_seconds FROM parts"
    )
    with op.batch_alter_table("grasps") as batch:
        batch.add_column(sa.Column("grasp_set_id", sa.Integer(), nullable=True))
    op.execute("UPDATE grasps SET grasp_set_id = part_id")  # each part's set has its id
    with op.batch_alter_table("grasps") as batch:
        batch.alter_column("grasp_set_id", existing_type=sa.Integer(), nullable=False)
        batch.create_foreign_key(
            op.f("fk_grasps_grasp_set_id_grasp_sets"),
            "grasp_sets",
            ["grasp_set_id"],
            ["id"],
            ondelete="CASCADE",
        )
        batch.drop_constraint("uq_grasps_part_id", type_="unique")
        batch.create_unique_constraint(op.f("uq_grasps_grasp_set_id"), ["grasp_set_id", "idx"])
        batch.drop_constraint("fk_grasps_gripper_id_grippers", type_="foreignkey")
        batch.drop_column("gripper_id")
    op.create_index("ix_grasps_grasp_set_id", "grasps", ["grasp_set_id"])
    with op.batch_alter_table("assemblies") as batch:
        batch.add_column(sa.Column("gripper_id", sa.Integer(), nullable=True))
    op.execute(
        "UPDATE assemblies SET gripper_id = "
        "(SELECT gripper_id FROM parts WHERE parts.id = assemblies.part_a_id)"
    )
    with op.batch_alter_table("assemblies") as batch:
        batch.alter_column("gripper_id", existing_type=sa.Integer(), nullable=False)
        batch.create_foreign_key(
            op.f("fk_assemblies_gripper_id_grippers"), "grippers", ["gripper_id"], ["id"]
        )
    with op.batch_alter_table("placements") as batch:
        batch.drop_column("n_grasps")
    with op.batch_alter_table("parts") as batch:
        batch.drop_constraint("fk_parts_gripper_id_grippers", type_="foreignkey")
        batch.drop_column("gripper_id")
        batch.drop_column("n_grasps")


def downgrade() -> None:
    # Keep each part's first set; delete the others with what depends on them.
    op.execute(
        "DELETE FROM grasps WHERE grasp_set_id NOT IN "
        "(SELECT MIN(id) FROM grasp_sets GROUP BY part_id)"
    )
    op.execute(
        "DELETE FROM grasp_sets WHERE id NOT IN (SELECT MIN(id) FROM grasp_sets GROUP BY part_id)"
    )
    op.execute(
        "DELETE FROM assemblies WHERE gripper_id != "
        "(SELECT gripper_id FROM grasp_sets WHERE grasp_sets.part_id = assemblies.part_a_id)"
    )
    # Foreign keys are off while migrating: remove the rows the cascades would have.
    op.execute("DELETE FROM placement_grasps WHERE grasp_id NOT IN (SELECT id FROM grasps)")
    op.execute("DELETE FROM candidate_grasps WHERE grasp_id NOT IN (SELECT id FROM grasps)")
    op.execute(
        "DELETE FROM candidate_grasps WHERE candidate_id NOT IN "
        "(SELECT id FROM assembly_candidates)"
    )
    op.execute(
        "DELETE FROM assembly_candidates WHERE assembly_id NOT IN (SELECT id FROM assemblies)"
    )
    with op.batch_alter_table("parts") as batch:
        batch.add_column(sa.Column("gripper_id", sa.Integer(), nullable=True))
        batch.add_column(sa.Column("n_grasps", sa.Integer(), nullable=True))
    op.execute(
        "UPDATE parts SET gripper_id = (SELECT gripper_id FROM grasp_sets s WHERE s.part_id = "
        "parts.id), n_grasps = (SELECT n_grasps FROM grasp_sets s WHERE s.part_id = parts.id), "
        "build_key = (SELECT build_key FROM grasp_sets s WHERE s.part_id = parts.id)"
    )
    # A part without a grasp set cannot be stored at 0005: drop it and what depends on it.
    orphan = "(SELECT id FROM parts WHERE gripper_id IS NULL)"
    op.execute(f"DELETE FROM assemblies WHERE part_a_id IN {orphan} OR part_b_id IN {orphan}")
    op.execute(
        "DELETE FROM assembly_candidates WHERE assembly_id NOT IN (SELECT id FROM assemblies)"
    )
    op.execute(
        "DELETE FROM candidate_grasps WHERE candidate_id NOT IN "
        "(SELECT id FROM assembly_candidates)"
    )
    op.execute(
        "DELETE FROM placement_grasps WHERE placement_id IN "
        f"(SELECT id FROM placements WHERE part_id IN {orphan})"
    )
    op.execute(f"DELETE FROM placements WHERE part_id IN {orphan}")
    op.execute(f"DELETE FROM convex_pieces WHERE part_id IN {orphan}")
    op.execute("DELETE FROM parts WHERE gripper_id IS NULL")
    with op.batch_alter_table("parts") as batch:
        batch.alter_column("gripper_id", existing_type=sa.Integer(), nullable=False)
        batch.alter_column("n_grasps", existing_type=sa.Integer(), nullable=False)
        batch.create_foreign_key(
            op.f("fk_parts_gripper_id_grippers"), "grippers", ["gripper_id"], ["id"]
        )
    with op.batch_alter_table("placements") as batch:
        batch.add_column(sa.Column("n_grasps", sa.Integer(), nullable=True))
    op.execute(
        "UPDATE placements SET n_grasps = (SELECT COUNT(*) FROM placement_grasps g "
        "WHERE g.placement_id = placements.id)"
    )
    with op.batch_alter_table("placements") as batch:
        batch.alter_column("n_grasps", existing_type=sa.Integer(), nullable=False)
    with op.batch_alter_table("assemblies") as batch:
        batch.drop_constraint("fk_assemblies_gripper_id_grippers", type_="foreignkey")
        batch.drop_column("gripper_id")
    op.drop_index("ix_grasps_grasp_set_id", table_name="grasps")
    with op.batch_alter_table("grasps") as batch:
        batch.add_column(sa.Column("gripper_id", sa.Integer(), nullable=True))
    op.execute(
        "UPDATE grasps SET gripper_id = "
        "(SELECT gripper_id FROM grasp_sets s WHERE s.id = grasps.grasp_set_id)"
    )
    with op.batch_alter_table("grasps") as batch:
        batch.alter_column("gripper_id", existing_type=sa.Integer(), nullable=False)
        batch.create_foreign_key(
            op.f("fk_grasps_gripper_id_grippers"), "grippers", ["gripper_id"], ["id"]
        )
        batch.drop_constraint("uq_grasps_grasp_set_id", type_="unique")
        batch.create_unique_constraint(op.f("uq_grasps_part_id"), ["part_id", "idx"])
        batch.drop_constraint("fk_grasps_grasp_set_id_grasp_sets", type_="foreignkey")
        batch.drop_column("grasp_set_id")
    op.drop_table("grasp_sets")
