"""Build plans and their runs, in process: pairs from fresh rows, skipping by content hash,
carrying a rebuilt part's pairs, and what is (not) written when an item fails."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from bench.dbcontent import contents
from graspdb.build.builder import Status, build, build_pair, build_parts
from graspdb.build.buildplan import PairRequest, plan_build
from graspdb.build.fanout import SerialExecutor, transport_part
from graspdb.build.pairside import pair_rows, side_from_rows, side_from_store
from graspdb.build.partrows import BuildParams, part_rows
from graspdb.errors import BuildError, BuildFailed, NotFoundError, PoseError
from graspdb.grippers.gripper import panda_hand
from graspdb.pairs.assembly import assembly_rows
from graspdb.parts.part import load_part
from graspdb.parts.task import load_task
from graspdb.store import (
    Database,
    get_part,
    read_grasps,
    read_pieces,
    read_placements,
    write_part,
)
from tests.buildkit import array_equal, check_consistent
from tests.conftest import PARTS, TASKS

pytestmark = pytest.mark.slow  # real builds

FAST = BuildParams(n_samples=300)  # small builds: these tests are about orchestration
PAPER = load_task(TASKS / "paper.toml").relative


def _parts(*names):
    return [load_part(PARTS / f"{n}.stl") for n in names]


def _paper_db(tmp_path, params=FAST):
    db = Database(tmp_path / "paper.sqlite", create=True)
    build(db, _parts("l_block", "block"), [PairRequest("l_block", "block", PAPER)], params)
    return db


def test_pair_from_fresh_rows_equals_pair_from_the_store(tmp_db):
    """The adapter a distributed build uses (PartRows -> PairSide) gives exactly what a
    round trip through the database gives, and so the same pair rows."""
    g = panda_hand()
    rows = {p.name: part_rows(p, g, FAST) for p in _parts("l_block", "block")}
    for k, r in enumerate(rows.values()):
        # exact pieces measure 0 excess; a non-zero one shows that it travels as well
        r.pieces_excess += 1e-5 * (k + 1)
        with tmp_db.transaction() as s:
            write_part(s, r)
    with tmp_db.session() as s:
        stored = {n: side_from_store(s, n) for n in rows}
    fresh = {n: side_from_rows(r) for n, r in rows.items()}
    for n in rows:
        f, s_ = fresh[n], stored[n]
        assert (f.name, f.geometry_sha256, f.volume) == (s_.name, s_.geometry_sha256, s_.volume)
        # the measured excess of the pieces (the overlap allowed at the relative pose)
        assert f.pieces_excess == s_.pieces_excess == rows[n].pieces_excess > 0
        for field in ("vertices", "faces", "com", "inertia"):
            assert array_equal(getattr(f, field), getattr(s_, field)), field
        # clearance: each grasp's own pre-grasp opening (not the constant for all)
        for field in ("ids", "hand_in_part", "p0", "p1", "width", "quality", "clearance"):
            assert array_equal(getattr(f.grasps, field), getattr(s_.grasps, field)), field
        assert array_equal(f.grasps.clearance, rows[n].grasp_sets[0].clearance)
        for field in ("ids", "part_in_table", "margin"):
            assert array_equal(getattr(f.placements, field), getattr(s_.placements, field))
        assert len(f.placements.grasps) == len(s_.placements.grasps) > 0
        assert all(map(array_equal, f.placements.grasps, s_.placements.grasps))
        assert len(f.pieces) == len(s_.pieces)
        for (v1, f1), (v2, f2) in zip(f.pieces, s_.pieces, strict=True):
            assert array_equal(v1, v2) and array_equal(f1, f2)
    # Everything assembly_rows reads of a part (gravity: faces, com, volume) is there.
    for side in (*fresh.values(), *stored.values()):
        for attr in ("name", "vertices", "faces", "com", "volume", "geometry_sha256"):
            assert getattr(side, attr) is not None, attr
    a = pair_rows(fresh["l_block"], fresh["block"], PAPER, g)
    b = pair_rows(stored["l_block"], stored["block"], PAPER, g)
    # ... and the same as assembly_rows given the stored records and arrays directly
    with tmp_db.session() as s:
        rec = {n: get_part(s, n) for n in rows}
        ga, gb = (read_grasps(s, rec[n].grasp_set().id) for n in ("l_block", "block"))
        pa, pb = read_placements(s, rec["l_block"].id, ga), read_placements(s, rec["block"].id, gb)
        qa, qb = (read_pieces(s, rec[n].id) for n in ("l_block", "block"))
    c = assembly_rows(
        rec["l_block"], rec["block"], PAPER, g, pa, pb, ga, gb, pa.grasps, pb.grasps, qa, qb
    )
    assert a.key == b.key == c.key and len(a.candidates) == len(b.candidates) > 0
    assert a.penetration == b.penetration == c.penetration
    for ca, cb, cc in zip(a.candidates, b.candidates, c.candidates, strict=True):
        for k, v in dataclasses.asdict(ca).items():
            for w in (getattr(cb, k), getattr(cc, k)):
                assert array_equal(v, w) if isinstance(v, np.ndarray) else v == w, k


def test_unchanged_items_are_skipped_and_force_plans_them_again(tmp_path):
    db = _paper_db(tmp_path)
    parts, pairs = _parts("l_block", "block"), [PairRequest("l_block", "block", PAPER)]
    plan = plan_build(db, parts, pairs, FAST)
    assert len(plan.items) == 3 and plan.todo == [] and plan.groups == []
    forced = plan_build(db, parts, pairs, FAST, force=True)
    assert len(forced.todo) == 3
    # Forcing rebuilds both parts, which removes the stored pair: one commit group.
    assert len(forced.groups) == 1 and len(forced.groups[0].items) == 3
    before = contents(db.engine.url.database)
    reps = build(db, parts, pairs, FAST).reports
    assert [r.status for r in reps] == [Status.UNCHANGED] * 3
    assert contents(db.engine.url.database) == before
    db.close()


def test_rebuilding_a_part_rebuilds_its_pairs_in_the_same_transaction(tmp_path):
    """New parameters for l_block: its stored pair with block is carried, not dropped, and
    holds what a build from scratch with those parameters holds."""
    db = _paper_db(tmp_path)
    seen = []
    reps = build_parts(
        db, _parts("l_block"), BuildParams(n_samples=300, seed=3), on_report=seen.append
    )
    assert [(r.name, r.status) for r in reps] == [("l_block", Status.REBUILT)]
    pair = [r for r in seen if r.label == "l_block+block"]
    assert len(pair) == 1 and pair[0].status == Status.REBUILT and pair[0].carried
    assert check_consistent(db.engine.url.database) == {"parts": 2, "assemblies": 1}
    # The same rows as l_block built with seed 3 and block with seed 0, then the pair.
    ref = Database(tmp_path / "ref.sqlite", create=True)
    build_parts(ref, _parts("l_block"), BuildParams(n_samples=300, seed=3))
    build_parts(ref, _parts("block"), FAST)
    build_pair(ref, "l_block", "block", PAPER)
    got, want = contents(db.engine.url.database), contents(ref.engine.url.database)
    for t in ("parts", "grasps", "placement_grasps", "assemblies", "assembly_candidates"):
        assert got[t] == want[t], t
    db.close()
    ref.close()


class _Losing(SerialExecutor):
    """Computes like the serial executor but loses every result whose label is in
    ``lose`` (as a cluster does when a worker dies for good)."""

    def __init__(self, lose):
        super().__init__()
        self.lose, self.labels = set(lose), {}

    def part(self, label, *args, **kw):
        job = super().part(label, *args, **kw)
        self.labels[id(job)] = label
        return job

    def pair(self, label, *args, **kw):
        job = super().pair(label, *args, **kw)
        self.labels[id(job)] = label
        return job

    def as_completed(self):
        for job, value, exc in super().as_completed():
            if self.labels[id(job)] in self.lose:
                yield job, None, ConnectionError("worker tcp://127.0.0.1:1 died")
            else:
                yield job, value, exc


def test_a_lost_pair_leaves_its_rebuilt_part_and_the_stored_pair_as_they_were(tmp_path):
    db = _paper_db(tmp_path)
    path = db.engine.url.database
    before = contents(path)
    seen = []
    with pytest.raises(BuildFailed) as err:
        build(
            db,
            _parts("l_block", "peg"),
            (),
            BuildParams(n_samples=300, seed=4),
            executor=_Losing({"l_block+block"}),
            on_report=seen.append,
        )
    assert err.value.exit_code == 1
    status = {r.label: (r.status, r.error) for r in seen}
    assert status["peg"][0] == Status.BUILT  # not tied to the lost item: written
    assert status["l_block+block"] == (
        Status.FAILED,
        "lost: ConnectionError: worker tcp://127.0.0.1:1 died",
    )
    assert status["l_block"] == (Status.FAILED, "not written: l_block+block failed")
    after = contents(path)
    for t in ("assemblies", "assembly_candidates", "placement_grasps", "grasps"):
        # l_block's old grasps are still there (peg's were added)
        assert set(before[t]) <= set(after[t]), t
    assert [r for r in after["parts"] if r[0] == "l_block"] == [
        r for r in before["parts"] if r[0] == "l_block"
    ]
    check_consistent(path)
    # Rerun with nothing lost: only l_block and its pair are built.
    reps = build(db, _parts("l_block", "peg"), (), BuildParams(n_samples=300, seed=4)).reports
    assert {r.label: r.status for r in reps} == {
        "l_block": Status.REBUILT,
        "peg": Status.UNCHANGED,
        "l_block+block": Status.REBUILT,
    }
    db.close()


def test_a_pair_that_cannot_be_rebuilt_is_reported_not_silently_dropped(tmp_path):
    """l_block replaced by a mesh whose leg is 1 cm thicker: at the stored relative pose
    the block would sit inside it. The part is written; the pair's loss is reported."""
    db = _paper_db(tmp_path)
    thick = trimesh.boolean.union(
        [
            trimesh.creation.box(bounds=[[-0.04, -0.02, 0], [0.04, 0.02, 0.03]]),
            trimesh.creation.box(bounds=[[-0.04, -0.02, 0], [-0.02, 0.02, 0.08]]),
        ],
        engine="manifold",
    )
    path = tmp_path / "l_block.stl"
    thick.export(path)
    seen = []
    with pytest.raises(BuildFailed, match="l_block\\+block"):
        build(db, [load_part(path)], (), FAST, on_report=seen.append)
    pair = next(r for r in seen if r.label == "l_block+block")
    assert pair.status == Status.FAILED and pair.carried
    assert "interpenetrate" in pair.error and "removed with its part's rebuild" in pair.error
    assert check_consistent(db.engine.url.database) == {"parts": 2, "assemblies": 0}
    db.close()


