"""The browser viewer of a found plan (``graspdb view``), served by viser.

viser ships its web client inside the wheel and serves it, and its lighting
environment, from the local server: nothing is fetched from the internet. The
server binds 127.0.0.1 unless told otherwise.

Playback is in real time: a timed plan's moves take their trajectories' time (grasps
and releases, which take none in the plan, FINGER_SECONDS each) and the plan's
execution clock is shown; the speed slider scales the playback.

Scene: robot links (visual meshes, see ``scene.RobotVisual``) under one frame
node each, parts under one frame node each, table and obstacles static. The
animation is ``scene.PlanScene.frames`` (trajectory samples, or joint paths
interpolated linearly in an untimed plan); playing moves the frame nodes only. GUI:
play, pause, step back/forward (to the previous/next plan step), a frame slider to
scrub, the speed, the execution clock, and the list of steps with the current one
marked.
"""

from __future__ import annotations

import contextlib
import io
import math
import threading
import time
from pathlib import Path

import numpy as np
import viser
import viser.transforms as vtf

from planner.plans.planfile import load_plan, require_found
from planner.viz.scene import PlanScene
from planner.viz.simulated import load_report

FPS = 30.0  # animation frames per second at speed 1
STEP_MARK = "\u25b6"
CAMERA_FOV = 45.0  # [deg] vertical field of view of the initial camera
GHOST_COLOUR = (0.2, 0.8, 0.35)  # the physics replay's parts (--simulated): green
GHOST_OPACITY = 0.45


def _wxyz(T: np.ndarray) -> np.ndarray:
    return vtf.SO3.from_matrix(T[:3, :3]).wxyz


def _rgb255(rgb) -> tuple[int, int, int]:
    return tuple(int(round(255 * float(c))) for c in rgb)


def _node(name: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name)


