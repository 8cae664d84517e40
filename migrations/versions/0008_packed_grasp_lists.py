"""Grasp lists packed: one array per placement and grasp set, two per candidate.

``placement_grasps`` held one row per (placement, grasp) and ``candidate_grasps`` one
per (candidate, role, grasp): about 300,000 rows for a catalogue of 40 parts, which the
build's one writer spent most of its time inserting. A list is only ever read whole, so
it is now stored whole, as positions in its grasp set (``Grasp.idx``, ascending), the
way ``disassembly_removals.grasps`` already are:

- ``placement_grasps`` becomes one row per (placement, grasp set of the part):
  ``n_grasps`` and ``grasps`` (<i4 (n_grasps,));
- ``assembly_candidates`` gain ``other_grasps`` (<i4 (n_other_grasps,)), positions in the
  set of the assembly's gripper of the part that is not the base, and ``base_grasps``
  (<i4 (n_base_grasps,)), of the base; ``candidate_grasps`` goes.

The lists stay consistent as before: a grasp set is only ever replaced whole, and
replacing it deletes its placement lists (cascade) and the pairs built on it
(``store.grasp_sets.write_grasp_set``).

Upgrade and downgrade convert every list; nothing is lost either way.

Revision ID: 0008_packed_grasp_lists
Revises: 0007_disassembly
Create Date: 2026-12-16
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import sqlalchemy as sa
from alembic import op

revision = "0008_packed_grasp_lists"
down_revision = "0007_disassembly"
branch_labels = None
depends_on = None

I4 = "<i4"


def _pack(idx) -> bytes:
    return np.asarray(sorted(idx), dtype=I4).tobytes()


def _unpack(blob: bytes) -> list[int]:
    return np.frombuffer(blob, dtype=I4).tolist()


def upgrade() -> None:
    conn = op.get_bind()
    op.rename_table("placement_grasps", "placement_grasps_0007")
    op.drop_index("ix_placement_grasps_grasp_id", table_name="placement_grasps_0007")
    op.create_table(
        "placement_grasps",
        sa.Column("placement_id", sa.Integer(), nullable=False),
        sa.Column("grasp_set_id", sa.Integer(), nullable=False),
        sa.Column("n_grasps", sa.Integer(), nullable=False),
        sa.Column("grasps", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(
            ["grasp_set_id"],
            ["grasp_sets.id"],
            name=op.f("fk_placement_grasps_grasp_set_id_grasp_sets"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["placement_id"],
            ["placements.id"],
            name=op.f("fk_placement_grasps_placement_id_placements"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("placement_id", "grasp_set_id", name=op.f("pk_placement_grasps")),
    )
    op.create_index("ix_placement_grasps_grasp_set_id", "placement_grasps", ["grasp_set_id"])
    lists: dict[tuple[int, int], list[int]] = {
        (pl, gs): []
        for pl, gs in conn.execute(
            sa.text(
                "SELECT pl.id, s.id FROM placements pl JOIN grasp_sets s ON s.part_id = pl.part_id"
            )
        )
    }
    for pl, gs, idx in conn.execute(
        sa.text(
            "SELECT o.placement_id, g.grasp_set_id, g.idx FROM placement_grasps_0007 o "
            "JOIN grasps g ON g.id = o.grasp_id"
        )
    ):
        lists.setdefault((pl, gs), []).append(idx)
    if lists:
        conn.execute(
            sa.text(
                "INSERT INTO placement_grasps (placement_id, grasp_set_id, n_grasps, grasps) "
                "VALUES (:p, :s, :n, :g)"
            ),
            [{"p": p, "s": s, "n": len(v), "g": _pack(v)} for (p, s), v in sorted(lists.items())],
        )
    op.drop_table("placement_grasps_0007")

    with op.batch_alter_table("assembly_candidates") as batch:
        batch.add_column(sa.Column("other_grasps", sa.LargeBinary(), nullable=True))
        batch.add_column(sa.Column("base_grasps", sa.LargeBinary(), nullable=True))
    per: dict[int, dict[str, list[int]]] = defaultdict(lambda: {"other": [], "base": []})
    for cid in conn.execute(sa.text("SELECT id FROM assembly_candidates")).scalars():
        per[cid]  # every candidate gets both lists, empty ones included
    for cid, role, idx in conn.execute(
        sa.text(
            "SELECT c.candidate_id, c.role, g.idx FROM candidate_grasps c "
            "JOIN grasps g ON g.id = c.grasp_id"
        )
    ):
        per[cid][role].append(idx)
    if per:
        conn.execute(
            sa.text(
                "UPDATE assembly_candidates SET other_grasps = :o, base_grasps = :b WHERE id = :c"
            ),
            [{"c": c, "o": _pack(v["other"]), "b": _pack(v["base"])} for c, v in per.items()],
        )
    with op.batch_alter_table("assembly_candidates") as batch:
        batch.alter_column("other_grasps", existing_type=sa.LargeBinary(), nullable=False)
        batch.alter_column("base_grasps", existing_type=sa.LargeBinary(), nullable=False)
    op.drop_index("ix_candidate_grasps_grasp_id", table_name="candidate_grasps")
    op.drop_table("candidate_grasps")


def downgrade() -> None:
    conn = op.get_bind()
    # (grasp set id, idx) -> grasp id
    grasp_id = {
        (s, i): g for g, s, i in conn.execute(sa.text("SELECT id, grasp_set_id, idx FROM grasps"))
    }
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
    # Each candidate's two sets: its assembly's gripper's, of the base and of the other part.
    rows = conn.execute(
        sa.text(
            "SELECT c.id, c.base, c.other_grasps, c.base_grasps, sa.id, sb.id "
            "FROM assembly_candidates c JOIN assemblies a ON a.id = c.assembly_id "
            "JOIN grasp_sets sa ON sa.part_id = a.part_a_id AND sa.gripper_id = a.gripper_id "
            "JOIN grasp_sets sb ON sb.part_id = a.part_b_id AND sb.gripper_id = a.gripper_id"
        )
    ).all()
    links = []
    for cid, base, other, based, set_a, set_b in rows:
        base_set, other_set = (set_a, set_b) if base == "A" else (set_b, set_a)
        links += [{"c": cid, "r": "other", "g": grasp_id[other_set, i]} for i in _unpack(other)]
        links += [{"c": cid, "r": "base", "g": grasp_id[base_set, i]} for i in _unpack(based)]
    if links:
        conn.execute(
            sa.text(
                "INSERT INTO candidate_grasps (candidate_id, role, grasp_id) VALUES (:c, :r, :g)"
            ),
            links,
        )
    with op.batch_alter_table("assembly_candidates") as batch:
        batch.drop_column("other_grasps")
        batch.drop_column("base_grasps")

    op.rename_table("placement_grasps", "placement_grasps_0008")
    op.drop_index("ix_placement_grasps_grasp_set_id", table_name="placement_grasps_0008")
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
    links = [
        {"p": pl, "g": grasp_id[gs, i]}
        for pl, gs, blob in conn.execute(
            sa.text("SELECT placement_id, grasp_set_id, grasps FROM placement_grasps_0008")
        )
        for i in _unpack(blob)
    ]
    if links:
        conn.execute(
            sa.text("INSERT INTO placement_grasps (placement_id, grasp_id) VALUES (:p, :g)"), links
        )
    op.drop_table("placement_grasps_0008")
