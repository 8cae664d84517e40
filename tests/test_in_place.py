"""planner.assembly.in_place end to end: a base already lying at ``assembly.at`` in a stable
placement, at any yaw, is not moved (no grasp of it, its final is its initial pose), in
format 1 and format 2; parts assembled on it stay too; a base that no grasp can lift still
gets its plan; a base 5 mm off, or in a placement that is not a goal, is moved as before.
Generated meshes (a blind socket and a peg, a plate wider than the jaw with a hole, a
plate with two through holes and two pins), every found plan checked by check-plan
(--require-timed)."""

from __future__ import annotations

import json
import math

import manifold3d as m3d
import numpy as np
import pytest
import trimesh

import planner
from graspdb import tolerances as tol
from graspdb.parts.task import load_task, parse_task, pose_spec
from graspdb.store import CandidateStatus, Database
from graspdb.transforms import rot_z, translation
from planner.assembly.goal_yaws import in_place_yaw
from planner.assembly.in_place import assembled_base, in_place_candidates, poses_close
from planner.plans.plan import summary
from planner.query.context import Options
from planner.query.problem import load_problem
from planner.robot.build import build_for_task
from tests.conftest import TASKS

pytestmark = pytest.mark.slow  # real builds and plans

AT = (0.5, 0.0)
OK = CandidateStatus.OK


def _box(lo, hi) -> m3d.Manifold:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return m3d.Manifold.cube(tuple(hi - lo)).translate(tuple(lo))


def _stl(man: m3d.Manifold, path) -> str:
    out = man.to_mesh()
    mesh = trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts))
    mesh.merge_vertices()
    mesh.export(path)
    return str(path)


def _hole(x: float, half: float = 0.0105, z0: float = -0.01, z1: float = 0.05):
    return _box([x - half, -half, z0], [x + half, half, z1])


HEAD = """[robot]
model = "panda"
[table]
height = 0.0
center = [0.5, 0.0]
size = [1.0, 1.2]
"""


def _part(name: str, mesh: str, xy, assembled_x: float | None = None) -> str:
    out = f'[parts.{name}]\nmesh = "{mesh}"\n'
    out += f"initial = {{ xyz = [{xy[0]}, {xy[1]}, 0.0], rpy = [0, 0, 0] }}\n"
    if assembled_x is not None:
        out += f"assembled = {{ xyz = [{assembled_x}, 0.0, 0.0], rpy = [0, 0, 0] }}\n"
    return out


def _pair(path, a: str, b: str, relative_z: float, ia, ib) -> dict:
    """A format-1 task (as parsed TOML): A, B at (x, y) on the table, B at z = relative_z
    in A."""
    path.write_text(
        'format = "graspdb-task/1"\n' + HEAD + _part("A", a, ia) + _part("B", b, ib)
        + f"[assembly]\nrelative = {{ xyz = [0.0, 0.0, {relative_z}], rpy = [0, 0, 0] }}\n"
        + f"at = [{AT[0]}, {AT[1]}]\n"
    )  # fmt: skip
    return load_task(path).raw


