"""Bearer tokens: the token file, and checking a presented token against it.

The file holds one client a line, ``name: <sha256 hex of the token>``; blank lines and
lines starting with ``#`` are ignored. Tokens themselves are never stored: ``add_token``
draws one from ``secrets`` (256 bits), returns it once and appends its hash. A stolen
file therefore lets nobody in, but a file others can *write* would let them add
themselves, so such a file is refused (as sshd refuses a writable authorized_keys).

``TokenTable.verify`` hashes the presented token and compares the digest with every
stored one by ``hmac.compare_digest``: the time it takes depends neither on which entry
matches nor on how many leading bytes agree. Messages never quote a token or a line of
the file (someone may have pasted a plain token there by mistake).
"""

from __future__ import annotations

import fcntl
import hashlib
import hmac
import logging
import os
import re
import secrets
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from graspdb.errors import choices
from planner.service.errors import ServiceConfigError

log = logging.getLogger("graspdb.service")

TOKEN_BYTES = 32  # secrets.token_urlsafe(32): 43 characters
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.@-]{0,63}\Z")
NAME_RULE = "1-64 letters, digits, '_', '.', '@' or '-', starting with a letter or digit"
_HASH_RE = re.compile(r"[0-9a-f]{64}\Z")
_HOW = "'graspdb token add NAME --tokens FILE' writes such lines"


def hash_token(token: bytes | str) -> str:
    """The SHA-256 of a token, as the file stores it (64 lowercase hex digits)."""
    data = token.encode() if isinstance(token, str) else token
    return hashlib.sha256(data).hexdigest()


@dataclass(frozen=True)
class TokenTable:
    """The clients of a token file: (name, SHA-256 digest) pairs in file order."""

    path: str
    entries: tuple[tuple[str, bytes], ...]

    @property
    def names(self) -> list[str]:
        return [name for name, _ in self.entries]

    def verify(self, token: bytes) -> str | None:
        """The client name whose token this is, or None. Constant time over the table."""
        digest = hashlib.sha256(token).digest()
        found = None
        for name, stored in self.entries:  # no early exit: every entry is compared
            if hmac.compare_digest(digest, stored):
                found = name
        return found


def check_name(name: str) -> None:
    if not NAME_RE.match(name):
        raise ServiceConfigError(f"token name {name!r} is not valid: use {NAME_RULE}")


def parse_tokens(text: str, path: str) -> TokenTable:
    """The table in ``text`` (the contents of ``path``); ServiceConfigError naming the
    first bad line."""
    entries: list[tuple[str, bytes]] = []
    seen_names: dict[str, int] = {}
    seen_hashes: dict[str, int] = {}
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        name, sep, value = (s.strip() for s in line.partition(":"))
        if not sep or not _HASH_RE.match(value.lower()):
            raise ServiceConfigError(
                f"{path} line {n}: expected 'NAME: SHA256' (the 64 hex digits of the token's "
                f"SHA-256, never the token itself; {_HOW})"
            )
        if not NAME_RE.match(name):
            raise ServiceConfigError(f"{path} line {n}: token name {name!r}: use {NAME_RULE}")
        if name in seen_names:
            raise ServiceConfigError(
                f"{path} lines {seen_names[name]} and {n}: the name {name!r} appears twice"
            )
        if value.lower() in seen_hashes:
            raise ServiceConfigError(
                f"{path} lines {seen_hashes[value.lower()]} and {n}: the same token twice "
                "(give each client its own)"
            )
        seen_names[name] = n
        seen_hashes[value.lower()] = n
        entries.append((name, bytes.fromhex(value)))
    return TokenTable(path, tuple(entries))


def _check_mode(st: os.stat_result, path: str) -> None:
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise ServiceConfigError(
            f"{path} is writable by other users (mode {stat.S_IMODE(st.st_mode):04o}): anyone "
            f"who can write it can add a token; run 'chmod 600 {path}'"
        )


def _read(path: str) -> tuple[str, os.stat_result]:
    try:
        with open(path, "rb") as f:
            st = os.fstat(f.fileno())
            if not stat.S_ISREG(st.st_mode):
                raise ServiceConfigError(f"{path} is not a regular file")
            data = f.read()
    except FileNotFoundError:
        raise ServiceConfigError(
            f"no token file at {path} (create one with 'graspdb token add NAME --tokens {path}')"
        ) from None
    except IsADirectoryError:
        raise ServiceConfigError(f"{path} is a directory, not a token file") from None
    except PermissionError:
        raise ServiceConfigError(f"cannot read the token file {path}: permission denied") from None
    _check_mode(st, path)
    try:
        return data.decode("utf-8"), st
    except UnicodeDecodeError:
        raise ServiceConfigError(f"{path} is not a text file (not UTF-8)") from None


def load_tokens(path: str | os.PathLike) -> TokenTable:
    """The token file ``path`` for serving: it must exist, be well formed and hold at
    least one token."""
    path = str(path)
    text, _st = _read(path)
    table = parse_tokens(text, path)
    if not table.entries:
        raise ServiceConfigError(
            f"{path} holds no tokens: add one with 'graspdb token add NAME --tokens {path}'"
        )
    return table


