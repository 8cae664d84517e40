"""SQLAlchemy 2 typed models: the graspdb schema.

Array columns are raw little-endian bytes (see ``arrays.py``); each says its dtype
and shape here. The schema itself is created and changed only by the Alembic
migrations in ``migrations/``; ``tests/test_migrations.py`` asserts that these
models and the migrations agree.
"""

from __future__ import annotations

from sqlalchemy import (
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

# Deterministic constraint names, so that batch migrations on SQLite can find them.
NAMING = {
    "ix": "ix_%(table_name)s_%(column_0_name)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)


class Gripper(Base):
    """A gripper as data (``graspdb.grippers.gripper.Gripper.to_dict`` as JSON)."""

    __tablename__ = "grippers"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64))
    digest: Mapped[str] = mapped_column(String(64), unique=True)  # sha256 of the spec
    spec_json: Mapped[str] = mapped_column(Text)


class Part(Base):
    """A rigid part: its mesh, mass properties, convex pieces and placements, and how they
    were built (the grasps are per gripper: ``GraspSet``)."""

    __tablename__ = "parts"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(128), unique=True)
    geometry_sha256: Mapped[str] = mapped_column(String(64), unique=True)  # of vertices + faces
    file_sha256: Mapped[str] = mapped_column(String(64))  # of the source file's bytes
    source_name: Mapped[str] = mapped_column(String(512))  # file name it was built from
    # The mesh file as given (NULL for parts stored before migration 0003).
    source_bytes: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True, deferred=True)
    scale: Mapped[float] = mapped_column(Float)
    n_vertices: Mapped[int] = mapped_column(Integer)
    vertices: Mapped[bytes] = mapped_column(LargeBinary)  # <f8 (n_vertices, 3) [m]
    n_faces: Mapped[int] = mapped_column(Integer)
    faces: Mapped[bytes] = mapped_column(LargeBinary)  # <i4 (n_faces, 3)
    volume: Mapped[float] = mapped_column(Float)  # [m^3]
    com_x: Mapped[float] = mapped_column(Float)  # centre of mass, part frame [m]
    com_y: Mapped[float] = mapped_column(Float)
    com_z: Mapped[float] = mapped_column(Float)
    inertia: Mapped[bytes] = mapped_column(LargeBinary)  # <f8 (3, 3) per unit density, at com
    params_json: Mapped[str] = mapped_column(Text)  # build parameters (mu, seed, ...)
    build_key: Mapped[str] = mapped_column(String(64))  # sha256(geometry, part params, code)
    repaired: Mapped[str] = mapped_column(Text, default="")  # what the loader repaired, if anything
    # graspdb.parts.repair.RepairReport as JSON (NULL for parts stored before migration 0004).
    repair_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    # How the convex pieces were made and how far they depart from the mesh [m], both
    # ways (graspdb.geometry.decompose; NULL for parts stored before migration 0005).
    pieces_method: Mapped[str | None] = mapped_column(String(32), nullable=True)
    pieces_excess: Mapped[float | None] = mapped_column(Float, nullable=True)
    pieces_deficit: Mapped[float | None] = mapped_column(Float, nullable=True)
    n_placements: Mapped[int] = mapped_column(Integer)
    build_seconds: Mapped[float] = mapped_column(Float)  # wall time (not part of row identity)

    pieces: Mapped[list[ConvexPiece]] = relationship(
        back_populates="part", cascade="all, delete-orphan", passive_deletes=True
    )


