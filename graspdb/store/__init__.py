"""The graspdb store: SQLAlchemy models, the database handle and a typed read/write API.

Names are imported from their modules when first used (PEP 562): ``from graspdb.store
import Database`` does not load SQLAlchemy, which the session API's modules import and
the online path does not need (it reads through ``graspdb.store.reads``).

Modules: ``models`` (the SQLAlchemy tables), ``db`` (the handle, migrations, locking),
``arrays`` (arrays as bytes with dtype and shape), ``records`` (the plain records read
back), ``rows`` (the plain records the builder writes), ``parts``, ``grasp_sets``,
``assemblies`` and ``disassembly`` (each table's typed read/write API), ``reads`` (the
online path's sqlite3 reads), ``report`` (summaries of what is stored) and ``check``
(``graspdb db check``).
"""

from __future__ import annotations

import importlib

_WHERE = {
    "AssemblyRecord": "assemblies",
    "count_rows": "assemblies",
    "delete_assembly": "assemblies",
    "find_assembly": "assemblies",
    "get_assembly": "assemblies",
    "list_assemblies": "assemblies",
    "read_candidates": "assemblies",
    "write_assembly": "assemblies",
    "Database": "db",
    "resolve_url": "db",
    "upgrade": "db",
    "DisassemblyRecord": "disassembly",
    "delete_disassembly": "disassembly",
    "disassemblies_by_content": "disassembly",
    "find_disassembly": "disassembly",
    "list_disassemblies": "disassembly",
    "read_disassembly": "disassembly",
    "write_disassembly": "disassembly",
    "get_grasp_set": "grasp_sets",
    "read_grasps": "grasp_sets",
    "read_gripper": "grasp_sets",
    "write_grasp_set": "grasp_sets",
    "delete_part": "parts",
    "find_part": "parts",
    "get_part": "parts",
    "list_parts": "parts",
    "part_by_file": "parts",
    "part_by_geometry": "parts",
    "part_names": "parts",
    "read_pieces": "parts",
    "read_placements": "parts",
    "read_source": "parts",
    "write_part": "parts",
    "AssemblyRows": "rows",
    "CandidateRow": "records",
    "CandidateStatus": "records",
    "DisassemblyRows": "rows",
    "EdgeRow": "rows",
    "GraspArrays": "records",
    "GraspSetRecord": "records",
    "GraspSetRows": "rows",
    "GripperRow": "rows",
    "NodeRow": "rows",
    "PartRecord": "records",
    "PartRows": "rows",
    "PlacementArrays": "records",
    "RemovalRow": "rows",
    "StanceRow": "rows",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'graspdb.store' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"graspdb.store.{_WHERE[name]}"), name)
    globals()[name] = value  # once: the next lookup is a plain global
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
