"""``graspdb serve`` end to end: a real server process on loopback, an HTTP client.

Two servers per module, without tokens (as on a workstation): a main one (2 workers,
queue 2) and a small one (1 worker, queue 0, no grace) for the queue-full and
hard-deadline cases. Tokens, per-client limits, metrics, faults and the load test are
in tests/test_service_ops.py. Nothing here asserts a wall-clock time: loops are
bounded in count and time.
"""

from __future__ import annotations

import copy
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import pytest

from tests.conftest import ROOT, TASKS

pytestmark = pytest.mark.slow  # running servers

httpx = pytest.importorskip("httpx")
pytest.importorskip("fastapi")
pytest.importorskip("uvicorn")

START_TIMEOUT = 240.0  # [s] spawning warm workers on 2 shared cores
CLIENT_TIMEOUT = 180.0  # [s] per request: the server's own limits answer first
STORED = {"l_block.stl": "l_block", "block.stl": "block", "socket.stl": "socket", "peg.stl": "peg"}


def request_for(task_file: str) -> dict:
    """A bundled TOML task as a service request: each ``mesh`` becomes ``part = <stem>``."""
    data = tomllib.loads((TASKS / task_file).read_text())
    for spec in data["parts"].values():
        spec["part"] = STORED[Path(spec.pop("mesh")).name]
    return data


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``python -m cli serve`` as a subprocess on a free loopback port."""

    def __init__(self, db: Path, tmp: Path, *args: str):
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = tmp / f"serve-{self.port}.log"
        # Exported meshes go to a temporary cache, not the user's.
        env = dict(os.environ, XDG_CACHE_HOME=str(tmp / "cache"))
        cmd = [sys.executable, "-m", "cli", "serve", "--db", str(db), "--port", str(self.port)]
        with open(self.log, "wb") as log:
            self.proc = subprocess.Popen(
                [*cmd, *args], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT
            )
        self.client = httpx.Client(base_url=self.url, timeout=CLIENT_TIMEOUT)
        self._wait_healthy()

    def _wait_healthy(self) -> None:
        t_end = time.monotonic() + START_TIMEOUT
        for _ in range(int(START_TIMEOUT / 0.25)):
            if self.proc.poll() is not None:
                pytest.fail(f"the server exited ({self.proc.returncode}):\n{self.output()}")
            try:
                if self.client.get("/healthz").status_code == 200:
                    return
            except httpx.TransportError:
                pass
            if time.monotonic() > t_end:
                break
            time.sleep(0.25)
        self.stop()
        pytest.fail(f"the server did not become healthy:\n{self.output()}")

    def output(self) -> str:
        return self.log.read_text(errors="replace")[-4000:]

    def wait_ready(self, workers: int) -> dict:
        """Until ``workers`` workers are idle (after a replacement); bounded."""
        health = {}
        for _ in range(int(START_TIMEOUT / 0.25)):
            health = self.client.get("/healthz").json()
            if health["ready"] == workers:
                return health
            time.sleep(0.25)
        pytest.fail(f"workers not ready: {health}\n{self.output()}")

    def stop(self) -> None:
        self.client.close()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


@pytest.fixture(scope="module")
def db_path(tmp_path_factory) -> Path:
    """A database with the paper and regrasp tasks' parts and pairs, built by the CLI (and
    the paper task's for the Gen3: the L-block and the block have the 2F-85's grasps)."""
    db = tmp_path_factory.mktemp("service-db") / "s.sqlite"
    for task in ("paper.toml", "regrasp.toml", "paper_gen3.toml"):
        subprocess.run(
            [sys.executable, "-m", "cli", "build", "--task", str(TASKS / task), "--db", str(db)],
            cwd=ROOT,
            check=True,
            capture_output=True,
            timeout=900,
        )
    return db


@pytest.fixture(scope="module")
def server(db_path, tmp_path_factory):
    srv = Server(db_path, tmp_path_factory.mktemp("serve"), "--workers", "2", "--queue", "2")
    yield srv
    srv.stop()
    # uvicorn shuts down cleanly, then re-raises the signal it caught.
    assert srv.proc.returncode in (0, -signal.SIGTERM), srv.output()
    assert "Application shutdown complete" in srv.output()


@pytest.fixture(scope="module")
def small_server(db_path, tmp_path_factory):
    args = ("--workers", "1", "--queue", "0", "--grace", "0")
    srv = Server(db_path, tmp_path_factory.mktemp("serve-small"), *args)
    yield srv
    srv.stop()


def _error(resp, status: int, error: str | None = None, *fragments: str) -> dict:
    """Assert a JSON error of this status, kind and message fragments; return its body."""
    assert resp.status_code == status, resp.text
    body = resp.json()
    assert body["status"] == status and isinstance(body["message"], str), body
    assert "\n" not in body["message"] and body["message"], body
    if error is not None:
        assert body["error"] == error, body
    for fragment in fragments:
        assert fragment in body["message"], body
    return body


def _same_plan(a: dict, b: dict) -> None:
    """Plans compared on what must agree (mesh paths differ: asset file vs exported cache)."""
    assert a["status"] == b["status"]
    assert a["base_part"] == b["base_part"]
    assert a["steps"] == b["steps"]
    for name in a["parts"]:
        assert a["parts"][name]["final"] == b["parts"][name]["final"]
        assert a["parts"][name]["initial"] == b["parts"][name]["initial"]


# -- service surface ---------------------------------------------------------------------


def test_healthz_parts_and_part_detail(server):
    health = server.client.get("/healthz").json()
    assert health["status"] == "ok" and health["workers"] == 2 and health["queue"] == 2

    parts = server.client.get("/v1/parts").json()
    assert [p["name"] for p in parts] == ["block", "l_block", "peg", "socket"]
    assert all(len(p["sha256"]) == 64 and p["grippers"][0]["grasps"] > 0 for p in parts)
    grippers = {p["name"]: [g["name"] for g in p["grippers"]] for p in parts}
    assert grippers["l_block"] == ["panda_hand", "robotiq_2f85"]
    assert grippers["peg"] == ["panda_hand"]

    detail = server.client.get("/v1/parts/l_block").json()
    n_panda = parts[1]["grippers"][0]["grasps"]
    assert detail["name"] == "l_block" and detail["grasps"] == n_panda
    other = server.client.get("/v1/parts/l_block", params={"gripper": "robotiq_2f85"}).json()
    assert other["gripper"] == "robotiq_2f85"
    assert other["grasps"] == parts[1]["grippers"][1]["grasps"]
    by_sha = server.client.get(f"/v1/parts/{parts[1]['sha256'][:12]}").json()
    assert by_sha["name"] == "l_block"
    with_all = server.client.get("/v1/parts/block", params={"all": "true"}).json()
    assert len(with_all["all_grasps"]) == parts[0]["grippers"][0]["grasps"]

    _error(server.client.get("/v1/parts/nope"), 404, "NotFoundError", "'nope'", "'l_block'")
    _error(server.client.get("/v2/nothing"), 404, None, "/v1/plans")


def test_without_tokens_nothing_asks_for_one(server):
    """Loopback without --tokens works as before: no Authorization needed anywhere, and
    every request counts as one anonymous client."""
    assert server.client.post("/v1/plans", json=request_for("paper.toml")).status_code == 200
    metrics = server.client.get("/metrics")
    assert metrics.status_code == 200 and "text/plain" in metrics.headers["content-type"]
    assert 'graspdb_plans_total{client="anonymous",status="found"}' in metrics.text
    spec = server.client.get("/openapi.json").json()
    assert "securitySchemes" not in spec.get("components", {})


def test_docs_and_openapi_need_no_internet(server):
    page = server.client.get("/docs")
    assert page.status_code == 200 and "text/html" in page.headers["content-type"]
    assert "://" not in page.text  # no external script, style or font
    assert 'id="token"' in page.text and '"Bearer " + token' in page.text
    spec = server.client.get("/openapi.json").json()
    paths = {"/v1/plans", "/v1/parts", "/v1/parts/{name}", "/healthz", "/metrics"}
    assert paths <= set(spec["paths"])
    post = spec["paths"]["/v1/plans"]["post"]
    assert {"seed", "time_limit"} <= {p["name"] for p in post["parameters"]}
    assert {"200", "400", "404", "413", "422", "429", "504"} <= set(post["responses"])
    example = post["requestBody"]["content"]["application/json"]["example"]
    assert example["parts"]["A"]["part"] == "l_block"


# -- planning ----------------------------------------------------------------------------


def test_paper_found_same_plan_as_cli(server, db_path, check_plan, tmp_path):
    resp = server.client.post("/v1/plans", json=request_for("paper.toml"), params={"seed": 0})
    assert resp.status_code == 200, resp.text
    plan = resp.json()
    assert plan["format"] == "graspdb-plan/1" and plan["status"] == "found"
    assert "resolve;dur=" in resp.headers["server-timing"]
    mesh = Path(plan["parts"]["A"]["mesh"])
    assert mesh.is_absolute() and mesh.is_file()

    out = tmp_path / "cli.json"
    cli = subprocess.run(
        [sys.executable, "-m", "cli", "plan", str(TASKS / "paper.toml"), "--db", str(db_path)]
        + ["--seed", "0", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert cli.returncode == 0, cli.stderr
    _same_plan(plan, json.loads(out.read_text()))

    report = check_plan(plan, require_timed=True)
    assert report["exit"] == 0 and report["valid"], report


def test_the_gen3_plans_too_with_its_gripper(server, check_plan):
    """Either robot model: the Gen3's request plans with the 2F-85's stored grasps."""
    resp = server.client.post("/v1/plans", json=request_for("paper_gen3.toml"), params={"seed": 0})
    assert resp.status_code == 200, resp.text
    plan = resp.json()
    assert plan["status"] == "found" and plan["robot"]["model"] == "gen3_robotiq_2f85"
    assert plan["robot"]["ee_link"] == "end_effector_link"
    report = check_plan(plan, require_timed=True)
    assert report["exit"] == 0 and report["valid"], report
    # socket and peg have grasps for the Franka Hand only: the error says what to build
    req = request_for("regrasp.toml")
    req["robot"]["model"] = "gen3_robotiq_2f85"
    _error(
        server.client.post("/v1/plans", json=req),
        404,
        "NotFoundError",
        "'robotiq_2f85'",
        "graspdb build --gripper robotiq_2f85 --part socket --part peg",
    )


def test_dt_query_option_times_the_plan_at_that_period(server, check_plan):
    resp = server.client.post("/v1/plans", json=request_for("paper.toml"), params={"dt": 0.02})
    assert resp.status_code == 200, resp.text
    plan = resp.json()
    moves = [s for s in plan["steps"] if s["type"] == "move"]
    assert moves and all(m["trajectory"]["dt"] == 0.02 for m in moves)
    report = check_plan(plan, require_timed=True)
    assert report["exit"] == 0 and report["valid"], report


def test_unreachable_is_infeasible_with_reasons(server):
    resp = server.client.post("/v1/plans", json=request_for("unreachable.toml"))
    assert resp.status_code == 200, resp.text
    plan = resp.json()
    assert plan["status"] == "infeasible" and "steps" not in plan
    assert "stopped" not in plan["search"]
    # shown (out of reach at every goal yaw): said in the JSON and in a header
    assert plan["search"]["complete"] is True and resp.headers["Graspdb-Complete"] == "true"
    reasons = [c["outcome"] for c in plan["search"]["candidates"]]
    assert reasons and all(isinstance(r, str) and r for r in reasons)


@pytest.mark.slow
def test_regrasp_found_and_valid(server, check_plan):
    resp = server.client.post("/v1/plans", json=request_for("regrasp.toml"))
    assert resp.status_code == 200, resp.text
    plan = resp.json()
    assert plan["status"] == "found", plan["search"]
    grasps = [s for s in plan["steps"] if s["type"] == "grasp"]
    assert len(grasps) > 2  # the slot forces a regrasp of the peg
    report = check_plan(plan, require_timed=True)
    assert report["exit"] == 0 and report["valid"], report


# -- bad requests ------------------------------------------------------------------------


def _set(path: str, value):
    def edit(task: dict) -> None:
        *keys, last = path.split(".")
        node = task
        for k in keys:
            node = node[int(k)] if isinstance(node, list) else node[k]
        if value is _DELETE:
            del node[last]
        elif isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value

    return edit


_DELETE = object()
NOT_ORTHONORMAL = [[1.0, 0.2, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1]]

BAD_TASKS = [
    # (case, edit, status, error, message fragments)
    ("missing table", _set("table", _DELETE), 400, "TaskError", ["table"]),
    ("missing part name", _set("parts.B.part", _DELETE), 400, "TaskError", ["parts.B.part"]),
    ("missing initial", _set("parts.A.initial", _DELETE), 422, "PoseError", ["parts.A.initial"]),
    ("unknown format", _set("format", "graspdb-task/9"), 400, "TaskError", ["graspdb-task/9"]),
    ("NaN pose", _set("parts.A.initial.xyz.0", float("nan")), 422, "PoseError", ["finite"]),
    ("inf pose", _set("assembly.relative.rpy.2", float("inf")), 422, "PoseError", ["finite"]),
    (
        "non-unit quaternion",
        _set("parts.B.initial", {"xyz": [0.45, 0.25, 0.0], "quat": [1.0, 0.5, 0.0, 0.0]}),
        422,
        "PoseError",
        ["parts.B.initial.quat", "unit quaternion"],
    ),
    (
        "non-orthonormal matrix",
        _set("assembly.relative", {"matrix": NOT_ORTHONORMAL}),
        422,
        "PoseError",
        ["assembly.relative"],
    ),
    ("unknown part", _set("parts.B.part", "nope"), 404, "NotFoundError", ["'nope'", "'block'"]),
    (
        "unknown assembly",
        _set("assembly.relative.xyz", [0.3, 0.0, 0.0]),
        404,
        "NotFoundError",
        ["graspdb build --task"],
    ),
    ("mesh path", _set("parts.A.mesh", "/etc/passwd"), 422, "MeshNotAllowed", ["parts.A.mesh"]),
    ("not resting", _set("parts.A.initial.xyz.2", 0.1), 400, "TaskError", ["does not rest"]),
]


@pytest.mark.parametrize(
    "edit,status,error,fragments", [c[1:] for c in BAD_TASKS], ids=[c[0] for c in BAD_TASKS]
)
def test_bad_task_is_refused_with_one_line(server, edit, status, error, fragments):
    task = copy.deepcopy(request_for("paper.toml"))
    edit(task)
    # json.dumps writes NaN/Infinity literals, as a careless client would.
    resp = server.client.post(
        "/v1/plans", content=json.dumps(task), headers={"content-type": "application/json"}
    )
    _error(resp, status, error, *fragments)


@pytest.mark.parametrize(
    "body,error",
    [(b"{not json", "MalformedJSON"), (b"", "MalformedJSON"), (b"[1, 2]", "BadRequest")],
    ids=["malformed", "empty", "not an object"],
)
def test_malformed_body_is_400(server, body, error):
    _error(server.client.post("/v1/plans", content=body), 400, error)


@pytest.mark.parametrize(
    "params,fragment",
    [
        ({"seed": "abc"}, "seed"),
        ({"seed": -1}, "seed"),
        ({"time_limit": 0}, "time_limit"),
        ({"time_limit": "nan"}, "time_limit"),
        ({"time_limit": 1e6}, "exceeds"),
        ({"dt": 0.1}, "dt"),
        ({"dt": 0}, "dt"),
    ],
    ids=[
        "seed not int",
        "seed negative",
        "time limit zero",
        "time limit nan",
        "above max",
        "dt too coarse",
        "dt zero",
    ],
)
def test_bad_options_are_422(server, params, fragment):
    resp = server.client.post("/v1/plans", json=request_for("paper.toml"), params=params)
    _error(resp, 422, "ValidationError", fragment)


def test_body_too_large_is_413(server):
    big = b"{" + b" " * (1 << 20) + b"}"  # valid JSON, one byte over the default limit
    _error(server.client.post("/v1/plans", content=big), 413, "BodyTooLarge")
    # Without Content-Length (chunked), the limit holds as the body streams in.
    chunks = (b" " * 65536 for _ in range(20))
    _error(server.client.post("/v1/plans", content=chunks), 413, "BodyTooLarge")


# -- limits ------------------------------------------------------------------------------


def test_planner_time_limit_is_504_with_the_stopped_plan(server):
    resp = server.client.post(
        "/v1/plans", json=request_for("paper.toml"), params={"time_limit": 0.001}
    )
    body = _error(resp, 504, "TimeLimit", "0.001 s")
    assert body["plan"]["status"] == "infeasible"
    assert "time limit" in body["plan"]["search"]["stopped"]
    assert body["plan"]["search"]["complete"] is False  # not found within the limits
    assert resp.headers["Graspdb-Complete"] == "false"


def test_hard_deadline_is_504_and_the_worker_is_replaced(small_server):
    # No grace: the worker cannot even resolve the task in 1 ms, so the HTTP layer's
    # deadline passes first and the worker is killed.
    small_server.wait_ready(1)
    resp = small_server.client.post(
        "/v1/plans", json=request_for("paper.toml"), params={"time_limit": 0.001}
    )
    body = _error(resp, 504, "Deadline", "replaced")
    assert "plan" not in body
    health = small_server.wait_ready(1)
    assert health["restarts"] >= 1
    again = small_server.client.post("/v1/plans", json=request_for("paper.toml"))
    assert again.status_code == 200 and again.json()["status"] == "found"


def _post_into(server: Server, task: dict, out: list) -> None:
    out.append(server.client.post("/v1/plans", json=task))


def test_queue_full_is_429(small_server):
    """1 worker, queue 0: while the worker is busy, one more request is refused at once."""
    long_task = request_for("regrasp.toml")  # seconds of planning: time to knock twice
    refused = None
    for _attempt in range(3):
        small_server.wait_ready(1)
        first: list = []
        t = threading.Thread(target=_post_into, args=(small_server, long_task, first))
        t.start()
        for _ in range(400):  # until the long request holds the worker
            if small_server.client.get("/healthz").json()["busy"] == 1 or not t.is_alive():
                break
            time.sleep(0.05)
        with httpx.Client(base_url=small_server.url, timeout=CLIENT_TIMEOUT) as other:
            second = other.post("/v1/plans", json=request_for("paper.toml"))
        t.join(CLIENT_TIMEOUT)
        assert first and first[0].status_code == 200, first
        if second.status_code == 429:
            refused = second
            break
        assert second.status_code == 200, second.text  # the long one finished first: retry
    assert refused is not None, "never saw the queue full"
    _error(refused, 429, "QueueFull", "busy")
    assert refused.headers["retry-after"]
