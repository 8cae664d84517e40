"""Generated task families (assets/families.py) and their harness (bench/family_harness.py).

The generators: the clearance asked is the one on the meshes (within 1e-6 m), every
initial pose rests stably on the table (the checker's rule), the meshes are watertight
except those meant to be broken (and those are broken), the spots are in reach and
apart, the copies share one mesh file, the base in place is at ``assembly.at``, and a
seed gives the same bytes. Planned (one database, fixed seeds): one small task of each
family is found and passes check-plan --require-timed, and the control (a cube wider
than the jaws) is shown infeasible with a complete search. The rates over a larger
sample, with both robots, are make bench's (bench/bench_families.py).
"""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
import trimesh

from assets.families import (
    FAMILIES,
    JAW_MAX,
    PIN_RADIUS,
    PINCH_MARGIN,
    ROBOTS,
    THIN_HEIGHT,
    generate,
    min_plug_length,
    pin_radii,
    pinchable_lying,
    sample,
    thin_heights,
)
from assets.family_parts import lying_pinch_radius, upright_hold
from assets.random_tasks import REACH
from bench.family_harness import run_tasks
from graspdb.geometry.decompose import decompose
from graspdb.geometry.support import resting_error
from graspdb.grippers.gripper import load_gripper
from graspdb.grippers.hand import hand_min_z
from graspdb.offers.grasps import plan_grasps
from graspdb.offers.placements import stable_placements
from graspdb.parts.task import parse_pose
from graspdb.tolerances import TABLE_CLEARANCE
from planner import Options

pytestmark = pytest.mark.slow  # generated families built and planned

INDICES = range(6)  # per family, for the generators' checks (meshes only: fast)
FITS = ("plug_socket", "pin_lying", "base_in_place")


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    root = tmp_path_factory.mktemp("families")
    return {(f, i): generate(f, root / f"{f}{i}", 1, i) for f in FAMILIES for i in INDICES}


def _load(ft):
    data = tomllib.loads(ft.path.read_text())
    meshes = {
        n: trimesh.load_mesh(ft.path.parent / p["mesh"], process=False)
        for n, p in data["parts"].items()
    }
    return data, meshes


