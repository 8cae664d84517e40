"""graspdb.sequences.screw_removal in the disassembly graph: a threaded part comes off only by
unscrewing (its edge has kind 'screw', its removals start at the thread's start), with
the grasps that can turn it; a depth below the thread's overlap is refused, naming the
thread; the screws enter the keys and the stored params. (The wrong hand, refused by
the helix sweep the edge runs, is in test_screw_sweep: a plain bore has no hand.)"""

from __future__ import annotations

import hashlib
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from assets.threads import Thread, bolt, bolt_pieces, bore_block, bore_block_pieces
from graspdb import tolerances as tol
from graspdb.errors import TaskError
from graspdb.geometry.screw_sweep import helix_radius, helix_samples
from graspdb.grippers.gripper import panda_hand
from graspdb.grippers.hand import HandCollision
from graspdb.parts.screw import Hand, Screw
from graspdb.sequences.assembled import check_assembly, content_key
from graspdb.sequences.disassembly import disassembly_rows
from graspdb.sequences.removal import SeqPart
from graspdb.sequences.screw_removal import ScrewRemovals
from graspdb.store.records import CandidateStatus

TH = Thread()
H = 0.008  # [m] the block's height: two turns of the 4 mm pitch
GAP = 5e-4  # [m] the head above the block when seated
HEAD = (0.013, 0.02)  # the bolt's head radius and height


def _part(name, mesh, pieces, placements, grasps):
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    rec = SimpleNamespace(
        name=name, vertices=V, faces=F, com=np.asarray(mesh.center_mass), volume=mesh.volume,
        geometry_sha256=hashlib.sha256(V.tobytes() + F.tobytes()).hexdigest(),
        build_key=name, pieces_excess=0.0,
    )  # fmt: skip
    H_, w = grasps
    pl = SimpleNamespace(
        part_in_table=np.asarray(placements), margin=np.full(len(placements), 0.01),
        grasps=[np.arange(len(w))] * len(placements),
    )  # fmt: skip
    g = SimpleNamespace(hand_in_part=H_, width=w, clearance=np.full(len(w), 0.01),
                        quality=np.ones(len(w)))  # fmt: skip
    return SeqPart(rec, g, pl, pieces)


def _top_grasps(gripper, zc, width, n=8):
    """n grasps of a round head from above (approach -z), yawed about the axis, and one
    from the side (approach -x): contact midpoint at (0, 0, zc) [m]."""
    out = []
    pc = gripper.pad_center(width / 2)
    for k in range(n):
        a = np.pi * k / n
        c, s = np.cos(a), np.sin(a)
        R = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])  # z_h = -z
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = np.array([0.0, 0.0, zc]) - R @ pc
        out.append(T)
    R = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # z_h = -x
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.array([0.0, 0.0, zc]) - R @ pc
    out.append(T)
    return np.stack(out), np.full(len(out), width)


@pytest.fixture(scope="module")
def joint():
    g = panda_hand()
    flip = np.diag([1.0, -1.0, -1.0, 1.0])
    flip[2, 3] = H + HEAD[1]  # upside down on its head
    b = _part("bolt", bolt(TH, shank=H), bolt_pieces(TH, shank=H), [flip],
              _top_grasps(g, H + HEAD[1] - 0.006, 2 * HEAD[0] * np.cos(np.pi / 48)))  # fmt: skip
    blk = _part("block", bore_block(TH, overlap=1e-3, height=H),
                bore_block_pieces(TH, overlap=1e-3, height=H), [np.eye(4)],
                (np.eye(4)[None], np.array([0.04])))  # fmt: skip
    A = np.eye(4)
    A[2, 3] = GAP
    return g, [blk, b], [np.eye(4), A]


def _screw(hand="right", depth=1.5e-3):
    return Screw(np.array([0.0, 0.0, 1.0]), np.zeros(3), TH.pitch, H / TH.pitch, Hand(hand), depth)


def _bolt_edge(rows, names):
    i = names.index("bolt")
    full = (1 << len(names)) - 1
    edges = [e for e in rows.edges if e.part == i and e.parent == full]
    st = {s.idx: s for s in rows.stances}
    up = [e for e in edges if st[e.stance].frame[2, 2] > 0.99]
    assert up, [(e.stance, e.reason) for e in edges]
    return up[0]


