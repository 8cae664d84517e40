"""The graspdb store: SQLAlchemy models, the database handle and a typed read/write API."""

from graspdb.store.api import (
    count_rows,
    delete_part,
    find_part,
    get_part,
    list_parts,
    part_by_geometry,
    part_names,
    read_grasps,
    read_pieces,
    read_placements,
    write_part,
)
from graspdb.store.db import Database, resolve_url, upgrade
from graspdb.store.records import GraspArrays, GripperRow, PartRecord, PartRows, PlacementArrays

__all__ = [
    "Database",
    "GraspArrays",
    "GripperRow",
    "PartRecord",
    "PartRows",
    "PlacementArrays",
    "count_rows",
    "delete_part",
    "find_part",
    "get_part",
    "list_parts",
    "part_by_geometry",
    "part_names",
    "read_grasps",
    "read_pieces",
    "read_placements",
    "resolve_url",
    "upgrade",
    "write_part",
]
