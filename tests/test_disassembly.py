"""graspdb.sequences.disassembly, graspdb.sequences.removal and graspdb.sequences.standing on the
bundled assemblies:
stances, removals and their reasons, gravity, the search and its budget, canonical order."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import coal
import numpy as np
import pytest

from graspdb import tolerances as tol
from graspdb.errors import NotFoundError, TaskError
from graspdb.geometry.convex import coal_convex
from graspdb.grippers.gripper import panda_hand
from graspdb.parts.task import load_task
from graspdb.sequences.assembled import check_assembly
from graspdb.sequences.disassembly import DisassemblyParams, disassembly_rows
from graspdb.sequences.removal import SeqPart
from graspdb.sequences.standing import fill, members
from graspdb.store import (
    CandidateStatus,
    get_part,
    read_grasps,
    read_pieces,
    read_placements,
)
from graspdb.transforms import translation
from tests.conftest import TASKS

pytestmark = pytest.mark.slow  # N-part builds

OK = CandidateStatus.OK


def seq_parts(db, task):
    """The task's parts as the builder sees them (stored), and their assembled poses."""
    from graspdb.build.sequence_build import stored_parts

    return stored_parts(db, task)


@pytest.fixture(scope="module")
def graphs(assembly_db_path):
    """The bundled assemblies' rows, computed again from the stored parts, with the
    task's names, the parts and their poses, all in canonical order."""
    from graspdb.sequences.assembled import canonical_order
    from graspdb.store import Database

    out = {}
    with Database(assembly_db_path) as db:
        for name in ("stack", "plate", "box", "frame"):
            task = load_task(TASKS / f"{name}.toml")
            parts, poses = seq_parts(db, task)
            rows = disassembly_rows(parts, poses, panda_hand())
            order = canonical_order([p.record.geometry_sha256 for p in parts], poses)
            out[name] = (
                rows,
                [task.parts[i].name for i in order],
                [parts[i] for i in order],
                [poses[i] for i in order],
            )
    return out


def _mask(names, *which):
    return sum(1 << names.index(w) for w in which)


def _edge(rows, stance, parent, part):
    (e,) = [e for e in rows.edges if e.stance == stance and e.parent == parent and e.part == part]
    return e


def _upright(rows):
    st = rows.stances[0]
    assert st.status is OK and st.searched and np.allclose(st.frame[2, :3], [0, 0, 1])
    return st.idx


def test_box_block_must_go_in_before_the_lid(graphs):
    rows, names, _, _ = graphs["box"]
    s = _upright(rows)
    full = _mask(names, "box", "block", "lid")
    lid = _edge(rows, s, full, names.index("lid"))
    assert lid.status is OK and np.allclose(lid.removals[0].direction, [0, 0, 1])
    assert len(lid.removals[0].grasps) > 0
    block = _edge(rows, s, full, names.index("block"))
    assert block.status is not OK and block.kind == "blocked"
    why = fill(block.reason, names)
    assert why.startswith("block cannot be removed: every one of")
    assert "+z by lid;" in why and "-z by box and the table" in why
    # the lid can never come second: {box, lid} is never reached by an accepted removal
    nodes = {(n.stance, n.mask): n for n in rows.nodes if n.stance == s}
    assert not nodes[(s, _mask(names, "box", "lid"))].expanded
    assert nodes[(s, _mask(names, "box", "block"))].complete
    assert nodes[(s, _mask(names, "box"))].base
    # which part rests on which, assembled in the stance (-1: the table)
    on = dict(zip(names, rows.stances[0].rests_on, strict=True))
    ix = names.index
    assert on == {"box": [-1], "block": [ix("box")], "lid": [ix("box")]}
    # the other stances: the block would fall (on its side, upside down)
    for st in rows.stances[1:]:
        assert st.status is not OK and "block would fall" in fill(st.reason, names)