@pytest.fixture(scope="module")
def kit(tmp_path_factory):
    """The generated parts and tasks, built once into a fresh database."""
    d = tmp_path_factory.mktemp("in_place")
    # a 50 mm socket with a blind 21 mm bore 30 mm deep (10 mm floor), a 20 mm peg
    socket = _stl(
        _box([-0.025, -0.025, 0], [0.025, 0.025, 0.04]) - _hole(0.0, z0=0.01), d / "socket.stl"
    )
    peg = _stl(_box([-0.01, -0.01, 0], [0.01, 0.01, 0.06]), d / "peg.stl")
    # 200 x 200 x 3 mm with a 21 mm hole: wider than the 80 mm jaw everywhere, too thin
    # to pinch on the table: no grasp lifts it
    plate = _stl(_box([-0.1, -0.1, 0], [0.1, 0.1, 0.003]) - _hole(0.0), d / "plate.stl")
    # 120 x 50 x 20 mm with two 21 mm through holes 60 mm apart, for two pegs on the table
    two = _box([-0.06, -0.025, 0], [0.06, 0.025, 0.02]) - _hole(-0.03) - _hole(0.03)
    two = _stl(two, d / "two_holes.stl")
    tasks = {
        # the socket is B: standing at `at` it is the base (the candidates of base B)
        "socket": _pair(d / "socket.toml", peg, socket, -0.0105, (0.4, 0.3), (0.45, -0.3)),
        # the peg stands on the table through the plate's hole
        "plate": _pair(d / "plate.toml", plate, peg, 0.0, AT, (0.45, 0.3)),
    }
    (d / "pins.toml").write_text(
        'format = "graspdb-task/2"\n' + HEAD + _part("plate", two, (0.45, -0.3), 0.0)
        + _part("pin1", peg, (0.4, 0.25), -0.03) + _part("pin2", peg, (0.55, 0.25), 0.03)
        + f"[assembly]\nat = [{AT[0]}, {AT[1]}]\n"
    )  # fmt: skip
    tasks["pins"] = load_task(d / "pins.toml").raw
    # the plate no grasp lifts with its peg, in format 2
    (d / "plate2.toml").write_text(
        'format = "graspdb-task/2"\n' + HEAD + _part("plate", plate, AT, 0.0)
        + _part("peg", peg, (0.45, 0.3), 0.0) + f"[assembly]\nat = [{AT[0]}, {AT[1]}]\n"
    )  # fmt: skip
    tasks["plate2"] = load_task(d / "plate2.toml").raw
    db = Database(d / "db.sqlite", create=True)
    for name in ("socket", "plate", "pins", "plate2"):
        build_for_task(db, load_task(d / f"{name}.toml"))
    yield db, tasks, d
    db.close()


def _task(raw: dict, poses: dict, d):
    data = json.loads(json.dumps(raw))
    for name, T in poses.items():
        data["parts"][name]["initial"] = pose_spec(T)
    return parse_task(data, base_dir=d, source="in-place test")


def _at(yaw: float, base_in_table: np.ndarray, dx: float = 0.0) -> np.ndarray:
    return translation(AT[0] + dx, AT[1], 0.0) @ rot_z(yaw) @ base_in_table


def _grasped(plan) -> set[str]:
    return {s["part"] for s in plan["steps"] if s["type"] == "grasp"}


def _valid(plan, check_plan):
    assert plan["status"] == "found", json.dumps(plan["search"].get("causes"))[:2000]
    rep = check_plan(plan, require_timed=True)
    assert rep["exit"] == 0 and rep["valid"], json.dumps(rep.get("violations", rep))[:3000]


def _stays(plan, name):
    p = plan["parts"][name]
    assert name not in _grasped(plan)
    assert np.array_equal(np.array(p["final"]), np.array(p["initial"]))
    assert name in plan["search"]["chosen"]["in_place"]


# -------------------------------------------------------------------- the rule


def test_in_place_yaw_finds_any_yaw_within_the_tolerances_only():
    rng = np.random.default_rng(7)
    placement = translation(0.0, 0.0, 0.02) @ rot_z(0.3)
    for yaw in rng.uniform(-math.pi, math.pi, 5):
        T = _at(yaw, placement)
        got = in_place_yaw(np.array(AT), 0.0, placement, T)
        assert got is not None and abs(math.remainder(got - yaw, 2 * math.pi)) < 1e-9
        near = translation(0.8 * tol.IN_PLACE_POS_TOL, 0.0, 0.0) @ T
        assert in_place_yaw(np.array(AT), 0.0, placement, near) is not None
        off = translation(1.2 * tol.IN_PLACE_POS_TOL, 0.0, 0.0) @ T
        assert in_place_yaw(np.array(AT), 0.0, placement, off) is None
        tilt = T @ np.array(
            trimesh.transformations.rotation_matrix(2 * tol.IN_PLACE_ANG_TOL, [1, 0, 0])
        )
        assert in_place_yaw(np.array(AT), 0.0, placement, tilt) is None
        assert in_place_yaw(np.array(AT), 0.01, placement, T) is None  # another table height
    # within half the checker's 1 mm / 0.01 rad: a final kept as the initial pose passes
    assert tol.IN_PLACE_POS_TOL <= 5e-4 and tol.IN_PLACE_ANG_TOL <= 5e-3
    assert poses_close(np.eye(4), translation(4e-4, 0, 0))
    assert not poses_close(np.eye(4), rot_z(0.006))


