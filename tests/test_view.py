"""Seeing a plan: graph SVG, keyframe PNGs, part picture, and the browser viewer in
headless Chromium (screenshot + console through the DevTools protocol).

One paper-task plan (and one infeasible plan) is made per module. Chromium comes
from Debian's ``chromium`` package: installed here when missing and we are root
(CI machines are fresh Debian with root), otherwise those tests skip, or fail
under ``CI=true``.
"""

from __future__ import annotations

import base64
import http.server
import io
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from tests.conftest import ROOT, TASKS

pytestmark = pytest.mark.slow  # a browser

SVG = "{http://www.w3.org/2000/svg}"
BLUE = np.array([0.18, 0.42, 0.85]) * 255  # part A (planner.viz.scene.PART_COLOURS)


def run(*args, code=0):
    res = CliRunner().invoke(cli, [str(a) for a in args])
    assert res.exit_code == code, res.output
    return res


@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    """{'db', 'found', 'infeasible', 'found_gen3'}: paths of a database and three plans."""
    import planner
    from graspdb.parts.task import load_task
    from graspdb.store import Database
    from planner import Options
    from planner.robot.build import build_for_task

    d = tmp_path_factory.mktemp("view")
    db_path = d / "v.sqlite"
    out = {"db": db_path}
    with Database(db_path, create=True) as db:
        for key, task in (
            ("found", "paper.toml"),
            ("infeasible", "unreachable.toml"),
            ("found_gen3", "paper_gen3.toml"),
        ):
            build_for_task(db, load_task(TASKS / task))
            doc = planner.plan(db, load_task(TASKS / task), Options(seed=0)).document
            assert doc["status"] == key.split("_")[0], doc["status"]
            out[key] = d / f"{key}.json"
            out[key].write_text(json.dumps(doc))
    return out


# ---------------------------------------------------------------- graph


def test_graph_svg_has_the_layers_nodes_and_path_of_the_plan(plans, tmp_path):
    svg = tmp_path / "g.svg"
    run("graph", plans["found"], "--out", svg)
    root = ET.parse(svg).getroot()
    graphs = json.loads(plans["found"].read_text())["search"]["graphs"]
    panels = {g.get("data-part"): g for g in root.iter(f"{SVG}g") if g.get("class") == "part"}
    assert set(panels) == set(graphs)
    for name, graph in graphs.items():
        panel = panels[name]
        layers = {
            g.get("data-layer"): g for g in panel.iter(f"{SVG}g") if g.get("class") == "layer"
        }
        assert set(layers) == {"init", "middle", "goal"}
        pruned = {(p["circle"], p["grasp"]) for p in graph["pruned"]}
        path = {(p["circle"], p["grasp"]) for p in graph["path"]}
        n_path = 0
        for layer, g in layers.items():
            circles = {c.get("data-key"): c for c in g if c.get("class") == "circle"}
            want = {c["key"]: c for c in graph["circles"] if c["layer"] == layer}
            assert set(circles) == set(want), layer
            for key, el in circles.items():
                c = want[key]
                nodes = [n for n in el if (n.get("class") or "").startswith("node ")]
                grasps = set(c["candidates"]) | set(c["valid"]) | {g for k, g in pruned if k == key}
                assert sorted(int(n.get("data-grasp")) for n in nodes) == sorted(grasps)
                cls = {int(n.get("data-grasp")): n.get("class").split()[1] for n in nodes}
                for gr, kind in cls.items():
                    if (key, gr) in path:
                        assert kind == "path"
                    elif (key, gr) in pruned:
                        assert kind == "pruned"
                    elif not c["evaluated"]:
                        assert kind == "unevaluated"
                    else:
                        assert kind == ("valid" if gr in c["valid"] else "invalid")
                n_path += sum(k == "path" for k in cls.values())
        assert n_path == len(path) > 0
        edges = [e for e in panel.iter(f"{SVG}path") if "edge" in (e.get("class") or "")]
        assert len(edges) == len(graph["path"]) - 1
    # placement circles grouped per placement
    groups = [r for r in root.iter(f"{SVG}rect") if r.get("class") == "placement-group"]
    want_groups = sum(
        len({c["placement"] for c in g["circles"] if c["layer"] == "middle"})
        for g in graphs.values()
    )
    assert len(groups) == want_groups