def test_frame_crossbar_tips_on_one_post(graphs):
    rows, names, _, _ = graphs["frame"]
    s = _upright(rows)
    full = _mask(names, "left", "right", "crossbar")
    for post in ("left", "right"):
        e = _edge(rows, s, full, names.index(post))
        assert e.kind == "blocked" and "+z by crossbar" in fill(e.reason, names)
    bar = _edge(rows, s, full, names.index("crossbar"))
    assert bar.status is OK
    nodes = {n.mask: n for n in rows.nodes if n.stance == s}
    for post in ("left", "right"):
        n = nodes[_mask(names, post, "crossbar")]
        assert not n.stands
        why = fill(n.reason, names)
        assert why.startswith("crossbar would tip: its centre of mass is ") and "outside" in why
    assert nodes[_mask(names, "left", "right")].complete
    on = dict(zip(names, rows.stances[0].rests_on, strict=True))
    assert on["crossbar"] == sorted([names.index("left"), names.index("right")])
    assert on["left"] == on["right"] == [-1]
    # in every usable stance the crossbar cannot stay on one post
    for st in rows.stances:
        if st.status is OK and st.searched:
            for post in ("left", "right"):
                e = _edge(rows, st.idx, full, names.index(post))
                assert e.status is not OK


def test_stack_only_the_top_comes_off(graphs):
    rows, names, _, _ = graphs["stack"]
    s = _upright(rows)
    full = _mask(names, "bottom", "middle", "top")
    for part, falls, drop in (("bottom", "middle", "40.5"), ("middle", "top", "41.0")):
        e = _edge(rows, s, full, names.index(part))
        assert e.kind == "falls"  # a free direction exists: sliding out sideways
        why = fill(e.reason, names)
        assert f"{falls} would fall" in why and f"drop {drop} mm" in why
    assert _edge(rows, s, full, names.index("top")).status is OK


def test_plate_search_dives_to_the_base_then_widens_within_its_budget(graphs):
    rows, names, _, _ = graphs["plate"]
    s = _upright(rows)
    n = len(names)
    full = (1 << n) - 1
    pegs = [p for p in names if p.startswith("peg")]
    for peg in pegs:
        e = _edge(rows, s, full, names.index(peg))
        assert e.status is OK and np.allclose(e.removals[0].direction, [0, 0, 1])
    plate = _edge(rows, s, full, names.index("plate"))
    assert plate.kind == "blocked"
    # middle pegs have neighbours on both sides: fewer grasps than the end ones
    g = {p: len(_edge(rows, s, full, names.index(p)).removals[0].grasps) for p in pegs}
    assert min(g["peg1"], g["peg4"]) > max(g["peg2"], g["peg3"])
    (st,) = [x for x in rows.stats["stances"] if x["stance"] == s]
    assert st["first_sequence"]["checks"] == n - 1  # the dive: the top part comes off each time
    assert st["expanded"] <= tol.DISASSEMBLY_NODES_PER_PART * n
    assert len([m for m in rows.nodes if m.stance == s]) < 2**n


def test_the_budget_caps_the_graph_and_says_so(graphs):
    _, names, parts, poses = graphs["plate"]
    rows = disassembly_rows(parts, poses, panda_hand(), DisassemblyParams(nodes_per_part=1))
    (st, *_) = rows.stats["stances"]
    assert st["expanded"] == len(names) and st["truncated"]
    rows = disassembly_rows(
        parts, poses, panda_hand(), DisassemblyParams(max_checks=2, max_stances=1)
    )
    assert rows.stats["checks"] == 2
    root = [n for n in rows.nodes if n.mask == (1 << len(names)) - 1]
    assert not root[0].complete  # no sequence within 2 checks: 4 are needed


def test_order_of_the_parts_does_not_matter(graphs):
    rows, _, parts, poses = graphs["plate"]
    perm = list(range(len(parts)))
    random.Random(3).shuffle(perm)
    again = disassembly_rows([parts[i] for i in perm], [poses[i] for i in perm], panda_hand())
    assert again.key == rows.key and again.content == rows.content

    def flat(r):
        return (
            [(s.idx, str(s.status), s.reason, s.bases, s.searched) for s in r.stances],
            [(n.stance, n.mask, n.stands, n.reason, n.expanded, n.complete) for n in r.nodes],
            [
                (e.stance, e.parent, e.part, str(e.status), e.reason, e.score)
                + tuple(
                    (tuple(x.direction), x.retract_distance, tuple(x.grasps)) for x in e.removals
                )
                for e in r.edges
            ],
        )

    assert flat(again) == flat(rows)


