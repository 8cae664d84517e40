"""Batched collision checks: a compiled sphere first pass, then coal for the rest.

`BatchChecker(world).first_invalid(Q, finger, margin)` answers for a batch of arm
configurations Q (B, 7) what checking them one at a time with `World.is_valid` would,
in order: the index of the first colliding one, or None; `all_valid` the same for any
order (an OMPL motion's), `valid` for one configuration (an OMPL state). It is exact: a
configuration is called free without coal only when every checked pair of the world is
clear in a conservative model of it by more than the pair's coal threshold, colliding
without coal only when an inner sphere of a link (inside its hull) is deeper in a box
than the pair's threshold by BATCH_HIT_EPS, and every other configuration goes to
`World.is_valid`.

The conservative model, per world object:

- robot links and the gripper: their spheres (planner/world/spheres.py), which contain
  the convex hulls coal checks, and their inner spheres, which the hulls contain; moved
  by the full model's kinematics (planner/world/batch_fk.py, and sphere_pass.c's);
- parts (held or not) and their meshes: each convex piece (or mesh) by the bounding
  sphere of its box (coal's ``aabb_center``, ``aabb_radius``);
- the table and the obstacles: their boxes, exactly (point-box distance);
- the table plane (the held part's): its half-space, exactly.

A pair collides in coal when its signed distance is below its threshold,
``margin - contact_tol`` ("env" pairs) or ``-contact_tol`` (collision.py's module doc);
BVH mesh pairs use ``max(margin - contact_tol, 0)``. The first pass calls a pair clear
when the spheres' gap exceeds ``max(threshold, 0) + BATCH_EPS``: the geometry lies inside
the spheres, so its distance is at least the gap. Two levels: each object's bounding
sphere first, then its spheres for the pairs the first level did not clear. A pair
whose two objects move together (the held part and the hand, the base link and a part
on the table) has one distance whatever the arm does: coal measures it once per world
state. A robot link against a box is never a mesh pair, so a proven collision there
is `World.is_valid`'s False.

The pass runs in C (sphere_pass.c, built by setup.py; `clear_numpy` is the same
clearance test in numpy, used where the extension is not built): `_sphere_pass.scan`
goes through a batch in the order asked up to the first configuration it cannot prove
free, coal checks that one, the scan resumes after it, so a colliding motion costs a
few states, not its whole batch.
"""

from __future__ import annotations

import coal
import numpy as np

from graspdb.tolerances import BATCH_EPS, BATCH_HIT_EPS, BATCH_MIN
from planner.world.batch_fk import TreeFK
from planner.world.spheres import robot_inner_spheres, robot_spheres

try:  # the compiled pass (setup.py); without it the numpy pass gives the same answers
    from planner.world import _sphere_pass
except ImportError:  # a source tree where `python setup.py build_ext --inplace` was not run
    _sphere_pass = None

_SPH, _BOX, _PLANE = 0, 1, 2
_FAMILIES = (_SPH, _BOX, _PLANE)  # the compiled pass's order
_KIND = {"F": 0, "R": 1, "P": 2}  # joint kinds, as sphere_pass.c numbers them
_STATES_KEPT = 8  # first-pass states kept per world, by its parts and their placements
_UNBUILT = object()  # `_compiled`: this world state has no first-pass state yet (not built)