def test_planning_refuses_bad_pairs_before_anything_is_written(tmp_path):
    db = _paper_db(tmp_path)
    path = db.engine.url.database
    before = contents(path)
    parts = _parts("peg")
    with pytest.raises(NotFoundError, match="no part 'pgg'.*'block', 'l_block' or 'peg'"):
        build(db, parts, [PairRequest("peg", "pgg", np.eye(4), "cat.toml: pairs[0]")], FAST)
    # two copies of one part are a pair (tests/test_copies.py), but not in one place
    with pytest.raises(BuildError, match="two copies of 'peg' at the identity relative pose"):
        build(db, parts, [PairRequest("peg", "peg", np.eye(4))], FAST)
    bad = np.eye(4)
    bad[0, 0] = np.nan
    with pytest.raises(PoseError, match="NaN"):
        build(db, parts, [PairRequest("peg", "block", bad)], FAST)
    renamed = dataclasses.replace(_parts("block")[0], name="brick")
    with pytest.raises(BuildError, match="already stored as part 'block'"):
        build(db, [renamed], (), FAST)
    assert contents(path) == before
    db.close()


def test_rows_do_not_depend_on_transport():
    """What a task receives (the part without its file bytes) builds the same rows, and
    the client puts the bytes back."""
    g = panda_hand()
    p = _parts("block")[0]
    a, b = part_rows(p, g, FAST), part_rows(transport_part(p), g, FAST)
    assert b.source_bytes == b"" and a.source_bytes == p.source_bytes
    assert a.build_key == b.build_key and array_equal(
        a.grasp_sets[0].hand_in_part, b.grasp_sets[0].hand_in_part
    )


