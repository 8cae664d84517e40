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
    """A gripper as data (``graspdb.gripper.Gripper.to_dict`` as JSON)."""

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
    # graspdb.repair.RepairReport as JSON (NULL for parts stored before migration 0004).
    repair_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    # How the convex pieces were made and how far they depart from the mesh [m], both
    # ways (graspdb.decompose; NULL for parts stored before migration 0005).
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
    """Grasps on the table (the paper's g_p): a grasp (of some gripper's set) whose hand
    clears the table with the part in the placement."""

    __tablename__ = "placement_grasps"
    placement_id: Mapped[int] = mapped_column(
        ForeignKey("placements.id", ondelete="CASCADE"), primary_key=True
    )
    grasp_id: Mapped[int] = mapped_column(
        ForeignKey("grasps.id", ondelete="CASCADE"), primary_key=True
    )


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


class CandidateGrasp(Base):
    """Grasps valid for a candidate: role 'other' (at the retracted and assembled pose)
    or 'base' (in the base's goal placement)."""

    __tablename__ = "candidate_grasps"
    candidate_id: Mapped[int] = mapped_column(
        ForeignKey("assembly_candidates.id", ondelete="CASCADE"), primary_key=True
    )
    role: Mapped[str] = mapped_column(String(8), primary_key=True)
    grasp_id: Mapped[int] = mapped_column(
        ForeignKey("grasps.id", ondelete="CASCADE"), primary_key=True
    )


Index("ix_grasps_part_id", Grasp.part_id)
Index("ix_grasps_grasp_set_id", Grasp.grasp_set_id)
Index("ix_placements_part_id", Placement.part_id)
Index("ix_placement_grasps_grasp_id", PlacementGrasp.grasp_id)
Index("ix_convex_pieces_part_id", ConvexPiece.part_id)
Index("ix_assemblies_part_a_id", Assembly.part_a_id)
Index("ix_assemblies_part_b_id", Assembly.part_b_id)
Index("ix_assembly_candidates_assembly_id", AssemblyCandidate.assembly_id)
Index("ix_candidate_grasps_grasp_id", CandidateGrasp.grasp_id)
