"""``graspdb serve`` as a team runs it: tokens, per-client limits, metrics, the access
log, and faults, against a real server on loopback started here.

One server with a token file (alice and bob), 2 workers and a queue of 4, so each token
may run 1 plan and have 2 waiting (the defaults). Long plans are the regrasp task
(seconds on a worker), short ones the paper task. Nothing asserts a wall-clock time:
loops are bounded in count and time; where an order of events matters, an attempt
whose precondition did not hold (a plan ended before the test could look) is retried.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tests.conftest import ROOT, TASKS
from tests.test_service import (
    CLIENT_TIMEOUT,
    START_TIMEOUT,
    Server,
    _error,
    _same_plan,
    request_for,
)

pytestmark = pytest.mark.slow  # running servers

httpx = pytest.importorskip("httpx")
parser = pytest.importorskip("prometheus_client.parser")

PAPER = request_for("paper.toml")
REGRASP = request_for("regrasp.toml")  # seconds of planning: holds a worker
UNREACHABLE = request_for("unreachable.toml")


def _build(db: Path, seed: int | None = None) -> None:
    for task in ("paper.toml", "regrasp.toml"):
        cmd = [sys.executable, "-m", "cli", "build", "--task", str(TASKS / task), "--db", str(db)]
        if seed is not None:
            cmd += ["--seed", str(seed)]
        subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, timeout=900)


@pytest.fixture(scope="module")
def ops_db(tmp_path_factory) -> Path:
    db = tmp_path_factory.mktemp("ops-db") / "served.sqlite"
    _build(db)
    return db


@pytest.fixture(scope="module")
def token_file(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("ops-tokens") / "tokens"


@pytest.fixture(scope="module")
def tokens(token_file) -> dict[str, str]:
    from planner.service.tokens import add_token

    return {name: add_token(token_file, name) for name in ("alice", "bob")}


@pytest.fixture(scope="module")
def ops(ops_db, token_file, tokens, tmp_path_factory):
    args = ("--workers", "2", "--queue", "4", "--tokens", str(token_file))
    srv = Server(ops_db, tmp_path_factory.mktemp("serve-ops"), *args)
    yield srv
    srv.stop()
    assert srv.proc.returncode in (0, -signal.SIGTERM), srv.output()
    assert "Application shutdown complete" in srv.output()
    log = srv.log.read_text(errors="replace")
    for token in tokens.values():
        assert token not in log  # never logged, whatever happened in the module


def client(srv: Server, token: str | None) -> httpx.Client:
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    return httpx.Client(base_url=srv.url, timeout=CLIENT_TIMEOUT, headers=headers)


def metrics(srv: Server, token: str) -> dict[tuple, float]:
    """{(sample name, sorted label items): value} from /metrics."""
    with client(srv, token) as c:
        resp = c.get("/metrics")
    assert resp.status_code == 200, resp.text
    out = {}
    for family in parser.text_string_to_metric_families(resp.text):
        for s in family.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out


def sample(m: dict, name: str, **labels) -> float:
    return m.get((name, tuple(sorted(labels.items()))), 0.0)


def until(predicate, what: str, srv: Server, timeout: float = START_TIMEOUT) -> None:
    for _ in range(int(timeout / 0.05)):
        if predicate():
            return
        time.sleep(0.05)
    pytest.fail(f"never saw {what}\n{srv.output()}")


def load(srv: Server, token: str, client_name: str) -> tuple[float, float]:
    """(running, queued) plans of a client, from /metrics."""
    m = metrics(srv, token)
    return (
        sample(m, "graspdb_client_plans", client=client_name, state="running"),
        sample(m, "graspdb_client_plans", client=client_name, state="queued"),
    )


def post_in_thread(srv: Server, token: str, task: dict, out: list) -> threading.Thread:
    def run():
        with client(srv, token) as c:
            resp = c.post("/v1/plans", json=task)
        out.append((resp, time.monotonic()))

    t = threading.Thread(target=run)
    t.start()
    return t


# -- tokens ------------------------------------------------------------------------------


def test_tokens_guard_v1_and_metrics_but_not_healthz(ops, tokens):
    with client(ops, None) as anon:
        assert anon.get("/healthz").json()["status"] == "ok"
        assert anon.get("/docs").status_code == 200
        spec = anon.get("/openapi.json").json()
        for path in ("/v1/parts", "/metrics"):
            resp = anon.get(path)
            body = _error(resp, 401, "Unauthorized", "Authorization: Bearer")
            assert resp.headers["www-authenticate"].startswith("Bearer")
            assert "token" in body["message"]
        # Refused before the body is read or a queue slot taken; unknown paths too.
        _error(anon.post("/v1/plans", json=PAPER), 401, "Unauthorized")
        _error(anon.get("/v1/nothing"), 401, "Unauthorized")
    assert spec["components"]["securitySchemes"]["bearer"]["scheme"] == "bearer"
    post = spec["paths"]["/v1/plans"]["post"]
    assert post["security"] == [{"bearer": []}] and "401" in post["responses"]
    assert "security" not in spec["paths"]["/healthz"]["get"]

    for header in (f"Bearer {tokens['alice']}x", f"Basic {tokens['alice']}", tokens["alice"]):
        with httpx.Client(base_url=ops.url, headers={"Authorization": header}) as c:
            resp = c.get("/v1/parts")
        _error(resp, 401, "Unauthorized", "unknown or revoked")
        assert 'error="invalid_token"' in resp.headers["www-authenticate"]

    with client(ops, tokens["alice"]) as alice:
        assert [p["name"] for p in alice.get("/v1/parts").json()] == [
            "block",
            "l_block",
            "peg",
            "socket",
        ]
        _error(alice.get("/v1/nothing"), 404, None, "/v1/plans")
        resp = alice.get("/metrics")
    assert resp.status_code == 200 and resp.headers["content-type"].startswith("text/plain")
    m = metrics(ops, tokens["bob"])
    assert sample(m, "graspdb_http_requests_total", route="/v1/parts", method="GET", status="401")
    assert sample(m, "graspdb_http_requests_total", route="/v1/parts", method="GET", status="200")
    assert sample(m, "graspdb_workers", state="ready") + sample(m, "graspdb_workers", state="busy")
    for name in (
        "graspdb_queue_depth",
        "graspdb_worker_restarts_total",
        "process_cpu_seconds_total",
    ):
        assert any(key[0] == name for key in m), name


def test_tokens_added_and_revoked_while_serving(ops, token_file):
    from planner.service.tokens import add_token, remove_token

    carol = add_token(token_file, "carol")
    with client(ops, carol) as c:
        assert c.get("/v1/parts").status_code == 200
        remove_token(token_file, "carol")
        _error(c.get("/v1/parts"), 401, "Unauthorized", "revoked")


# -- per-client limits -------------------------------------------------------------------


def test_a_saturated_client_gets_429_while_others_are_answered(ops, tokens):
    """alice fills her limit (1 running + 2 waiting): her next request is 429 with
    Retry-After, and bob's plan is answered at once by the worker she may not take,
    before any of hers."""
    for _attempt in range(3):
        ops.wait_ready(2)
        alice: list = []
        threads = [post_in_thread(ops, tokens["alice"], REGRASP, alice) for _ in range(3)]
        until(
            lambda alice=alice: load(ops, tokens["alice"], "alice") == (1, 2) or alice,
            "alice running 1 and waiting 2",
            ops,
        )
        with client(ops, tokens["alice"]) as c:
            extra = c.post("/v1/plans", json=PAPER)
        with client(ops, tokens["bob"]) as c:
            bob = c.post("/v1/plans", json=PAPER)
        bob_done = time.monotonic()
        for t in threads:
            t.join(CLIENT_TIMEOUT)
        assert len(alice) == 3 and all(r.status_code == 200 for r, _ in alice), alice
        assert bob.status_code == 200 and bob.json()["status"] == "found", bob.text
        if extra.status_code == 429 and bob_done < min(done for _, done in alice):
            break
        # A regrasp plan ended before the test looked (a loaded machine): try again.
        assert extra.status_code in (200, 429), extra.text
    else:
        pytest.fail("alice was never seen saturated with bob answered first")
    _error(extra, 429, "ClientLimit", "'alice'", "1 running + 2 waiting")
    assert int(extra.headers["retry-after"]) >= 1


def _raw_post(srv: Server, token: str, task: dict) -> socket.socket:
    """A plan request on a bare socket, so that the test can hang up while it waits."""
    body = json.dumps(task).encode()
    head = (
        f"POST /v1/plans HTTP/1.1\r\nHost: 127.0.0.1:{srv.port}\r\n"
        f"Authorization: Bearer {token}\r\nContent-Type: application/json\r\n"
        f"Content-Length: {len(body)}\r\n\r\n"
    )
    sock = socket.create_connection(("127.0.0.1", srv.port), timeout=CLIENT_TIMEOUT)
    sock.sendall(head.encode() + body)
    return sock


def test_a_client_that_hangs_up_while_queued_is_dropped_not_planned(ops, tokens):
    token = tokens["alice"]
    jobs, dropped = "graspdb_jobs_total", "graspdb_plans_dropped_total"
    for _attempt in range(3):
        ops.wait_ready(2)
        before = metrics(ops, token)
        first: list = []
        t = post_in_thread(ops, token, REGRASP, first)
        until(
            lambda first=first: load(ops, token, "alice")[0] == 1 or first,
            "alice's plan running",
            ops,
        )
        sock = _raw_post(ops, token, UNREACHABLE)  # waits: alice may run only one
        until(
            lambda first=first: load(ops, token, "alice")[1] == 1 or first,
            "alice's second queued",
            ops,
        )
        queued = not first
        sock.close()
        t.join(CLIENT_TIMEOUT)
        assert first and first[0][0].status_code == 200
        if not queued:
            continue  # the regrasp plan ended before the second was seen waiting
        m: dict = {}

        def settled(m=m, before=before):
            m.update(metrics(ops, token))
            return (
                sample(m, dropped, stage="queued") == sample(before, dropped, stage="queued") + 1
                or sample(m, jobs) >= sample(before, jobs) + 2
            )

        until(settled, "the hung-up request accounted for", ops)
        ops.wait_ready(2)
        m = metrics(ops, token)
        if sample(m, dropped, stage="queued") == sample(before, dropped, stage="queued") + 1:
            break
        # Planned: the regrasp plan ended in the instant between the test seeing the
        # second request wait and hanging up. Try again; a server that never drops fails.
    else:
        pytest.fail("the hung-up request was never dropped")
    # Exactly one job ran (the regrasp plan); the hung-up one never reached a worker.
    assert sample(m, jobs) == sample(before, jobs) + 1
    assert sample(m, "graspdb_plans_total", status="infeasible", client="alice") == sample(
        before, "graspdb_plans_total", status="infeasible", client="alice"
    )
    assert sample(m, "graspdb_client_plans", client="alice", state="queued") == 0
    assert (
        sample(m, "graspdb_http_requests_total", route="/v1/plans", method="POST", status="499")
        == sample(
            before, "graspdb_http_requests_total", route="/v1/plans", method="POST", status="499"
        )
        + 1
    )


# -- faults ------------------------------------------------------------------------------


def worker_pids(server_pid: int) -> list[int]:
    """The server's planner processes (multiprocessing spawn children), from /proc."""
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                cmdline = f.read()
        except (OSError, ValueError, IndexError):
            continue
        if ppid == server_pid and b"spawn_main" in cmdline:
            pids.append(int(entry))
    return pids


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="finds workers in /proc")
def test_workers_killed_mid_plan_and_idle_are_replaced(ops, tokens, check_plan):
    """SIGKILL both workers while one plans: that request is a 500 JSON error, the idle
    one is noticed before a request meets it, both are replaced, and the next plans
    are answered."""
    token = tokens["alice"]
    for _attempt in range(3):
        ops.wait_ready(2)
        before = metrics(ops, token)
        pids = worker_pids(ops.proc.pid)
        assert len(pids) == 2, pids
        out: list = []
        t = post_in_thread(ops, token, REGRASP, out)
        until(
            lambda out=out: ops.client.get("/healthz").json()["busy"] == 1 or out,
            "a busy worker",
            ops,
        )
        if out:  # answered before the test could kill anything
            t.join(CLIENT_TIMEOUT)
            continue
        for pid in pids:
            os.kill(pid, signal.SIGKILL)
        t.join(CLIENT_TIMEOUT)
        break
    else:
        pytest.fail("never caught a worker mid-plan")
    _error(out[0][0], 500, "WorkerCrashed", "replaced")
    health = ops.wait_ready(2)
    assert health["status"] == "ok" and health["restarts"] >= 2
    assert not set(worker_pids(ops.proc.pid)) & set(pids)
    m = metrics(ops, token)
    for reason in ("crashed", "died_idle"):
        key = ("graspdb_worker_restarts_total",)
        assert sample(m, *key, reason=reason) == sample(before, *key, reason=reason) + 1, reason
    for name in ("alice", "bob"):
        with client(ops, tokens[name]) as c:
            resp = c.post("/v1/plans", json=PAPER)
        assert resp.status_code == 200 and resp.json()["status"] == "found", resp.text
    report = check_plan(resp.json())
    assert report["exit"] == 0 and report["valid"], report


