"""The HTTP API fuzzed by Schemathesis from its own OpenAPI document, against real
``graspdb serve`` processes on loopback started (and stopped) here.

Two servers on a copy of the committed test database, one worker each and a short
--time-limit (a generated task that happens to plan is bounded by it): one without
tokens, one with a token file. The guarded one is fuzzed with the valid token, with
an unknown one and with none. Every response must be no 5xx, have a status the
document lists for that operation, a documented content type and a body matching the
documented schema; a request that breaks the schema must be refused with 4xx; without
a valid token every guarded operation must be 401.

``make test`` runs a few derandomised examples per operation and mode; ``make fuzz``
(GRASPDB_FUZZ=long) many more. The requests sent are counted, per server and mode,
and the last test asserts that the fuzzing really ran (it cannot pass by skipping).
"""

from __future__ import annotations

import json
import shutil
from collections import Counter

import pytest
import schemathesis  # noqa: E402  (the test extra installs it: never skipped)
from schemathesis.specs.openapi.checks import (  # noqa: E402
    content_type_conformance,
    negative_data_rejection,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from tests.conftest import TEST_DB
from tests.fuzzkit import fuzz_settings
from tests.test_service import Server

pytestmark = pytest.mark.slow  # running servers, fuzzed

# not_a_server_error is replaced by _no_5xx: a plan's 504 (its time limit passed, or the
# hard deadline after it) is a documented answer, not a server error.
CHECKS = [
    status_code_conformance,
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
    negative_data_rejection,
]
OPEN_PATHS = {"/healthz"}  # documented paths that need no token
SENT: Counter = Counter()  # (server, mode, operation) -> requests
TIMED_OUT: Counter = Counter()  # plans answered 504, by kind
EXAMPLES = 8  # per operation and generation mode in make test


def _serve(tmp_path_factory, name: str, *args: str) -> Server:
    tmp = tmp_path_factory.mktemp(f"fuzz-{name}")
    db = tmp / "served.sqlite"
    shutil.copy(TEST_DB, db)
    srv = Server(db, tmp, "--workers", "1", "--queue", "1", "--time-limit", "2", *args)
    srv.db = db
    return srv


@pytest.fixture(scope="module")
def open_server(tmp_path_factory):
    srv = _serve(tmp_path_factory, "open")
    yield srv
    srv.stop()
    _no_traceback_sent(srv)


@pytest.fixture(scope="module")
def guarded_server(tmp_path_factory):
    from planner.service.tokens import add_token

    token_file = tmp_path_factory.mktemp("fuzz-tokens") / "tokens"
    token = add_token(token_file, "fuzzer")
    srv = _serve(tmp_path_factory, "guarded", "--tokens", str(token_file))
    srv.token = token
    yield srv
    srv.stop()
    _no_traceback_sent(srv)
    assert token not in srv.log.read_text(errors="replace")


def _no_traceback_sent(srv: Server) -> None:
    log = srv.log.read_text(errors="replace")
    assert "Traceback" not in log, log[-4000:]  # nothing failed inside, not even logged


OPERATIONS = [
    ("POST", "/v1/plans"),
    ("GET", "/v1/parts"),
    ("GET", "/v1/parts/{name}"),
    ("GET", "/metrics"),
    ("GET", "/healthz"),
]
MODES = ["positive", "negative"]
# Operations with parameters or a body, which the negative mode can make invalid (the
# guarded server's others still have the Authorization header to negate).
NEGATABLE = {("POST", "/v1/plans"), ("GET", "/v1/parts/{name}")}
GUARDED_NEGATABLE = NEGATABLE | {("GET", "/v1/parts"), ("GET", "/metrics")}


def _cases(negatable: set) -> list:
    return [
        pytest.param(m, p, mode, id=f"{m} {p} {mode}")
        for m, p in OPERATIONS
        for mode in MODES
        if mode == "positive" or (m, p) in negatable
    ]


@pytest.fixture(scope="module")
def open_api(open_server):
    return schemathesis.openapi.from_url(f"{open_server.url}/openapi.json")


@pytest.fixture(scope="module")
def guarded_api(guarded_server):
    return schemathesis.openapi.from_url(f"{guarded_server.url}/openapi.json")


def test_the_document_lists_exactly_the_fuzzed_operations(open_api, guarded_api):
    for schema in (open_api, guarded_api):
        ops = {(op.ok().method.upper(), op.ok().path) for op in schema.get_all_operations()}
        assert ops == set(OPERATIONS)


def _fuzz(schema, method: str, path: str, mode: str, examples: int, run) -> None:
    """``run(case)`` on ``examples`` generated cases of one operation (and, in the
    positive mode, on the document's own examples first)."""
    from hypothesis import given

    op = schema[path][method]
    strategy = op.as_strategy(generation_mode=schemathesis.GenerationMode(mode))
    if mode == "positive":
        for example in schema.get_strategies_from_examples(op):
            fuzz_settings(1, 1)(given(example)(run))()
    fuzz_settings(examples)(given(strategy)(run))()


def _call(case, server: str, mode: str, token: str | None = None):
    """Send ``case`` with ``token`` as its bearer token (none: no Authorization header),
    check the response; a case whose Authorization header Schemathesis itself made
    invalid (negative mode) keeps it, and must be refused."""
    SENT[(server, mode, f"{case.method.upper()} {case.path}")] += 1
    header_negated = _negated(case, "header")
    if not header_negated:
        case.headers = {k: v for k, v in (case.headers or {}).items() if k != "Authorization"}
        if token is not None:
            case.headers["Authorization"] = f"Bearer {token}"
    response = case.call(timeout=60)
    case.validate_response(response, checks=CHECKS)
    _no_5xx(case, response)
    return response, header_negated


def _no_5xx(case, response) -> None:
    """No 5xx but a plan's documented 504s: TimeLimit (the search stopped at the time
    limit asked for, e.g. 5e-324 s) and Deadline (the worker overran it by the grace)."""
    if response.status_code < 500:
        return
    timed_out = response.status_code == 504 and case.path == "/v1/plans"
    assert timed_out and response.json()["error"] in ("TimeLimit", "Deadline"), response.text
    TIMED_OUT[response.json()["error"]] += 1


def _negated(case, location: str) -> bool:
    components = case.meta.components if case.meta else {}
    return any(
        str(loc.value) == location and info.mode.value == "negative"
        for loc, info in components.items()
    )


@pytest.mark.parametrize("method,path,mode", _cases(NEGATABLE))
def test_fuzz_open_server(open_api, method, path, mode):
    """No tokens: nothing is 401, everything else as documented."""

    def run(case):
        response, _ = _call(case, "open", f"no tokens, {mode}")
        assert response.status_code != 401, response.text

    _fuzz(open_api, method, path, mode, EXAMPLES, run)


@pytest.mark.parametrize("method,path,mode", _cases(GUARDED_NEGATABLE))
def test_fuzz_guarded_server_with_the_token(guarded_api, guarded_server, method, path, mode):
    def run(case):
        token = guarded_server.token
        response, header_negated = _call(case, "guarded", f"valid token, {mode}", token)
        if not header_negated:
            assert response.status_code != 401, response.text

    _fuzz(guarded_api, method, path, mode, EXAMPLES, run)


@pytest.mark.parametrize("method,path", OPERATIONS, ids=[f"{m} {p}" for m, p in OPERATIONS])
def test_fuzz_guarded_server_without_a_valid_token(guarded_api, method, path):
    """Every guarded operation is 401 for a missing or unknown token, whatever the
    request (valid or not); /healthz answers."""

    def run(case):
        for who, token in (("no token", None), ("unknown token", "x" * 43)):
            response, _ = _call(case, "guarded", who, token)
            if case.path in OPEN_PATHS:
                assert response.status_code != 401
                continue
            assert response.status_code == 401, response.text
            body = response.json()
            assert body["status"] == 401 and body["error"] == "Unauthorized"
            assert response.headers["www-authenticate"][0].startswith("Bearer")

    for mode in MODES:
        if mode == "positive" or (method, path) in GUARDED_NEGATABLE:
            _fuzz(guarded_api, method, path, mode, EXAMPLES // 2, run)


def test_fuzzing_sent_requests_to_every_operation_and_mode(open_server, guarded_server):
    """The fuzz tests above ran (a skipped or empty fuzz must not pass), over every
    documented operation; the counts are printed (make fuzz reports them)."""
    seen = {(server, mode.split(",")[0], op) for (server, mode, op) in SENT}
    for method, path in OPERATIONS:
        op = f"{method} {path}"
        for server, who in (
            ("open", "no tokens"),
            ("guarded", "valid token"),
            ("guarded", "no token"),
            ("guarded", "unknown token"),
        ):
            assert (server, who, op) in seen, (server, who, op, SENT)
    # An operation without parameters has one request to make per header variant;
    # those with parameters or a body get their examples.
    for (server, mode, op), n in SENT.items():
        varied = tuple(op.split(" ", 1)) in NEGATABLE
        assert n >= (EXAMPLES // 2 if varied else 1), (server, mode, op, n)
    report = {" / ".join(k): n for k, n in sorted(SENT.items())}
    report["total"] = sum(SENT.values())
    report.update({f"504 {kind}": n for kind, n in TIMED_OUT.items()})
    print("\nSchemathesis requests:", json.dumps(report, indent=1))


# -- findings kept as regression cases ---------------------------------------------------


@pytest.mark.parametrize("dt", [1.192092896e-07, 2.225073858507203e-309, 0.0009])
def test_finding_a_microscopic_dt_is_422_not_minutes_of_sampling(open_server, dt):
    """Found by the fuzz: the document's example task with dt=1.19e-7 planned, then
    sampled ~10^7 points a move in the worker (minutes, gigabytes). dt is now at least
    tolerances.TRAJECTORY_MIN_DT, refused before the request takes a queue slot."""
    from tests.test_service import request_for

    resp = open_server.client.post("/v1/plans", json=request_for("paper.toml"), params={"dt": dt})
    assert resp.status_code == 422, resp.text
    assert "dt" in resp.json()["message"]
