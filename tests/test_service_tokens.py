"""Tokens (planner.service.tokens), the bind rule and per-client defaults
(planner.service.config), and the ``graspdb token`` / ``graspdb serve`` refusals (CLI)."""

from __future__ import annotations

import hashlib
import os
import stat

import pytest
from click.testing import CliRunner

from cli.main import cli
from planner.service import tokens as tokmod
from planner.service.config import ServiceConfig, check_bind, is_loopback
from planner.service.errors import ServiceConfigError
from planner.service.tokens import (
    Authenticator,
    add_token,
    hash_token,
    list_tokens,
    load_tokens,
    parse_tokens,
    remove_token,
)

H1 = hash_token("one")
H2 = hash_token("two")


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


# -- the file ----------------------------------------------------------------------------


def test_parse_names_hashes_comments_and_blank_lines():
    table = parse_tokens(f"# team\n\nalice: {H1}\n  bob :{H2.upper()}  \n", "f")
    assert table.names == ["alice", "bob"]
    assert table.verify(b"one") == "alice" and table.verify(b"two") == "bob"
    assert table.verify(b"three") is None and table.verify(b"") is None
    assert hash_token("one") == hashlib.sha256(b"one").hexdigest()


@pytest.mark.parametrize("position", [0, 2, None], ids=["first", "last", "none"])
def test_verify_compares_every_entry_whichever_matches(monkeypatch, position):
    """Constant time over the table: no early exit on a match or on a name."""
    table = parse_tokens("".join(f"c{i}: {hash_token(f't{i}')}\n" for i in range(3)), "f")
    calls = []
    real = tokmod.hmac.compare_digest

    def counting(a, b):
        calls.append(1)
        return real(a, b)

    monkeypatch.setattr(tokmod.hmac, "compare_digest", counting)
    token = f"t{position}".encode() if position is not None else b"nope"
    assert table.verify(token) == (f"c{position}" if position is not None else None)
    assert len(calls) == 3


PLAIN = "s3cr3t-plain-token-pasted-by-mistake"


@pytest.mark.parametrize(
    "text,fragments",
    [
        (f"alice {H1}\n", ["line 1", "NAME: SHA256"]),
        (f"alice: {PLAIN}\n", ["line 1", "never the token itself"]),
        (f"# ok\nalice: {H1[:-1]}\n", ["line 2"]),
        (f"al ice: {H1}\n", ["line 1", "'al ice'"]),
        (f"alice: {H1}\nalice: {H2}\n", ["lines 1 and 2", "'alice' appears twice"]),
        (f"alice: {H1}\nbob: {H1}\n", ["lines 1 and 2", "same token twice"]),
        (f"{PLAIN}\n", ["line 1"]),
    ],
    ids=["no colon", "plain token", "short hash", "bad name", "dup name", "dup hash", "bare"],
)
def test_malformed_file_is_one_line_that_never_quotes_a_token(text, fragments):
    with pytest.raises(ServiceConfigError) as exc:
        parse_tokens(text, "tokens.txt")
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("tokens.txt")
    for fragment in fragments:
        assert fragment in msg, msg
    assert PLAIN not in msg


def test_load_refuses_missing_empty_writable_and_directory(tmp_path):
    path = tmp_path / "tokens"
    with pytest.raises(ServiceConfigError, match="no token file .*graspdb token add"):
        load_tokens(path)
    path.write_text("# nobody yet\n")
    path.chmod(0o600)
    with pytest.raises(ServiceConfigError, match="holds no tokens"):
        load_tokens(path)
    path.write_text(f"alice: {H1}\n")
    path.chmod(0o622)
    with pytest.raises(ServiceConfigError, match="writable by other users .*chmod 600"):
        load_tokens(path)
    path.chmod(0o644)  # readable is fine: it holds hashes, not tokens
    assert load_tokens(path).names == ["alice"]
    with pytest.raises(ServiceConfigError, match="directory"):
        load_tokens(tmp_path)


