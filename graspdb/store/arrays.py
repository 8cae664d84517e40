"""Arrays in the database as raw bytes with an explicit dtype and shape.

Every BLOB column that holds an array documents its dtype (always little-endian)
and shape in the model; the variable dimension is stored in a sibling count
column. ``unpack`` checks the byte length so a corrupt row raises instead of
producing garbage. Nothing is ever pickled.
"""

from __future__ import annotations

import numpy as np

from graspdb.errors import BuildError, SchemaError


def pack(array: np.ndarray, dtype: str) -> bytes:
    """Raw bytes of ``array`` cast to ``dtype`` (e.g. ``'<f8'``), C order."""
    return np.ascontiguousarray(array, dtype=np.dtype(dtype)).tobytes()


def pack_each(arrays: np.ndarray, dtype: str) -> list[bytes]:
    """``[pack(a, dtype) for a in arrays]`` from one buffer: (n, ...) -> n blobs."""
    buf = np.ascontiguousarray(arrays, dtype=np.dtype(dtype))
    size = buf[0].nbytes if len(buf) else 0
    raw = buf.tobytes()
    return [raw[i * size : (i + 1) * size] for i in range(len(buf))]


def unpack(blob: bytes, dtype: str, shape: tuple[int, ...]) -> np.ndarray:
    """The array stored by :func:`pack`; raises SchemaError if the size does not match."""
    dt = np.dtype(dtype)
    expected = int(np.prod(shape)) * dt.itemsize
    if blob is None or len(blob) != expected:
        got = "NULL" if blob is None else f"{len(blob)} bytes"
        raise SchemaError(
            f"corrupt array column: expected {expected} bytes of {dtype} {shape}, got {got}"
        )
    # Copy so the array is writable and owns its memory (frombuffer views are read-only).
    return np.frombuffer(blob, dtype=dt).reshape(shape).astype(dt.newbyteorder("="), copy=True)


def unpack_many(blobs: list[bytes], dtype: str, shape: tuple[int, ...]) -> np.ndarray:
    """Stack equal-shaped arrays: ``(len(blobs),) + shape``; one join, one copy."""
    dt = np.dtype(dtype)
    item = int(np.prod(shape)) * dt.itemsize
    if any(b is None or len(b) != item for b in blobs):
        raise SchemaError(f"corrupt array column: expected {item} bytes of {dtype} {shape}")
    flat = np.frombuffer(b"".join(blobs), dtype=dt)
    return flat.reshape((len(blobs),) + tuple(shape)).astype(dt.newbyteorder("="), copy=True)


def pack_positions(positions, limit: int, what: str = "a grasp list") -> tuple[int, bytes]:
    """A grasp list as stored: (count, ``<i4`` bytes of the positions, unique, ascending).

    BuildError (naming ``what``) if a position is not in ``[0, limit)``, the set's size:
    the list would name a grasp the set does not have."""
    pos = np.unique(np.asarray(positions, dtype=np.int64))
    if len(pos) and (pos[0] < 0 or pos[-1] >= limit):
        raise BuildError(f"{what} names a grasp outside the set of {limit}")
    return len(pos), pos.astype("<i4").tobytes()


def unpack_positions(blob: bytes, n: int, limit: int) -> np.ndarray:
    """(n,) int64 positions stored by :func:`pack_positions`; SchemaError if the size does
    not match or a position is not in ``[0, limit)`` (the grasp set's size)."""
    pos = unpack(blob, "<i4", (n,)).astype(np.int64)
    if n and (pos.min() < 0 or pos.max() >= limit):
        raise SchemaError(f"corrupt grasp list: positions outside a set of {limit} grasps")
    return pos