def test_graph_of_an_infeasible_plan_is_a_one_line_error(plans, tmp_path):
    res = run("graph", plans["infeasible"], "--out", tmp_path / "g.svg", code=2)
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "infeasible" in lines[0], res.output
    assert not (tmp_path / "g.svg").exists()


@pytest.mark.parametrize("command", ["graph", "render", "view"])
def test_a_file_that_is_not_a_plan_is_refused(tmp_path, command):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "graspdb-task/1"}))
    args = ["--out", tmp_path / "o"] if command != "view" else ["--port", _free_port()]
    res = run(command, bad, *args, code=2)
    assert "not a graspdb-plan/1 or graspdb-plan/2 plan" in res.output


# ---------------------------------------------------------------- pictures


def _png(path: Path) -> np.ndarray:
    from planner.viz.raster import read_png

    return read_png(path)


def test_render_writes_one_png_per_keyframe_of_the_requested_size(plans, tmp_path):
    res = run("render", plans["found"], "--out", tmp_path / "k", "--size", "320x240")
    steps = json.loads(plans["found"].read_text())["steps"]
    n_keys = sum(s["type"] in ("grasp", "release") for s in steps) + 1
    files = sorted((tmp_path / "k").glob("*.png"))
    assert len(files) == n_keys and len(res.output.strip().splitlines()) == n_keys
    assert "final" in files[-1].name and "grasp" in files[0].name
    for f in files:
        img = _png(f)
        assert img.shape == (240, 320, 3)
        assert img.std() > 20  # not uniform
        blue = np.abs(img.astype(float) - BLUE).max(axis=2) < 60
        assert blue.sum() > 10, f"{f.name}: part A is not visible"


def test_render_shows_the_gen3_and_its_gripper(plans, tmp_path):
    """The Gen3's visual meshes (its .dae files) and the 2F-85's, posed with the knuckle
    and its mimic joints; the close-up inset frames the gripper at a grasp."""
    from planner.viz.render import _close_up
    from planner.viz.scene import PlanScene

    doc = json.loads(plans["found_gen3"].read_text())
    scene = PlanScene(doc)
    r = scene.robot
    assert r.source == "visual"
    assert {"shoulder_link", "bracelet_link", "robotiq_85_left_finger_tip_link"} <= set(r.meshes)
    grasp = next(kf for kf in scene.keyframes if kf.kind == "grasp")
    meshes = scene.meshes_at(grasp.frame)
    tips = [m for m in meshes if m.name.startswith("robotiq_85_left_finger_tip_link/")]
    part = [m for m in meshes if m.name.startswith("part/")]
    assert tips and part
    hand = tuple(f"{n}/" for n in r.robot.hand_links)
    lo, hi = _close_up(meshes, hand)
    tip = np.concatenate([m.vertices for m in tips])
    assert (tip >= lo - 1e-9).all() and (tip <= hi + 1e-9).all()  # the inset shows the hand
    # the fingers move with the plan's knuckle value: open at the start, closed at a grasp
    t0 = np.concatenate(
        [m.vertices for m in scene.meshes_at(0) if m.name in {t.name for t in tips}]
    )
    assert np.abs(tip.mean(axis=0) - t0.mean(axis=0)).max() > 1e-3
    res = run("render", plans["found_gen3"], "--out", tmp_path / "g", "--size", "320x240")
    files = sorted((tmp_path / "g").glob("*.png"))
    assert len(files) == len(res.output.strip().splitlines()) == len(scene.keyframes)
    for f in files:
        img = _png(f)
        blue = np.abs(img.astype(float) - BLUE).max(axis=2) < 60
        assert img.shape == (240, 320, 3) and blue.sum() > 10, f.name