def test_a_threaded_part_comes_off_only_by_unscrewing(joint):
    g, parts, poses = joint
    rows = disassembly_rows(parts, poses, g, screws=[None, _screw()])
    e = _bolt_edge(rows, rows.part_names)
    assert e.status is CandidateStatus.OK and e.kind == "screw", e.reason
    # removals from the thread's start: upward first, only the grasps from above
    assert np.allclose(e.removals[0].direction, [0.0, 0.0, 1.0])
    for r in e.removals:
        assert len(r.grasps) and r.grasps.max() < 8  # the side grasp (index 8) cannot turn it
    assert rows.params["screws"][rows.part_names.index("bolt")]["hand"] == "right"
    assert rows.params["screws"][rows.part_names.index("block")] is None
    assert rows.stats["helix_sweeps"] >= 1
    # without the key the bolt's crests cut 1 mm into the block: refused as interpenetrating
    with pytest.raises(TaskError, match="interpenetrate by 1.0"):
        disassembly_rows(parts, poses, g)


def test_depth_below_the_overlap_is_refused(joint):
    g, parts, poses = joint
    with pytest.raises(TaskError, match=r"the thread of bolt#\d overlaps block#\d by 1.0\d mm .* "
                       r"deeper than its screw depth 0.50 mm"):  # fmt: skip
        disassembly_rows(parts, poses, g, screws=[None, _screw(depth=5e-4)])


def test_screws_enter_the_content_key():
    geo, poses = ["a", "b"], [np.eye(4), np.eye(4)]
    plain = content_key(geo, poses)
    assert content_key(geo, poses, [None, None]) == plain  # no thread: the key as before
    keyed = content_key(geo, poses, [None, _screw()])
    assert keyed != plain and keyed != content_key(geo, poses, [None, _screw("left")])
    names = ["block", "bolt"]
    pieces = [bore_block_pieces(TH, overlap=1e-3, height=H), bolt_pieces(TH, shank=H)]
    A = np.eye(4)
    A[2, 3] = GAP
    notes = check_assembly(names, pieces, [np.eye(4), A], [0.0, 0.0], screws=[None, _screw()])
    assert any("overlap allowed on the helix of bolt (screw depth 1.50 mm)" in n for n in notes)


@pytest.mark.parametrize("stride", [16, 200])
def test_turning_grasps_tried_coarse_first_as_at_every_sample(joint, monkeypatch, stride):
    """The turning grasps' hands are tried at every stride-th helix sample first: the
    grasps found hitting a post beside the bolt are those that hit it at some sample, one
    by one, whatever the stride (200: most are only met between the coarse samples)."""
    g, parts, poses = joint
    monkeypatch.setattr(tol, "SCREW_COARSE_STRIDE", stride)
    post = trimesh.creation.box((0.004, 0.004, 0.06))
    post.apply_translation([0.075, 0.0, 0.03 + H])
    pp = _part("post", post, [(np.asarray(post.vertices), np.asarray(post.faces))], [np.eye(4)],
               (np.eye(4)[None], np.array([0.04])))  # fmt: skip
    sc = Screw(np.array([0.0, 0.0, 1.0]), np.zeros(3), TH.pitch, 0.5, Hand("right"), 1.5e-3)
    R = ScrewRemovals([pp, parts[1]], [np.eye(4), poses[1]], g, None, np.zeros((1, 3)),
                      [None, sc])  # fmt: skip
    rng = np.random.default_rng(0)
    hands_in_part = []
    for _ in range(40):  # from above, yawed at random, at random heights over the head
        c, s = np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a)
        T = np.eye(4)
        T[:3, :3] = [[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]]
        T[:3, 3] = [0.0, 0.0, H + HEAD[1] - 0.006 + rng.uniform(0, 0.03)]
        T[:3, 3] -= T[:3, :3] @ g.pad_center(0.0125)
        hands_in_part.append(T)
    Hg, held = np.stack(hands_in_part), np.full(40, 0.0125)
    hands = [np.vstack(g.pieces(f)) @ T[:3, :3].T + T[:3, 3] for T, f in zip(Hg, held, strict=True)]
    S = helix_samples(sc, max(helix_radius(W, sc) for W in hands))
    Hs = poses[1] @ sc.at(S)
    got = R._hand_hits((0,), Hs, Hg, held, hands)
    hc = HandCollision(g, pp.pieces, margin=tol.SCREW_SWEEP_STEP)
    # (grasps, samples): each grasp at every sample
    every = np.array([hc.collides(Hs @ T, f) for T, f in zip(Hg, held, strict=True)])
    assert np.array_equal(got, every.any(axis=1))
    assert got.any() and not got.all()
    if stride == 200:
        assert (got & ~every[:, ::stride].any(axis=1)).any()