def _set_id(rec) -> tuple:
    gs = rec.grasp_set("panda_hand")
    return gs.id, gs.build_key, gs.n_grasps


def test_grippers_share_a_part_and_a_whole_rebuild_carries_every_grippers_pairs(tmp_path):
    """A second gripper's build adds its grasps on the stored pieces and placements (the
    first gripper's rows untouched); a whole rebuild (new seed) rebuilds both grippers'
    grasps and carries both pairs, each with its own gripper's grasps."""
    from graspdb.grippers.gripper import load_gripper
    from graspdb.store import list_assemblies

    db = _paper_db(tmp_path)
    with db.session() as s:
        panda_sets = {n: _set_id(get_part(s, n)) for n in ("l_block", "block")}
        pieces = {n: read_pieces(s, get_part(s, n).id) for n in ("l_block", "block")}
    g2 = load_gripper("robotiq_2f85")
    pair = [PairRequest("l_block", "block", PAPER)]
    summary = build(db, _parts("l_block", "block"), pair, FAST, gripper=g2)
    assert [(r.status, r.gripper) for r in summary.reports] == [(Status.BUILT, "robotiq_2f85")] * 3
    with db.session() as s:
        for n in ("l_block", "block"):
            rec = get_part(s, n)
            assert _set_id(rec) == panda_sets[n]  # the same set, untouched
            assert rec.grippers == ["panda_hand", "robotiq_2f85"]
            assert all(
                array_equal(a[0], b[0])
                for a, b in zip(read_pieces(s, rec.id), pieces[n], strict=True)
            )
    # A whole rebuild for the 2F-85: the Franka Hand's grasps and pair come with it
    # (the pair asked for is written before the carried one: a new row may take the
    # id of a removed one, which must not be deleted then).
    seed = dataclasses.replace(FAST, seed=1)
    summary = build(db, _parts("l_block", "block"), pair, seed, gripper=g2)
    parts, pairs = summary.parts, summary.pairs
    assert {(r.status, r.also_rebuilt) for r in parts} == {(Status.REBUILT, ("panda_hand",))}
    assert sorted((q.gripper, q.carried, q.status) for q in pairs) == [
        ("panda_hand", True, Status.REBUILT),
        ("robotiq_2f85", False, Status.REBUILT),
    ]
    with db.session() as s:
        stored = sorted((a.gripper_name, a.n_accepted) for a in list_assemblies(s))
        for n in ("l_block", "block"):
            assert all(g.params["seed"] == 1 for g in get_part(s, n).grasp_sets)
    assert stored == sorted((q.gripper, q.accepted) for q in pairs)
    check_consistent(db.engine.url.database)
    db.close()