def test_render_refuses_a_bad_size_and_an_infeasible_plan(plans, tmp_path):
    assert (
        "WIDTHxHEIGHT"
        in run("render", plans["found"], "--out", tmp_path, "--size", "big", code=2).output
    )
    assert "infeasible" in run("render", plans["infeasible"], "--out", tmp_path, code=2).output


def test_rasteriser_keeps_the_nearer_triangle_whatever_the_order():
    from planner.viz.raster import Camera, render
    from planner.viz.scene import Mesh

    def square(z, rgb):
        v = np.array([[-1, -1, z], [1, -1, z], [1, 1, z], [-1, 1, z]], float)
        return Mesh(str(rgb), v, np.array([[0, 1, 2], [0, 2, 3]]), rgb)

    cam = Camera(np.array([0.0, 0, 5]), np.zeros(3), 40, 30, up=(0.0, 1.0, 0.0))
    near, far = square(0.5, (1.0, 0.0, 0.0)), square(-0.5, (0.0, 0.0, 1.0))
    for meshes in ([near, far], [far, near]):
        img = render(meshes, cam, outlines=False)
        centre = img[15, 20].astype(int)
        assert centre[0] > 100 and centre[2] < 30, centre


def test_held_part_moves_with_the_hand_and_rests_at_its_final_pose(plans):
    from planner.plans.planfile import load_plan
    from planner.viz.scene import PlanScene

    doc = load_plan(plans["found"])
    scene = PlanScene(doc)
    fk = scene.robot.robot.fk
    grasps = {
        i: np.array(s["ee_in_part"]) for i, s in enumerate(doc["steps"]) if s["type"] == "grasp"
    }
    checked = 0
    for fr in scene.frames[:: max(1, len(scene.frames) // 60)]:
        if fr.held and doc["steps"][fr.step]["type"] == "move":
            g = max(i for i in grasps if i <= fr.step)
            np.testing.assert_allclose(fr.parts[fr.held] @ grasps[g], fk(fr.q), atol=1e-9)
            checked += 1
    assert checked > 5
    last = scene.frames[-1]
    for name, p in doc["parts"].items():
        np.testing.assert_allclose(last.parts[name], np.array(p["final"]), atol=2e-3)
    kinds = [s.label for s in scene.steps]
    assert kinds.count("grasp") == 2 and "lift" in kinds and "insert" in kinds


def test_playback_follows_the_trajectory_timing(plans):
    """Frames are the trajectories' samples at their times; the playback clock maps to
    the frame whose time it is, grasps and releases pause the clock, the text shows it."""
    from planner.plans.planfile import load_plan
    from planner.viz.scene import FINGER_SECONDS, PlanScene

    doc = load_plan(plans["found"])
    scene = PlanScene(doc)
    assert scene.timed
    assert scene.duration == pytest.approx(doc["search"]["execution"]["duration_s"], abs=1e-6)
    times = np.array([f.time for f in scene.frames])
    assert (np.diff(times) >= -1e-12).all() and times[-1] == pytest.approx(scene.duration)
    assert (np.diff(scene.walls) >= -1e-12).all()
    events = sum(s["type"] != "move" for s in doc["steps"])
    assert scene.walls[-1] == pytest.approx(scene.duration + events * FINGER_SECONDS)
    # every frame of a move is one of its trajectory samples, at the sample's time
    t0 = 0.0
    for i, st in enumerate(doc["steps"]):
        if st["type"] != "move":
            continue
        X = np.array(st["trajectory"]["positions"])
        dt = st["trajectory"]["dt"]
        for fr in (f for f in scene.frames if f.step == i):
            k = round((fr.time - t0) / dt)
            np.testing.assert_array_equal(fr.q, X[k])
        t0 += (len(X) - 1) * dt
    # the playback clock: 1.0 s in (before any grasp) is the frame at execution time 1.0 s
    k = scene.frame_at(1.0)
    assert scene.frames[k].time <= 1.0 < scene.frames[k].time + 0.05
    assert scene.frame_at(-1.0) == 0 and scene.frame_at(1e9) == len(scene.frames) - 1
    assert scene.time_text(k) == f"**t = {scene.frames[k].time:.2f} s** of {scene.duration:.2f} s"
    # an untimed plan plays its paths and says so
    for st in doc["steps"]:
        st.pop("trajectory", None)
    untimed = PlanScene(doc)
    assert not untimed.timed and untimed.duration is None
    assert "untimed" in untimed.time_text(0)


def test_show_render_draws_the_part(plans, tmp_path):
    out = tmp_path / "part.png"
    res = run("show", "l_block", "--db", plans["db"], "--render", out)
    assert "picture written" in res.output and "l_block" in res.output
    img = _png(out)
    assert img.shape == (700, 1200, 3) and img.std() > 20
    green = (img[..., 1] > 150) & (img[..., 0] < 120) & (img[..., 2] < 120)
    assert green.sum() > 20  # the best grasps are drawn green


# ---------------------------------------------------------------- the browser viewer


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def chromium() -> str:
    path = shutil.which("chromium") or (
        "/usr/bin/chromium" if os.path.exists("/usr/bin/chromium") else None
    )
    if path is None and hasattr(os, "geteuid") and os.geteuid() == 0 and shutil.which("apt-get"):
        env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
        subprocess.run(["apt-get", "update", "-qq"], env=env, capture_output=True, timeout=900)
        subprocess.run(
            ["apt-get", "install", "-y", "-qq", "chromium"],
            env=env,
            capture_output=True,
            timeout=1800,
        )
        path = shutil.which("chromium")
    if path is None:
        why = "headless Chromium is needed: apt-get install chromium (as root)"
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(f"CI=true: {why}")  # CI must run the browser tests, never skip them
        pytest.skip(why)
    return path


class Browser:
    """Headless Chromium driven through the DevTools protocol (websockets client).

    Collects console errors, uncaught exceptions, error log entries and failed
    network loads; external hosts do not resolve, so a fetch from the internet fails."""

    def __init__(self, exe: str, tmp: Path, size=(1280, 800)) -> None:
        self.proc = subprocess.Popen(
            [
                exe, "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                f"--user-data-dir={tmp / 'profile'}", "--remote-debugging-port=0",
                "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
                f"--window-size={size[0]},{size[1]}", "about:blank",
            ],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        url = None
        for line in self.proc.stderr:  # "DevTools listening on ws://..."
            if "DevTools listening on" in line:
                url = line.split("listening on", 1)[1].strip()
                break
        if url is None:
            self.close()
            pytest.fail("chromium did not start its DevTools endpoint")
        threading.Thread(target=self.proc.stderr.read, daemon=True).start()  # keep draining
        from websockets.sync.client import connect

        self.ws = connect(url, max_size=None, open_timeout=60)
        self.n = 0
        self.errors: list[str] = []
        self.events: list[dict] = []
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)[
            "sessionId"
        ]
        for domain in ("Runtime", "Log", "Page", "Network"):
            self.call(f"{domain}.enable", session=True)
        self.call(
            "Emulation.setDeviceMetricsOverride",
            session=True, width=size[0], height=size[1], deviceScaleFactor=1, mobile=False,
        )  # fmt: skip

    def call(self, method: str, session: bool = False, **params) -> dict:
        self.n += 1
        msg = {"id": self.n, "method": method, "params": params}
        if session:
            msg["sessionId"] = self.session
        self.ws.send(json.dumps(msg))
        while True:
            reply = json.loads(self.ws.recv(timeout=120))
            if reply.get("id") == self.n:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self._event(reply)

    def _event(self, ev: dict) -> None:
        m, p = ev.get("method"), ev.get("params", {})
        self.events.append(ev)
        if m == "Runtime.exceptionThrown":
            d = p["exceptionDetails"]
            self.errors.append(
                f"uncaught: {d.get('exception', {}).get('description') or d['text']}"
            )
        elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            self.errors.append(
                "console.error: "
                + " ".join(str(a.get("value", a.get("description"))) for a in p["args"])
            )
        elif m == "Log.entryAdded" and p["entry"]["level"] == "error":
            self.errors.append(f"log: {p['entry']['text']} {p['entry'].get('url', '')}")
        elif m == "Network.loadingFailed" and not p.get("canceled"):
            self.errors.append(f"network: {p.get('errorText')}")

    def open(self, url: str) -> None:
        self.call("Page.navigate", session=True, url=url)

    def screenshot(self) -> np.ndarray:
        from PIL import Image

        data = self.call("Page.captureScreenshot", session=True, format="png")["data"]
        return np.asarray(Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB"))

    def pump(self, seconds: float) -> None:
        """Let the page run, collecting its events."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                self._event(json.loads(self.ws.recv(timeout=left)))
            except TimeoutError:
                break

    def close(self) -> None:
        try:
            if getattr(self, "ws", None) is not None:
                self.ws.close()
        finally:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def _scene_drawn(img: np.ndarray) -> dict:
    f = img.astype(float)
    blue = np.abs(f - BLUE).max(axis=2) < 50  # part A
    dark = (np.abs(f - 64).max(axis=2) < 25) & (f.std(axis=2) < 8)  # the Panda's dark grey joints
    return dict(blue=int(blue.sum()), dark=int(dark.sum()), std=float(img.std()))


def test_console_check_catches_errors(chromium, tmp_path):
    """The console and network checks below would see a broken page."""
    (tmp_path / "index.html").write_text(
        '<html><body><script>console.error("boom");'
        ' setTimeout(() => { throw new Error("kaboom") }, 5);</script><img src="http://example.invalid/x.png"></body></html>'
    )
    handler = lambda *a: http.server.SimpleHTTPRequestHandler(*a, directory=str(tmp_path))  # noqa: E731
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    b = Browser(chromium, tmp_path, (400, 300))
    try:
        b.open(f"http://127.0.0.1:{httpd.server_address[1]}/")
        b.pump(3.0)
    finally:
        b.close()
        httpd.shutdown()
        httpd.server_close()
    text = "\n".join(b.errors)
    assert "boom" in text and "kaboom" in text and "network:" in text, text


@pytest.mark.parametrize("which", ["found", "found_gen3"])
def test_viewer_renders_in_headless_chromium_without_console_errors(
    plans, chromium, tmp_path, which
):
    port = _free_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    server = subprocess.Popen(
        [sys.executable, "-m", "cli", "view", str(plans[which]), "--port", str(port)],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    b = None
    try:
        first = server.stdout.readline()  # printed once the server listens
        assert first.startswith(f"viewer at http://127.0.0.1:{port}"), first  # loopback default
        b = Browser(chromium, tmp_path)
        b.open(f"http://127.0.0.1:{port}/")
        seen = {}
        for _ in range(40):  # until the scene is drawn (software WebGL is slow), then check
            b.pump(1.5)
            seen = _scene_drawn(b.screenshot())
            if seen["blue"] > 30 and seen["dark"] > 200:
                break
        assert seen["std"] > 3, seen  # not a blank page (most of it is background)
        assert seen["blue"] > 30 and seen["dark"] > 200, f"scene not drawn: {seen}"
        assert b.errors == [], b.errors
    finally:
        if b is not None:
            b.close()
        server.terminate()
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
    assert server.returncode is not None
