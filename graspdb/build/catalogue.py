"""Pairs files (``graspdb build --pairs FILE.toml``): a catalogue of parts and pairs.

Format ``graspdb-pairs/1`` (TOML; mesh paths are relative to the file)::

    format = "graspdb-pairs/1"

    [parts]                                  # part name = mesh file, or a table
    l_block = "parts/l_block.stl"
    socket  = { mesh = "parts/socket_mm.stl", scale = 0.001 }

    [[pairs]]                                # B's part frame in A's, as in a task
    a = "l_block"
    b = "block"                              # a part above, or one already stored
    relative = { xyz = [0.008, 0.0, 0.0205], rpy = [0.0, 0.0, 0.0] }

A pair's parts are named in ``[parts]`` or already in the database; ``a = b`` pairs a
part with a copy of itself (two identical bricks, say; the part is stored once). Poses take
``rpy`` or ``quat = [w, x, y, z]`` as in ``graspdb-task/1``. Every mesh is loaded and
validated here, before anything is built; unknown keys are refused (a typo is an
error, not a silently ignored setting).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from graspdb.build.buildplan import PairRequest
from graspdb.errors import TaskError
from graspdb.parts.part import Part, load_part
from graspdb.parts.task import parse_pose

PAIRS_FORMAT = "graspdb-pairs/1"


@dataclass(frozen=True)
class Catalogue:
    """A pairs file, read: its parts (validated) and its pairs, in file order."""

    parts: list[Part]
    pairs: list[PairRequest]
    source: str


def _keys(table: dict, allowed: set[str], where: str) -> None:
    extra = sorted(set(table) - allowed)
    if extra:
        raise TaskError(f"{where}: unknown key {extra[0]!r}; expected {', '.join(sorted(allowed))}")


def _name(value, where: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise TaskError(f"{where} must be a part name, got {value!r}")
    return value


def load_catalogue(path: str | Path, max_repair: float | None = None) -> Catalogue:
    """Read and validate a pairs file; raises TaskError, PoseError or MeshError (one line).

    max_repair : [m] accepted repair distance for its meshes (``parts.load_part``).
    """
    path = Path(path)
    src = str(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise TaskError(f"{src}: cannot read the pairs file ({exc.strerror or exc})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise TaskError(f"{src}: not valid TOML ({exc})") from None
    if data.get("format") != PAIRS_FORMAT:
        raise TaskError(
            f"{src}: unknown pairs file format {data.get('format')!r}; this graspdb reads "
            f"{PAIRS_FORMAT!r} (format = {PAIRS_FORMAT!r} on the first line)"
        )
    _keys(data, {"format", "parts", "pairs"}, src)
    base = path.resolve().parent
    table = data.get("parts", {})
    if not isinstance(table, dict):
        raise TaskError(f"{src}: [parts] must be a table of name = mesh file")
    parts = []
    for name, spec in table.items():
        where = f"{src}: parts.{name}"
        if isinstance(spec, str):
            spec = {"mesh": spec}
        if not isinstance(spec, dict) or not isinstance(spec.get("mesh"), str):
            raise TaskError(f"{where} must be a mesh path or {{ mesh = PATH, scale = S }}")
        _keys(spec, {"mesh", "scale"}, where)
        scale = spec.get("scale", 1.0)
        if (
            isinstance(scale, bool)
            or not isinstance(scale, int | float)
            or not math.isfinite(scale)
        ):
            raise TaskError(f"{where}.scale must be a number, got {scale!r}")
        mesh = base / spec["mesh"]
        if not mesh.is_file():
            raise TaskError(f"{where}.mesh: no file {mesh}")
        part = load_part(mesh, name=_name(name, where), scale=float(scale), max_repair=max_repair)
        parts.append(part)
    rows = data.get("pairs", [])
    if not isinstance(rows, list):
        raise TaskError(f"{src}: pairs must be an array of tables [[pairs]]")
    pairs = []
    for i, row in enumerate(rows):
        where = f"{src}: pairs[{i}]"
        if not isinstance(row, dict):
            raise TaskError(f"{where} must be a table with a, b and relative")
        _keys(row, {"a", "b", "relative"}, where)
        missing = [k for k in ("a", "b", "relative") if k not in row]
        if missing:
            raise TaskError(f"{where} lacks {', '.join(missing)}")
        a, b = _name(row["a"], f"{where}.a"), _name(row["b"], f"{where}.b")
        pairs.append(PairRequest(a, b, parse_pose(row["relative"], f"{where}.relative"), where))
    if not parts and not pairs:
        raise TaskError(f"{src}: the pairs file lists no parts and no pairs")
    return Catalogue(parts, pairs, src)