def test_nothing_in_place_in_the_paper_task_leaves_its_search_as_it_was(demo_db):
    """The general case: no candidate is in place (the search order is the stored one)."""
    problem = load_problem(demo_db, load_task(TASKS / "paper.toml"))
    assert in_place_candidates(problem) == []
    assert assembled_base(problem) is None


# -------------------------------------------------------------------- format 1


def test_a_socket_standing_at_the_spot_at_random_yaws_is_not_moved(kit, check_plan):
    db, tasks, d = kit
    problem = load_problem(db, _task(tasks["socket"], {}, d))
    cand = next(c for c in problem.candidates if c.base == "B" and c.status is OK)
    rng = np.random.default_rng(21)
    for k, yaw in enumerate(rng.uniform(-math.pi, math.pi, 3)):
        plan = planner.plan(db, _task(tasks["socket"], {"B": _at(yaw, cand.base_pose)}, d),
                         Options(seed=k)).document  # fmt: skip
        _valid(plan, check_plan)
        assert plan["base_part"] == "B" and _grasped(plan) == {"A"}
        _stays(plan, "B")
        online = [c for c in plan["search"]["candidates"] if c["stage"] != "offline"]
        assert online[0]["label"].endswith("(base in place)")
        assert plan["search"]["chosen"]["label"] == online[0]["label"]


@pytest.mark.parametrize("why", ["5 mm off", "upside down"])
def test_a_socket_near_the_spot_or_in_another_placement_is_moved(kit, check_plan, why):
    db, tasks, d = kit
    problem = load_problem(db, _task(tasks["socket"], {}, d))
    if why == "5 mm off":
        cand = next(c for c in problem.candidates if c.base == "B" and c.status is OK)
        T = _at(0.4, cand.base_pose, dx=0.005)
    else:  # a stable placement of the socket that no accepted candidate has
        ok = {c.placement_idx for c in problem.candidates if c.base == "B" and c.status is OK}
        pl = problem.parts["B"].placements.part_in_table
        k = next(i for i in range(len(pl)) if i not in ok and pl[i][2, 2] < -0.99)
        T = _at(0.4, pl[k])
    task = _task(tasks["socket"], {"B": T}, d)
    assert in_place_candidates(load_problem(db, task)) == []
    plan = planner.plan(db, task, Options(seed=0)).document
    _valid(plan, check_plan)
    assert _grasped(plan) == {"A", "B"}
    assert not any("in place" in c["label"] for c in plan["search"]["candidates"])
    assert "in_place" not in plan["search"]["chosen"]


def test_a_plate_no_grasp_can_lift_at_the_spot_still_gets_its_plan(kit, check_plan):
    db, tasks, d = kit
    problem = load_problem(db, _task(tasks["plate"], {}, d))
    assert len(problem.parts["A"].grasps) == 0  # the test means what it says
    # the build rejected the plate's placements as a base for its grasps
    assert not any(c.status is OK for c in problem.candidates if c.base == "A")
    flat = problem.parts["A"].placements.part_in_table[0]
    plan = planner.plan(
        db, _task(tasks["plate"], {"A": _at(2.2, flat)}, d), Options(seed=0)
    ).document
    _valid(plan, check_plan)
    assert plan["base_part"] == "A" and _grasped(plan) == {"B"}
    _stays(plan, "A")
    assert "in place, not moved: A" in summary(plan)
    # 5 mm off it must be moved, and cannot be: infeasible, the plate named
    plan = planner.plan(
        db, _task(tasks["plate"], {"A": _at(2.2, flat, 0.005)}, d), Options(seed=0)
    ).document
    assert plan["status"] == "infeasible"
    assert any(c["part"] == "A" and "initial pose" in c["cause"] for c in plan["search"]["causes"])