class _State:
    """The first pass's arrays for one world state (its objects, pairs and placements).

    prefix None: the robot, table, plane and obstacles only (the world's first objects,
    which never change) and the pairs among them; else that prefix's state extended by
    the parts and their pairs (`BatchChecker` keeps the prefix: a search attaches,
    detaches and moves parts all the time)."""

    def __init__(self, world, prefix: _State | None = None) -> None:
        objs = world._objs
        n_static = len(world._static)
        if prefix is None:
            spheres = robot_spheres(world.robot)
            inner = robot_inner_spheres(world.robot)
            lists = dict(sj=[], sc=[], sr=[], shape=[], oj=[], oc=[], orad=[], first=[])
            lists.update(boxes=[], planes=[], const=[], ij=[], ic=[], ir=[], ispan=[], hit=[])
            span, arrays, supported = range(n_static), None, True
        else:
            spheres, inner = {}, {}
            lists = {k: list(v) for k, v in prefix._lists.items()}
            span, arrays, supported = range(n_static, len(objs)), prefix.fam, prefix.supported
        L = lists
        for oi in span:
            o = objs[oi]
            P = o.placement
            Rp, tp = np.asarray(P.rotation), np.asarray(P.translation)
            g = o.geometry
            if o.kind in ("table", "obstacle") and o.joint == 0 and isinstance(g, coal.Box):
                L["boxes"].append((Rp, tp, np.asarray(g.halfSide, dtype=np.float64)))
                L["shape"].append((_BOX, len(L["boxes"]) - 1))
                continue
            if o.kind == "plane" and isinstance(g, coal.Halfspace):
                n = Rp @ np.asarray(g.n, dtype=np.float64)
                L["planes"].append((n, float(g.d) + float(n @ tp)))
                L["shape"].append((_PLANE, len(L["planes"]) - 1))
                continue
            ic, ir = inner.get(o.name, (np.zeros((0, 3)), np.zeros(0)))
            L["ispan"].append((len(L["ir"]), len(L["ir"]) + len(ir)))
            L["ij"] += [o.joint] * len(ir)
            L["ic"] += list(ic @ Rp.T + tp)
            L["ir"] += list(ir)
            if o.kind == "robot":
                c, r = spheres[o.name]
            else:  # a part's piece or mesh: the sphere around its box
                g.computeLocalAABB()
                c = np.asarray(g.aabb_center, dtype=np.float64).reshape(1, 3)
                r = np.array([float(g.aabb_radius)])
            c = c @ Rp.T + tp
            mid = (c.min(axis=0) + c.max(axis=0)) / 2.0
            L["shape"].append((_SPH, len(L["oj"])))
            L["first"].append(len(L["sr"]))
            L["oj"].append(o.joint)
            L["oc"].append(mid)
            L["orad"].append(float((np.linalg.norm(c - mid, axis=1) + r).max()))
            L["sj"] += [o.joint] * len(r)
            L["sc"] += list(c)
            L["sr"] += list(r)
        self._lists = lists
        first = [*L["first"], len(L["sr"])]
        shape = L["shape"]
        # entries: level 1 (object a, other b, env flag), level 2 (sphere a, other b, level-1 id)
        fam = {k: ([], []) for k in (_SPH, _BOX, _PLANE)}
        objpair = {k: [] for k in fam}  # each level-1 entry's world objects (i, j), i < j
        base1 = {k: 0 if arrays is None else len(arrays[k][0]) for k in fam}
        env_pair = world._env_pair
        for k, cp in enumerate(world._gmodel.collisionPairs):
            i, j = int(cp.first), int(cp.second)
            if (max(i, j) >= n_static) == (prefix is None):
                continue  # the prefix's pairs, or the parts'
            (ki, ai), (kj, aj) = shape[i], shape[j]
            if ki != _SPH:
                (ki, ai, i), (kj, aj, j) = (kj, aj, j), (ki, ai, i)
            if ki != _SPH:
                supported = False  # no sphere side: no first pass for this world
                continue
            oi, oj_ = objs[i], objs[j]
            if oi.joint == oj_.joint:  # boxes and planes are on joint 0 (fixed)
                L["const"].append((_distance(oi, oj_), bool(env_pair[k])))
                continue
            lvl1, lvl2 = fam[kj]
            e1 = base1[kj] + len(lvl1)
            lvl1.append((ai, aj, bool(env_pair[k])))
            objpair[kj].append((min(i, j), max(i, j)))
            if kj == _BOX:  # inner spheres in the box: the pair collides (see `limits`)
                L["hit"] += [(t, aj, int(env_pair[k])) for t in range(*L["ispan"][ai])]
            for s in range(first[ai], first[ai + 1]):
                if kj == _SPH:
                    lvl2 += [(s, t, e1) for t in range(first[aj], first[aj + 1])]
                else:
                    lvl2.append((s, aj, e1))
        self.supported = supported
        self.fam = {
            k: (np.array(v1, dtype=int).reshape(-1, 3), np.array(v2, dtype=int).reshape(-1, 3))
            for k, (v1, v2) in fam.items()
        }
        if arrays is not None:
            self.fam = {
                k: tuple(np.concatenate([a, b]) for a, b in zip(arrays[k], v, strict=True))
                for k, v in self.fam.items()
            }
        sj, sc, sr = L["sj"], L["sc"], L["sr"]
        self.s_joint, self.s_c, self.s_r = np.array(sj, int), np.array(sc), np.array(sr)
        self.s_c = self.s_c.reshape(-1, 3)
        self.o_joint, self.o_c = np.array(L["oj"], int), np.array(L["oc"]).reshape(-1, 3)
        self.o_r = np.array(L["orad"])
        self.o_at, self.s_at = _at(self.o_joint, self.o_c), _at(self.s_joint, self.s_c)
        boxes, planes = L["boxes"], L["planes"]
        self.box_R = np.array([b[0] for b in boxes]).reshape(-1, 3, 3)
        self.box_t = np.array([b[1] for b in boxes]).reshape(-1, 3)
        self.box_h = np.array([b[2] for b in boxes]).reshape(-1, 3)
        self.pl_n = np.array([p[0] for p in planes]).reshape(-1, 3)
        self.pl_d = np.array([p[1] for p in planes]).reshape(-1)
        # level-2 entries of each level-1 entry: l2[start[e1] : start[e1] + count[e1]]
        self.span = {}
        for k, (l1, l2) in self.fam.items():
            count = np.bincount(l2[:, 2], minlength=len(l1)) if len(l2) else np.zeros(len(l1), int)
            self.span[k] = (np.cumsum(count) - count, count)
        self.const = np.array(L["const"], dtype=np.float64).reshape(-1, 2)
        self.i_joint, self.i_r = np.array(L["ij"], int), np.array(L["ir"], dtype=np.float64)
        self.i_c = np.array(L["ic"], dtype=np.float64).reshape(-1, 3)
        self.hit = np.array(L["hit"], dtype=int).reshape(-1, 3)  # (inner sphere, box, env)
        self._limits: dict[float, dict] = {}
        self._packed: tuple[np.ndarray, np.ndarray] | None = None
        self._objpair = {k: list(v) for k, v in objpair.items()}
        if prefix is not None:
            self._objpair = {k: prefix._objpair[k] + objpair[k] for k in fam}
        self._pair_index: np.ndarray | None = None
        # level-1 entries at or past this number are plane pairs (the compiled numbering)
        self.n1_plane = len(self.fam[_SPH][0]) + len(self.fam[_BOX][0])

    def pair_index(self, world) -> np.ndarray:
        """(n1,) int64: the world's coal pair index of each level-1 entry, in the compiled
        pass's numbering (families in order). The world's pairs are ordered by its
        objects, the same for the same parts and held part: made once."""
        if self._pair_index is None:
            at = {
                (int(cp.first), int(cp.second)): k
                for k, cp in enumerate(world._gmodel.collisionPairs)
            }
            self._pair_index = np.array(
                [at[ij] for k in _FAMILIES for ij in self._objpair[k]], dtype=np.int64
            )
        return self._pair_index

    def packed(self, fk: TreeFK, robot) -> tuple[np.ndarray, np.ndarray]:
        """(ints int64, reals float64): the kinematic chain, the spheres, the boxes and
        planes and the pair entries, in sphere_pass.c's layout (its header comment)."""
        if self._packed is None:
            J = fk.J
            fams = [self.fam[k] for k in _FAMILIES]
            head = [J, len(fk.iq), robot.n, len(robot.finger_idx_q), len(self.o_r)]
            head += [len(self.s_r), len(self.box_h), len(self.pl_d)]
            head += [len(l1) for l1, _ in fams] + [len(l2) for _, l2 in fams]
            head += [len(self.i_r), len(self.hit)]
            ints = [head, fk.parent, [_KIND[k] for k in fk.kind], [max(i, 0) for i in fk.iq]]
            ints += [robot.arm_idx_q, robot.finger_idx_q, self.o_joint, self.s_joint]
            for k, (l1, l2) in zip(_FAMILIES, fams, strict=True):
                start, count = self.span[k]
                ints += [l1[:, :2].ravel(), start, count, l2[:, :2].ravel()]
            ints += [self.i_joint, self.hit[:, :2].ravel()]
            reals = [fk.M0[:, :3, :].ravel(), fk.axis.ravel(), robot.finger_mult]
            reals += [robot.finger_offset, self.o_c.ravel(), self.s_c.ravel()]
            reals += [self.box_R.ravel(), self.box_t.ravel(), self.box_h.ravel()]
            reals += [self.pl_n.ravel(), self.pl_d.ravel(), self.i_c.ravel()]
            self._packed = (
                np.concatenate([np.asarray(v, dtype=np.int64).ravel() for v in ints]),
                np.concatenate([np.asarray(v, dtype=np.float64).ravel() for v in reals]),
            )
        return self._packed

    def limits(self, margin: float, tol: float) -> dict:
        """Per family: the level-1 and level-2 clearance limits [m] at this margin."""
        lim = self._limits.get(margin)
        if lim is None:
            lim = {}
            for k, (l1, l2) in self.fam.items():
                thr1 = BATCH_EPS + np.maximum(margin * l1[:, 2] - tol, 0.0)
                r1 = self.o_r[l1[:, 0]] + (self.o_r[l1[:, 1]] if k == _SPH else 0.0)
                r2 = self.s_r[l2[:, 0]] + (self.s_r[l2[:, 1]] if k == _SPH else 0.0)
                lim[k] = (r1 + thr1, r2 + thr1[l2[:, 2]] if len(l2) else np.zeros(0))
            c = self.const
            lim["const"] = bool(
                (c[:, 0] > BATCH_EPS + np.maximum(margin * c[:, 1] - tol, 0.0)).all()
            )
            # an inner sphere whose centre is closer to (deeper in) a box than its radius
            # plus the pair's threshold (coal's: margin - tol, or -tol) minus BATCH_HIT_EPS
            h = self.hit
            lim["hit"] = self.i_r[h[:, 0]] + margin * h[:, 2] - tol - BATCH_HIT_EPS
            lim["packed"] = np.concatenate([*(v for k in _FAMILIES for v in lim[k]), lim["hit"]])
            self._limits[margin] = lim
        return lim


