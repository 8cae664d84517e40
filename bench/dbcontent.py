"""A database's content without its row ids: to compare builds made in different orders.

A distributed build writes parts and pairs in the order their results arrive, so row ids
differ from a serial build's; the content must not. Every table's rows are taken with
``id`` and the wall-clock ``build_seconds`` left out and each foreign key replaced by
the natural key of the row it points to (a part's name, a grasp set's (part, gripper),
a placement's (part, idx), a grasp's (grasp set, idx), an assembly's key, a candidate's
(assembly key, idx)), then sorted.
"""

from __future__ import annotations

import hashlib
import sqlite3
from pathlib import Path

SKIP = {"id", "build_seconds"}
# table -> the columns that identify a row (after foreign keys are resolved)
NATURAL = {
    "grippers": ("digest",),
    "parts": ("name",),
    "grasp_sets": ("part_id", "gripper_id"),
    "convex_pieces": ("part_id", "idx"),
    "grasps": ("grasp_set_id", "idx"),
    "placements": ("part_id", "idx"),
    "assemblies": ("key",),
    "assembly_candidates": ("assembly_id", "idx"),
}
# Referenced tables first, so that their natural keys are known when resolving.
ORDER = (
    "grippers",
    "parts",
    "grasp_sets",
    "convex_pieces",
    "grasps",
    "placements",
    "assemblies",
)


def contents(path: str | Path) -> dict[str, list[tuple]]:
    """Per table, its rows as sorted tuples (column order of the table, ids resolved)."""
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as conn:
        tables = [
            r[0]
            for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table' ORDER BY name")
        ]
        rest = [t for t in tables if t not in ORDER]
        natural: dict[str, dict[int, tuple]] = {}
        out = {}
        for t in [*(t for t in ORDER if t in tables), *rest]:
            cols = [r[1] for r in conn.execute(f"PRAGMA table_info({t})")]
            fks = {r[3]: r[2] for r in conn.execute(f"PRAGMA foreign_key_list({t})")}
            rows = []
            for row in conn.execute(f"SELECT {', '.join(cols)} FROM {t}"):
                rec = dict(zip(cols, row, strict=True))
                for c, ref in fks.items():
                    if rec[c] is not None:
                        rec[c] = natural[ref][rec[c]]
                if t in NATURAL and "id" in rec:
                    natural.setdefault(t, {})[rec["id"]] = tuple(rec[c] for c in NATURAL[t])
                rows.append(tuple(v for c, v in rec.items() if c not in SKIP))
            out[t] = sorted(rows, key=repr)
        return out


def digests(path: str | Path) -> dict[str, tuple[int, str]]:
    """Per table: (row count, sha256 of its sorted rows)."""
    out = {}
    for t, rows in contents(path).items():
        h = hashlib.sha256()
        for r in rows:
            h.update(repr(r).encode())
        out[t] = (len(rows), h.hexdigest())
    return out
