"""Generated task families (issue 21): CAD-like fits, small parts, parts in place, copies.

    python -m assets.families OUTDIR [--n 12] [--seed 1] [--family plug_socket ...]

Each generator writes, in a directory of its own, the meshes (binary STL, metres; the
booleans by manifold3d) and a task (``task.toml``, graspdb-task/1 or /2) with every part
in a random stable pose (``graspdb.offers.placements``, or lying for pins, checked with the
checker's resting rule) at a random yaw and a random spot in the arm's reach (the annulus
of ``assets/random_tasks.py``), apart from each other and from the assembly's spot.
Deterministic for (family, seed, index). ``family.json`` beside it says what the task is
(`FamilyTask`): its parameters, whether it is feasible by construction and why, and which
items of issue 21 it is expected to need (a guess from the geometry, for the report).

Families (``FAMILIES``):

- ``plug_socket``: a plug in a socket, round (64-128 segments) or square, a blind hole
  (the plug stands on its floor) or a through hole (the plug stands on the table),
  0.05-0.5 mm clearance (exact on the meshes: the polygons' flats are that far apart),
  one socket in three thinner than 10 mm (``thin_heights``: at least 7.6 mm for the
  2F-85 where the socket must be moved); some with two faces missing (open edges) or a
  tab overlapping the socket's wall without a boolean (crossing faces), some with the
  plug 0.05 mm below the table when assembled (a CAD file's contact).
- ``pin_lying``: a round pin lying on the table, to be picked and put in a socket: 5-8 mm
  across where the task's gripper can pinch a 5 mm pin lying down (the Panda), else from
  the smallest it can pinch plus PINCH_MARGIN a side (``pin_radii``; the 2F-85's
  fingertips reach 4.5 mm past its pads, so it pinches a lying pin 13.2 mm across or
  more: ``family_parts.lying_pinch_radius``). A thinner one cannot be stood up by it.

Every plug and peg is long enough to be stood up from lying by the task's robot
(``min_plug_length``: Panda 50.9 mm, Gen3 with the 2F-85 44.1 mm): a shorter one lying
on its side can be pinched where it lies but cannot be turned upright by pick and place
(held along its axis from above, it stands only where the hand, now horizontal, and the
wrist clear the table), so such a task would be infeasible, not feasible by
construction. For the same reason a socket or a plate starts upright, or on a side at
least that tall (``turnable``): one upside down, or a thin one on its edge, cannot be
turned over.
- ``base_in_place``: the socket already stands at ``assembly.at`` (upright, random yaw);
  one in two too wide for the jaws (90 mm), so it can only stay where it is.
- ``two_copy``: two identical blocks or L's stacked (format 1, one mesh file for A and B).
- ``four_copy``: a plate with four identical pegs in blind holes (format 2).
- ``control``: a 95 mm cube to stack on a block: wider than the jaw every way, it cannot
  be grasped, so the task is infeasible by construction (the harness's negative case).
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from assets.family_parts import (
    TABLE,
    assembly_circle,
    box,
    crossing_tab,
    lying_pinch_radius,
    open_edges,
    place,
    polygon,
    prism,
    rest_poses,
    socket,
    spot,
    to_mesh,
    upright_hold,
)
from assets.random_tasks import toml_text
from graspdb.parts.task import pose_spec
from graspdb.transforms import rot_z, translation

FAMILIES = ("plug_socket", "pin_lying", "base_in_place", "two_copy", "four_copy", "control")
ROBOTS = ("panda", "gen3_robotiq_2f85")  # each task's robot is drawn from these
# [m] the widest opening of the two grippers: the Panda hand's 80 mm, the 2F-85's 85 mm
# (graspdb/grippers/gripper_data/*.toml); the control cube and the wide sockets exceed it
JAW_MAX = 0.085
# [m] a plug or peg is at least this much longer than the height at which the task's
# gripper can hold it upright with a horizontal approach (``upright_hold``): one that
# lies on the table can then be stood up by pick and place, and held from above there
UPRIGHT_MARGIN = 0.005
# [m] the lowest contact above the table a grasp at the pads' centres reaches: half the
# Franka pad's 18.5 mm length plus the 2 mm table clearance (only for `needs`).
CENTRE_CONTACT_MIN_Z = 0.0185 / 2 + 0.002
CLEARANCE = (0.05e-3, 0.5e-3)  # [m] radial / per-side clearance of a fit
PIN_RADIUS = (0.0025, 0.004)  # [m] a lying pin's radius, where the gripper pinches it ...
# [m] ... else from the gripper's smallest lying pinch radius plus this (room for the
# polygon's facets and for contacts a few degrees off the horizontal diameter: a 3.75
# degree roll lowers the 2F-85's fingertip 0.7 mm), over the same span
PINCH_MARGIN = 0.001
# [m] a thin socket's height (issue 21: sockets thinner than 10 mm); one that must be
# moved is at least its gripper's lying pinch radius plus PINCH_MARGIN tall: lying flat,
# it is held by its side walls, below whose top the contacts must be (the 2F-85's
# fingertips reach 4.5 mm below its contacts: 7.6 mm at least)
THIN_HEIGHT = (0.006, 0.0095)
PROTRUSION = (0.02, 0.035)  # [m] a plug sticks out of its socket by this (held above it)
CAD_DROP = 0.05e-3  # [m] a CAD file's plug below the table when assembled (issue 21, item 2)
# round sections' tessellations, CAD-like; the test suite draws coarser ones (check-plan's
# coacd loop takes over ten minutes on a 64-128-sided bore)
ROUND_SEGMENTS = (64, 96, 128)


@dataclass
class FamilyTask:
    """One generated task. ``feasible``: True / False by construction, None unknown;
    ``why``: the construction's argument; ``needs``: the issue-21 items (``identical``,
    ``cad_contact``, ``fingertip``, ``in_place``, ``repair``) it is expected to need;
    ``broken``: mesh files meant to be not watertight or self-crossing."""

    path: Path
    family: str
    robot: str
    variant: str
    seed: int
    index: int
    feasible: bool | None
    why: str
    needs: list[str] = field(default_factory=list)
    params: dict = field(default_factory=dict)
    broken: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.path.parent.name

    def to_json(self) -> dict:
        return dict(asdict(self), path=self.path.name)  # beside family.json


# -- tasks -----------------------------------------------------------------------------


def min_plug_length(robot: str) -> float:
    """[m] the shortest plug or peg the generator makes for ``robot`` (UPRIGHT_MARGIN)."""
    return upright_hold(robot) + UPRIGHT_MARGIN


def turnable(mesh: trimesh.Trimesh, poses: np.ndarray, robot: str) -> np.ndarray:
    """The rest poses (k, 4, 4) of a socket or plate from which ``robot`` can put it
    upright (its z up, how it is assembled): upright already, or standing at least
    ``min_plug_length`` tall, so that a horizontal hold at its top turns it over, as
    for a lying plug. A 6 mm socket 40 mm across on its edge is neither: held
    horizontally at its top the Panda's wrist is in the table (it needs 46 mm)."""
    V = np.asarray(mesh.vertices)
    keep = [
        T for T in poses if T[2, 2] > 1 - 1e-9 or np.ptp(V @ T[2, :3]) >= min_plug_length(robot)
    ]
    return np.array(keep)