def test_stored_graph_is_the_computed_one(graphs, assembly_db_path):
    from graspdb.store import Database, disassemblies_by_content, read_disassembly

    rows, _, _, _ = graphs["box"]
    with Database(assembly_db_path) as db, db.session() as s:
        (rec,) = disassemblies_by_content(s, rows.content)
        stored = read_disassembly(s, rec)
    assert rec.key == rows.key
    assert [(n.stance, n.mask, n.complete) for n in stored.nodes] == [
        (n.stance, n.mask, n.complete) for n in rows.nodes
    ]
    for a, b in zip(stored.edges, rows.edges, strict=True):
        assert (a.parent, a.part, a.status, a.reason) == (b.parent, b.part, b.status, b.reason)
        for x, y in zip(a.removals, b.removals, strict=True):
            assert np.allclose(x.direction, y.direction) and np.array_equal(x.grasps, y.grasps)


def test_exact_removal_agrees_with_a_sampled_sweep(graphs):
    """Removing a peg from the plate with its neighbours: the exact verdict per direction
    against coal along the path at SWEEP_STEP (pieces placed, penetration over contact)."""
    rows, names, parts, poses = graphs["plate"]
    from graspdb.sequences.disassembly import Disassembler

    dis = Disassembler(parts, poses, panda_hand())
    p = names.index("peg2")
    others = [q for q in range(len(names)) if q != p]
    dirs = dis.removals.directions(p, others, None)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    D = dis.removals.D
    rng = np.random.default_rng(0)
    picks = np.r_[np.arange(6), rng.choice(len(D), 10, replace=False)]
    geo = {q: [coal_convex(v, f) for v, f in dis.removals.placed[q]] for q in range(len(names))}
    for k in picks.tolist():
        d, r = D[k], float(dirs.retract[k])
        deepest = 0.0
        for s in np.arange(tol.SWEEP_STEP, r + 1e-12, tol.SWEEP_STEP):
            T = coal.Transform3s(np.eye(3), s * d)
            for ga in geo[p]:
                for q in others:
                    for gb in geo[q]:
                        res.clear()
                        deepest = max(
                            deepest, -coal.distance(ga, T, gb, coal.Transform3s(), req, res)
                        )
        sampled_ok = deepest <= tol.SWEEP_CONTACT_TOL + 1e-6
        assert bool(dirs.valid[k]) == sampled_ok, (k, d, r, deepest)


def test_bad_assembled_poses_are_one_line_task_errors(graphs):
    _, names, parts, poses = graphs["stack"]
    pieces = [p.pieces for p in parts]
    bad = [T.copy() for T in poses]
    bad[1] = translation(0, 0, -0.005) @ bad[1]  # 5.5 mm into the block below (0.5 mm gap)
    with pytest.raises(TaskError, match=r"interpenetrate by 4\.50 mm at their assembled poses"):
        check_assembly(names, pieces, bad, [0.0] * 3)
    far = [T.copy() for T in poses]
    far[2] = translation(0.2, 0, 0) @ far[2]
    with pytest.raises(TaskError, match=r"part top touches nothing in the assembly: .* 145\.0 mm"):
        check_assembly(names, pieces, far, [0.0] * 3)
    check_assembly(names, pieces, poses, [0.0] * 3)  # the bundled one is fine


def test_standing_counts_only_what_is_under_a_part(graphs):
    """The drop test: a point on a support's underside is not held by it (the box upside
    down: its floor above the block; see the box test's stances), a point above it is."""
    from graspdb.sequences.standing import drop_distances, rest, surface_points

    slab = np.array([[0, 0, 1, -0.5], [0, 0, -1, 0.4], [1, 0, 0, -1], [-1, 0, 0, -1],
                     [0, 1, 0, -1], [0, -1, 0, -1]], dtype=float)  # fmt: skip
    t = drop_distances(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.4], [0, 0, 0.45]]), [slab], -5.0)
    assert t.tolist() == pytest.approx([0.5, 5.4, 0.0])  # above, under (not held), inside
    rows, names, parts, poses = graphs["box"]
    b = parts[names.index("block")].record
    samples = surface_points(b.vertices, b.faces)
    r = rest(b.vertices, b.com, np.eye(4), [], samples)
    assert r.drop == pytest.approx(0.0) and r.stable
    r = rest(b.vertices, b.com, translation(0, 0, 0.01), [], samples)
    assert r.drop == pytest.approx(0.01) and not r.supported