def test_add_creates_0600_appends_and_refuses_a_duplicate(tmp_path):
    path = tmp_path / "tokens"
    t1 = add_token(path, "alice")
    assert _mode(path) == 0o600
    assert path.read_text() == f"alice: {hash_token(t1)}\n"
    assert len(t1) >= 43 and t1 not in path.read_text()
    t2 = add_token(path, "bob")
    assert t2 != t1 and list_tokens(path) == ["alice", "bob"]
    before = path.read_bytes()
    with pytest.raises(ServiceConfigError, match="already has a token named 'alice'"):
        add_token(path, "alice")
    with pytest.raises(ServiceConfigError, match="not valid"):
        add_token(path, "bad name")
    assert path.read_bytes() == before
    assert load_tokens(path).verify(t2.encode()) == "bob"


def test_add_to_a_malformed_file_leaves_it_as_it_was(tmp_path):
    path = tmp_path / "tokens"
    path.write_text("garbage\n")
    path.chmod(0o600)
    with pytest.raises(ServiceConfigError, match="line 1"):
        add_token(path, "alice")
    assert path.read_text() == "garbage\n"
    with pytest.raises(ServiceConfigError, match="no directory"):
        add_token(tmp_path / "missing" / "tokens", "alice")


def test_add_after_a_line_without_newline(tmp_path):
    path = tmp_path / "tokens"
    path.write_text(f"alice: {H1}")
    path.chmod(0o600)
    add_token(path, "bob")
    assert list_tokens(path) == ["alice", "bob"]


def test_remove_rewrites_without_the_line_and_keeps_comments(tmp_path):
    path = tmp_path / "tokens"
    path.write_text(f"# alice: the robot cell\nalice: {H1}\nbob: {H2}\n")
    path.chmod(0o600)
    remove_token(path, "alice")
    assert path.read_text() == f"# alice: the robot cell\nbob: {H2}\n"
    assert _mode(path) == 0o600
    with pytest.raises(ServiceConfigError, match="no token named 'carol'; it has 'bob'"):
        remove_token(path, "carol")
    assert [p.name for p in tmp_path.iterdir()] == ["tokens"]  # no temporary file left


def test_authenticator_follows_the_file(tmp_path, caplog):
    path = tmp_path / "tokens"
    alice = add_token(path, "alice")
    auth = Authenticator(path)
    assert auth.client(f"Bearer {alice}".encode()) == "alice"
    assert auth.client(f"bearer   {alice}  ".encode()) == "alice"  # scheme is case-blind
    for header in (None, b"", b"Bearer", b"Bearer ", f"Basic {alice}".encode(), alice.encode()):
        assert auth.client(header) is None, header
    bob = add_token(path, "bob")  # added while serving: accepted at once
    assert auth.client(f"Bearer {bob}".encode()) == "bob"
    remove_token(path, "alice")  # revoked while serving: refused at once
    assert auth.client(f"Bearer {alice}".encode()) is None
    good = path.read_bytes()
    with open(path, "a") as f:  # a broken edit is logged and fails closed: nobody is in
        f.write("oops\n")
    with caplog.at_level("ERROR", logger="graspdb.service"):
        assert auth.client(f"Bearer {bob}".encode()) is None
    assert "no token is in force" in caplog.text and "line 2" in caplog.text
    assert bob not in caplog.text and auth.refresh() == 0 and "line 2" in auth.problem
    path.write_bytes(good)  # fixed: in force again, no restart
    assert auth.client(f"Bearer {bob}".encode()) == "bob" and auth.problem is None


@pytest.mark.parametrize("how", ["remove the last", "empty", "delete", "chmod 666", "binary"])
def test_authenticator_fails_closed_when_no_token_is_left(tmp_path, caplog, how):
    """Revoking the last token, emptying or deleting the file, or making it unsafe or
    unreadable leaves no token valid (the bug: the old table stayed in force)."""
    path = tmp_path / "tokens"
    alice = add_token(path, "alice")
    auth = Authenticator(path)
    header = f"Bearer {alice}".encode()
    assert auth.client(header) == "alice" and auth.refresh() == 1
    if how == "remove the last":
        remove_token(path, "alice")
    elif how == "empty":
        path.write_text("")
    elif how == "delete":
        path.unlink()
    elif how == "chmod 666":
        path.chmod(0o666)
    else:
        path.write_bytes(b"\xff\xfe" * 40)
    with caplog.at_level("ERROR", logger="graspdb.service"):
        assert auth.client(header) is None
    assert auth.refresh() == 0 and auth.problem
    assert "no token is in force" in caplog.text and alice not in caplog.text


