"""Threaded parts with real helical threads (issue 26): a bolt, a nut, a block with a
threaded bore, a plate with threaded studs. Pure, deterministic functions from their
dimensions to watertight meshes (manifold3d booleans: the same bytes on every run).

A thread is a triangle profile (in the r, z half-plane) swept along a helix: at helix
angle theta the profile sits at z = z0 + sigma * pitch * theta / (2 pi) (sigma = +1
right-handed, -1 left-handed), its base sunk into the core (so the union has no
coplanar faces) and its apex at the crest. Consecutive profiles are joined by quads and
the two ends capped: a twisted triangular prism, closed and outward-wound.

Frames: every part's mesh frame has z along the thread's axis and rests on z = 0.

- ``bolt``: a round head on top (z from ``shank`` up) of a threaded shank from z = 0;
  its screw key backs out along +z (``bolt_screw``).
- ``nut``: a square nut with a threaded through-bore along z, the same thread with
  ``clearance`` [m] radially and half a pitch axially: a bolt turned along the helix
  clears it; pushed straight, its crests hit the nut's (they interlock by the thread's
  height minus the clearance).
- ``bore_block``: a block with a plain bore between the thread's minor and major radii:
  the bolt's crests cut into it by ``overlap`` on the helix and off it (a self-tapping
  thread; the task's ``depth`` must cover it).
- ``stud_plate``: a plate with ``n`` threaded studs standing up from it, in a row along
  x; each nut goes on a stud (``nut``'s thread fits ``stud``'s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import manifold3d as m3d
import numpy as np
import trimesh

SEGMENTS_PER_TURN = 32  # profiles per turn of a thread (and sides of its core)
SINK = 4e-4  # [m] the thread's base sunk into its core (or the nut's body)


@dataclass(frozen=True)
class Thread:
    """A thread's dimensions [m]: pitch (per turn), minor and major radius (root and
    crest of the external thread), hand 'right' or 'left'."""

    pitch: float = 0.004
    minor: float = 0.006
    major: float = 0.008
    hand: str = "right"

    @property
    def sign(self) -> float:
        return 1.0 if self.hand == "right" else -1.0


def _mesh(man: m3d.Manifold) -> trimesh.Trimesh:
    if man.status() != m3d.Error.NoError:
        raise ValueError(f"thread solid is not a manifold ({man.status().name})")
    out = man.to_mesh()
    mesh = trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts))
    mesh.merge_vertices()
    return mesh


def _solid(vertices: np.ndarray, faces: np.ndarray) -> m3d.Manifold:
    mesh = m3d.Mesh(
        vert_properties=np.ascontiguousarray(vertices, dtype=np.float32),
        tri_verts=np.ascontiguousarray(faces, dtype=np.uint32),
    )
    man = m3d.Manifold(mesh)
    if man.status() != m3d.Error.NoError:
        raise ValueError(f"thread ridge is not a manifold ({man.status().name})")
    return man


def ridge(thread: Thread, z0: float, length: float, base: float, crest: float) -> m3d.Manifold:
    """The swept triangle: its base at radius ``base``, its apex at ``crest`` (inside or
    outside the base: an external or internal thread), the profile's base 0.8 pitch wide,
    its centre at z0 + 0.4 pitch at angle 0 and at z0 + 0.4 pitch + pitch * theta / 2 pi at
    angle sigma * theta, within z0 .. z0 + ``length`` (whole profiles only)."""
    p = thread.pitch
    n = max(2, int(math.floor((length - 0.8 * p) / p * SEGMENTS_PER_TURN)) + 1)
    theta = np.arange(n) * (2.0 * math.pi / SEGMENTS_PER_TURN)
    zc = z0 + 0.4 * p + theta / (2.0 * math.pi) * p
    ang = thread.sign * theta
    c, s = np.cos(ang), np.sin(ang)
    prof = np.array([[base, -0.4 * p], [crest, 0.0], [base, 0.4 * p]])  # (r, dz)
    V = np.empty((n, 3, 3))
    V[:, :, 0] = prof[None, :, 0] * c[:, None]
    V[:, :, 1] = prof[None, :, 0] * s[:, None]
    V[:, :, 2] = zc[:, None] + prof[None, :, 1]
    faces = []
    for k in range(n - 1):
        a, b = 3 * k, 3 * (k + 1)
        for i in range(3):
            j = (i + 1) % 3
            faces += [[a + i, b + i, b + j], [a + i, b + j, a + j]]
    faces += [[0, 1, 2], [3 * (n - 1) + 2, 3 * (n - 1) + 1, 3 * (n - 1)]]
    F = np.asarray(faces, dtype=np.int64)
    man = _solid(V.reshape(-1, 3), F)
    if man.volume() < 0 or man.status() != m3d.Error.NoError:
        man = _solid(V.reshape(-1, 3), F[:, ::-1])
    return man


def _cylinder(radius: float, height: float, z0: float = 0.0, sides: int = SEGMENTS_PER_TURN):
    """A ``sides``-gon prism; turned half a side so that its edges never lie in the planes
    of a ridge's profiles (edges through the ridge's edges: coincident vertices)."""
    man = m3d.Manifold.cylinder(height, radius, radius, sides)
    return man.rotate((0.0, 0.0, 180.0 / sides)).translate((0.0, 0.0, z0))


def _box(lo, hi) -> m3d.Manifold:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return m3d.Manifold.cube(tuple(hi - lo)).translate(tuple(lo))


def external(thread: Thread, length: float, z0: float = 0.0) -> m3d.Manifold:
    """A threaded rod from z0 over ``length``: the core at the minor radius and the
    ridge out to the major."""
    core = _cylinder(thread.minor, length, z0, SEGMENTS_PER_TURN)
    return core + ridge(thread, z0, length, thread.minor - SINK, thread.major)


def bolt(
    thread: Thread = Thread(), shank: float = 0.016, head_radius: float = 0.013,
    head_height: float = 0.02,
) -> trimesh.Trimesh:  # fmt: skip
    """A bolt: a threaded shank from z = 0 to ``shank``, a round head above it (the hand
    holds the head, around the axis)."""
    head = _cylinder(head_radius, head_height, shank, 48)
    return _mesh(external(thread, shank + SINK) + head)


def nut(
    thread: Thread = Thread(), height: float = 0.016, size: float = 0.03,
    clearance: float = 3e-4, shift: float = 0.0,
) -> trimesh.Trimesh:  # fmt: skip
    """A size x size square nut, ``height`` tall, with a threaded through-bore (module
    doc) that meshes with ``thread`` at ``clearance`` [m] radially and half a pitch
    axially: with an external thread (``external``) whose frame is at z = ``shift`` in
    the nut's (unturned), or anywhere on its helix from there."""
    rb = thread.major + clearance  # the bore's radius: the external crest's, plus clearance
    body = _box([-size / 2, -size / 2, 0.0], [size / 2, size / 2, height])
    body = body - _cylinder(rb, height + 0.02, -0.01, SEGMENTS_PER_TURN)
    # the internal ridge: a whole turn beyond each face, cut off by the body's faces
    p = thread.pitch
    z0 = shift + p / 2 - math.ceil((shift + 1.5 * p) / p) * p  # at or below -p, in phase
    r = ridge(thread, z0, height - z0 + p, rb + SINK, thread.minor + clearance)
    return _mesh(body + (r ^ _box([-size, -size, 0.0], [size, size, height])))