def _centres(H: np.ndarray, runs: list, c1: np.ndarray) -> tuple[np.ndarray, ...]:
    """x, y, z (B, n) each: base-frame centres [m] of n points, from the joint frames H
    (B, J, 3, 4); c1 (4, n) the points in their joints' frames (homogeneous), runs
    [(start, end, joint)] the consecutive points on one joint: a product per run."""
    B = len(H)
    out = np.empty((3, B, c1.shape[1]))
    for a, b, j in runs:
        out[:, :, a:b] = (H[:, j].reshape(-1, 4) @ c1[:, a:b]).reshape(B, 3, b - a).swapaxes(0, 1)
    return out[0], out[1], out[2]


def _ok(kind: int, st: _State, Pa: tuple, Pb: tuple | None, b: np.ndarray, lim: np.ndarray):
    """(...,) bool: spheres at Pa = (x, y, z) (...,) [m] clear of their other side by more
    than lim (...,) [m]: spheres at Pb (x, y, z), or box / plane b (...,)."""
    x, y, z = Pa
    if kind == _SPH:
        dx, dy, dz = x - Pb[0], y - Pb[1], z - Pb[2]
        return dx * dx + dy * dy + dz * dz > lim * lim
    if kind == _BOX:  # the centre in the box frame, its distance outside the box
        t, R, h = st.box_t[b], st.box_R[b], st.box_h[b]
        x, y, z = x - t[..., 0], y - t[..., 1], z - t[..., 2]
        out = 0.0
        for k in range(3):
            u = np.abs(x * R[..., 0, k] + y * R[..., 1, k] + z * R[..., 2, k]) - h[..., k]
            u = np.maximum(u, 0.0)
            out = out + u * u
        return out > lim * lim
    n = st.pl_n[b]
    return x * n[..., 0] + y * n[..., 1] + z * n[..., 2] - st.pl_d[b] > lim