def _intact(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """A broken mesh made whole for its centre of mass: holes filled, crossing shells
    united (manifold3d)."""
    m = mesh.copy()
    m.merge_vertices()
    if not m.is_watertight:
        trimesh.repair.fill_holes(m)
    bodies = m.split(only_watertight=False)
    return trimesh.boolean.union(bodies, engine="manifold") if len(bodies) > 1 else m


def _segments(mesh, T, z: float) -> np.ndarray:
    """(m, 2, 2) the mesh's section at height z [m] (its frame T in the socket's)."""
    seg = trimesh.intersections.mesh_plane(
        mesh,
        plane_normal=T[:3, :3].T @ [0, 0, 1],
        plane_origin=np.linalg.solve(T, [0, 0, z, 1])[:3],
    )
    return (seg @ T[:3, :3].T + T[:3, 3])[:, :, :2]


def _gap(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest distance [m] between two sets of disjoint 2-D segments (m, 2, 2): at an
    endpoint of one of them."""

    def pts_to_segs(p, s):
        d = s[:, 1] - s[:, 0]
        t = np.einsum("pmk,mk->pm", p[:, None] - s[None, :, 0], d) / np.einsum("mk,mk->m", d, d)
        q = s[None, :, 0] + np.clip(t, 0, 1)[..., None] * d[None]
        return np.linalg.norm(p[:, None] - q, axis=2).min()

    return min(pts_to_segs(a.reshape(-1, 2), b), pts_to_segs(b.reshape(-1, 2), a))


def _fit_clearance(socket, plug, rel, z: float, near: float) -> float:
    """The lateral gap between the plug (at ``rel`` in the socket's frame) and the hole
    wall (the socket's section within ``near`` of the axis) at height z."""
    hole = _segments(socket, np.eye(4), z)
    hole = hole[np.linalg.norm(hole, axis=2).max(axis=1) < near]
    return _gap(_segments(plug, rel, z), hole)


@pytest.mark.parametrize("family", ["plug_socket", "pin_lying", "base_in_place", "four_copy"])
def test_the_clearance_on_the_meshes_is_the_one_asked(generated, family):
    for i in INDICES:
        ft = generated[family, i]
        data, meshes = _load(ft)
        p = ft.params
        assert 0.05e-3 <= p["clearance"] <= 0.5e-3
        if family == "four_copy":
            sock, plug = meshes["plate"], meshes["peg1"]
            rel = parse_pose(data["parts"]["peg1"]["assembled"], "peg1")
            z = p["plate_thickness"] - 0.002
            hole = _segments(sock, np.eye(4), z)
            d = np.linalg.norm(hole - rel[:2, 3], axis=2).max(axis=1)
            got = _gap(_segments(plug, rel, z), hole[d < 2 * p["peg"]])  # its own hole
        else:
            sock, plug = meshes["socket"], meshes["plug"]
            rel = parse_pose(data["assembly"]["relative"], "relative")
            top = p["socket_height"]
            z = top / 2 if p["through"] else (rel[2, 3] + top) / 2
            got = _fit_clearance(sock, plug, rel, z, p["plug"] * 1.5 + p["clearance"])
        assert abs(got - p["clearance"]) < 1e-6, (ft.name, got, p["clearance"])
        # the plug stands on the hole's floor (blind) or on the table (through), or
        # 0.05 mm below it (a CAD file's contact)
        low = (np.asarray(plug.vertices) @ rel[:3, :3].T + rel[:3, 3])[:, 2].min()
        if family == "four_copy" or not p["through"]:
            floor = rel[2, 3] if family == "four_copy" else p["plug_z"]
            assert low == pytest.approx(floor, abs=1e-9)
        else:
            cad = "cad" in ft.variant.split("-")
            assert low == pytest.approx(-0.05e-3 if cad else 0.0, abs=1e-9)


def test_round_sections_are_finely_tessellated_and_sockets_thin_ones_too(generated):
    fits = [generated[f, i] for f in FITS for i in INDICES]
    rounds = [ft for ft in fits if ft.params["shape"] == "round"]
    assert rounds and all(64 <= ft.params["segments"] <= 128 for ft in rounds)
    assert any(ft.params["shape"] == "square" for ft in fits)
    assert any(ft.params["through"] for ft in fits) and not all(ft.params["through"] for ft in fits)
    assert any(ft.params["socket_height"] < 0.01 for ft in fits)
    pins = [generated["pin_lying", i] for i in INDICES]
    assert {ft.robot for ft in pins} == set(ROBOTS)  # both robots' ranges are drawn
    for ft in pins:
        lo, hi = pin_radii(ft.robot)
        assert lo <= ft.params["plug"] <= hi, ft.name


def test_lying_pins_are_drawn_as_thin_as_the_tasks_gripper_can_pinch():
    """5-8 mm across where the gripper pinches a 5 mm pin lying down (the Panda's pads
    reach their fingertips' ends); the 2F-85's fingertips reach 4.5 mm past its pads,
    so with the hand 2 mm above the table it pinches a lying pin from 13.2 mm across
    (its grasps: none of a 12.2 mm pin lying down clears the table, 10 of a 15.2 mm)."""
    assert pin_radii("panda") == PIN_RADIUS and lying_pinch_radius("panda") <= PIN_RADIUS[0]
    r = lying_pinch_radius("gen3_robotiq_2f85")
    assert r > PIN_RADIUS[1]  # no 5-8 mm pin lying down is pinched clear of the table
    assert pin_radii("gen3_robotiq_2f85") == pytest.approx((r + PINCH_MARGIN, r + 0.0025))


@pytest.mark.parametrize("height", [0.0063, "least"])
def test_thin_sockets_to_be_moved_are_tall_enough_for_the_tasks_gripper(height):
    """A thin socket lying flat is held by its side walls. The 2F-85 (fingertips 4.5 mm
    below its contacts) holds none of a 6.3 mm plate clear of the table (a seed-4 task
    called feasible was shown infeasible), but holds the least height drawn for it."""
    lo = thin_heights("gen3_robotiq_2f85", moved=True)[0]
    assert lo > THIN_HEIGHT[0] and thin_heights("panda", moved=True) == THIN_HEIGHT
    assert thin_heights("gen3_robotiq_2f85", moved=False) == THIN_HEIGHT  # stays put
    h = lo if height == "least" else height
    g = load_gripper("robotiq_2f85")
    m = trimesh.creation.box((0.033, 0.033, h))
    m.apply_translation([0.0, 0.0, h / 2])  # the part frame is the table's
    gs = plan_grasps(m, m.center_mass, decompose(m).pieces, g,
                     placements=stable_placements(m, m.center_mass).part_in_table)  # fmt: skip
    H = gs.hand_in_part
    z = np.minimum(hand_min_z(g, H, gs.open_finger(g)), hand_min_z(g, H, gs.width / 2))
    clear = int((z >= TABLE_CLEARANCE).sum())
    assert (clear >= 10) if height == "least" else (clear == 0), (h, clear)


def test_initial_poses_rest_stably_on_the_table(generated):
    for ft in generated.values():
        data, meshes = _load(ft)
        for name, p in data["parts"].items():
            mesh = meshes[name]
            whole = _intact(mesh) if p["mesh"] in ft.broken else mesh
            T = parse_pose(p["initial"], name)
            lo, hi = np.array([0.0, -0.6]), np.array([1.0, 0.6])
            err = resting_error(np.asarray(mesh.vertices), whole.center_mass, T, 0.0, lo, hi)
            assert err is None, (ft.name, name, err)


def test_plugs_are_long_enough_to_be_stood_up_by_the_tasks_gripper(generated):
    """A plug or peg lying down is stood up by a horizontal grasp: it must reach higher
    than the lowest such grasp of the task's gripper (else the task is not feasible)."""
    for ft in generated.values():
        data, meshes = _load(ft)
        for name in data["parts"]:
            if name == "plug" or name.startswith("peg"):
                length = float(np.ptp(np.asarray(meshes[name].vertices)[:, 2]))
                # STL stores float32: 4 nm at 50 mm
                assert length >= min_plug_length(ft.robot) - 1e-8, (ft.name, length)
                assert min_plug_length(ft.robot) > upright_hold(ft.robot) > 0.02


def test_sockets_and_plates_start_where_they_can_be_turned_upright(generated):
    """Upright already, or standing at least as tall as a plug must be long (held
    horizontally at its top, the hand and the wrist clear the table): not upside down,
    nor a thin socket on its edge."""
    for ft in generated.values():
        data, meshes = _load(ft)
        for name in ("socket", "plate"):
            if name not in data["parts"]:
                continue
            T = parse_pose(data["parts"][name]["initial"], name)
            height = np.ptp(np.asarray(meshes[name].vertices) @ T[2, :3])
            assert T[2, 2] > 1 - 1e-9 or height >= min_plug_length(ft.robot) - 1e-8, ft.name


def test_plugs_and_pegs_start_where_they_can_be_inserted_from(generated):
    """Upright, or lying (or, square, upside down) only where the task's gripper pinches
    them lying down (the 2F-85 not below 7.6 mm, a square one's top edge); never a
    round one upside down (no placement on its side to turn it over through)."""
    seen = set()
    for ft in generated.values():
        data, _ = _load(ft)
        for name in data["parts"]:
            if name != "plug" and not name.startswith("peg"):
                continue
            up = parse_pose(data["parts"][name]["initial"], name)[2, 2]
            if up > 1 - 1e-9:
                continue
            p = ft.params
            shape, size = p["shape"], p["plug"] if "plug" in p else p["peg"]
            assert pinchable_lying(shape, size, ft.robot), (ft.name, name, size)
            assert shape == "square" or abs(up) < 1e-9, (ft.name, name)  # round: lying only
            seen.add(ft.robot)
    assert seen == set(ROBOTS)  # both robots' tasks have some


def test_pins_lie_on_the_table(generated):
    for i in INDICES:
        ft = generated["pin_lying", i]
        data, _ = _load(ft)
        axis = parse_pose(data["parts"]["plug"]["initial"], "plug")[:3, 2]
        assert abs(axis[2]) < 1e-9, ft.name


def test_meshes_watertight_except_the_broken_ones(generated):
    kinds = set()
    for ft in generated.values():
        data, meshes = _load(ft)
        for name, p in data["parts"].items():
            m = meshes[name].copy()
            m.merge_vertices()
            if p["mesh"] not in ft.broken:
                assert m.is_watertight and m.is_winding_consistent and m.volume > 0, ft.name
                continue
            if "open" in ft.variant.split("-"):
                assert not m.is_watertight, ft.name
                kinds.add("open")
            else:  # two closed shells crossing: more volume than their union
                bodies = m.split(only_watertight=False)
                assert len(bodies) == 2 and m.is_watertight, ft.name
                union = trimesh.boolean.union(bodies, engine="manifold")
                assert sum(b.volume for b in bodies) > union.volume + 1e-9, ft.name
                kinds.add("cross")
    assert kinds == {"open", "cross"}  # both kinds are in the sample


def test_spots_in_reach_apart_and_copies_share_a_mesh(generated):
    for ft in generated.values():
        data, meshes = _load(ft)
        at = np.array(data["assembly"]["at"])
        assert REACH[0] <= np.linalg.norm(at) <= REACH[1]
        centres = []
        for name, p in data["parts"].items():
            T = parse_pose(p["initial"], name)
            xy = (np.asarray(meshes[name].vertices) @ T[:3, :3].T + T[:3, 3])[:, :2]
            c = (xy.min(0) + xy.max(0)) / 2
            centres.append((c, np.linalg.norm(xy - c, axis=1).max()))
            if ft.family != "base_in_place" or name != "socket":
                assert REACH[0] <= np.linalg.norm(T[:2, 3]) <= REACH[1], (ft.name, name)
                assert np.linalg.norm(c - at) > 0.02, (ft.name, name)  # off the spot
        for k, (c, r) in enumerate(centres):
            assert all(np.linalg.norm(c - c2) > r + r2 for c2, r2 in centres[:k]), ft.name
        files = [p["mesh"] for p in data["parts"].values()]
        if ft.family == "two_copy":
            assert data["format"] == "graspdb-task/1" and files[0] == files[1]
        if ft.family == "four_copy":
            assert data["format"] == "graspdb-task/2" and len(set(files[1:])) == 1
            assert len(files) == 5


def test_the_base_in_place_stands_at_the_spot_and_wide_ones_exceed_the_jaw(generated):
    for i in INDICES:
        ft = generated["base_in_place", i]
        data, meshes = _load(ft)
        T = parse_pose(data["parts"]["socket"]["initial"], "socket")
        assert np.allclose(T[:2, 3], data["assembly"]["at"], atol=1e-12)
        assert T[2, 2] == pytest.approx(1.0) and abs(T[2, 3]) < 1e-12  # upright on its foot
        if "wide" in ft.variant:
            assert min(meshes["socket"].extents[:2]) > JAW_MAX and "in_place" in ft.needs


def test_the_control_cannot_be_grasped_and_the_others_fit_the_jaw(generated):
    for ft in generated.values():
        data, meshes = _load(ft)
        if ft.family == "control":
            assert ft.feasible is False and min(meshes["cube"].extents) > JAW_MAX
            continue
        assert ft.feasible is True and ft.why
        moved = [n for n in data["parts"] if not (ft.family == "base_in_place" and n == "socket")]
        assert all(min(meshes[n].extents) < JAW_MAX - 0.01 for n in moved), ft.name


def test_a_seed_gives_the_same_bytes(tmp_path):
    for fam in FAMILIES:
        a = generate(fam, tmp_path / "a" / fam, 7, 3)
        b = generate(fam, tmp_path / "b" / fam, 7, 3)
        c = generate(fam, tmp_path / "c" / fam, 8, 3)
        files = sorted(p.name for p in a.path.parent.iterdir())
        assert files == sorted(p.name for p in b.path.parent.iterdir())
        for f in files:
            assert (a.path.parent / f).read_bytes() == (b.path.parent / f).read_bytes(), f
        assert a.path.read_text() != c.path.read_text()


def test_a_sample_takes_the_families_in_turn(tmp_path):
    tasks = sample(tmp_path, 8, 1)
    assert [t.family for t in tasks] == [*FAMILIES, *FAMILIES[:2]]
    assert len({t.path.parent for t in tasks}) == 8


# -- planned: a small fixed sample, one task of each family, planned and checked -------

# (family, index) of seed PLAN_SEED, the Panda, octagonal "round" sections: small meshes
# whose build, plan and check take seconds (the 64-128-sided ones are the bench's, their
# check-plan takes minutes). Issue 21's rates over a larger sample are make bench's
# (bench/bench_families.py).
PLAN_SEED = 3
PLANNED = (
    ("plug_socket", 2),
    ("pin_lying", 0),
    ("base_in_place", 1),
    ("two_copy", 0),
    ("four_copy", 1),
)
CONTROL = ("control", 0)
# [s] the plans' wall-clock limit: they take seconds of CPU, but the suite's 2 cores are
# shared (on a loaded machine the four-copy task got 4 s of CPU in the default 60 s)
PLAN_TIME_LIMIT = 300.0


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """The sample and the control built into one database and planned (library calls, as
    the CLI makes them): family -> Outcome."""
    root = tmp_path_factory.mktemp("planned")
    tasks = [
        generate(f, root / f"{f}{i:03d}", PLAN_SEED, i, segments=(8,), robots=("panda",))
        for f, i in (*PLANNED, CONTROL)
    ]
    out = run_tasks(
        tasks,
        root / "db.sqlite",
        Options(seed=PLAN_SEED, time_limit=PLAN_TIME_LIMIT),
        root,
        check=False,
    )
    return {o.task.family: o for o in out}


@pytest.mark.slow
@pytest.mark.parametrize("family", [f for f, _ in PLANNED])
def test_a_task_of_each_family_is_found_and_valid(planned, family, check_plan):
    o = planned[family]
    assert o.task.feasible and o.result == "found_valid", (o.task.name, o.result, o.detail)
    report = check_plan(o.plan_path)
    assert report["exit"] == 0 and report["valid"], (o.task.name, report.get("violations"))


@pytest.mark.slow
def test_the_control_is_shown_infeasible_over_the_whole_model(planned):
    o = planned["control"]
    assert o.task.feasible is False
    assert o.result == "infeasible_complete" and o.complete is True, (o.result, o.detail)