def pinchable_lying(shape: str, size: float, robot: str) -> bool:
    """Whether ``robot`` pinches a plug or peg of this section (``size`` [m]: radius, or
    half-side) lying on the table: its contacts can be as high as a pin's it pinches
    (``pin_radii``): the axis of a round one, the top edge of a square one's side."""
    return (size if shape == "round" else 2 * size) >= pin_radii(robot)[0] - 1e-12


def plug_poses(mesh, shape: str, size: float, robot: str, lying: bool) -> np.ndarray:
    """A plug's or peg's rest poses (k, 4, 4): lying on its side (``lying``, a round
    one), or its stable placements from which it can be inserted: upright, and where it
    lies pinchable (``pinchable_lying``) a square one on a side or upside down (turned
    over through a placement on its side). Not a round one upside down: it has no stable
    placement on its side to be turned over through (a 64-128-gon's facets are too
    narrow), and one pick turns it over only if held horizontally at both ends."""
    if lying:
        return rest_poses(mesh, lying=True)
    turn = shape == "square" and pinchable_lying(shape, size, robot)
    return np.array([T for T in rest_poses(mesh) if T[2, 2] > 1 - 1e-9 or turn])


def pin_radii(robot: str) -> tuple[float, float]:
    """[m] the radii a lying pin is drawn from for ``robot``: PIN_RADIUS where its gripper
    pinches that thin a pin lying down, else PIN_RADIUS's span from its smallest lying
    pinch radius (``lying_pinch_radius``) plus PINCH_MARGIN."""
    lo, hi = PIN_RADIUS
    r = lying_pinch_radius(robot)
    return (lo, hi) if r <= lo else (r + PINCH_MARGIN, r + PINCH_MARGIN + hi - lo)


