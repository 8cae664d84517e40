"""Collision world of one planning query: robot, table, static boxes and the parts.

Everything is a pinocchio `GeometryObject` checked by coal through a broadphase
manager (`BroadPhaseManager_DynamicAABBTreeCollisionManager`, about 10-15 us per
check). Internally the world is expressed in the robot's BASE frame (pinocchio's
frame); every pose crossing the API is in the WORLD frame.

Which pairs are checked mirrors ../shared/tools/check_plan.py `World._allowed`:

- robot link vs robot link, except the SRDF's disabled pairs;
- robot link vs table, except the base links (the root link and the links fixed to it:
  ``panda_link0``; the Gen3's ``base_link``);
- robot link vs obstacles, and vs every part that is not held (fingers included);
- the held part vs every robot link except the fingers (their pads touch it);
- the held part vs the table plane (the checker compares the held part's lowest hull
  vertex with the table height, everywhere, so it is a coal `Halfspace` here);
- the held part vs obstacles and vs the other parts;
- parts that are not held are not checked against each other or the table;
- a part added with its mesh is, while not held, checked against the held part as that
  mesh (a coal BVH: exact, where convex pieces of a curved bore can bulge by more than
  the contact tolerance), and the robot still against its pieces.

Robot links and parts are convex: link meshes become the `coal.Convex` hull of
their vertices (as the checker does), parts are lists of convex pieces.

Collision threshold. A pair collides when coal's signed distance is below its
`security_margin`:

- ``margin - contact_tol`` for pairs whose relative pose the planner controls
  (robot vs environment, held part vs environment): `margin` is the planning safety
  distance (coal also inflates the broadphase AABBs by it, so no pair is missed;
  except the held part against the table's half-space, where the broadphase lets
  states within the margin above the plane through: only penetration counts there,
  kept so that plans stay as they were);
- ``-contact_tol`` for robot self-collision and the held part vs the arm: the margin
  is a clearance from the world, and these pairs sit closer than a centimetre at
  ordinary configurations (the held part is almost touching the palm);

`contact_tol` (tolerances.CONTACT_TOL, 0.2 mm, the checker allows 1 mm) is the
penetration depth tolerated at margin 0, so that a part placed on the table or
into its mate within IK accuracy still counts as collision-free.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin

from graspdb.errors import PlanningError, choices
from graspdb.tolerances import CONTACT_TOL, TABLE_THICKNESS
from graspdb.transforms import Piece
from planner.robot.arm import Robot
from planner.world.batch_check import BatchChecker
from planner.world.geometry import (
    Checker,
    Obj,
    PartObj,
    link_convex,
    mesh_bvh,
    piece_convex,
    pieces_ok,
    se3,
)

_MARGIN_CACHE = 4  # GeometryData + manager kept per distinct margin value
_WORLD_STATES = 8  # geometry models kept, by (parts, held part): see World._rebuild
_MESH_CONTACTS = 4096  # contacts (triangles) kept of a held part touching a part's mesh


class World:
    """Robot + table + boxes + parts, checked with coal.

    batched : class default True; False checks every configuration one at a time
        (OMPL's own motion checks: bench/bench_batch.py's "before")

    robot : Robot (its base pose places the robot in the world)
    table_center : (2,) world xy of the table top's centre [m]
    table_size : (2,) x, y extent of the table top [m]
    table_height : world z of the table top [m]
    obstacles : list of (size (3,) [m], pose (4, 4) world pose of the box centre)
    margin : default safety distance [m] of `is_valid` when called without one
    contact_tol : penetration depth [m] tolerated at margin 0 (see the module doc)
    """

    batched: bool = True

    def __init__(
        self,
        robot: Robot,
        table_center: np.ndarray,
        table_size: np.ndarray,
        table_height: float,
        obstacles: list[tuple[np.ndarray, np.ndarray]] | None = None,
        margin: float = 0.0,
        contact_tol: float = CONTACT_TOL,
    ) -> None:
        self.robot = robot
        self.model = robot.full_model
        self.data = self.model.createData()
        self.margin = float(margin)
        self.contact_tol = float(contact_tol)
        self.table_center = np.asarray(table_center, dtype=np.float64).reshape(2)
        self.table_size = np.asarray(table_size, dtype=np.float64).reshape(2)
        self.table_height = float(table_height)
        if (self.table_size <= 0).any():
            raise PlanningError(f"table size must be positive, got {self.table_size.tolist()}")
        self._finger_links = set(robot.finger_links)
        hand = self.model.frames[self.model.getFrameId(robot.spec.ee_link)]
        self._hand_joint = hand.parentJoint
        self._hand_frame = self.model.getFrameId(robot.spec.ee_link)
        self._hand_in_joint = hand.placement  # SE3, hand frame in its parent joint
        self._static: list[Obj] = self._robot_objects() + self._env_objects(obstacles or [])
        self._wrist = self._wrist_points()
        self._parts: dict[str, PartObj] = {}
        self._meshes: dict[str, coal.BVHModelOBBRSS] = {}  # parts' exact meshes (add_part)
        self._held: str | None = None
        self._last_q: np.ndarray = robot.home.copy()
        self._x = np.zeros(self.model.nq)  # full-model configuration buffer
        n = robot.n
        # fast path: arm joints first, then fingers that all take the finger value itself
        self._static_pairs: list[list[tuple[int, str]]] | None = None  # see _rebuild
        self._states: dict[tuple, tuple] = {}  # see _rebuild
        self._version = 0  # bumped whenever objects, pairs or placements change
        self._batch: BatchChecker | None = None  # the batched check, made when first asked
        self._contiguous = bool(
            (robot.arm_idx_q == np.arange(n)).all()
            and (robot.finger_idx_q == np.arange(n, self.model.nq)).all()
            and (robot.finger_mult == 1.0).all()
            and (robot.finger_offset == 0.0).all()
        )
        self._rebuild()

    # ------------------------------------------------------------------ construction

    def _robot_objects(self) -> list[Obj]:
        out = []
        for g in self.robot.full_collision_model.geometryObjects:
            owner = self.model.frames[g.parentFrame].name
            geom = g.geometry
            if isinstance(geom, coal.BVHModelBase):
                geom = link_convex(geom)
            out.append(Obj(g.name, owner, "robot", g.parentJoint, g.parentFrame, g.placement, geom))
        return out

    def _wrist_points(self) -> np.ndarray:
        """(k, 3) hull vertices [m], in the hand frame, of the robot links that move rigidly
        with the hand whatever the fingers do (the links on the hand's parent joint)."""
        inv = self._hand_in_joint.inverse()
        pts = [np.zeros((0, 3))]
        for o in self._static:
            if o.kind == "robot" and o.joint == self._hand_joint and hasattr(o.geometry, "points"):
                M = inv * o.placement
                pts.append(np.asarray(o.geometry.points()) @ M.rotation.T + M.translation)
        return np.vstack(pts)

    def _env_objects(self, obstacles: list[tuple[np.ndarray, np.ndarray]]) -> list[Obj]:
        binv = self.robot.base_inv
        T = np.eye(4)
        T[:2, 3] = self.table_center
        T[2, 3] = self.table_height - TABLE_THICKNESS / 2
        sx, sy = self.table_size
        out = [
            Obj("table", "table", "table", 0, 0, se3(binv @ T), coal.Box(sx, sy, TABLE_THICKNESS))
        ]
        # the plane z = table height in the base frame: n . x <= d is "below the table"
        n = binv[:3, :3] @ np.array([0.0, 0.0, 1.0])
        p = binv[:3, :3] @ np.array([0.0, 0.0, self.table_height]) + binv[:3, 3]
        plane = coal.Halfspace(n, float(n @ p))
        out.append(Obj("table plane", "table", "plane", 0, 0, pin.SE3.Identity(), plane))
        for i, (size, pose) in enumerate(obstacles):
            size = np.asarray(size, dtype=np.float64).reshape(3)
            pose = np.asarray(pose, dtype=np.float64).reshape(4, 4)
            if (size <= 0).any():
                raise PlanningError(f"obstacle {i}: size must be positive, got {size.tolist()}")
            name = f"obstacle {i}"
            out.append(Obj(name, name, "obstacle", 0, 0, se3(binv @ pose), coal.Box(*size)))
        return out

    def _part_objects(self) -> list[Obj]:
        out = []
        self._version += 1
        binv = self.robot.base_inv
        for name, p in self._parts.items():
            if name == self._held:
                place = self._hand_in_joint * se3(np.linalg.inv(p.ee_in_part))
                joint, frame = self._hand_joint, self._hand_frame
            else:
                place, joint, frame = se3(binv @ p.pose), 0, 0
            for i, g in enumerate(p.pieces):
                out.append(Obj(f"{name}/{i}", name, "part", joint, frame, place, g))
            if name != self._held and name in self._meshes:
                out.append(
                    Obj(f"{name}/mesh", name, "mesh", joint, frame, place, self._meshes[name])
                )
        return out

    def _pair_class(self, a: Obj, b: Obj) -> str | None:
        """None: not checked; "env": planning margin applies; "near": margin 0 (module doc)."""
        if a.owner == b.owner:
            return None
        held = self._held
        if "mesh" in (a.kind, b.kind):  # a part's exact mesh: only against the held part
            o = b if a.kind == "mesh" else a
            return "env" if o.kind == "part" and o.owner == held else None
        if b.kind == "robot":
            a, b = b, a
        if a.kind == "robot":
            if b.kind == "robot":
                if frozenset((a.owner, b.owner)) in self.robot.disabled_pairs:
                    return None
                return "near"
            if b.kind == "table":
                return None if a.owner in self.robot.base_links else "env"
            if b.kind == "plane":
                return None
            if b.kind == "part" and b.owner == held:
                return None if a.owner in self._finger_links else "near"
            return "env"
        # environment pairs: only the held part, against obstacles, other parts and the plane
        if held not in (a.owner, b.owner):
            return None
        other = b if a.owner == held else a
        if other.kind == "part" and other.owner in self._meshes:
            return None  # checked against that part's mesh instead
        return None if other.kind == "table" else "env"

    def _rebuild(self) -> None:
        """New GeometryModel (objects and pairs); called when parts are added or (de)tached.

        A search attaches and detaches the same parts over and over: the models (and their
        checkers) of the last few states (parts, held part) are kept, and one returned to
        gets only its parts' placements set again, to what a new model would have."""
        self._version += 1
        key = (self._held, tuple((n, id(p)) for n, p in self._parts.items()))
        kept = self._states.get(key)
        if kept is not None:
            (self._objs, self._gmodel, self._env_pair, self._mesh_pair, self._owner_pairs,
             self._part_geom_ids, self._checkers) = kept  # fmt: skip
            self._place_parts()
            return
        gm = pin.GeometryModel()
        objs = self._static + self._part_objects()
        for o in objs:
            gm.addGeometryObject(
                pin.GeometryObject(o.name, o.joint, o.frame, o.placement, o.geometry)
            )
        n_static = len(self._static)
        if self._static_pairs is None:  # robot, table, obstacles: classed once (held or not)
            self._static_pairs = [
                [(j, c) for j in range(i + 1, n_static) if (c := self._pair_class(a, objs[j]))]
                for i, a in enumerate(objs[:n_static])
            ]
        pairs, classes = [], []
        for i in range(len(objs)):
            if i < n_static:
                for j, c in self._static_pairs[i]:
                    pairs.append((i, j))
                    classes.append(c)
            for j in range(max(i + 1, n_static), len(objs)):
                c = self._pair_class(objs[i], objs[j])
                if c is not None:
                    pairs.append((i, j))
                    classes.append(c)
        for i, j in pairs:
            gm.addCollisionPair(pin.CollisionPair(i, j))
        self._objs = objs
        self._gmodel = gm
        self._env_pair = np.array([c == "env" for c in classes], dtype=bool)
        self._mesh_pair = np.array(
            [objs[i].kind == "mesh" or objs[j].kind == "mesh" for i, j in pairs], dtype=bool
        )
        self._owner_pairs = [(objs[i].owner, objs[j].owner) for i, j in pairs]
        self._part_geom_ids = {
            name: [k for k, o in enumerate(objs) if o.kind in ("part", "mesh") and o.owner == name]
            for name in self._parts
        }
        self._checkers: dict[float, Checker] = {}
        if len(self._states) >= _WORLD_STATES:
            self._states.pop(next(iter(self._states)))
        self._states[key] = (
            objs, gm, self._env_pair, self._mesh_pair, self._owner_pairs,
            self._part_geom_ids, self._checkers,
        )  # fmt: skip

    def _place_parts(self) -> None:
        """Every part's geometry placements from its pose (held: from its grasp), as
        ``_part_objects`` makes them."""
        self._version += 1
        binv = self.robot.base_inv
        for name, p in self._parts.items():
            if name == self._held:
                place = self._hand_in_joint * se3(np.linalg.inv(p.ee_in_part))
            else:
                place = se3(binv @ p.pose)
            for k in self._part_geom_ids[name]:
                self._gmodel.geometryObjects[k].placement = place
                self._objs[k].placement = place

    def _checker(self, margin: float) -> Checker:
        c = self._checkers.get(margin)
        if c is None:
            if len(self._checkers) >= _MARGIN_CACHE:
                self._checkers.pop(next(iter(self._checkers)))
            gd = pin.GeometryData(self._gmodel)
            for k, req in enumerate(gd.collisionRequests):
                # Keep contacts on: coal 3.0.3 misses some real overlaps (about 1 in 3000
                # near-contact poses in our tests) when enable_contact is False.
                req.enable_contact = True
                req.security_margin = (margin if self._env_pair[k] else 0.0) - self.contact_tol
                if self._mesh_pair[k]:  # coal: no negative margin for a BVH (see _mesh_ok)
                    req.security_margin = max(req.security_margin, 0.0)
                    req.num_max_contacts = _MESH_CONTACTS  # the deepest, not the first
            mgr = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(
                self.model, self._gmodel, gd
            )
            c = Checker(gd, mgr, self._gmodel)
            self._checkers[margin] = c
        return c

    # ------------------------------------------------------------------ parts

    @property
    def held(self) -> str | None:
        """Name of the part moving with the hand, or None."""
        return self._held

    @property
    def parts(self) -> tuple[str, ...]:
        return tuple(self._parts)

    def part_pose(self, name: str) -> np.ndarray:
        """(4, 4) world pose of a part that is not held."""
        p = self._part(name)
        if name == self._held:
            raise PlanningError(f"part {name!r} is held: its pose follows the hand")
        return p.pose.copy()

    def _part(self, name: str) -> PartObj:
        if name not in self._parts:
            raise PlanningError(f"no part {name!r} in the world (parts: {choices(self._parts)})")
        return self._parts[name]

    def add_part(
        self,
        name: str,
        pieces: list[Piece],
        pose: np.ndarray,
        mesh: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """Add part `name`: convex pieces in its part frame, at world `pose` (4, 4).

        mesh : its closed mesh (V (n, 3) [m], F (m, 3)) in the part frame, if known: while
        the part is not held, the held part is checked against this mesh (a coal BVH)
        instead of its pieces, which can bulge into a tight bore by more than the contact
        tolerance (coacd on curved parts); the robot is still checked against its pieces.
        """
        if name in self._parts:
            raise PlanningError(f"part {name!r} is already in the world")
        if name in {o.owner for o in self._static}:
            raise PlanningError(f"part name {name!r} clashes with a robot link or obstacle")
        pieces = pieces_ok(name, pieces)
        geoms = [piece_convex(v, f) for v, f in pieces]
        verts = np.vstack([v for v, _ in pieces])
        self._parts[name] = PartObj(geoms, verts, np.asarray(pose, dtype=np.float64).copy())
        if mesh is not None:
            self._meshes[name] = mesh_bvh(*mesh)
        self._rebuild()

    def set_part_pose(self, name: str, pose: np.ndarray) -> None:
        """Move a part that is not held to world `pose` (4, 4) (no rebuild: placements only)."""
        p = self._part(name)
        if name == self._held:
            raise PlanningError(f"part {name!r} is held: detach it before moving it")
        p.pose = np.asarray(pose, dtype=np.float64).copy()
        self._version += 1
        place = se3(self.robot.base_inv @ p.pose)
        for k in self._part_geom_ids[name]:
            self._gmodel.geometryObjects[k].placement = place
            self._objs[k].placement = place

    def remove_part(self, name: str) -> None:
        """Remove a part (held or not)."""
        self._part(name)
        del self._parts[name]
        if self._held == name:
            self._held = None
        self._rebuild()

    def attach(self, name: str, ee_in_part: np.ndarray) -> None:
        """Make part `name` move rigidly with the hand.

        ee_in_part : (4, 4) pose of the hand (ee link) in the part frame.
        """
        p = self._part(name)
        if self._held is not None:
            raise PlanningError(f"cannot attach {name!r}: the hand already holds {self._held!r}")
        p.ee_in_part = np.asarray(ee_in_part, dtype=np.float64).copy()
        self._held = name
        self._rebuild()

    def detach(self, name: str, q: np.ndarray | None = None) -> np.ndarray:
        """Release the held part where it is; returns its world pose (4, 4).

        q : (7,) arm configuration [rad] of the release; default: the last one checked.
        """
        p = self._part(name)
        if self._held != name:
            raise PlanningError(f"cannot detach {name!r}: the hand holds {self._held!r}")
        q = self._last_q if q is None else np.asarray(q, dtype=np.float64)
        p.pose = self.robot.fk(q) @ np.linalg.inv(p.ee_in_part)
        p.ee_in_part = None
        self._held = None
        self._rebuild()
        return p.pose.copy()

    def held_part_pose(self, q: np.ndarray) -> np.ndarray:
        """World pose (4, 4) of the held part at arm configuration q (7,) [rad]."""
        if self._held is None:
            raise PlanningError("no part is held")
        return self.robot.fk(q) @ np.linalg.inv(self._parts[self._held].ee_in_part)

    # ------------------------------------------------------------------ queries

    def _set_q(self, q: np.ndarray, finger: float) -> np.ndarray:
        x = self._x
        if self._contiguous:
            n = self.robot.n
            x[:n] = q
            x[n:] = finger
        else:
            r = self.robot
            x[r.arm_idx_q] = q
            x[r.finger_idx_q] = r.finger_mult * finger + r.finger_offset
        return x

    def is_valid(self, q: np.ndarray, finger: float, margin: float | None = None) -> bool:
        """True if configuration q (7,) [rad] with fingers at `finger` [m] is collision-free.

        margin : safety distance [m] to the environment (None: the world's default).
        Joint limits are not checked here (see motion.check_path). Batched worlds (the
        default) try the compiled sphere pass first (planner/world/batch_check.py), a few
        microseconds, where its state of the world is already made (by a batch), and ask
        coal only where it proves nothing: `exact_valid`'s answer.
        """
        m = self.margin if margin is None else float(margin)
        if self.batched:
            b = self._batch
            if b is None:
                b = self._batch = BatchChecker(self)
            return b.valid(np.ascontiguousarray(q, dtype=np.float64), float(finger), m, False)
        return self.exact_valid(q, finger, m)

    def exact_valid(self, q: np.ndarray, finger: float, margin: float | None = None) -> bool:
        """`is_valid` from coal alone (the reference of the sphere pass, and its fallback)."""
        m = self.margin if margin is None else float(margin)
        c = self._checkers.get(m) or self._checker(m)
        x = self._set_q(q, finger)
        self._last_q = x[self.robot.arm_idx_q]  # a copy (fancy indexing), for detach()
        if not pin.computeCollisions(self.model, self.data, c.manager, x, True):
            return True
        # a Python bool: OMPL's nanobind callback refuses numpy's (std::bad_cast)
        return bool(self._mesh_pair.any()) and self._mesh_ok(c, x, m)

    def pairs_valid(self, q: np.ndarray, finger: float, margin: float, pairs: list[int]) -> bool:
        """`exact_valid` where every coal pair but `pairs` (indices into the geometry
        model's pairs) is known clear (the sphere pass proved them): coal's narrow phase
        on those pairs only, with the same requests and the same mesh-depth rule."""
        m = float(margin)
        c = self._checkers.get(m) or self._checker(m)
        x = self._set_q(q, finger)
        self._last_q = x[self.robot.arm_idx_q]  # a copy (fancy indexing), for detach()
        if not pairs:
            return True
        pin.updateGeometryPlacements(self.model, self.data, self._gmodel, c.data, x)
        allowed = self.contact_tol - m
        for k in pairs:
            if not pin.computeCollision(self._gmodel, c.data, k):
                continue
            if not self._mesh_pair[k] or allowed <= 0.0:
                return False
            res = c.data.collisionResults[k]
            if max((abs(ct.penetration_depth) for ct in res.getContacts()), default=1.0) > allowed:
                return False
        return True

    def first_invalid(
        self, Q: np.ndarray, finger: float, margin: float | np.ndarray | None = None
    ) -> int | None:
        """Index of the first configuration of Q (B, 7) [rad] that `is_valid` refuses at
        `margin` [m] (scalar or (B,); None: the world's), or None: the same answer as
        checking them in order, from a vectorised sphere pass and coal for the rest
        (planner/world/batch_check.py)."""
        if not self.batched:
            Q = np.asarray(Q, dtype=np.float64)
            m = np.broadcast_to(np.asarray(self.margin if margin is None else margin), len(Q))
            return next((b for b, q in enumerate(Q) if not self.is_valid(q, finger, m[b])), None)
        if self._batch is None:
            self._batch = BatchChecker(self)
        return self._batch.first_invalid(Q, finger, margin)

    @property
    def version(self) -> int:
        """Changes whenever the objects, the checked pairs or a placement change."""
        return self._version

    def _mesh_ok(self, c: Checker, x: np.ndarray, margin: float) -> bool:
        """After a collision was found: True if every colliding pair is the held part
        against a part's mesh, penetrating it by no more than the tolerated depth.

        coal refuses a negative security margin for a BVH, so those pairs are checked at
        margin max(margin - contact_tol, 0), which reports touching ones too; their depth
        (the deepest contact, convex piece against triangles) decides."""
        pin.computeCollisions(self.model, self.data, self._gmodel, c.data, x, False)
        allowed = self.contact_tol - margin
        for k, res in enumerate(c.data.collisionResults):
            if not (res.isCollision() and c.data.activeCollisionPairs[k]):
                continue
            if not self._mesh_pair[k] or allowed <= 0.0:
                return False
            depth = max((abs(ct.penetration_depth) for ct in res.getContacts()), default=1.0)
            if depth > allowed:
                return False
        return True

    def wrist_in_table(self, hand_poses: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(n,) bool: the links rigid with the hand would collide with the table top at
        these hand world poses (n, 4, 4), whatever the arm does (see `_wrist_points`).

        Only sure collisions count: a hull vertex deeper inside the table box than the
        tolerated penetration means a signed distance at least that negative, so
        `is_valid` would refuse every configuration placing the hand there. A cheap
        test run before IK; IK and `is_valid` still decide the rest.
        """
        H = np.asarray(hand_poses, dtype=np.float64).reshape(-1, 4, 4)
        if not len(self._wrist):
            return np.zeros(len(H), dtype=bool)
        P = self._wrist @ H[:, :3, :3].transpose(0, 2, 1) + H[:, None, :3, 3]  # (n, k, 3)
        half = np.array([*(self.table_size / 2), TABLE_THICKNESS / 2])
        centre = np.array([*self.table_center, self.table_height - TABLE_THICKNESS / 2])
        depth = (half - np.abs(P - centre)).min(axis=2)  # > 0 inside the box
        return depth.max(axis=1) > self.contact_tol - float(margin) + 1e-9

    def collisions(
        self, q: np.ndarray, finger: float, margin: float | None = None
    ) -> list[tuple[str, str]]:
        """Owner-name pairs in collision at q (7,) [rad], fingers at `finger` [m] (diagnostics).

        Owners are link names, "table", "obstacle <i>" and part names.
        """
        m = self.margin if margin is None else float(margin)
        c = self._checker(m)
        self._last_q = np.array(q, dtype=np.float64)
        x = self._set_q(self._last_q, finger)
        pin.computeCollisions(self.model, self.data, self._gmodel, c.data, x, False)
        out = []
        for k, res in enumerate(c.data.collisionResults):
            if res.isCollision() and c.data.activeCollisionPairs[k]:
                pair = self._owner_pairs[k]
                if pair not in out:
                    out.append(pair)
        return out

    @property
    def last_q(self) -> np.ndarray:
        """(7,) the configuration of the last is_valid / collisions call [rad]."""
        return np.array(self._last_q, dtype=np.float64)

    def checked_pairs(self) -> list[tuple[str, str]]:
        """Owner-name pairs of every geometry pair checked (with repeats; for tests)."""
        return list(self._owner_pairs)


class Overlap:
    """Does a part at a pose overlap the obstacles or other parts? (coal, with penetration)

    A static question, asked before anything moves: an initial pose, a placement on the
    table, a goal pose. The parts are given by their convex pieces; geometries are built
    once per part object.
    """

    def __init__(self, obstacles: list[tuple[np.ndarray, np.ndarray]]) -> None:
        self.static = [(coal.Box(*map(float, size)), np.asarray(pose)) for size, pose in obstacles]
        self._geoms: dict[int, tuple[list, list]] = {}  # id -> (geometries, the pieces kept alive)
        self._req = coal.CollisionRequest()
        self._req.enable_contact = True  # coal 3.0.3 misses overlaps without contacts

    def geoms(self, pieces: list[Piece]) -> list[coal.ConvexBase]:
        """coal geometries of a part's pieces, built once per pieces list."""
        k = id(pieces)
        if k not in self._geoms:
            self._geoms[k] = ([piece_convex(v, f) for v, f in pieces], pieces)
        return self._geoms[k][0]

    def depth(self, ga, Ta: np.ndarray, gb, Tb: np.ndarray) -> float:
        """Penetration depth [m] of two geometries at world poses Ta, Tb (0 if apart)."""
        res = coal.CollisionResult()
        ta = coal.Transform3s(Ta[:3, :3], Ta[:3, 3])
        tb = coal.Transform3s(Tb[:3, :3], Tb[:3, 3])
        if not coal.collide(ga, ta, gb, tb, self._req, res):
            return 0.0
        # coal's sign convention for the depth changed between releases: use |depth|.
        # A collision reported without contacts counts as deep (refused).
        return max((abs(c.penetration_depth) for c in res.getContacts()), default=1.0)

    def hits(
        self,
        pieces: list[Piece],
        pose: np.ndarray,
        others: list[tuple[str, list[Piece], np.ndarray]],
        tol_depth: float,
    ) -> str | None:
        """Why a part (its ``pieces``) at world ``pose`` overlaps something deeper than
        ``tol_depth`` [m]: an obstacle, or one of ``others`` = [(name, pieces, pose)]."""
        for ga in self.geoms(pieces):
            for i, (gb, Tb) in enumerate(self.static):
                if self.depth(ga, pose, gb, Tb) > tol_depth:
                    return f"overlaps obstacle {i}"
            for name, opieces, To in others:
                for gb in self.geoms(opieces):
                    if self.depth(ga, pose, gb, To) > tol_depth:
                        return f"overlaps part {name}"
        return None
