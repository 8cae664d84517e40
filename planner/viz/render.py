"""Keyframe pictures of a found plan (``graspdb render``), made without a display.

One PNG per grasp, per release and of the final assembly, from one camera for
all of them (fitted to the robot and parts over every keyframe), with a close-up
inset of the hand and parts in the top-right corner. Drawn by ``planner.viz.raster``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.plans.planfile import PlanFileError, load_plan, require_found
from planner.viz.raster import fit_camera, render, write_png
from planner.viz.scene import Mesh, PlanScene, scene_bounds
from planner.viz.simulated import load_report

INSET = 0.36  # inset width and height as a fraction of the picture's
MIN_SIZE = 64  # [px] smallest picture side accepted
HAND_NEAR = 0.05  # [m] the close-up includes the hand when its box is this near the parts


@dataclass(frozen=True)
class Picture:
    """A written keyframe: path, frame index, kind ('grasp', 'release', 'final'), title."""

    path: Path
    frame: int
    kind: str
    title: str


def parse_size(text: str) -> tuple[int, int]:
    """'800x600' -> (800, 600) (PlanFileError on anything else or below MIN_SIZE)."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise PlanFileError(f"size must be WIDTHxHEIGHT in pixels (e.g. 800x600), got {text!r}")
    w, h = int(m.group(1)), int(m.group(2))
    if min(w, h) < MIN_SIZE:
        raise PlanFileError(f"size {w}x{h} is too small: at least {MIN_SIZE} px each side")
    return w, h


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")


def render_frame(
    scene: PlanScene,
    k: int,
    size: tuple[int, int],
    bounds: np.ndarray | None = None,
    parts: dict[str, np.ndarray] | None = None,
) -> np.ndarray:
    """Frame k as an (h, w, 3) uint8 picture with a close-up inset.

    bounds : (2, 3) world box [m] the main camera frames (default: this frame's robot
    and parts); parts : name -> (4, 4) poses to draw the parts at (default the frame's)."""
    w, h = size
    meshes = scene.meshes_at(k, parts)
    lo, hi = scene_bounds(meshes) if bounds is None else bounds
    img = render(meshes, fit_camera(lo, hi, w, h))
    iw, ih = int(w * INSET), int(h * INSET)
    if min(iw, ih) >= 24:
        clo, chi = _close_up(meshes, tuple(f"{n}/" for n in scene.robot.robot.hand_links))
        pad = 0.25 * float(np.max(chi - clo))
        inset = render(meshes, fit_camera(clo - pad, chi + pad, iw, ih, margin=1.0))
        inset[:2], inset[-2:], inset[:, :2], inset[:, -2:] = 60, 60, 60, 60  # a frame
        img[4 : 4 + ih, w - iw - 4 : w - 4] = inset
    return img


def _close_up(meshes: list[Mesh], hand_prefixes: tuple[str, ...]) -> np.ndarray:
    """(2, 3) box around the parts, and the hand too when it is near them [m].

    hand_prefixes : the names of the hand's meshes start with one of these (its links)."""
    parts = _box([m for m in meshes if m.name.startswith("part/")])
    hand = _box([m for m in meshes if m.name.startswith(hand_prefixes)])
    gap = np.maximum(0.0, np.maximum(parts[0] - hand[1], hand[0] - parts[1]))
    if float(np.linalg.norm(gap)) < HAND_NEAR:
        return np.stack([np.minimum(parts[0], hand[0]), np.maximum(parts[1], hand[1])])
    return parts


def _box(meshes: list[Mesh]) -> np.ndarray:
    pts = np.concatenate([m.vertices for m in meshes])
    return np.stack([pts.min(axis=0), pts.max(axis=0)])


def render_keyframes(
    plan_path: str | Path,
    out_dir: str | Path,
    size: tuple[int, int] = (800, 600),
    simulated: str | Path | None = None,
) -> list[Picture]:
    """Write ``NN_<kind>_<what>.png`` for each keyframe of the plan into out_dir; with
    ``simulated`` (a ``graspdb simulate`` report of the plan) one more, of the parts where
    the physics replay left them (kind 'simulated')."""
    doc = load_plan(plan_path)
    require_found(doc, "keyframes", str(plan_path))
    scene = PlanScene(doc)
    sim = None if simulated is None else load_report(simulated, scene)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # one camera for all pictures: the union of every keyframe's robot and parts
    boxes = [scene_bounds(scene.meshes_at(kf.frame)) for kf in scene.keyframes]
    bounds = np.stack(
        [np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)]
    )
    pictures = []
    for i, kf in enumerate(scene.keyframes):
        what = kf.title.split(": ", 1)[-1]
        path = out / f"{i:02d}_{_slug(what)}.png"
        write_png(path, render_frame(scene, kf.frame, size, bounds))
        pictures.append(Picture(path, kf.frame, kf.kind, kf.title))
    if sim is not None:
        k = len(scene.frames) - 1
        verdict = "works" if sim.works else f"fails: {sim.failure}"
        path = out / f"{len(pictures):02d}_simulated_final.png"
        write_png(path, render_frame(scene, k, size, bounds, sim.final()))
        pictures.append(Picture(path, k, "simulated", f"the simulated final state ({verdict})"))
    return pictures