def test_the_database_replaced_while_serving_is_seen(ops, ops_db, tokens, check_plan, tmp_path):
    """A rebuild (another seed: other grasps) written to a new file and moved over the
    served one: the next listing and the next plan come from the new file."""
    from graspdb.store import Database
    from graspdb.store.report import parts_summary

    with client(ops, tokens["alice"]) as c:
        old = c.post("/v1/plans", json=PAPER, params={"seed": 0})
        assert old.status_code == 200 and old.json()["status"] == "found", old.text
        new = tmp_path / "rebuilt.sqlite"
        _build(new, seed=5)
        os.replace(new, ops_db)
        listing = c.get("/v1/parts").json()
        resp = c.post("/v1/plans", json=PAPER, params={"seed": 0})
    with Database(ops_db) as db:
        assert listing == json.loads(json.dumps(parts_summary(db)))
    assert resp.status_code == 200, resp.text
    plan = resp.json()
    assert plan["status"] == "found"
    grasps = [
        [s["ee_in_part"] for s in p["steps"] if s["type"] == "grasp"] for p in (old.json(), plan)
    ]
    assert grasps[0] != grasps[1]  # seed 5's grasps, not those of the file replaced

    out = tmp_path / "cli.json"
    cli = subprocess.run(
        [sys.executable, "-m", "cli", "plan", str(TASKS / "paper.toml"), "--db", str(ops_db)]
        + ["--seed", "0", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert cli.returncode == 0, cli.stderr
    _same_plan(plan, json.loads(out.read_text()))
    report = check_plan(plan)
    assert report["exit"] == 0 and report["valid"], report


# -- access log --------------------------------------------------------------------------


def test_access_log_is_one_json_line_per_request(ops, tokens):
    marker = f"/v1/parts/no-such-part-{os.getpid()}"
    with client(ops, tokens["bob"]) as bob, client(ops, None) as anon:
        assert bob.post("/v1/plans", json=PAPER).status_code == 200
        assert bob.get(marker).status_code == 404
        assert anon.get(marker).status_code == 401
    lines = []
    for _ in range(100):  # the log is flushed line by line; give it a moment
        lines = [
            json.loads(line)
            for line in ops.log.read_text(errors="replace").splitlines()
            if line.startswith("{")
        ]
        if sum(1 for r in lines if r["path"] == marker) == 2:
            break
        time.sleep(0.05)
    keys = {
        "time",
        "client",
        "remote",
        "method",
        "route",
        "path",
        "status",
        "latency_s",
        "plan_status",
        "request_id",
    }
    assert lines and all(set(r) == keys for r in lines)
    assert all(len(r["request_id"]) == 16 for r in lines)  # the X-Request-Id sent back
    plans = [r for r in lines if r["route"] == "/v1/plans" and r["client"] == "bob"]
    assert plans and plans[-1]["status"] == 200 and plans[-1]["plan_status"] == "found"
    assert plans[-1]["latency_s"] > 0 and plans[-1]["remote"] == "127.0.0.1"
    mine = [r for r in lines if r["path"] == marker]
    assert [(r["client"], r["status"], r["route"]) for r in mine] == [
        ("bob", 404, "/v1/parts/{name}"),
        (None, 401, "/v1/parts/{name}"),
    ]
    assert any(r["route"] == "/healthz" and r["client"] is None for r in lines)


# -- load --------------------------------------------------------------------------------


@pytest.mark.slow
def test_eight_clients_two_tokens_30_s_fair_and_no_5xx(ops, tokens, check_plan):
    """6 clients share alice's token and 2 bob's, for 30 s, honouring Retry-After. No
    5xx; each token gets a fair share of plans (within 2x) although alice sends three
    times as many; the same task and seed give the same plan on any worker; every
    distinct found plan is valid."""
    ops.wait_ready(2)
    tasks = {"paper": PAPER, "unreachable": UNREACHABLE}
    results: list[tuple[str, str, int, int, str, str | None]] = []
    lock = threading.Lock()
    stop_at = time.monotonic() + 30.0

    def run(k: int, name: str) -> None:
        with client(ops, tokens[name]) as c:
            for i in range(400):  # bounded in count as well as in time
                if time.monotonic() > stop_at:
                    return
                task = "unreachable" if (i + k) % 4 == 3 else "paper"
                seed = (i + k) % 3
                resp = c.post("/v1/plans", json=tasks[task], params={"seed": seed})
                retry = resp.headers.get("retry-after")
                with lock:
                    results.append((name, task, seed, resp.status_code, resp.text, retry))
                if resp.status_code == 429:
                    time.sleep(float(retry))

    owners = ["alice"] * 6 + ["bob"] * 2
    threads = [threading.Thread(target=run, args=(k, n)) for k, n in enumerate(owners)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(CLIENT_TIMEOUT + 60)
    assert results
    errors = [r[:4] + (r[4][:300],) for r in results if r[3] >= 500]
    assert errors == [], errors[:3]
    assert {r[3] for r in results} <= {200, 429}, {r[3] for r in results}
    assert all(r[5] and int(r[5]) >= 1 for r in results if r[3] == 429)
    answered = {name: sum(1 for r in results if r[0] == name and r[3] == 200) for name in tokens}
    assert min(answered.values()) > 0, answered
    assert max(answered.values()) <= 2 * min(answered.values()), answered

    by_key: dict[tuple[str, int], set[str]] = {}
    distinct: dict[str, dict] = {}
    for _name, task, seed, status, text, _retry in results:
        if status != 200:
            continue
        plan = json.loads(text)
        if task == "unreachable":
            assert plan["status"] == "infeasible"
            continue
        assert plan["status"] == "found"
        digest = json.dumps(plan["steps"], sort_keys=True)
        by_key.setdefault((task, seed), set()).add(digest)
        distinct.setdefault(digest, plan)
    assert distinct and all(len(v) == 1 for v in by_key.values()), {
        k: len(v) for k, v in by_key.items()
    }
    for plan in distinct.values():  # identical plans get the same verdict: check each once
        report = check_plan(plan)
        assert report["exit"] == 0 and report["valid"], report