def bore_block(
    thread: Thread = Thread(), overlap: float = 1e-3, height: float = 0.02, size: float = 0.04
) -> trimesh.Trimesh:
    """A size x size block with a plain through-bore of radius major - ``overlap``: the
    bolt's crests cut into its wall by ``overlap`` [m]."""
    body = _box([-size / 2, -size / 2, 0.0], [size / 2, size / 2, height])
    return _mesh(body - _cylinder(thread.major - overlap, height + 0.02, -0.01, SEGMENTS_PER_TURN))


STUD_PITCH = 0.05  # [m] between the studs of a plate


def stud_plate(
    n: int, thread: Thread = Thread(), stud: float = 0.02, thickness: float = 0.01,
    width: float = 0.05,
) -> trimesh.Trimesh:  # fmt: skip
    """A plate ``thickness`` thick with ``n`` threaded studs ``stud`` long standing up
    from its top in a row along x, stud k at x = (k - (n - 1) / 2) * STUD_PITCH."""
    half = (n - 1) * STUD_PITCH / 2 + 0.03
    plate = _box([-half, -width / 2, 0.0], [half, width / 2, thickness])
    for k in range(n):
        x = (k - (n - 1) / 2) * STUD_PITCH
        plate = plate + external(thread, stud + SINK, thickness - SINK).translate((x, 0.0, 0.0))
    return _mesh(plate)