def test_locked_rings_have_no_sequence(tmp_path):
    """Two square rings hung in each other like chain links: no part can be removed in
    any stance; every removal says what blocks which direction."""
    from assets.parts.make_parts import square_ring
    from graspdb.build.builder import build_parts
    from graspdb.build.partsource import load_parts
    from graspdb.store import Database

    ring = square_ring()
    path = tmp_path / "ring.stl"
    ring.export(path)
    with Database(tmp_path / "r.sqlite", create=True) as db:
        build_parts(db, load_parts([path]))
        with db.session() as s:
            rec = get_part(s, "ring")
            gs = rec.grasp_set("panda_hand")
            g = read_grasps(s, gs.id)
            pl, pc = read_placements(s, rec.id, g), read_pieces(s, rec.id)
            part = SeqPart(rec, g, pl, pc, gs.build_key)
    turned = np.array([[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0.0105], [0, 0, 0, 1]], float)
    rows = disassembly_rows([part, part], [np.eye(4), turned], panda_hand())
    full = 3
    usable = [s for s in rows.stances if s.status is OK and s.searched]
    assert usable
    for st in usable:
        root = [n for n in rows.nodes if n.stance == st.idx and n.mask == full][0]
        assert root.stands and not root.complete
        es = [e for e in rows.edges if e.stance == st.idx and e.parent == full]
        assert len(es) == 2 and all(e.kind == "blocked" for e in es)
        for e in es:
            why = fill(e.reason, ["A", "B"])
            other = "B" if members(1 << e.part) == [0] else "A"
            assert "cannot be removed: every one of" in why and f"by {other}" in why
    assert math.isfinite(rows.build_seconds)


def test_params_are_checked():
    with pytest.raises(Exception, match="nodes_per_part must be >= 1"):
        DisassemblyParams(nodes_per_part=0)
    assert replace(DisassemblyParams(), max_stances=1).max_stances == 1


def test_graphs_are_per_gripper_and_go_with_the_grasps_they_use(assembly_db):
    """A graph uses one gripper's grasps (by index in its set): rebuilding a part's grasps
    for that gripper removes the graphs built on them (the other gripper's pair stays);
    the task's next build makes the graph again, under the key the planner looks up."""
    from graspdb.build.builder import build_parts
    from graspdb.build.partrows import BuildParams
    from graspdb.build.partsource import stored_parts
    from graspdb.parts.task import load_task
    from graspdb.store import list_assemblies, list_disassemblies
    from planner.query.sequence_problem import load_sequence_problem
    from planner.robot.build import build_for_task

    task = load_task(TASKS / "stack.toml")
    db = assembly_db
    load_sequence_problem(db, task)  # the builder's key is the planner's
    with db.session() as s:
        before = {tuple(sorted(r.part_names)): r.key for r in list_disassemblies(s)}
        pairs = {(a.part_a, a.part_b, a.gripper_name) for a in list_assemblies(s)}
    assert ("block", "block", "block") in before
    reps = build_parts(db, stored_parts(db, ["block"]), BuildParams(n_samples=300))
    assert [(r.name, r.status, r.gripper) for r in reps[:1]] == [("block", "rebuilt", "panda_hand")]
    with db.session() as s:
        after = {tuple(sorted(r.part_names)) for r in list_disassemblies(s)}
        assert pairs == {(a.part_a, a.part_b, a.gripper_name) for a in list_assemblies(s)}
        assert get_part(s, "block").grasp_set("robotiq_2f85") is not None  # kept
    assert ("block", "block", "block") not in after  # built on the replaced grasps
    assert set(before) - after == {k for k in before if "block" in k}
    with pytest.raises(NotFoundError, match="disassembly graph"):
        load_sequence_problem(db, task)
    rep = build_for_task(db, task, BuildParams(n_samples=300))
    assert rep.disassembly.status == "built" and rep.disassembly.gripper == "panda_hand"
    assert load_sequence_problem(db, task).record.key != before[("block", "block", "block")]