@contextmanager
def _locked(path: str, create: bool) -> Iterator[int]:
    """An exclusive flock on ``path`` (created 0600 if asked), retried until the file
    locked is still the one at ``path`` (remove_token replaces it)."""
    flags = os.O_RDWR | (os.O_CREAT if create else 0)
    for _ in range(100):
        try:
            fd = os.open(path, flags, 0o600)
        except FileNotFoundError:
            raise ServiceConfigError(
                f"no token file at {path}"
                + ("" if create else f" (create one with 'graspdb token add NAME --tokens {path}')")
            ) from None
        except (IsADirectoryError, NotADirectoryError, PermissionError) as exc:
            raise ServiceConfigError(f"cannot open the token file {path}: {exc.strerror}") from None
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:
            same = False
        if same:
            try:
                yield fd
            finally:
                os.close(fd)  # releases the lock
            return
        os.close(fd)
    raise ServiceConfigError(f"{path} keeps being replaced: try again")


def _contents(fd: int, path: str) -> str:
    st = os.fstat(fd)
    _check_mode(st, path)
    data = os.pread(fd, st.st_size, 0)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise ServiceConfigError(f"{path} is not a text file (not UTF-8)") from None


def add_token(path: str | os.PathLike, name: str) -> str:
    """Make a token for ``name``, append its hash to ``path`` (created with mode 0600) and
    return the token: the only time it exists in plain text."""
    path = str(path)
    check_name(name)
    if not Path(path).parent.is_dir():
        raise ServiceConfigError(f"cannot create {path}: no directory {Path(path).parent}")
    with _locked(path, create=True) as fd:
        text = _contents(fd, path)
        table = parse_tokens(text, path)
        if name in table.names:
            raise ServiceConfigError(
                f"{path} already has a token named {name!r}: pick another name, or revoke it "
                f"first with 'graspdb token remove {name} --tokens {path}'"
            )
        token = secrets.token_urlsafe(TOKEN_BYTES)
        line = f"{name}: {hash_token(token)}\n"
        if text and not text.endswith("\n"):
            line = "\n" + line
        os.lseek(fd, 0, os.SEEK_END)
        os.write(fd, line.encode())
        os.fsync(fd)
    return token


def remove_token(path: str | os.PathLike, name: str) -> None:
    """Revoke ``name``: rewrite ``path`` without its line (atomically: a server reading
    the file sees the old one or the new one, never half of it)."""
    path = str(path)
    with _locked(path, create=False) as fd:
        text = _contents(fd, path)
        table = parse_tokens(text, path)
        if name not in table.names:
            raise ServiceConfigError(
                f"{path} has no token named {name!r}; it has {choices(table.names)}"
            )
        kept = [
            raw
            for raw in text.splitlines(keepends=True)
            if raw.partition(":")[0].strip() != name or raw.lstrip().startswith("#")
        ]
        tmp = f"{path}.{os.getpid()}.tmp"
        tfd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.write(tfd, "".join(kept).encode())
            os.fsync(tfd)
        finally:
            os.close(tfd)
        os.replace(tmp, path)


def list_tokens(path: str | os.PathLike) -> list[str]:
    """The client names in ``path`` (an empty or missing file is an error)."""
    return load_tokens(path).names


class Authenticator:
    """The server's view of the token file, re-read when the file changes (a token added
    or revoked takes effect at the next request, no restart).

    Revocation fails closed: a file emptied, deleted, made unsafe or edited so that it no
    longer parses leaves *no* token in force (every request that needs one gets 401) and
    the reason is logged, until a good file is back. Only the file read at start must be
    good: the server refuses to start on a bad one.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = os.path.abspath(path)  # the server may be started from anywhere
        self.table = load_tokens(self.path)
        self._signature = _signature(self.path)
        self.problem: str | None = None  # why no token is in force, while none is

    def client(self, authorization: bytes | None) -> str | None:
        """The client name for an ``Authorization`` header value, or None."""
        self.refresh()
        if not authorization:
            return None
        scheme, _, token = authorization.strip().partition(b" ")
        if scheme.lower() != b"bearer" or not token.strip():
            return None
        return self.table.verify(token.strip())

    def refresh(self) -> int:
        """Re-read the file if it changed; the number of tokens now in force."""
        sig = _signature(self.path)
        if sig == self._signature:
            return len(self.table.entries)
        self._signature = sig
        try:
            self.table = load_tokens(self.path)
        except ServiceConfigError as exc:
            self.table = TokenTable(self.path, ())
            self.problem = str(exc)
            log.error(
                "token file not usable, no token is in force (every request gets 401): %s", exc
            )
            return 0
        self.problem = None
        log.info("token file %s reloaded: %d tokens", self.path, len(self.table.entries))
        return len(self.table.entries)


def _signature(path: str) -> tuple | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_dev, st.st_ino, st.st_mtime_ns, st.st_size, st.st_mode)
