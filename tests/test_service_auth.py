"""Revocation that fails closed, against a real ``graspdb serve --tokens`` on loopback
started (and stopped) here; and a 500 that tells the client nothing but a request id.

The served database is a copy of the committed test database; one worker. Each test
leaves the token file as it found it (alice's token), so the order does not matter.
"""

from __future__ import annotations

import logging
import shutil

import httpx  # noqa: E402  (the test extra installs it: never skipped)
import pytest

from graspdb.errors import PlanningError
from tests.conftest import TEST_DB
from tests.test_service import Server, _error

# Every kind of route that needs a token: a listing, a part, a plan, metrics, unknown.
GUARDED = [
    ("GET", "/v1/parts"),
    ("GET", "/v1/parts/block"),
    ("POST", "/v1/plans"),
    ("GET", "/metrics"),
    ("GET", "/no/such/route"),
]


@pytest.fixture(scope="module")
def auth_server(tmp_path_factory):
    from planner.service.tokens import add_token

    tmp = tmp_path_factory.mktemp("serve-auth")
    db = tmp / "served.sqlite"
    shutil.copy(TEST_DB, db)
    token_file = tmp / "tokens"
    token = add_token(token_file, "alice")
    args = ("--workers", "1", "--queue", "1", "--tokens", str(token_file))
    srv = Server(db, tmp, *args)
    srv.token_file = token_file
    srv.good = token_file.read_bytes()
    srv.token = token
    yield srv
    srv.stop()
    assert token not in srv.log.read_text(errors="replace")


@pytest.fixture
def srv(auth_server):
    """The server with alice's token in force before and after the test."""
    _restore(auth_server)
    yield auth_server
    _restore(auth_server)


def _restore(srv: Server) -> None:
    srv.token_file.write_bytes(srv.good)
    srv.token_file.chmod(0o600)
    health = srv.client.get("/healthz").json()
    assert (health["auth"], health["tokens"]) == ("tokens", 1), health


def _as(srv: Server, token: str) -> httpx.Client:
    return httpx.Client(base_url=srv.url, headers={"Authorization": f"Bearer {token}"})


def _all_refused(srv: Server, token: str) -> None:
    with _as(srv, token) as c:
        for method, path in GUARDED:
            resp = c.request(method, path, json={} if method == "POST" else None)
            _error(resp, 401, "Unauthorized", "unknown or revoked token")
        for method, path in GUARDED:  # and without a token
            resp = srv.client.request(method, path)
            _error(resp, 401, "Unauthorized", "needs a token")
    health = srv.client.get("/healthz")  # open: it says why
    assert health.status_code == 200
    assert (health.json()["auth"], health.json()["tokens"]) == ("no tokens loaded", 0)


def _accepted(srv: Server, token: str) -> None:
    with _as(srv, token) as c:
        assert c.get("/v1/parts").status_code == 200
        assert c.get("/metrics").status_code == 200


def test_removing_the_only_token_revokes_it(srv):
    from planner.service.tokens import add_token, remove_token

    _accepted(srv, srv.token)
    remove_token(srv.token_file, "alice")
    assert "alice" not in srv.token_file.read_text()
    _all_refused(srv, srv.token)
    bob = add_token(srv.token_file, "bob")  # a new token counts at once, the old stays out
    _accepted(srv, bob)
    with _as(srv, srv.token) as c:
        _error(c.get("/v1/parts"), 401, "Unauthorized")


def test_deleting_the_token_file_revokes_every_token(srv):
    _accepted(srv, srv.token)
    srv.token_file.unlink()
    _all_refused(srv, srv.token)
    assert "no token file" in srv.output()


@pytest.mark.parametrize(
    "extra,reason",
    [
        (b"bob: not-a-hash\n", "line 2"),  # alice's valid line stays: one bad line voids all
        (b"\xff\xfe\x00garbage", "not UTF-8"),
        (None, "holds no tokens"),  # emptied
    ],
    ids=["bad line", "binary", "empty"],
)
def test_an_unparsable_or_empty_file_keeps_nothing_in_force_and_logs_why(srv, extra, reason):
    _accepted(srv, srv.token)
    srv.token_file.write_bytes(b"" if extra is None else srv.good + extra)
    _all_refused(srv, srv.token)
    why = [line for line in srv.output().splitlines() if "no token is in force" in line]
    assert why and reason in why[-1], srv.output()[-2000:]
    _restore(srv)
    _accepted(srv, srv.token)  # a fixed file counts again without a restart


# -- 500s ---------------------------------------------------------------------------------

SECRET = "/srv/private/layout.sqlite: no such table grasp_sets_v7"


def _app_with_faults():
    """The real app (no workers: its lifespan is not run) with two routes that fail."""
    from planner.service import ServiceConfig, create_app

    app = create_app(ServiceConfig(db_url="sqlite://"))

    @app.get("/boom")
    def boom():
        raise KeyError(SECRET)

    @app.get("/planning-bug")
    def planning_bug():
        raise PlanningError(SECRET)

    return app


@pytest.mark.parametrize("path", ["/boom", "/planning-bug"])
def test_a_500_sends_a_request_id_and_logs_the_exception(path, caplog):
    import asyncio

    app = _app_with_faults()
    transport = httpx.ASGITransport(app=app, raise_app_exceptions=False)

    async def get():
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
            return await c.get(path)

    with caplog.at_level(logging.ERROR, logger="graspdb.service"):
        resp = asyncio.run(get())
    body = _error(resp, 500, "InternalError", "request id")
    rid = body["request_id"]
    assert len(rid) == 16 and rid in body["message"] and resp.headers["x-request-id"] == rid
    text = resp.text
    for leak in ("KeyError", "PlanningError", "no such table", "/srv/private", "Traceback"):
        assert leak not in text, text
    logged = [r for r in caplog.records if rid in r.getMessage()]
    assert logged and logged[0].exc_info is not None
    assert SECRET in str(logged[0].exc_info[1])


def test_a_worker_bug_is_500_with_a_request_id_and_the_traceback_logged(caplog):
    from planner.service import ServiceConfig
    from planner.service.answers import plan_response
    from planner.service.pool import Answer

    tb = f'Traceback (most recent call last):\n  File "x.py"\nValueError: {SECRET}\n'
    answer = Answer("error", (500, "InternalError", f"ValueError: {SECRET}", tb), 0.0)
    with caplog.at_level(logging.ERROR, logger="graspdb.service"):
        resp = plan_response(answer, 1.0, ServiceConfig(db_url="sqlite://"), "0123456789abcdef")
    assert resp.status_code == 500
    text = resp.body.decode()
    assert "0123456789abcdef" in text and SECRET not in text and "ValueError" not in text
    assert SECRET in caplog.text and "0123456789abcdef" in caplog.text and "x.py" in caplog.text
