"""What a mesh file declares, checked before it is parsed: a binary STL's triangle
count, a PLY or OFF header's element counts, a 3MF archive's unpacked size. A file
that declares 10^7 triangles in a few bytes (or a zip bomb) is refused in O(header)
time and memory instead of being handed to a parser that allocates for it.
"""

from __future__ import annotations

import io
import re
import struct
import zipfile

from graspdb import tolerances as tol
from graspdb.errors import MeshError

_STL_HEADER = 84  # 80-byte comment + uint32 triangle count
_STL_TRIANGLE = 50  # normal, 3 vertices (12 float32) + uint16 attribute
_PLY_ELEMENT = re.compile(rb"^element\s+(\S+)\s+(\S+)\s*$")
_HEADER_SCAN = 1 << 16  # [bytes] a PLY header is a few hundred bytes


def check_declared_size(data: bytes, suffix: str, where: str) -> None:
    """MeshError (one line) if the file's own header declares more than
    ``tolerances.MESH_MAX_FACES`` triangles (or vertices), is truncated against what it
    declares, or unpacks to more than ``tolerances.MESH_MAX_BYTES``."""
    if suffix == ".stl":
        _stl(data, where)
    elif suffix == ".ply":
        _ply(data, where)
    elif suffix == ".off":
        _off(data, where)
    elif suffix == ".3mf":
        _zip(data, where)


def _cap(n: int, what: str, where: str) -> None:
    if n > tol.MESH_MAX_FACES:
        raise MeshError(
            f"{where}: declares {n} {what}, over the cap of {tol.MESH_MAX_FACES} (simplify "
            "the mesh first)"
        )


def _stl(data: bytes, where: str) -> None:
    if data.lstrip()[:5].lower() == b"solid" and b"facet" in data[:_HEADER_SCAN]:
        return  # ASCII: its size is its content (bounded by MESH_MAX_BYTES)
    if len(data) < _STL_HEADER:
        raise MeshError(
            f"{where}: not a readable stl mesh (a binary STL has a {_STL_HEADER}-byte header, "
            f"this file {len(data)} bytes)"
        )
    (n,) = struct.unpack_from("<I", data, 80)
    need = _STL_HEADER + _STL_TRIANGLE * n
    if len(data) < need:
        raise MeshError(
            f"{where}: not a readable stl mesh (truncated or not STL: a binary STL declaring "
            f"{n} triangles has {need} bytes, this file {len(data)})"
        )
    _cap(n, "triangles", where)


def _ply(data: bytes, where: str) -> None:
    head = data[:_HEADER_SCAN]
    if not head.startswith(b"ply"):
        raise MeshError(f"{where}: not a PLY file (it must start with 'ply')")
    end = head.find(b"end_header")
    if end < 0:
        raise MeshError(f"{where}: PLY header without 'end_header' in its first 64 KiB")
    for line in head[:end].splitlines():
        m = _PLY_ELEMENT.match(line.strip())
        if m:
            try:
                n = int(m.group(2))
            except ValueError:
                raise MeshError(
                    f"{where}: PLY element count {m.group(2)!r} is not a number"
                ) from None
            if n < 0:
                raise MeshError(f"{where}: PLY element count {n} is negative")
            _cap(n, f"{m.group(1).decode(errors='replace')} elements", where)


def _off(data: bytes, where: str) -> None:
    lines = [ln.strip() for ln in data[:_HEADER_SCAN].splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith(b"#")]
    if not lines or not lines[0].upper().endswith(b"OFF"):
        raise MeshError(f"{where}: not an OFF file (it must start with 'OFF')")
    counts = lines[0].upper().split(b"OFF", 1)[1].split() or (
        lines[1].split() if len(lines) > 1 else []
    )
    for token in counts[:2]:
        try:
            n = int(token)
        except ValueError:
            raise MeshError(f"{where}: OFF count {token!r} is not a number") from None
        if n < 0:
            raise MeshError(f"{where}: OFF count {n} is negative")
        _cap(n, "vertices or faces", where)


def _zip(data: bytes, where: str) -> None:
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            unpacked = sum(info.file_size for info in z.infolist())
    except (zipfile.BadZipFile, ValueError, OSError) as exc:
        raise MeshError(f"{where}: not a 3MF (zip) archive ({exc})") from None
    if unpacked > tol.MESH_MAX_BYTES:
        raise MeshError(
            f"{where}: unpacks to {unpacked} bytes, over the {tol.MESH_MAX_BYTES}-byte cap"
        )