def test_a_pair_already_assembled_at_the_spot_moves_nothing(kit, check_plan):
    """The peg through the plate, both on the table: nothing moves. check-plan wants a
    found plan's steps non-empty, so the plan has one move that stays where the arm is."""
    db, tasks, d = kit
    problem = load_problem(db, _task(tasks["plate"], {}, d))
    T = _at(-1.0, problem.parts["A"].placements.part_in_table[0])
    plan = planner.plan(db, _task(tasks["plate"], {"A": T, "B": T}, d), Options(seed=0)).document
    _valid(plan, check_plan)
    assert _grasped(plan) == set()
    assert len(plan["steps"]) == 1 and plan["steps"][0]["path"][0] == plan["steps"][0]["path"][1]
    _stays(plan, "A")
    _stays(plan, "B")


# -------------------------------------------------------------------- format 2


@pytest.mark.parametrize("placed", [("plate",), ("plate", "pin1"), ("plate", "pin1", "pin2")])
def test_format_2_parts_assembled_on_a_base_in_place_stay(kit, check_plan, placed):
    db, tasks, d = kit
    rng = np.random.default_rng(len(placed))
    F = translation(AT[0], AT[1], 0.0) @ rot_z(float(rng.uniform(-math.pi, math.pi)))
    assembled = {
        "plate": np.eye(4),
        "pin1": translation(-0.03, 0, 0),
        "pin2": translation(0.03, 0, 0),
    }
    task = _task(tasks["pins"], {n: F @ assembled[n] for n in placed}, d)
    plan = planner.plan(db, task, Options(seed=0)).document
    _valid(plan, check_plan)
    assert plan["base_part"] == "plate"
    for name in placed:
        _stays(plan, name)
    moved = {"plate", "pin1", "pin2"} - set(placed)
    assert _grasped(plan) == moved
    assert set(plan["search"]["sequence"]) == moved


def _expire_first(monkeypatch, module, name):
    """Replace ``module.name`` (the in-place starts) by one that finds the query's time
    already spent, as on a loaded machine at the widest level: nothing is tried."""
    real = getattr(module, name)

    def expired(ctx, *args):
        ctx.clock.limit = 0.0  # the level's or, at the last level, the query's clock
        return real(ctx, *args)

    monkeypatch.setattr(module, name, expired)


@pytest.mark.parametrize("fmt", [1, 2])
def test_a_stuck_base_whose_in_place_start_the_clock_cut_is_not_shown_infeasible(
    kit, monkeypatch, fmt
):
    """A plate no grasp lifts lies at the spot: only the start that leaves it in place can
    plan. When the time runs out before that start is tried, the answer is a time-out,
    never "no plan is shown" (search.complete false, search.stopped says why)."""
    import planner.assembly.search as pair_search
    import planner.assembly.sequence as seq_search

    db, tasks, d = kit
    if fmt == 1:
        problem = load_problem(db, _task(tasks["plate"], {}, d))
        flat = problem.parts["A"].placements.part_in_table[0]
        task = _task(tasks["plate"], {"A": _at(2.2, flat)}, d)
        _expire_first(monkeypatch, pair_search, "in_place_attempts")
    else:
        task = _task(tasks["plate2"], {}, d)
        _expire_first(monkeypatch, seq_search, "_in_place")
    res = planner.plan(db, task, Options(seed=0))
    causes = res.document["search"]["causes"]
    assert any("initial pose" in c["cause"] for c in causes), causes  # the plate is stuck
    assert res.status == "infeasible"
    assert res.complete is False and res.document["search"]["complete"] is False
    assert "time limit" in res.document["search"]["stopped"]