def thin_heights(robot: str, moved: bool) -> tuple[float, float]:
    """[m] the heights a thin socket is drawn from for ``robot`` (THIN_HEIGHT), raised to
    what its gripper can pinch by the side walls when the socket must be moved."""
    lo, hi = THIN_HEIGHT
    return (max(lo, lying_pinch_radius(robot) + PINCH_MARGIN), hi) if moved else (lo, hi)


def _loguniform(rng, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _lowest_hold(mesh: trimesh.Trimesh, T: np.ndarray, round_lying: bool) -> float:
    """[m] how high above the table a grasp can hold the part at pose T, roughly: half
    its height lying round (the contacts at the axis), else its height less 1 mm."""
    z = (np.asarray(mesh.vertices) @ T[:3, :3].T + T[:3, 3])[:, 2]
    h = float(z.max() - z.min())
    return h / 2 if round_lying else h - 0.001


def _robot(family: str, seed: int, index: int, robots) -> str:
    """The task's robot model, drawn from ``robots`` by a generator of its own (so that
    the parts' draws are the same whichever robots are asked)."""
    rng = np.random.default_rng([seed, FAMILIES.index(family), index, 1000])
    return str(robots[int(rng.integers(len(robots)))])


def _task(fmt: int, parts: dict, assembly: dict, robot: str) -> dict:
    return {
        "format": f"graspdb-task/{fmt}",
        "robot": {"model": robot},
        "table": dict(TABLE),
        "parts": parts,
        "assembly": assembly,
    }


def _fit(
    rng,
    shape: str,
    segments: int,
    plug: float,
    c: float,
    outer_shape: str,
    outer: float,
    height: float,
    through: bool,
    floor: float,
    min_length: float,
):
    """(socket solid, plug solid, plug length (at least ``min_length``), plug's z in the
    socket frame)."""
    hole = polygon(shape, plug + c, segments)
    sock = socket(polygon(outer_shape, outer, segments), hole, height, None if through else floor)
    depth = height if through else height - floor
    length = max(depth + rng.uniform(*PROTRUSION), min_length)
    return (
        sock,
        prism(polygon(shape, plug, segments), 0.0, length),
        length,
        0.0 if through else floor,
    )


def _plug_socket(
    rng, index: int, robot: str, *, in_place: bool = False, pin: bool = False, segments=None
) -> tuple:
    """The meshes, parameters and poses of a plug-socket task (module doc)."""
    shape = "round" if pin else str(rng.choice(["round", "square"]))
    segments = int(rng.choice(list(segments or ROUND_SEGMENTS)))
    through = bool(rng.random() < 0.5)
    c = _loguniform(rng, *CLEARANCE)
    wide = in_place and index % 2 == 1
    thin = index % 3 == 0 and not pin
    low = thin_heights(robot, moved=not in_place)
    height = rng.uniform(*low) if thin or wide else rng.uniform(0.012, 0.03)
    plug = rng.uniform(*pin_radii(robot)) if pin else rng.uniform(0.003, 0.006 if wide else 0.01)
    outer = 0.045 if wide else min(0.034, plug + c + rng.uniform(0.005, 0.015))
    outer_shape = "round" if wide else str(rng.choice(["round", "square"]))
    floor = rng.uniform(0.002, min(0.004, height - 0.003))
    solid, plug_solid, length, z = _fit(
        rng, shape, segments, plug, c, outer_shape, outer, height, through, floor,
        min_plug_length(robot),
    )  # fmt: skip
    variant = [shape, "through" if through else "blind"] + (["thin"] if thin else [])
    variant += ["wide"] if wide else []
    breakage = (
        "" if in_place or pin else str(rng.choice(["", "", "", "", "", "open", "cross", "cad"]))
    )
    if breakage == "cad" and not through:
        breakage = ""
    sock_mesh = to_mesh(solid)
    broken = None
    if breakage == "open":
        broken = open_edges(sock_mesh, rng)
    elif breakage == "cross":
        broken, sock_mesh = crossing_tab(solid, outer, height)
    if breakage == "cad":
        z -= CAD_DROP
    variant += [breakage] if breakage else []
    plug_mesh = to_mesh(plug_solid)
    params = dict(shape=shape, segments=segments if shape == "round" else 4, clearance=c,
                  through=through, socket_height=height, plug=plug, outer=outer,
                  outer_shape=outer_shape, plug_length=length, plug_z=z)  # fmt: skip
    return sock_mesh, broken, plug_mesh, translation(0.0, 0.0, z), variant, breakage, params


def _write(out: Path, meshes: dict, task: dict, meta: dict) -> FamilyTask:
    out.mkdir(parents=True, exist_ok=True)
    for fname, mesh in meshes.items():
        mesh.export(out / fname)
    (out / "task.toml").write_text(toml_text(task))
    ft = FamilyTask(path=out / "task.toml", robot=task["robot"]["model"], **meta)
    (out / "family.json").write_text(json.dumps(ft.to_json(), indent=1) + "\n")
    return ft


def gen_fit(
    family: str, out: Path, seed: int, index: int, segments=None, robot: str = "panda"
) -> FamilyTask:
    """``plug_socket``, ``pin_lying`` or ``base_in_place`` (module doc)."""
    rng = np.random.default_rng([seed, FAMILIES.index(family), index])
    in_place, pin = family == "base_in_place", family == "pin_lying"
    sock, broken, plug, rel, variant, breakage, params = _plug_socket(
        rng, index, robot, in_place=in_place, pin=pin, segments=segments
    )
    at = spot(rng)
    circles = [assembly_circle(at, [(sock, np.eye(4)), (plug, rel)])]
    fixed = {}
    if in_place:
        fixed["socket"] = translation(at[0], at[1], 0.0) @ rot_z(rng.uniform(0, 2 * math.pi))
    pinch = pinchable_lying(params["shape"], params["plug"], robot)
    plug_lying = pin or (params["shape"] == "round" and rng.random() < 0.5 and pinch)
    poses = place(
        rng,
        {
            "socket": (sock, turnable(sock, rest_poses(sock), robot)),
            "plug": (plug, plug_poses(plug, params["shape"], params["plug"], robot, plug_lying)),
        },
        circles,
        fixed,
    )
    stem = f"{family}{index:03d}"
    files = {"socket": f"{stem}_socket.stl", "plug": f"{stem}_plug.stl"}
    parts = {n: {"mesh": files[n], "initial": pose_spec(poses[n])} for n in ("socket", "plug")}
    assembly = {"relative": pose_spec(rel), "at": [float(at[0]), float(at[1])]}
    needs = []
    if breakage == "cad":
        needs.append("cad_contact")
    if params["shape"] == "round":
        needs.append("exact_checks")  # curved: convex pieces vs a 0.05-0.5 mm fit
    low = [("plug", plug_lying and params["shape"] == "round")]
    low += [] if in_place else [("socket", False)]
    if any(
        _lowest_hold(m, poses[n], r) < CENTRE_CONTACT_MIN_Z
        for n, r in low
        for m in [plug if n == "plug" else sock]
    ):
        needs.append("fingertip")
    if in_place and ("wide" in variant or "thin" in variant):
        needs.append("in_place")  # too wide for the jaw, or too thin for centred contacts
    if breakage in ("open", "cross"):
        needs.append("repair")
    why = (
        f"clearance {params['clearance'] * 1e3:.3f} mm >= 0; the plug is "
        f"{2 * params['plug'] * 1e3:.1f} mm across (jaw {JAW_MAX * 1e3:.0f} mm) and sticks out "
        f"of the socket by {(params['plug_length'] - params['socket_height']) * 1e3:.0f} mm or "
        "more; the socket stands upright on the table at the spot"
        + ("; it is there already" if in_place else f", {2 * params['outer'] * 1e3:.0f} mm across")
        + f"; the plug is {params['plug_length'] * 1e3:.0f} mm long, so it can be stood up "
        f"from lying (held horizontally {upright_hold(robot) * 1e3:.0f} mm up or higher)"
        + (
            f"; lying, it is pinched with the hand clear of the table (this gripper: "
            f"{2 * lying_pinch_radius(robot) * 1e3:.1f} mm across or more)"
            if pin
            else ""
        )
        + "; every spot is in the arm's reach"
    )
    meshes = {files["socket"]: broken if broken is not None else sock, files["plug"]: plug}
    meta = dict(family=family, variant="-".join(variant), seed=seed, index=index,
                feasible=True, why=why, needs=needs, params=params,
                broken=[files["socket"]] if broken is not None else [])  # fmt: skip
    return _write(out, meshes, _task(1, parts, assembly, robot), meta)


def gen_two_copy(out: Path, seed: int, index: int, robot: str = "panda") -> FamilyTask:
    """Two identical blocks stacked, or two L's closing a frame (format 1, one mesh)."""
    rng = np.random.default_rng([seed, FAMILIES.index("two_copy"), index])
    gap = rng.uniform(0.0, 0.5e-3)
    if index % 2 == 0:
        sx, sy, sz = rng.uniform(0.025, 0.06), rng.uniform(0.02, 0.045), rng.uniform(0.015, 0.04)
        mesh = to_mesh(box([-sx / 2, -sy / 2, 0.0], [sx / 2, sy / 2, sz]))
        rel = translation(0.0, 0.0, sz + gap)
        variant, params = "blocks", dict(size=[sx, sy, sz], gap=gap)
    else:
        a, w = rng.uniform(0.02, 0.035), rng.uniform(0.01, 0.02)
        t, h = rng.uniform(0.008, 0.015), rng.uniform(0.03, 0.06)
        mesh = to_mesh(box([-a, -w, 0.0], [a, w, t]) + box([-a, -w, 0.0], [-a + t, w, h]))
        flip = np.diag([-1.0, 1.0, -1.0, 1.0])  # turned over about y: the two close a frame
        rel = translation(0.0, 0.0, h + t + gap) @ flip
        variant, params = "l_frame", dict(half=a, half_width=w, leg=t, height=h, gap=gap)
    at = spot(rng)
    circles = [assembly_circle(at, [(mesh, np.eye(4)), (mesh, rel)])]
    poses = place(rng, {"A": (mesh, rest_poses(mesh)), "B": (mesh, rest_poses(mesh))}, circles)
    fname = f"two_copy{index:03d}.stl"
    parts = {n: {"mesh": fname, "initial": pose_spec(poses[n])} for n in ("A", "B")}
    assembly = {"relative": pose_spec(rel), "at": [float(at[0]), float(at[1])]}
    why = (
        f"B rests on A {gap * 1e3:.2f} mm above it, each graspable across "
        f"{2 * (params.get('half_width') or params['size'][1] / 2) * 1e3:.0f} mm; spots in reach"
    )
    meta = dict(family="two_copy", variant=variant, seed=seed, index=index, feasible=True,
                why=why, needs=["identical"], params=params)  # fmt: skip
    return _write(out, {fname: mesh}, _task(1, parts, assembly, robot), meta)


def gen_four_copy(
    out: Path, seed: int, index: int, segments=None, robot: str = "panda"
) -> FamilyTask:
    """A plate with four identical pegs in a row of blind holes (format 2)."""
    rng = np.random.default_rng([seed, FAMILIES.index("four_copy"), index])
    shape = str(rng.choice(["round", "square"]))
    segments = int(rng.choice(list(segments or ROUND_SEGMENTS)))
    p, c = rng.uniform(0.004, 0.008), _loguniform(rng, *CLEARANCE)
    thick, floor = rng.uniform(0.012, 0.02), 0.004
    pitch = 2 * p + 0.03
    half, w = 1.5 * pitch + p + 0.015, rng.uniform(0.018, 0.025)
    plate = box([-half, -w, 0.0], [half, w, thick])
    xs = (np.arange(4) - 1.5) * pitch
    for x in xs:
        plate = plate - prism(polygon(shape, p + c, segments), floor, thick + 0.01).translate(
            (float(x), 0.0, 0.0)
        )
    length = max(thick - floor + rng.uniform(*PROTRUSION), min_plug_length(robot))
    peg = to_mesh(prism(polygon(shape, p, segments), 0.0, length))
    plate_mesh = to_mesh(plate)
    assembled = {f"peg{k + 1}": translation(float(x), 0.0, floor) for k, x in enumerate(xs)}
    at = spot(rng)
    circles = [
        assembly_circle(at, [(plate_mesh, np.eye(4))] + [(peg, T) for T in assembled.values()])
    ]
    lying = shape == "round" and rng.random() < 0.5 and pinchable_lying(shape, p, robot)
    todo = {"plate": (plate_mesh, turnable(plate_mesh, rest_poses(plate_mesh), robot))}
    todo |= {n: (peg, plug_poses(peg, shape, p, robot, lying)) for n in assembled}
    poses = place(rng, todo, circles)
    stem = f"four_copy{index:03d}"
    files = {"plate": f"{stem}_plate.stl", "peg": f"{stem}_peg.stl"}
    parts = {"plate": {"mesh": files["plate"], "initial": pose_spec(poses["plate"]),
                       "assembled": pose_spec(np.eye(4))}}  # fmt: skip
    for n, T in assembled.items():
        parts[n] = {"mesh": files["peg"], "initial": pose_spec(poses[n]), "assembled": pose_spec(T)}
    needs = ["exact_checks"] if shape == "round" else []  # format 2 takes copies already
    low = [_lowest_hold(peg, poses[n], lying) for n in assembled]
    if min(low + [_lowest_hold(plate_mesh, poses["plate"], False)]) < CENTRE_CONTACT_MIN_Z:
        needs.append("fingertip")
    params = dict(shape=shape, segments=segments if shape == "round" else 4, peg=p,
                  clearance=c, plate_thickness=thick, pitch=pitch, peg_length=length)  # fmt: skip
    why = (
        f"clearance {c * 1e3:.3f} mm >= 0, pegs {2 * p * 1e3:.1f} mm across standing on the "
        f"holes' floors, sticking out {(length - thick + floor) * 1e3:.0f} mm, {pitch * 1e3:.0f} "
        f"mm apart, {length * 1e3:.0f} mm long (stood up from lying if need be); the plate "
        f"{2 * w * 1e3:.0f} mm across; spots in reach"
    )
    meta = dict(family="four_copy", variant=f"{shape}", seed=seed, index=index, feasible=True,
                why=why, needs=needs, params=params)  # fmt: skip
    return _write(
        out,
        {files["plate"]: plate_mesh, files["peg"]: peg},
        _task(2, parts, {"at": [float(at[0]), float(at[1])]}, robot),
        meta,
    )


def gen_control(out: Path, seed: int, index: int, robot: str = "panda") -> FamilyTask:
    """An 85 mm cube to stack on a block: it cannot be grasped (infeasible)."""
    rng = np.random.default_rng([seed, FAMILIES.index("control"), index])
    s = 0.095
    block = to_mesh(box([-0.02, -0.02, 0.0], [0.02, 0.02, 0.03]))
    cube = to_mesh(box([-s / 2, -s / 2, 0.0], [s / 2, s / 2, s]))
    rel = translation(0.0, 0.0, 0.0305)
    at = spot(rng)
    circles = [assembly_circle(at, [(block, np.eye(4)), (cube, rel)])]
    poses = place(
        rng, {"block": (block, rest_poses(block)), "cube": (cube, rest_poses(cube))}, circles
    )
    files = {"block": f"control{index:03d}_block.stl", "cube": f"control{index:03d}_cube.stl"}
    parts = {n: {"mesh": files[n], "initial": pose_spec(poses[n])} for n in ("block", "cube")}
    why = (
        f"the cube is {s * 1e3:.0f} mm across between every pair of parallel faces, the jaw "
        f"opens to {JAW_MAX * 1e3:.0f} mm, and it must move (it is not at the assembly's spot)"
    )
    meta = dict(family="control", variant="cube95", seed=seed, index=index, feasible=False,
                why=why, needs=[], params=dict(cube=s))  # fmt: skip
    assembly = {"relative": pose_spec(rel), "at": [float(at[0]), float(at[1])]}
    return _write(
        out, {files["block"]: block, files["cube"]: cube}, _task(1, parts, assembly, robot), meta
    )


def generate(
    family: str, out: Path, seed: int, index: int, segments=None, robots=ROBOTS
) -> FamilyTask:
    """One task of ``family`` in the directory ``out`` (created); ``segments``: the round
    sections' tessellations to draw from (default ``ROUND_SEGMENTS``); ``robots``: the
    robot models to draw the task's from (default both)."""
    robot = _robot(family, seed, index, robots) if family in FAMILIES else ""
    if family in ("plug_socket", "pin_lying", "base_in_place"):
        return gen_fit(family, Path(out), seed, index, segments, robot)
    if family == "four_copy":
        return gen_four_copy(Path(out), seed, index, segments, robot)
    gens = dict(two_copy=gen_two_copy, control=gen_control)
    if family not in gens:
        raise ValueError(f"unknown family {family!r}; choose from {', '.join(FAMILIES)}")
    return gens[family](Path(out), seed, index, robot)


def sample(
    out: Path,
    n: int,
    seed: int,
    families=FAMILIES,
    weights: dict | None = None,
    segments=None,
    robots=ROBOTS,
):
    """``n`` tasks in ``out/<family><index>/``, the families in turn (``weights``: how many
    of each per round, default one; ``control`` once every round of the others;
    ``segments`` and ``robots`` as in ``generate``)."""
    weights = weights or {}
    order = [f for f in families for _ in range(weights.get(f, 1))]
    counts = dict.fromkeys(families, 0)
    tasks = []
    for k in range(n):
        fam = order[k % len(order)]
        i = counts[fam]
        counts[fam] += 1
        tasks.append(generate(fam, Path(out) / f"{fam}{i:03d}", seed, i, segments, robots))
    return tasks


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--n", type=int, default=12)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--family", action="append", choices=FAMILIES)
    args = ap.parse_args(argv)
    for t in sample(Path(args.out), args.n, args.seed, tuple(args.family or FAMILIES)):
        print(f"{t.path}: {t.variant}, feasible {t.feasible}, needs {','.join(t.needs) or '-'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