def _hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    h = trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))
    return np.asarray(h.vertices), np.asarray(h.faces, dtype=np.int64)


def _wedges(
    rb: float, sides: int, size: float, height: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Convex pieces of a size x size x height block less a ``sides``-gon bore of radius
    ``rb`` (``_cylinder``'s, turned half a side): per side, the region between it, the
    rays through its corners and the outside (convex: a cone under 180 degrees cut by
    the side's line and the square)."""
    a = (np.arange(sides + 1) + 0.5) * (2 * math.pi / sides)  # the rotated bore polygon
    ring = rb * np.c_[np.cos(a), np.sin(a)]
    out = []
    for k in range(sides):
        pts = [ring[k], ring[k + 1]]
        for ang in (a[k], a[k + 1]):  # where the rays through the bore's corners leave
            d = np.array([math.cos(ang), math.sin(ang)])
            pts.append(d * (size / 2) / np.abs(d).max())
        for cx in (-1, 1):
            for cy in (-1, 1):
                c = np.array([cx, cy]) * size / 2
                ang = math.atan2(c[1], c[0]) % (2 * math.pi)
                if a[k] % (2 * math.pi) <= ang <= a[k + 1] % (2 * math.pi) or (
                    a[k + 1] > 2 * math.pi and (ang >= a[k] or ang <= a[k + 1] - 2 * math.pi)
                ):
                    pts.append(c)
        P = np.array(pts)
        out.append(
            _hull(np.vstack([np.c_[P, np.zeros(len(P))], np.c_[P, np.full(len(P), height)]]))
        )
    return out


def nut_pieces(
    thread: Thread = Thread(), height: float = 0.016, size: float = 0.03,
    clearance: float = 3e-4, shift: float = 0.0,
) -> list[tuple[np.ndarray, np.ndarray]]:  # fmt: skip
    """Convex pieces covering ``nut`` (same arguments), made from its construction rather
    than by a decomposition (which takes a minute on a thread): the body's wedges between
    the bore's sides and the outside, and the hull of each pair of consecutive ridge
    profiles, cut at the nut's faces. They stick out of the mesh only where a ridge's
    twisted sides bulge (micrometres). For tests of the helix sweep."""
    rb = thread.major + clearance
    sides = SEGMENTS_PER_TURN
    out = _wedges(rb, sides, size, height)
    p = thread.pitch
    z0 = shift + p / 2 - math.ceil((shift + 1.5 * p) / p) * p
    n = int(math.floor((height - z0 + p - 0.8 * p) / p * sides)) + 1
    theta = np.arange(n) * (2 * math.pi / sides)
    zc = z0 + 0.4 * p + theta / (2 * math.pi) * p
    ang = thread.sign * theta
    prof = np.array([[rb + SINK, -0.4 * p], [thread.minor + clearance, 0.0], [rb + SINK, 0.4 * p]])
    for k in range(n - 1):
        ks = [k, k + 1]
        V = np.array(
            [[r * math.cos(ang[i]), r * math.sin(ang[i]), zc[i] + dz] for i in ks for r, dz in prof]
        )
        if V[:, 2].max() <= 0.0 or V[:, 2].min() >= height:
            continue
        h = trimesh.convex.convex_hull(V)
        if V[:, 2].min() < 0.0:
            h = h.slice_plane([0, 0, 0], [0, 0, 1], cap=True)
        if V[:, 2].max() > height:
            h = h.slice_plane([0, 0, height], [0, 0, -1], cap=True)
        if h is not None and len(h.vertices) >= 4 and h.volume > 1e-15:
            out.append(_hull(h.vertices))
    return out


def _prism(r: float, z0: float, h: float, sides: int) -> tuple[np.ndarray, np.ndarray]:
    """The hull of ``_cylinder``'s polygon prism (turned half a side)."""
    a = (np.arange(sides) + 0.5) * (2 * math.pi / sides)
    ring = r * np.c_[np.cos(a), np.sin(a)]
    return _hull(np.vstack([np.c_[ring, np.full(sides, z0)], np.c_[ring, np.full(sides, z0 + h)]]))


def external_pieces(
    thread: Thread, length: float, z0: float = 0.0, x: float = 0.0
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Convex pieces covering ``external(thread, length, z0)`` moved by ``x`` along x: the
    core and the hull of each pair of consecutive ridge profiles."""
    out = [_prism(thread.minor, z0, length, SEGMENTS_PER_TURN)]
    p, sides = thread.pitch, SEGMENTS_PER_TURN
    n = max(2, int(math.floor((length - 0.8 * p) / p * sides)) + 1)
    theta = np.arange(n) * (2 * math.pi / sides)
    zc = z0 + 0.4 * p + theta / (2 * math.pi) * p
    ang = thread.sign * theta
    prof = np.array(
        [[thread.minor - SINK, -0.4 * p], [thread.major, 0.0], [thread.minor - SINK, 0.4 * p]]
    )
    for k in range(n - 1):
        V = [
            [r * math.cos(ang[i]), r * math.sin(ang[i]), zc[i] + dz]
            for i in (k, k + 1)
            for r, dz in prof
        ]
        out.append(_hull(np.array(V)))
    out = [(v + np.array([x, 0.0, 0.0]), f) for v, f in out]
    return out


def bolt_pieces(
    thread: Thread = Thread(), shank: float = 0.016, head_radius: float = 0.013,
    head_height: float = 0.02,
) -> list[tuple[np.ndarray, np.ndarray]]:  # fmt: skip
    """Convex pieces covering ``bolt`` (same arguments), from its construction: the head
    and the threaded shank's (``external_pieces``)."""
    return [_prism(head_radius, shank, head_height, 48), *external_pieces(thread, shank + SINK)]


def stud_plate_pieces(
    n: int, thread: Thread = Thread(), stud: float = 0.02, thickness: float = 0.01,
    width: float = 0.05,
) -> list[tuple[np.ndarray, np.ndarray]]:  # fmt: skip
    """Convex pieces covering ``stud_plate`` (same arguments)."""
    half = (n - 1) * STUD_PITCH / 2 + 0.03
    lo, hi = np.array([-half, -width / 2, 0.0]), np.array([half, width / 2, thickness])
    out = [_hull(np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                           for z in (lo[2], hi[2])]))]  # fmt: skip
    for k in range(n):
        x = (k - (n - 1) / 2) * STUD_PITCH
        out += external_pieces(thread, stud + SINK, thickness - SINK, x)
    return out


def bore_block_pieces(
    thread: Thread = Thread(), overlap: float = 1e-3, height: float = 0.02, size: float = 0.04
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Convex pieces of ``bore_block`` (same arguments): exact, one wedge per side of its bore."""
    return _wedges(thread.major - overlap, SEGMENTS_PER_TURN, size, height)


BUNDLED_TURNS = 2.0  # the bundled bolt's thread: 2 turns of the 4 mm pitch into its block


def bundled() -> dict[str, trimesh.Trimesh]:
    """The bundled threaded parts (``assets/tasks/bolt.toml``): an 8 mm shank bolt (2
    turns), its left-handed twin, a block with a plain bore the crests cut 1 mm into, a
    nut it turns into, and a plate with two studs."""
    th, h = Thread(), Thread().pitch * BUNDLED_TURNS
    return {
        "bolt": bolt(th, shank=h),
        "bolt_left": bolt(Thread(hand="left"), shank=h),
        "thread_block": bore_block(th, overlap=1e-3, height=h),
        "nut": nut(th, height=h, shift=5e-4),
        "stud_plate": stud_plate(2, th, stud=h),
    }


def main(argv: list[str] | None = None) -> None:
    """python -m assets.threads [OUTDIR]: write the bundled threaded parts (binary STL)."""
    import sys
    from pathlib import Path

    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else Path(__file__).parent / "parts"
    out.mkdir(parents=True, exist_ok=True)
    for name, mesh in bundled().items():
        assert mesh.is_watertight and mesh.volume > 0, name
        mesh.export(out / f"{name}.stl")
        print(f"{name}: {len(mesh.faces)} faces, extents {np.round(mesh.extents, 4).tolist()}")


if __name__ == "__main__":
    main()