# -- config ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "host,loopback",
    [
        ("127.0.0.1", True),
        ("127.3.2.1", True),
        ("localhost", True),
        ("::1", True),
        ("[::1]", True),
        ("0.0.0.0", False),
        ("::", False),
        ("192.168.1.5", False),
        ("planner.example.org", False),
    ],
)
def test_is_loopback(host, loopback):
    assert is_loopback(host) is loopback


def test_a_public_address_needs_tokens():
    check_bind("127.0.0.1", None)
    check_bind("0.0.0.0", "tokens.txt")
    with pytest.raises(ServiceConfigError, match="--tokens"):
        check_bind("0.0.0.0", None)


@pytest.mark.parametrize(
    "workers,queue,running,waiting",
    [(1, 0, 1, 0), (1, 1, 1, 1), (2, 2, 1, 1), (4, 4, 3, 2), (8, 3, 7, 2)],
)
def test_per_client_defaults_leave_room_for_others(workers, queue, running, waiting):
    cfg = ServiceConfig("sqlite://", workers=workers, queue=queue, tokens="t")
    assert (cfg.n_client_concurrency, cfg.n_client_queue) == (running, waiting)
    assert ServiceConfig("sqlite://", workers=workers, queue=queue).n_client_concurrency is None
    capped = ServiceConfig("sqlite://", workers=2, queue=2, tokens="t", client_concurrency=9)
    assert capped.n_client_concurrency == 2


# -- CLI ---------------------------------------------------------------------------------


def test_cli_token_add_list_remove(tmp_path):
    path = tmp_path / "tokens"
    runner = CliRunner()
    res = runner.invoke(cli, ["token", "add", "alice", "--tokens", str(path)])
    assert res.exit_code == 0, res.output
    token = res.stdout.strip()
    assert "\n" not in token and load_tokens(path).verify(token.encode()) == "alice"
    assert "not stored anywhere" in res.stderr
    res = runner.invoke(cli, ["token", "add", "alice", "--tokens", str(path)])
    assert res.exit_code == 2 and res.stderr.count("\n") == 1
    assert res.stderr.startswith("error: ") and "already has a token named 'alice'" in res.stderr
    res = runner.invoke(cli, ["token", "list", "--tokens", str(path)])
    assert res.exit_code == 0 and res.stdout == "alice\n"
    res = runner.invoke(cli, ["token", "remove", "bob", "--tokens", str(path)])
    assert res.exit_code == 2 and "no token named 'bob'" in res.stderr
    res = runner.invoke(cli, ["token", "remove", "alice", "--tokens", str(path)])
    assert res.exit_code == 0 and "removed 'alice'" in res.stderr
    assert "no tokens left" in res.stderr and "401" in res.stderr


def test_cli_serve_refuses_before_starting(demo_db, tmp_path):
    runner = CliRunner()
    db = ["--db", demo_db.url]
    res = runner.invoke(cli, ["serve", *db, "--host", "0.0.0.0", "--port", "1"])
    assert res.exit_code == 2 and res.stderr.count("\n") == 1, res.output
    assert "--tokens" in res.stderr and "0.0.0.0" in res.stderr
    bad = tmp_path / "tokens"
    bad.write_text("not a token line\n")
    bad.chmod(0o600)
    res = runner.invoke(cli, ["serve", *db, "--tokens", str(bad), "--port", "1"])
    assert res.exit_code == 2 and res.stderr.count("\n") == 1, res.output
    assert "line 1" in res.stderr and "not a token line" not in res.stderr
    res = runner.invoke(cli, ["serve", *db, "--tokens", str(tmp_path / "none"), "--port", "1"])
    assert res.exit_code == 2 and "no token file" in res.stderr