class ConvexPiece(Base):
    """One convex piece of a part's collision geometry (hull or coacd piece)."""

    __tablename__ = "convex_pieces"
    __table_args__ = (UniqueConstraint("part_id", "idx"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    part_id: Mapped[int] = mapped_column(ForeignKey("parts.id", ondelete="CASCADE"))
    idx: Mapped[int] = mapped_column(Integer)
    n_vertices: Mapped[int] = mapped_column(Integer)
    vertices: Mapped[bytes] = mapped_column(LargeBinary)  # <f8 (n_vertices, 3) [m]
    n_faces: Mapped[int] = mapped_column(Integer)
    faces: Mapped[bytes] = mapped_column(LargeBinary)  # <i4 (n_faces, 3)

    part: Mapped[Part] = relationship(back_populates="pieces")


class GraspSet(Base):
    """A part's grasps for one gripper, and how they were built."""

    __tablename__ = "grasp_sets"
    __table_args__ = (UniqueConstraint("part_id", "gripper_id"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    part_id: Mapped[int] = mapped_column(ForeignKey("parts.id", ondelete="CASCADE"))
    gripper_id: Mapped[int] = mapped_column(ForeignKey("grippers.id"))
    build_key: Mapped[str] = mapped_column(String(64))  # sha256(geometry, gripper, params, code)
    params_json: Mapped[str] = mapped_column(Text)  # build parameters (mu, seed, ...)
    n_grasps: Mapped[int] = mapped_column(Integer)
    build_seconds: Mapped[float] = mapped_column(Float)  # wall time (not part of row identity)


class Grasp(Base):
    """A force-closure grasp of the free part (the paper's g_f), for one gripper."""

    __tablename__ = "grasps"
    __table_args__ = (UniqueConstraint("grasp_set_id", "idx"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    part_id: Mapped[int] = mapped_column(ForeignKey("parts.id", ondelete="CASCADE"))
    grasp_set_id: Mapped[int] = mapped_column(ForeignKey("grasp_sets.id", ondelete="CASCADE"))
    idx: Mapped[int] = mapped_column(Integer)  # rank within the set (0 = best quality)
    p0_x: Mapped[float] = mapped_column(Float)  # contact on the -closing finger, part frame [m]
    p0_y: Mapped[float] = mapped_column(Float)
    p0_z: Mapped[float] = mapped_column(Float)
    p1_x: Mapped[float] = mapped_column(Float)  # contact on the +closing finger, part frame [m]
    p1_y: Mapped[float] = mapped_column(Float)
    p1_z: Mapped[float] = mapped_column(Float)
    width: Mapped[float] = mapped_column(Float)  # jaw gap at the contacts [m]
    quality: Mapped[float] = mapped_column(Float)  # in [0, 1], higher is better
    # [m] per side: the hand opens to width / 2 + this before closing (NULL before 0005)
    clearance: Mapped[float | None] = mapped_column(Float, nullable=True)
    hand_in_part: Mapped[bytes] = mapped_column(LargeBinary)  # <f8 (4, 4) hand frame in part


class Placement(Base):
    """A stable resting pose of the part on the table (the paper's (p_Ap, R_Ap))."""

    __tablename__ = "placements"
    __table_args__ = (UniqueConstraint("part_id", "idx"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    part_id: Mapped[int] = mapped_column(ForeignKey("parts.id", ondelete="CASCADE"))
    idx: Mapped[int] = mapped_column(Integer)
    part_in_table: Mapped[bytes] = mapped_column(LargeBinary)  # <f8 (4, 4), translation (0,0,tz)
    margin: Mapped[float] = mapped_column(Float)  # com inside the support polygon [m]


class PlacementGrasp(Base):
    """Grasps on the table (the paper's g_p): the grasps of one of the part's grasp sets
    whose hand clears the table with the part in the placement, one row per (placement,
    grasp set), empty lists included."""

    __tablename__ = "placement_grasps"
    placement_id: Mapped[int] = mapped_column(
        ForeignKey("placements.id", ondelete="CASCADE"), primary_key=True
    )
    grasp_set_id: Mapped[int] = mapped_column(
        ForeignKey("grasp_sets.id", ondelete="CASCADE"), primary_key=True
    )
    n_grasps: Mapped[int] = mapped_column(Integer)
    grasps: Mapped[bytes] = mapped_column(LargeBinary)  # <i4 (n_grasps,) Grasp.idx, ascending


class Assembly(Base):
    """An ordered pair (A, B) of stored parts, B's pose in A's frame, and the gripper whose
    grasps its candidates use."""

    __tablename__ = "assemblies"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    part_a_id: Mapped[int] = mapped_column(ForeignKey("parts.id", ondelete="CASCADE"))
    part_b_id: Mapped[int] = mapped_column(ForeignKey("parts.id", ondelete="CASCADE"))
    gripper_id: Mapped[int] = mapped_column(ForeignKey("grippers.id"))
    relative: Mapped[bytes] = mapped_column(LargeBinary)  # <f8 (4, 4) B's frame in A's
    key: Mapped[str] = mapped_column(String(64), unique=True)  # sha256(parts, relative, params)
    params_json: Mapped[str] = mapped_column(Text)
    penetration: Mapped[float] = mapped_column(Float)  # [m] deepest A/B overlap, assembled
    n_candidates: Mapped[int] = mapped_column(Integer)
    n_accepted: Mapped[int] = mapped_column(Integer)
    build_seconds: Mapped[float] = mapped_column(Float)


class AssemblyCandidate(Base):
    """A candidate (base placement, assembled pose, retracted pose), accepted or rejected.

    Poses are in the goal's table frame (see ``records.CandidateRow``).
    """

    __tablename__ = "assembly_candidates"
    __table_args__ = (UniqueConstraint("assembly_id", "idx"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    assembly_id: Mapped[int] = mapped_column(ForeignKey("assemblies.id", ondelete="CASCADE"))
    idx: Mapped[int] = mapped_column(Integer)  # the order to try them in
    base: Mapped[str] = mapped_column(String(1))  # 'A' or 'B'
    placement_id: Mapped[int] = mapped_column(ForeignKey("placements.id", ondelete="CASCADE"))
    status: Mapped[str] = mapped_column(String(16))  # 'ok' or 'rejected'
    reason: Mapped[str] = mapped_column(Text)
    dir_x: Mapped[float] = mapped_column(Float)  # unit retraction direction, table frame
    dir_y: Mapped[float] = mapped_column(Float)
    dir_z: Mapped[float] = mapped_column(Float)
    retract_distance: Mapped[float] = mapped_column(Float)  # [m]
    score: Mapped[float] = mapped_column(Float)
    base_pose: Mapped[bytes] = mapped_column(LargeBinary)  # <f8 (4, 4)
    assembled_pose: Mapped[bytes] = mapped_column(LargeBinary)  # <f8 (4, 4)
    retracted_pose: Mapped[bytes] = mapped_column(LargeBinary)  # <f8 (4, 4)
    n_other_grasps: Mapped[int] = mapped_column(Integer)
    n_base_grasps: Mapped[int] = mapped_column(Integer)
    # Grasps valid for the candidate, as Grasp.idx (ascending) in the set of the
    # assembly's gripper: of the part that is not the base, at the retracted and the
    # assembled pose, and of the base in its goal placement.
    other_grasps: Mapped[bytes] = mapped_column(LargeBinary)  # <i4 (n_other_grasps,)
    base_grasps: Mapped[bytes] = mapped_column(LargeBinary)  # <i4 (n_base_grasps,)


class Disassembly(Base):
    """An assembly of two or more stored parts at their assembled poses, with its stances
    and disassembly graph (graspdb.sequences.disassembly), keyed by content."""

    __tablename__ = "disassemblies"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    # sha256(geometries, build keys, poses, gripper, params, code)
    key: Mapped[str] = mapped_column(String(64), unique=True)
    content: Mapped[str] = mapped_column(String(64))  # sha256(geometries, poses) only
    gripper_id: Mapped[int] = mapped_column(ForeignKey("grippers.id"))
    n_parts: Mapped[int] = mapped_column(Integer)
    params_json: Mapped[str] = mapped_column(Text)
    stats_json: Mapped[str] = mapped_column(Text)  # removal checks, budget, per stance
    n_stances: Mapped[int] = mapped_column(Integer)
    n_nodes: Mapped[int] = mapped_column(Integer)
    n_edges: Mapped[int] = mapped_column(Integer)
    build_seconds: Mapped[float] = mapped_column(Float)


class DisassemblyPart(Base):
    """Part ``idx`` (canonical order) of a disassembly and its pose in the assembly frame."""

    __tablename__ = "disassembly_parts"
    disassembly_id: Mapped[int] = mapped_column(
        ForeignKey("disassemblies.id", ondelete="CASCADE"), primary_key=True
    )
    idx: Mapped[int] = mapped_column(Integer, primary_key=True)
    part_id: Mapped[int] = mapped_column(ForeignKey("parts.id", ondelete="CASCADE"))
    assembled: Mapped[bytes] = mapped_column(LargeBinary)  # <f8 (4, 4)


class DisassemblyStance(Base):
    """How the whole assembly stands on the table (rows.StanceRow)."""

    __tablename__ = "disassembly_stances"
    __table_args__ = (UniqueConstraint("disassembly_id", "idx"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    disassembly_id: Mapped[int] = mapped_column(ForeignKey("disassemblies.id", ondelete="CASCADE"))
    idx: Mapped[int] = mapped_column(Integer)  # the order to try them in
    number: Mapped[int] = mapped_column(Integer)  # the stance's own number (reasons name it)
    part_idx: Mapped[int] = mapped_column(Integer)  # the part whose placement defines it ...
    placement_idx: Mapped[int] = mapped_column(Integer)  # ... and that placement
    frame: Mapped[bytes] = mapped_column(LargeBinary)  # <f8 (4, 4) assembly in table frame
    status: Mapped[str] = mapped_column(String(16))  # 'ok' or 'rejected'
    reason: Mapped[str] = mapped_column(Text)  # a template: {i} names part i
    score: Mapped[float] = mapped_column(Float)
    bases_json: Mapped[str] = mapped_column(Text)  # [[part idx, placement idx], ...]
    rests_json: Mapped[str] = mapped_column(Text)  # per part: [part idx, ...], -1 the table
    searched: Mapped[int] = mapped_column(Integer)  # 1: its graph was built


class DisassemblyNode(Base):
    """A sub-assembly reached in a stance (rows.NodeRow); mask: hex bit mask."""

    __tablename__ = "disassembly_nodes"
    __table_args__ = (UniqueConstraint("stance_id", "mask"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    stance_id: Mapped[int] = mapped_column(ForeignKey("disassembly_stances.id", ondelete="CASCADE"))
    mask: Mapped[str] = mapped_column(String(16))
    n_parts: Mapped[int] = mapped_column(Integer)
    stands: Mapped[int] = mapped_column(Integer)
    reason: Mapped[str] = mapped_column(Text)
    expanded: Mapped[int] = mapped_column(Integer)
    base: Mapped[int] = mapped_column(Integer)
    complete: Mapped[int] = mapped_column(Integer)


class DisassemblyEdge(Base):
    """A removal tried (rows.EdgeRow): part ``part_idx`` out of the node, to ``child``."""

    __tablename__ = "disassembly_edges"
    __table_args__ = (UniqueConstraint("node_id", "part_idx"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    node_id: Mapped[int] = mapped_column(ForeignKey("disassembly_nodes.id", ondelete="CASCADE"))
    part_idx: Mapped[int] = mapped_column(Integer)
    child_id: Mapped[int] = mapped_column(ForeignKey("disassembly_nodes.id", ondelete="CASCADE"))
    status: Mapped[str] = mapped_column(String(16))  # 'ok' or 'rejected'
    kind: Mapped[str] = mapped_column(String(16))  # 'ok', 'screw', 'blocked', 'falls', 'grasps'
    reason: Mapped[str] = mapped_column(Text)  # a template: {i} names part i
    score: Mapped[float] = mapped_column(Float)


class DisassemblyRemoval(Base):
    """One direction of an accepted removal (rows.RemovalRow), best first."""

    __tablename__ = "disassembly_removals"
    edge_id: Mapped[int] = mapped_column(
        ForeignKey("disassembly_edges.id", ondelete="CASCADE"), primary_key=True
    )
    rank: Mapped[int] = mapped_column(Integer, primary_key=True)
    dir_x: Mapped[float] = mapped_column(Float)  # unit, assembly frame
    dir_y: Mapped[float] = mapped_column(Float)
    dir_z: Mapped[float] = mapped_column(Float)
    retract_distance: Mapped[float] = mapped_column(Float)  # [m]
    n_grasps: Mapped[int] = mapped_column(Integer)
    grasps: Mapped[bytes] = mapped_column(LargeBinary)  # <i4 (n_grasps,) Grasp.idx of the part


Index("ix_grasps_part_id", Grasp.part_id)
Index("ix_grasps_grasp_set_id", Grasp.grasp_set_id)
Index("ix_placements_part_id", Placement.part_id)
Index("ix_placement_grasps_grasp_set_id", PlacementGrasp.grasp_set_id)
Index("ix_convex_pieces_part_id", ConvexPiece.part_id)
Index("ix_assemblies_part_a_id", Assembly.part_a_id)
Index("ix_assemblies_part_b_id", Assembly.part_b_id)
Index("ix_assembly_candidates_assembly_id", AssemblyCandidate.assembly_id)
Index("ix_disassemblies_content", Disassembly.content)
Index("ix_disassembly_parts_part_id", DisassemblyPart.part_id)
Index("ix_disassembly_nodes_stance_id", DisassemblyNode.stance_id)
Index("ix_disassembly_edges_node_id", DisassemblyEdge.node_id)
Index("ix_disassembly_edges_child_id", DisassemblyEdge.child_id)