def _at(joint: np.ndarray, c: np.ndarray) -> tuple[list, np.ndarray]:
    """`_centres`'s (runs, c1 (4, n)) of points c (n, 3) in the frames of `joint` (n,)."""
    cut = [0, *(np.flatnonzero(np.diff(joint)) + 1).tolist(), len(joint)]
    runs = [(a, b, int(joint[a])) for a, b in zip(cut[:-1], cut[1:], strict=True) if b > a]
    return runs, np.vstack([c.reshape(-1, 3).T, np.ones(len(c))])


def _distance(a, b) -> float:
    """coal's distance [m] between two world objects at their placements (same frame)."""
    ta = coal.Transform3s(np.asarray(a.placement.rotation), np.asarray(a.placement.translation))
    tb = coal.Transform3s(np.asarray(b.placement.rotation), np.asarray(b.placement.translation))
    res = coal.DistanceResult()
    return float(coal.distance(a.geometry, ta, b.geometry, tb, coal.DistanceRequest(), res))


class BatchChecker:
    """Batched, exact `World.is_valid` over many configurations of one world.

    world : planner.world.collision.World (not imported here: the World makes its
        checker from this module)
    """

    def __init__(self, world) -> None:
        self.world = world
        self.fk = TreeFK(world.model)
        self.fk.shared(world.robot.finger_idx_q)  # one finger value a batch
        self._state: _State | None = None
        self._prefix: _State | None = None  # robot, table, obstacles: built once
        self._states: dict[tuple, tuple] = {}  # the last few part states (see _current)
        self._version = -1
        self.stats = dict(configs=0, cleared=0, hit=0, exact=0, declined=0)
        self._packed_version = -1  # the compiled pass's buffers, per margin (`_compiled`)
        self._packed: dict[float, tuple | None] = {}
        self._out = np.zeros(1, dtype=np.uint8)
        self._entries = np.zeros(0, dtype=np.int64)  # `_exact`'s unproven pairs (grown)

    def _current(self, build: bool = True) -> _State | None:
        """The first pass's state of the world as it is; None if it is not kept and not
        `build` (making one costs milliseconds: worth it for a batch, not one check)."""
        w = self.world
        if self._state is None or self._version != w.version:
            if self._prefix is None:
                if not build:
                    return None
                self._prefix = _State(w)
            # a search returns to the same parts at the same placements again and again
            parts = w._objs[len(w._static) :]
            key = (
                w.held,
                tuple(
                    (o.name, o.kind, o.joint, id(o.geometry), o.placement.homogeneous.tobytes())
                    for o in parts
                ),
            )
            kept = self._states.get(key)
            if kept is None:
                if not build:
                    return None
                if len(self._states) >= _STATES_KEPT:
                    self._states.pop(next(iter(self._states)))
                # the geometries are kept with it: their ids in the key cannot be reused
                kept = (_State(w, self._prefix), [o.geometry for o in parts])
                self._states[key] = kept
            self._state = kept[0]
            self._version = w.version
        return self._state

    def clear(self, Q: np.ndarray, finger: float, margin: float) -> np.ndarray:
        """(B,) bool: configurations Q (B, 7) [rad] the sphere pass proves free at `margin`
        [m] (False: not proven, coal decides). The compiled pass (sphere_pass.c) when
        built, else `clear_numpy`: the same answers."""
        if _sphere_pass is None:
            return self.clear_numpy(Q, finger, margin)
        st = self._current()
        Q = np.ascontiguousarray(Q, dtype=np.float64).reshape(-1, self.world.robot.n)
        B = len(Q)
        lim = st.limits(float(margin), self.world.contact_tol)
        if not st.supported or not lim["const"]:
            self.stats["declined"] += B  # a pair the spheres cannot clear at any q
            return np.zeros(B, dtype=bool)
        ints, reals = st.packed(self.fk, self.world.robot)
        code = np.empty(B, dtype=np.uint8)  # 1 proven free, 2 proven colliding, 0 neither
        _sphere_pass.clear(ints, reals, lim["packed"], Q, float(finger), code)
        return code == 1

    def clear_numpy(self, Q: np.ndarray, finger: float, margin: float) -> np.ndarray:
        """`clear` in numpy: the reference of the compiled pass (tests/test_batch_check.py)
        and the pass where it is not built."""
        st = self._current()
        Q = np.asarray(Q, dtype=np.float64).reshape(-1, self.world.robot.n)
        B = len(Q)
        lim = st.limits(float(margin), self.world.contact_tol)
        if not st.supported or not lim["const"]:
            self.stats["declined"] += B  # a pair the spheres cannot clear at any q
            return np.zeros(B, dtype=bool)
        r = self.world.robot
        X = np.empty((B, self.world.model.nq))
        X[:, r.arm_idx_q] = Q
        X[:, r.finger_idx_q] = r.finger_mult * finger + r.finger_offset
        H = self.fk(X)
        OC = _centres(H, *st.o_at)
        ok = np.ones(B, dtype=bool)
        SC = None
        S = len(st.s_r)
        for k, (l1, l2) in st.fam.items():
            if not len(l1):
                continue
            lim1, lim2 = lim[k]
            a, b = l1[:, 0], l1[:, 1]
            Pa = tuple(c[:, a] for c in OC)
            Pb = tuple(c[:, b] for c in OC) if k == _SPH else None
            rows, e1 = np.nonzero(~_ok(k, st, Pa, Pb, b, lim1))  # level 1 fails (B, E1)
            if not len(rows):
                continue
            if SC is None:
                SC = tuple(c.ravel() for c in _centres(H, *st.s_at))
            # level 2, only where level 1 failed: every sphere entry of each (row, e1)
            start, count = st.span[k]
            cnt = count[e1]
            rb = np.repeat(rows, cnt)
            e2 = np.arange(len(rb)) + np.repeat(start[e1] - (np.cumsum(cnt) - cnt), cnt)
            ia, b2 = rb * S + l2[e2, 0], l2[e2, 1]
            Pa = tuple(c[ia] for c in SC)
            Pb = tuple(c[rb * S + b2] for c in SC) if k == _SPH else None
            ok[rb[~_ok(k, st, Pa, Pb, b2, lim2[e2])]] = False
        return ok

    def _compiled(self, margin: float, build: bool = True) -> tuple | None:
        """(ints, reals, lims) of the compiled pass at `margin` [m] for the world as it
        is, or None: not built, a pair the spheres cannot clear at any q, or (not
        `build`) a world state the pass has not met yet."""
        w = self.world
        if _sphere_pass is None:
            return None
        if self._packed_version != w.version:
            self._packed_version, self._packed = w.version, {}
        out = self._packed.get(margin, False)
        if out is _UNBUILT and not build:
            return None
        if out is False or out is _UNBUILT:
            st = self._current(build)
            if st is None:  # not kept: a later batch may still build it
                self._packed[margin] = _UNBUILT  # (asked again until the world changes)
                return None
            lim = st.limits(float(margin), w.contact_tol)
            out = (*st.packed(self.fk, w.robot), lim["packed"])
            n1 = sum(len(st.fam[k][0]) for k in _FAMILIES)
            if len(self._entries) < n1:
                self._entries = np.zeros(n1, dtype=np.int64)
            out = out if st.supported and lim["const"] else None
            self._packed[margin] = out
        return out

    def valid(self, q: np.ndarray, finger: float, margin: float, build: bool = True) -> bool:
        """`World.exact_valid(q, finger, margin)` for one configuration q (7,) [rad] (C
        contiguous float64): the compiled sphere pass first, coal where it proves
        nothing (`World.is_valid` of a batched world). Per call overhead kept small: OMPL
        calls it for every state it samples. Not `build`: coal alone in a world state
        the pass has not met (`World.is_valid`'s single checks)."""
        w = self.world
        c = self._compiled(margin, build)
        self.stats["configs"] += 1
        if c is not None:
            _sphere_pass.clear(c[0], c[1], c[2], q, finger, self._out)
            code = self._out[0]
            if code:  # 1: proven free, 2: proven colliding
                self.stats["cleared" if code == 1 else "hit"] += 1
                w._last_q = q.copy()  # as is_valid leaves it (World.detach's default)
                return bool(code == 1)  # a Python bool: OMPL refuses numpy's
            self.stats["exact"] += 1
            return self._exact(c, q, finger, margin)
        self.stats["exact"] += 1
        return w.exact_valid(q, finger, margin)

    def _exact(self, c: tuple, q: np.ndarray, finger: float, margin: float) -> bool:
        """`World.exact_valid` of a configuration q (7,) the compiled pass `c` did not
        prove: coal on the pairs it did not prove clear only (`World.pairs_valid`), the
        others being clear by more than their threshold. Plane pairs (the held part and
        the table's half-space) go to the broadphase check: it has its own rule there
        (its infinite box), which these answers must stay."""
        n = _sphere_pass.unproven(c[0], c[1], c[2], q, finger, self._entries)
        st = self._state
        if n < 0 or st is None:  # not met: the scan proves such a q before
            return self.world.exact_valid(q, finger, margin)
        e = self._entries[:n]
        if n and e[-1] >= st.n1_plane:  # entries come in the families' order
            return self.world.exact_valid(q, finger, margin)
        return self.world.pairs_valid(q, finger, margin, st.pair_index(self.world)[e].tolist())

    def _first_bad(self, Q: np.ndarray, finger: float, m, order: np.ndarray) -> int | None:
        """The first position p of `order` (int64 indices into Q (B, 7) [rad]) whose
        configuration is invalid at its margin m [m] (a float, or (B,) one per row), or
        None. Lazily: the compiled pass scans in order up to a configuration it cannot
        prove free, coal checks that one, the scan goes on after it (one margin); else
        a mask of the whole batch (several margins, or no compiled pass)."""
        w = self.world
        if isinstance(m, float):
            one = m
        else:
            one = float(m[0]) if len(m) and (m == m[0]).all() else None
        c = None if one is None else self._compiled(one)
        if c is not None:
            p, n = 0, len(order)
            while True:
                p0, (p, hit) = p, _sphere_pass.scan(c[0], c[1], c[2], Q, finger, order, p)
                self.stats["configs"] += p - p0 + (p < n)
                self.stats["cleared"] += p - p0
                if p >= n:
                    return None
                if hit:  # an inner sphere deep in a box: coal would say so too
                    self.stats["hit"] += 1
                    w._last_q = Q[order[p]].copy()
                    return p
                self.stats["exact"] += 1
                if not self._exact(c, Q[order[p]], finger, one):
                    return p
                p += 1
        m = np.broadcast_to(np.asarray(m, dtype=np.float64), (len(Q),))
        free = self._free(Q, finger, m)
        for p, b in enumerate(order):
            if not free[b]:
                self.stats["exact"] += 1
                if not w.exact_valid(Q[b], finger, float(m[b])):
                    return p
        return None

    def _free(self, Q: np.ndarray, finger: float, m: np.ndarray) -> np.ndarray:
        """(B,) bool: rows of Q (B, 7) the sphere pass proves free at their margins m (B,)."""
        B = len(Q)
        self.stats["configs"] += B
        free = np.zeros(B, dtype=bool)
        if _sphere_pass is not None or B >= BATCH_MIN:  # BATCH_MIN: numpy's overhead
            for mv in sorted(set(m.tolist())):  # not np.unique: it loads numpy.ma
                rows = m == mv
                free[rows] = self.clear(Q[rows], finger, float(mv))
        self.stats["cleared"] += int(free.sum())
        return free

    def first_invalid(
        self, Q: np.ndarray, finger: float, margin: float | np.ndarray | None = None
    ) -> int | None:
        """Index of the first configuration of Q (B, 7) [rad] that `World.is_valid` would
        refuse at `margin` [m] (a scalar, or (B,) one per configuration; None: the
        world's), or None if all are free. Leaves ``world.last_q`` as checking them in
        order would."""
        w = self.world
        Q = np.ascontiguousarray(Q, dtype=np.float64).reshape(-1, w.robot.n)
        B = len(Q)
        m = w.margin if margin is None else margin
        m = float(m) if np.ndim(m) == 0 else np.broadcast_to(np.asarray(m, float), (B,))
        bad = self._first_bad(Q, finger, m, np.arange(B, dtype=np.int64))
        if bad is None:
            w._last_q = Q[-1].copy()
        return bad

    def all_valid(self, Q: np.ndarray, finger: float, m, order) -> bool:
        """True if every configuration of Q (B, 7) [rad] is valid at its margin m [m] (a
        float, or (B,) one per row), checked in `order` (indices into Q, each once: a
        motion's colliding state is found sooner in OMPL's order than in sequence)."""
        Q = np.ascontiguousarray(Q, dtype=np.float64)
        return self._first_bad(Q, finger, m, np.asarray(order, dtype=np.int64)) is None


def checker_of(world) -> BatchChecker:
    """The world's batched checker (made on first use, kept by the world)."""
    if world._batch is None:
        world._batch = BatchChecker(world)
    return world._batch
