"""Reading an input file within a size cap: one ``fstat`` and a bounded read, before any
parsing, so that a path to a directory, a device (``/dev/zero`` never ends), a FIFO
(``open`` would wait for a writer) or a huge file is refused in bounded time and memory
with one line naming it.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from graspdb.errors import GraspdbError


def read_capped(path: str | Path, max_bytes: int, what: str, error: type[GraspdbError]) -> bytes:
    """The bytes of the regular file ``path`` (``what`` names it in messages, e.g. 'the
    task'), at most ``max_bytes``; else ``error`` with one line.

    The file is opened non-blocking so that a FIFO cannot hang the open; the cap is
    checked on the size ``fstat`` reports and again on what is read (a file that grows,
    or a /proc file that reports size 0)."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except IsADirectoryError:
        raise error(f"{path}: cannot read {what} (it is a directory)") from None
    except OSError as exc:
        raise error(f"{path}: cannot read {what} ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise error(f"{path}: cannot read {what} (it is a directory)")
        if not stat.S_ISREG(st.st_mode):
            raise error(
                f"{path}: cannot read {what} (not a regular file: a device, FIFO or socket)"
            )
        if st.st_size > max_bytes:
            raise error(
                f"{path}: cannot read {what} ({_size(st.st_size)}, "
                f"over the cap of {_size(max_bytes)})"
            )
        chunks, total = [], 0
        while True:
            chunk = os.read(fd, min(1 << 20, max_bytes + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > max_bytes:
                raise error(f"{path}: cannot read {what} (over the cap of {_size(max_bytes)})")
        return b"".join(chunks)
    except OSError as exc:
        raise error(f"{path}: cannot read {what} ({exc.strerror or exc})") from None
    finally:
        os.close(fd)


def _size(n: int) -> str:
    for unit, scale in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n} bytes"
