"""Which of a part's grasps survive its insertion into a placed base: the hand (open,
closed and as held) against the table and the base, at the retracted and assembled poses
and along the straight path between them. Poses are (4, 4) in the table frame [m]."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull

from graspdb import tolerances as tol
from graspdb.grippers.gripper import Gripper
from graspdb.grippers.hand import HandCollision, hand_min_z, open_finger
from graspdb.transforms import Piece, transform_points


def placed_pieces(pieces: Sequence[Piece], T: np.ndarray) -> list[Piece]:
    return [
        (transform_points(np.asarray(v, dtype=np.float64), T), np.asarray(f)) for v, f in pieces
    ]


def _swept(pieces: Sequence[Piece], shift: np.ndarray) -> list[Piece]:
    """Each convex piece swept by the translation ``shift (3,)``: hull of both ends."""
    out = []
    for v, _ in pieces:
        pts = np.vstack([v, v + shift])
        hull = ConvexHull(pts)
        out.append((pts[hull.vertices], _reindex(hull)))
    return out


def _reindex(hull: ConvexHull) -> np.ndarray:
    remap = np.full(len(hull.points), -1, dtype=np.int64)
    remap[hull.vertices] = np.arange(len(hull.vertices))
    return remap[hull.simplices].astype(np.int64)


@dataclass
class AtBase:
    """The other part's grasps at its assembled pose on one placed base."""

    H_ass: np.ndarray  # (g, 4, 4) hand poses in the table frame
    ok: np.ndarray  # (g,) bool: table and open hand clear there
    placed: list[Piece]  # the base's pieces in the table frame
    hc: HandCollision


class GraspCheck:
    """Which of the other part's grasps stay valid along an insertion: the hand open
    and as held clears the table, the open hand clears the base at the retracted and
    assembled poses, and the closed hand clears it along the whole path."""

    def __init__(self, g, gripper: Gripper, params) -> None:
        """g : the part's grasps (hand_in_part (g, 4, 4), width (g,), clearance (g,));
        params : AssemblyParams (table_clearance [m])."""
        self.gripper, self.params = gripper, params
        self.H_part = np.asarray(g.hand_in_part, dtype=np.float64).reshape(-1, 4, 4)
        width = np.asarray(g.width, dtype=np.float64)
        self.f_open = open_finger(width, gripper, np.asarray(g.clearance, dtype=np.float64))
        self.f_closed = width / 2.0 + tol.GRASP_CLOSED_EPS  # touching the other part: short
        self.f_held = width / 2.0  # the hand above the table: as it is

    def _above_table(self, H: np.ndarray) -> np.ndarray:
        z = self.params.table_clearance
        return (hand_min_z(self.gripper, H, self.f_open) >= z) & (
            hand_min_z(self.gripper, H, self.f_held) >= z
        )

    def at_assembled(self, assembled: np.ndarray, placed: list[Piece]) -> AtBase:
        """Stage 1, independent of the direction: table and open hand at the assembled
        pose (assembled (4, 4): the other part in the table frame)."""
        H_ass = assembled @ self.H_part
        ok = self._above_table(H_ass)
        hc = HandCollision(self.gripper, placed)
        k = np.flatnonzero(ok)
        ok[k[hc.collides(H_ass[k], self.f_open[k])]] = False
        return AtBase(H_ass, ok, placed, hc)

    def along(self, at: AtBase, d: np.ndarray, r: float) -> np.ndarray:
        """Indices (int64) of the grasps valid for the insertion along d (3,) from r [m]
        away."""
        H_ret = at.H_ass.copy()
        H_ret[:, :3, 3] += r * d
        ok = at.ok & self._above_table(H_ret)
        k = np.flatnonzero(ok)
        ok[k[at.hc.collides(H_ret[k], self.f_open[k])]] = False
        # closed hand along the whole path: base pieces swept back by -r d
        k = np.flatnonzero(ok)
        if len(k):
            swept = HandCollision(self.gripper, _swept(at.placed, -r * d))
            ok[k[swept.collides(at.H_ass[k], self.f_closed[k])]] = False
        return np.flatnonzero(ok).astype(np.int64)