class PlanViewer:
    """A running viewer. url: where to open it; stop(): shut the server down."""

    def __init__(
        self,
        doc: dict,
        host: str = "127.0.0.1",
        port: int = 8080,
        simulated: str | Path | None = None,
    ) -> None:
        self.scene = PlanScene(doc)
        # a physics replay's part poses, drawn as translucent ghosts beside the plan's
        self.sim = None if simulated is None else load_report(simulated, self.scene)
        with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner: keep quiet
            self.server = viser.ViserServer(
                host=host, port=port, label="graspdb plan", verbose=False
            )
        # no share button: sharing would open a tunnel through a server on the internet
        self.server.gui.configure_theme(show_share_button=False)
        self.url = f"http://{host}:{self.server.get_port()}"
        self.frame = 0
        self.clock = 0.0  # [s] playback time at speed 1 (scene.Frame.wall)
        self.playing = False
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._shown_step = None
        self._setting_slider = False
        try:
            self._build_scene()
            self._build_gui()
            self.show(0)
        except BaseException:
            with contextlib.redirect_stdout(io.StringIO()):
                self.server.stop()
            raise
        self._thread = threading.Thread(target=self._loop, name="graspdb-view", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ scene

    def _build_scene(self) -> None:
        s, sc = self.scene, self.server.scene
        sc.set_up_direction("+z")
        for m in s.static:
            sc.add_mesh_simple(
                f"/world/{_node(m.name)}",
                m.vertices,
                m.faces,
                color=_rgb255(m.rgb),
                flat_shading=True,
            )
        self.links = {}
        for link, meshes in s.robot.meshes.items():
            self.links[link] = sc.add_frame(f"/robot/{link}", show_axes=False)
            for m in meshes:
                sc.add_mesh_simple(
                    f"/robot/{link}/{_node(m.name)}", m.vertices, m.faces, color=_rgb255(m.rgb)
                )
        self.part_nodes = {}
        for name, meshes in s.parts.items():
            self.part_nodes[name] = sc.add_frame(f"/parts/{_node(name)}", show_axes=False)
            for m in meshes:
                sc.add_mesh_simple(
                    f"/parts/{_node(name)}/{_node(m.name)}",
                    m.vertices,
                    m.faces,
                    color=_rgb255(m.rgb),
                    flat_shading=True,
                )
        self.ghost_nodes = {}
        for name, meshes in s.parts.items() if self.sim is not None else ():
            self.ghost_nodes[name] = sc.add_frame(f"/simulated/{_node(name)}", show_axes=False)
            for m in meshes:
                sc.add_mesh_simple(
                    f"/simulated/{_node(name)}/{_node(m.name)}",
                    m.vertices,
                    m.faces,
                    color=_rgb255(GHOST_COLOUR),
                    opacity=GHOST_OPACITY,
                    flat_shading=True,
                )
        # a camera looking at the workspace from the front right, above the table
        t = s.doc["task"].get("table", {})
        cx, cy = (float(v) for v in t.get("center", [0.5, 0.0]))
        cam = self.server.initial_camera
        cam.fov = math.radians(CAMERA_FOV)
        cam.look_at = (cx * 0.6, cy, 0.3)
        cam.position = (cx * 0.6 + 1.6, cy - 1.4, 1.2)

    def show(self, k: int, clock: float | None = None) -> None:
        """Pose everything as in frame k and mark its step; the playback clock goes to
        `clock` (default: frame k's)."""
        s = self.scene
        k = int(min(max(k, 0), len(s.frames) - 1))
        fr = s.frames[k]
        self.clock = fr.wall if clock is None else clock
        if k != self.frame or clock is None:
            self.time_md.content = s.time_text(k)
        with self.server.atomic():
            for link, T in s.robot.link_poses(fr.q, fr.finger).items():
                h = self.links[link]
                h.position, h.wxyz = T[:3, 3], _wxyz(T)
            for name, T in fr.parts.items():
                h = self.part_nodes[name]
                h.position, h.wxyz = T[:3, 3], _wxyz(T)
            if self.sim is not None:
                for name, T in self.sim.at_frame(k).items():
                    h = self.ghost_nodes[name]
                    h.position, h.wxyz = T[:3, 3], _wxyz(T)
        self.frame = k
        self._setting_slider = True
        try:
            self.slider.value = k
        finally:
            self._setting_slider = False
        if fr.step != self._shown_step:
            self._shown_step = fr.step
            self.current.content = self._current_text(fr.step)
            self.steps_md.content = self._steps_text(fr.step)

    # ------------------------------------------------------------------ GUI

    def _build_gui(self) -> None:
        gui, s = self.server.gui, self.scene
        with gui.add_folder("Playback"):
            play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            pause = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
            steps = gui.add_button_group("Step", ("\u25c0 previous", "next \u25b6"))
            self.slider = gui.add_slider(
                "Frame", min=0, max=len(s.frames) - 1, step=1, initial_value=0
            )
            self.speed = gui.add_slider("Speed", min=0.25, max=4.0, step=0.25, initial_value=1.0)
            self.time_md = gui.add_markdown(s.time_text(0))
            self.current = gui.add_markdown(self._current_text(-1))
        with gui.add_folder("Steps"):
            self.steps_md = gui.add_markdown(self._steps_text(-1))

        @play.on_click
        def _(_event) -> None:
            if self.frame >= len(s.frames) - 1:
                self.show(0)
            self.playing = True

        @pause.on_click
        def _(_event) -> None:
            self.playing = False

        @steps.on_click
        def _(event) -> None:
            self.playing = False
            self.step(1 if "next" in event.target.value else -1)

        @self.slider.on_update
        def _(_event) -> None:
            if not self._setting_slider:  # a user scrubbing, not the animation
                self.playing = False
                with self._lock:
                    self.show(int(self.slider.value))

    def step(self, direction: int) -> None:
        """Jump to the first frame of the next (+1) or previous (-1) plan step."""
        s = self.scene
        cur = s.frames[self.frame].step
        if direction > 0:
            target = next((a for a, _b in s.step_frames[cur + 1 :]), len(s.frames) - 1)
        else:
            starts = [a for a, _b in s.step_frames[: max(cur, 0)]]
            a_cur = s.step_frames[cur][0] if cur >= 0 else 0
            target = a_cur if self.frame > a_cur else (starts[-1] if starts else 0)
        with self._lock:
            self.show(target)

    def _current_text(self, step: int) -> str:
        if step < 0:
            return "**start**: the arm at its start configuration"
        info = self.scene.steps[step]
        return f"**step {step + 1} of {len(self.scene.steps)}**: {info.text}"

    def _steps_text(self, step: int) -> str:
        lines = []
        for info in self.scene.steps:
            tag = ""
            if info.label in ("regrasp", "place"):
                tag = " *(regrasp)*" if info.label == "regrasp" else " *(on the table)*"
            # "n " not "n.": a markdown ordered list would not survive the bold current line
            text = f"{info.index + 1}\u2002{info.text}{tag}"
            lines.append(f"{STEP_MARK} **{text}**" if info.index == step else text)
        return "  \n".join(lines)

    # ------------------------------------------------------------------ running

    def _loop(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(1.0 / FPS):
            now = time.monotonic()
            dt, last = now - last, now
            if not self.playing:
                continue
            clock = self.clock + dt * float(self.speed.value)
            with self._lock:
                self.show(self.scene.frame_at(clock), clock)
            if self.frame >= len(self.scene.frames) - 1:
                self.playing = False

    def wait(self) -> None:
        """Block until stop() (or KeyboardInterrupt); the server is stopped on the way out."""
        try:
            while not self._stop.wait(0.5):
                pass
        finally:
            self.stop()

    def stop(self) -> None:
        if self._stop.is_set() and not self._thread.is_alive():
            return
        self._stop.set()
        self._thread.join(timeout=5)
        with contextlib.redirect_stdout(io.StringIO()):  # "(viser) Server stopped"
            self.server.stop()


def open_viewer(
    plan_path: str | Path,
    host: str = "127.0.0.1",
    port: int = 8080,
    simulated: str | Path | None = None,
) -> PlanViewer:
    """Start the viewer of a found plan (returns at once; the server runs in threads);
    ``simulated``: a ``graspdb simulate`` report of it, its part poses shown as ghosts."""
    doc = load_plan(plan_path)
    require_found(doc, "motion", str(plan_path))
    return PlanViewer(doc, host, port, simulated)
