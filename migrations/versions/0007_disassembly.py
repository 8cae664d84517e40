"""Disassemblies: assemblies of two or more parts (graspdb-task/2), their stances and
disassembly graphs (graspdb.sequences.disassembly): sub-assemblies as nodes, removals tried as
edges (the rejected ones with their reasons), each accepted removal's directions with
the grasps valid at both ends.

Revision ID: 0007_disassembly
Revises: 0006_grasp_sets
Create Date: 2026-12-16

(Written in parallel with 0006 (grippers) and re-chained after it when merged.)
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007_disassembly"
down_revision = "0006_grasp_sets"
branch_labels = None
depends_on = None


def _fk(cols, table, name, **kw):
    return sa.ForeignKeyConstraint(cols, [f"{table}.id"], name=op.f(name), **kw)


def upgrade() -> None:
    op.create_table(
        "disassemblies",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("key", sa.String(length=64), nullable=False),
        sa.Column("content", sa.String(length=64), nullable=False),
        sa.Column("gripper_id", sa.Integer(), nullable=False),
        sa.Column("n_parts", sa.Integer(), nullable=False),
        sa.Column("params_json", sa.Text(), nullable=False),
        sa.Column("stats_json", sa.Text(), nullable=False),
        sa.Column("n_stances", sa.Integer(), nullable=False),
        sa.Column("n_nodes", sa.Integer(), nullable=False),
        sa.Column("n_edges", sa.Integer(), nullable=False),
        sa.Column("build_seconds", sa.Float(), nullable=False),
        _fk(["gripper_id"], "grippers", "fk_disassemblies_gripper_id_grippers"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_disassemblies")),
        sa.UniqueConstraint("key", name=op.f("uq_disassemblies_key")),
    )
    op.create_index("ix_disassemblies_content", "disassemblies", ["content"])
    op.create_table(
        "disassembly_parts",
        sa.Column("disassembly_id", sa.Integer(), nullable=False),
        sa.Column("idx", sa.Integer(), nullable=False),
        sa.Column("part_id", sa.Integer(), nullable=False),
        sa.Column("assembled", sa.LargeBinary(), nullable=False),
        _fk(
            ["disassembly_id"],
            "disassemblies",
            "fk_disassembly_parts_disassembly_id_disassemblies",
            ondelete="CASCADE",
        ),
        _fk(["part_id"], "parts", "fk_disassembly_parts_part_id_parts", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("disassembly_id", "idx", name=op.f("pk_disassembly_parts")),
    )
    op.create_index("ix_disassembly_parts_part_id", "disassembly_parts", ["part_id"])
    op.create_table(
        "disassembly_stances",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("disassembly_id", sa.Integer(), nullable=False),
        sa.Column("idx", sa.Integer(), nullable=False),
        sa.Column("number", sa.Integer(), nullable=False),
        sa.Column("part_idx", sa.Integer(), nullable=False),
        sa.Column("placement_idx", sa.Integer(), nullable=False),
        sa.Column("frame", sa.LargeBinary(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("score", sa.Float(), nullable=False),
        sa.Column("bases_json", sa.Text(), nullable=False),
        sa.Column("rests_json", sa.Text(), nullable=False),
        sa.Column("searched", sa.Integer(), nullable=False),
        _fk(
            ["disassembly_id"],
            "disassemblies",
            "fk_disassembly_stances_disassembly_id_disassemblies",
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_disassembly_stances")),
        sa.UniqueConstraint(
            "disassembly_id", "idx", name=op.f("uq_disassembly_stances_disassembly_id")
        ),
    )
    op.create_table(
        "disassembly_nodes",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("stance_id", sa.Integer(), nullable=False),
        sa.Column("mask", sa.String(length=16), nullable=False),
        sa.Column("n_parts", sa.Integer(), nullable=False),
        sa.Column("stands", sa.Integer(), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("expanded", sa.Integer(), nullable=False),
        sa.Column("base", sa.Integer(), nullable=False),
        sa.Column("complete", sa.Integer(), nullable=False),
        _fk(
            ["stance_id"],
            "disassembly_stances",
            "fk_disassembly_nodes_stance_id_disassembly_stances",
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_disassembly_nodes")),
        sa.UniqueConstraint("stance_id", "mask", name=op.f("uq_disassembly_nodes_stance_id")),
    )
    op.create_index("ix_disassembly_nodes_stance_id", "disassembly_nodes", ["stance_id"])
    op.create_table(
        "disassembly_edges",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("node_id", sa.Integer(), nullable=False),
        sa.Column("part_idx", sa.Integer(), nullable=False),
        sa.Column("child_id", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("score", sa.Float(), nullable=False),
        _fk(
            ["node_id"],
            "disassembly_nodes",
            "fk_disassembly_edges_node_id_disassembly_nodes",
            ondelete="CASCADE",
        ),
        _fk(
            ["child_id"],
            "disassembly_nodes",
            "fk_disassembly_edges_child_id_disassembly_nodes",
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_disassembly_edges")),
        sa.UniqueConstraint("node_id", "part_idx", name=op.f("uq_disassembly_edges_node_id")),
    )
    op.create_index("ix_disassembly_edges_node_id", "disassembly_edges", ["node_id"])
    op.create_index("ix_disassembly_edges_child_id", "disassembly_edges", ["child_id"])
    op.create_table(
        "disassembly_removals",
        sa.Column("edge_id", sa.Integer(), nullable=False),
        sa.Column("rank", sa.Integer(), nullable=False),
        sa.Column("dir_x", sa.Float(), nullable=False),
        sa.Column("dir_y", sa.Float(), nullable=False),
        sa.Column("dir_z", sa.Float(), nullable=False),
        sa.Column("retract_distance", sa.Float(), nullable=False),
        sa.Column("n_grasps", sa.Integer(), nullable=False),
        sa.Column("grasps", sa.LargeBinary(), nullable=False),
        _fk(
            ["edge_id"],
            "disassembly_edges",
            "fk_disassembly_removals_edge_id_disassembly_edges",
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("edge_id", "rank", name=op.f("pk_disassembly_removals")),
    )


def downgrade() -> None:
    op.drop_table("disassembly_removals")
    op.drop_index("ix_disassembly_edges_child_id", table_name="disassembly_edges")
    op.drop_index("ix_disassembly_edges_node_id", table_name="disassembly_edges")
    op.drop_table("disassembly_edges")
    op.drop_index("ix_disassembly_nodes_stance_id", table_name="disassembly_nodes")
    op.drop_table("disassembly_nodes")
    op.drop_table("disassembly_stances")
    op.drop_index("ix_disassembly_parts_part_id", table_name="disassembly_parts")
    op.drop_table("disassembly_parts")
    op.drop_index("ix_disassemblies_content", table_name="disassemblies")
    op.drop_table("disassemblies")
