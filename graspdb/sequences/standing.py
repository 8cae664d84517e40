"""Does a sub-assembly stand on the table, in a stance, under gravity?

A sub-assembly stands when

- every part rests on what is under it (the table and the other parts of the
  sub-assembly): moved down it meets them within ``DROP - SUPPORT_MIN_DEPTH`` (so that
  the plan checker's ``support`` rule holds), and its centre of mass lies over its
  support polygon by at least REST_MARGIN (:func:`graspdb.offers.gravity.rest`: no part falls
  or tips);
- and the whole sub-assembly does not tip over: its centre of mass (uniform density)
  lies over its footprint on the table (the convex hull of the points of its parts within
  REST_TOL of the table top) by at least REST_MARGIN.

A part's rest depends only on which parts are under it, so each answer is cached by
(stance, part, the parts of the sub-assembly that can be under it). Reasons are
templates in which ``{i}`` names part i (see :func:`fill`).

The drop test is :func:`graspdb.offers.gravity.drop_distances`, the two-part builder's: a
point must go *into* a support to meet it (an interval of positive length along its
vertical line), so a point on a support's underside or side (a block hanging under a
box's floor, lying against a wall) is not held by it.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from graspdb import tolerances as tol
from graspdb.geometry.support import hull2d, polygon_margin
from graspdb.offers.gravity import Rest, drop_distances, surface_points
from graspdb.sequences.removal import SeqPart
from graspdb.transforms import Piece, transform_points


def _equations(pieces: Sequence[Piece], pose: np.ndarray, lo, hi) -> list[np.ndarray]:
    """Hull equations of the pieces at ``pose`` whose xy box meets [lo, hi]."""
    # scipy-heavy: only for the build's standing checks; the online path loads no scipy
    from scipy.spatial import ConvexHull, QhullError

    out = []
    for v, _ in pieces:
        W = transform_points(np.asarray(v, np.float64), pose)
        if (W[:, :2].max(axis=0) >= lo).all() and (W[:, :2].min(axis=0) <= hi).all():
            try:
                out.append(ConvexHull(W).equations)
            except QhullError:
                continue
    return out


def rest(vertices, com, pose, supports, samples) -> Rest:
    """How a part at ``pose`` rests on the table (z = 0) and ``supports`` = [(pieces,
    pose)]: as :func:`graspdb.offers.gravity.rest`, with the drop test of this module."""
    P = transform_points(np.vstack([vertices, samples]).astype(np.float64), pose)
    lo, hi = P[:, :2].min(axis=0), P[:, :2].max(axis=0)
    eqs = [e for pieces, T in supports for e in _equations(pieces, T, lo, hi)]
    t = drop_distances(P, eqs, 0.0)
    g0 = float(t.min())
    if not np.isfinite(g0):
        return Rest(np.inf, -np.inf, np.zeros((0, 2)))
    touching = P[t <= g0 + tol.SUPPORT_CONTACT_BAND]
    poly = hull2d(touching[:, :2])
    c = pose[:3, :3] @ np.asarray(com, np.float64) + pose[:3, 3]
    return Rest(g0, polygon_margin(poly, c[:2]), poly)


def fill(template: str, names: Sequence[str]) -> str:
    """A reason template with every ``{i}`` replaced by ``names[i]`` (no eval, no format:
    part names may hold braces)."""
    return re.sub(r"\{(\d+)\}", lambda m: str(names[int(m.group(1))]), template)


def members(mask: int) -> list[int]:
    """The part indices of a sub-assembly given as a bit mask (bit i: part i)."""
    return [i for i in range(mask.bit_length()) if mask >> i & 1]


def listing(idx: Sequence[int]) -> str:
    """A template naming the parts ``idx``: '{0}, {2} and {3}'."""
    names = [f"{{{i}}}" for i in idx]
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _where(margin: float) -> str:
    """Where a centre of mass is with respect to a support polygon, in words."""
    if not np.isfinite(margin):
        return "has no support polygon"
    if margin < 0:
        return f"is {-margin * 1e3:.1f} mm outside its support polygon"
    return f"is only {margin * 1e3:.1f} mm inside its support polygon"


class Standing:
    """Gravity checks of the sub-assemblies of one assembly (module doc).

    parts : the parts;  poses : their (4, 4) poses in the assembly frame
    """

    def __init__(self, parts: Sequence[SeqPart], poses: Sequence[np.ndarray]):
        self.parts, self.poses = list(parts), list(poses)
        self.samples = [
            surface_points(p.record.vertices, p.record.faces, seed=0) for p in self.parts
        ]
        self._rest: dict[tuple, Rest] = {}
        self._stands: dict[tuple[int, int], str | None] = {}
        self._boxes: dict[int, tuple[np.ndarray, np.ndarray, list[np.ndarray]]] = {}
        self.rest_calls = 0  # statistics

    def _stance(self, sidx: int, frame: np.ndarray):
        """Per stance: each part's vertices and world box in the table frame."""
        if sidx not in self._boxes:
            V = [
                transform_points(np.asarray(p.record.vertices, np.float64), frame @ T)
                for p, T in zip(self.parts, self.poses, strict=True)
            ]
            lo = np.array([v.min(axis=0) for v in V])
            hi = np.array([v.max(axis=0) for v in V])
            self._boxes[sidx] = (lo, hi, V)
        return self._boxes[sidx]

    def low(self, sidx: int, frame: np.ndarray, i: int) -> float:
        """[m] part i's lowest point above the table top in the stance."""
        return float(self._stance(sidx, frame)[0][i, 2])

    def _under(self, sidx: int, frame: np.ndarray, i: int, S: Sequence[int]) -> tuple[int, ...]:
        """The parts of S (i excepted) that can be under part i: their boxes overlap its
        box in xy and start below its top."""
        lo, hi, _ = self._stance(sidx, frame)
        return tuple(
            j
            for j in S
            if j != i
            and (lo[j, :2] <= hi[i, :2]).all()
            and (lo[i, :2] <= hi[j, :2]).all()
            and lo[j, 2] < hi[i, 2]
        )

    def rest_of(self, sidx: int, frame: np.ndarray, i: int, S: Sequence[int]) -> Rest:
        """How part i rests on the table and the other parts of S in the stance."""
        under = self._under(sidx, frame, i, S)
        key = (sidx, i, under)
        if key not in self._rest:
            p = self.parts[i]
            supports = [(self.parts[j].pieces, frame @ self.poses[j]) for j in under]
            self._rest[key] = rest(
                p.record.vertices, p.record.com, frame @ self.poses[i], supports, self.samples[i]
            )
            self.rest_calls += 1
        return self._rest[key]

    def rests_on(self, sidx: int, frame: np.ndarray, mask: int) -> list[list[int]]:
        """Per part of the sub-assembly (in index order): what it rests on, the parts
        (their indices) and the table (-1) that its lowest points meet first."""
        S = members(mask)
        out = []
        for i in S:
            p = self.parts[i]
            X = frame @ self.poses[i]
            P = transform_points(np.vstack([p.record.vertices, self.samples[i]]), X)
            lo, hi = P[:, :2].min(axis=0), P[:, :2].max(axis=0)
            drops = {-1: float(drop_distances(P, [], 0.0).min())}
            for j in self._under(sidx, frame, i, S):
                eqs = _equations(self.parts[j].pieces, frame @ self.poses[j], lo, hi)
                drops[j] = float(drop_distances(P, eqs, None).min()) if eqs else np.inf
            g0 = min(drops.values())
            near = g0 + tol.SUPPORT_CONTACT_BAND
            out.append(sorted(j for j, d in drops.items() if d <= near and np.isfinite(d)))
        return out

    def stands(self, sidx: int, frame: np.ndarray, mask: int) -> str | None:
        """None if the sub-assembly ``mask`` stands in the stance, else why not (a
        template; module doc)."""
        key = (sidx, mask)
        if key in self._stands:
            return self._stands[key]
        S = members(mask)
        why = None
        for i in S:
            why = self._why(i, self.rest_of(sidx, frame, i, S), self._under(sidx, frame, i, S))
            if why:
                break
        if why is None:
            why = self._tips(sidx, frame, S)
        self._stands[key] = why
        return why

    @staticmethod
    def _why(i: int, r: Rest, under: Sequence[int]) -> str | None:
        """Why part i does not rest (a template), or None."""
        if not r.supported:
            what = (
                "neither the table" + "".join(f" nor {{{j}}}" for j in under)
                if under
                else "nothing"
            )
            fall = (
                "nothing is under it"
                if not np.isfinite(r.drop)
                else f"it would drop {r.drop * 1e3:.1f} mm" + ("" if under else " onto the table")
            )
            return (
                f"{{{i}}} would fall: moved {tol.DROP * 1e3:.0f} mm down it meets {what} ({fall})"
            )
        if r.margin < tol.REST_MARGIN:
            on = ", ".join([f"{{{j}}}" for j in under] + ["the table"])
            return (
                f"{{{i}}} would tip: its centre of mass {_where(r.margin)} on what is under it "
                f"({on}; needs {tol.REST_MARGIN * 1e3:.0f} mm)"
            )
        return None

    def _tips(self, sidx: int, frame: np.ndarray, S: Sequence[int]) -> str | None:
        _, _, V = self._stance(sidx, frame)
        foot = np.vstack([V[i][V[i][:, 2] <= tol.REST_TOL] for i in S])
        w = np.array([self.parts[i].record.volume for i in S])
        c = np.array(
            [(frame @ self.poses[i])[:3, :3] @ self.parts[i].record.com for i in S]
        ) + np.array([(frame @ self.poses[i])[:3, 3] for i in S])
        com = (w[:, None] * c).sum(axis=0) / w.sum()
        margin = polygon_margin(hull2d(foot[:, :2]), com[:2]) if len(foot) else -np.inf
        if margin >= tol.REST_MARGIN:
            return None
        where = _where(margin).replace("support polygon", "footprint on the table")
        return (
            f"{listing(S)} together would tip over: their centre of mass {where} (needs "
            f"{tol.REST_MARGIN * 1e3:.0f} mm)"
        )
