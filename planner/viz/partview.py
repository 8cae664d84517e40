"""A stored part, a sample of its grasps and its placements in one PNG (``show --render``).

Left panel: the part (part frame) with a sample of its grasps (of one gripper), each
drawn as a small gripper: two fingers at the contacts' sides (along the gripper's
closing axis, half the grasp width from the pads' centre) joined by a palm bar behind
them (along -z, the approach axis), coloured from green (best quality) to red (worst of
the sample). Right: small multiples, one per stable placement, the part resting on a
table square (placements in stored order, row by row). Drawn by ``raster``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from graspdb.grippers.gripper import Gripper
from graspdb.store import (
    Database,
    get_grasp_set,
    get_part,
    read_grasps,
    read_gripper,
    read_placements,
)
from planner.viz.raster import fit_camera, render, write_png
from planner.viz.scene import Mesh, box_mesh

PART_RGB = (0.55, 0.62, 0.75)
PLACE_TABLE_RGB = (0.80, 0.72, 0.58)
GAP = 3  # [px] between panels
GRIP_BAR = 0.12  # finger and palm thickness, as a fraction of the part's size
FINGER_LEN = 0.35  # finger length, as a fraction of the part's size


def _grasp_glyph(i: int, frame: np.ndarray, width: float, size: float, rgb):
    """A gripper shape in the part frame: two fingers and a palm bar (3 boxes).

    frame : (4, 4) the grasp frame in the part frame: origin at the pads' centre, y the
    closing axis, z the approach axis."""
    t, L = GRIP_BAR * size * 0.25, FINGER_LEN * size
    half = width / 2 + t / 2
    out = []
    for side in (-1.0, 1.0):
        T = np.eye(4)
        T[:3, 3] = [0.0, side * half, -L / 2 + t]
        out.append(box_mesh(f"grasp/{i}", [t, t, L], rgb, frame @ T))
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, -L + t / 2]
    out.append(box_mesh(f"grasp/{i}", [t, 2 * half + t, t], rgb, frame @ T))
    return out


def grasp_frames(gripper: Gripper, hand_in_part: np.ndarray, width: np.ndarray) -> np.ndarray:
    """(n, 4, 4) grasp frames (origin at the pads' centre, y closing, z approach) of hand
    frames (n, 4, 4) in the part frame, the pads at ``width / 2`` (n,)."""
    A = np.tile(np.eye(4), (len(width), 1, 1))
    A[:, :3, :3] = gripper.hand_axes
    A[:, :3, 3] = gripper.pad_center(np.asarray(width, float) / 2.0)
    return hand_in_part @ A


def _quality_rgb(x: float) -> tuple[float, float, float]:
    """0 (worst) .. 1 (best) -> red .. green."""
    return (0.85 * (1 - x) + 0.1, 0.25 + 0.6 * x, 0.2)


def render_part(
    database: Database,
    key: str,
    out: str | Path,
    size: tuple[int, int] = (1200, 700),
    n_grasps: int = 16,
    gripper: str | None = None,
) -> dict:
    """Write the picture of part ``key`` (name or sha256 prefix) to ``out`` (PNG), with
    its grasps for ``gripper`` (a name; None: the first it was built for).

    Returns {path, grasps_drawn, grasps, placements, gripper}."""
    with database.session() as s:
        rec = get_part(s, key)
        gs = get_grasp_set(rec, gripper) if (gripper or rec.grasp_sets) else None
        grasps = read_grasps(s, gs.id if gs else -1)  # no set: no grasps
        places = read_placements(s, rec.id, grasps)
        hand = Gripper.from_dict(read_gripper(s, gs.gripper_digest)) if gs else None
    W, H = size
    V, F = np.asarray(rec.vertices, float), np.asarray(rec.faces, np.int64)
    ext = float(np.max(V.max(axis=0) - V.min(axis=0)))
    part = Mesh("part", V, F, PART_RGB)

    # a sample spread over the quality order (grasps are stored best first)
    g = len(grasps)
    pick = np.unique(np.linspace(0, g - 1, min(n_grasps, g)).round().astype(int)) if g else []
    meshes = [part]
    if len(pick):
        frames = grasp_frames(hand, grasps.hand_in_part[pick], grasps.width[pick])
    for j, i in enumerate(pick):
        rgb = _quality_rgb(1.0 - j / max(1, len(pick) - 1))
        meshes += _grasp_glyph(j, frames[j], float(grasps.width[i]), ext, rgb)
    pts = np.concatenate([m.vertices for m in meshes])
    left_w = W if len(places) == 0 else int(W * 0.5)
    canvas = np.full((H, W, 3), 255, np.uint8)
    canvas[:, :left_w] = render(
        meshes, fit_camera(pts.min(axis=0), pts.max(axis=0), left_w, H, direction=(1.0, -0.7, 0.8))
    )

    k = len(places)
    if k:
        rw = W - left_w - GAP
        cols = max(1, math.ceil(math.sqrt(k * rw / H)))
        rows = math.ceil(k / cols)
        cw, ch = (rw - GAP * (cols - 1)) // cols, (H - GAP * (rows - 1)) // rows
        for p in range(k):
            r, c = divmod(p, cols)
            T = places.part_in_table[p]
            posed = part.transformed(T)
            lo, hi = posed.vertices.min(axis=0), posed.vertices.max(axis=0)
            Tt = np.eye(4)
            Tt[:3, 3] = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, -0.002]
            table = box_mesh("table", [1.6 * ext, 1.6 * ext, 0.004], PLACE_TABLE_RGB, Tt)
            img = render([table, posed], fit_camera(lo, hi, cw, ch, direction=(1.0, -0.8, 0.6)))
            x0, y0 = left_w + GAP + c * (cw + GAP), r * (ch + GAP)
            canvas[y0 : y0 + ch, x0 : x0 + cw] = img
    write_png(out, canvas)
    return dict(
        path=str(out),
        grasps_drawn=len(pick),
        grasps=g,
        placements=k,
        gripper=gs.gripper_name if gs else None,
    )
