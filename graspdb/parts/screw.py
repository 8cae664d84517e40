"""Screw joints (format 2, ../shared/formats/README.md "Screw joints"): a threaded part's
helix into the assembly, read from a task's ``screw`` key and validated as the format says.

A part carrying ``screw = {axis, point, pitch, turns, hand, depth}`` reaches its
assembled pose along the helix

    H(s) = T(point) . Trans(axis . pitch . s) . Rot(axis, sigma . 2 pi . s) . T(-point),

s in [0, turns], sigma = +1 right-handed, -1 left-handed, all in the part's mesh frame:
s = 0 is seated, s = turns the thread's start (first engagement). Backing a right-hand
thread out turns it anticlockwise seen from where it backs out to (positive about
``axis``). Its world pose on the helix at s is ``home @ H(s)`` with ``home`` the part's
assembled pose in the world (F . assembled).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from graspdb import tolerances as tol
from graspdb.errors import TaskError, choices

SCREW_KEYS = ("axis", "point", "pitch", "turns", "hand", "depth")


class Hand(StrEnum):
    """A thread's handedness; ``sign`` is sigma of the helix."""

    RIGHT = "right"
    LEFT = "left"

    @property
    def sign(self) -> float:
        return 1.0 if self is Hand.RIGHT else -1.0


@dataclass(frozen=True)
class Screw:
    """A threaded part's helix in its mesh frame.

    axis : (3,) unit, the direction in which the part backs out;  point : (3,) [m] a point
    on the axis;  pitch [m / turn] > 0;  turns > 0;  hand;  depth [m] >= 0: how deep the
    part may overlap other parts while on its helix.
    """

    axis: np.ndarray
    point: np.ndarray
    pitch: float
    turns: float
    hand: Hand = Hand.RIGHT
    depth: float = tol.SCREW_DEPTH

    @property
    def length(self) -> float:
        """[m] the helix's travel along the axis, s = 0 .. turns."""
        return self.pitch * self.turns

    @property
    def angle(self) -> float:
        """[rad] the helix's total rotation, s = 0 .. turns (unsigned)."""
        return 2.0 * math.pi * self.turns

    def at(self, s) -> np.ndarray:
        """H(s) : (n, 4, 4) for s : (n,) (or a scalar) [turns], mesh frame."""
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        a = self.axis
        K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        th = self.hand.sign * 2.0 * math.pi * s
        H = np.tile(np.eye(4), (len(s), 1, 1))
        H[:, :3, :3] += np.sin(th)[:, None, None] * K + (1.0 - np.cos(th))[:, None, None] * (K @ K)
        H[:, :3, 3] = self.point + (s * self.pitch)[:, None] * a - H[:, :3, :3] @ self.point
        return H

    def param(self, G: np.ndarray) -> np.ndarray:
        """s : (n,) of relative poses G (n, 4, 4) = home^-1 . P: the offset along the axis
        over the pitch (the format's definition)."""
        G = np.asarray(G, dtype=np.float64).reshape(-1, 4, 4)
        return G[:, :3, 3] @ self.axis / self.pitch

    def on(
        self, G: np.ndarray, pos_tol: float = tol.SCREW_POS_TOL, ang_tol: float = tol.SCREW_ANG_TOL
    ) -> np.ndarray:
        """bool (n,): which relative poses G (n, 4, 4) (home^-1 . world pose) are on the
        helix: within pos_tol [m] and ang_tol [rad] of H(s) at their own s, s in [0, turns]
        within pos_tol along the axis. check-plan's rule with its tolerances as defaults."""
        G = np.asarray(G, dtype=np.float64).reshape(-1, 4, 4)
        s = self.param(G)
        H = self.at(s)
        dp = np.linalg.norm(G[:, :3, 3] - H[:, :3, 3], axis=1)
        c = (np.einsum("nij,nij->n", G[:, :3, :3], H[:, :3, :3]) - 1.0) / 2.0
        slack = pos_tol / self.pitch
        return (
            (dp <= pos_tol) & (c >= math.cos(ang_tol)) & (s >= -slack) & (s <= self.turns + slack)
        )

    def to_dict(self) -> dict:
        """The format's table (axis normalised), for keys and storage."""
        return dict(
            axis=[float(v) for v in self.axis],
            point=[float(v) for v in self.point],
            pitch=float(self.pitch),
            turns=float(self.turns),
            hand=str(self.hand),
            depth=float(self.depth),
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> Screw:
        return cls(
            np.asarray(d["axis"], dtype=np.float64),
            np.asarray(d["point"], dtype=np.float64),
            float(d["pitch"]),
            float(d["turns"]),
            Hand(d["hand"]),
            float(d["depth"]),
        )

    @classmethod
    def from_json(cls, text: str) -> Screw:
        return cls.from_dict(json.loads(text))


def _number(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise TaskError(f"{where}: expected a finite number, got {v!r}")
    try:  # TOML and JSON integers are unbounded
        f = float(v)
    except OverflowError:
        f = math.inf
    if not math.isfinite(f):
        raise TaskError(f"{where}: {str(v)[:24]} is not a finite number")
    return f


def _vector(v, where: str) -> np.ndarray:
    if not isinstance(v, list | tuple) or len(v) != 3:
        raise TaskError(f"{where}: expected a list of 3 numbers, got {str(v)[:80]}")
    return np.array([_number(x, where) for x in v])


def parse_screw(spec, where: str) -> Screw:
    """A part's ``screw`` table -> Screw, or a one-line TaskError naming the key and value.

    The format's rules: axis not zero (normalised here), point optional ([0, 0, 0]),
    pitch > 0, turns > 0, hand 'right' (default) or 'left', depth >= 0 (default
    SCREW_DEPTH); no other keys."""
    if not isinstance(spec, dict):
        raise TaskError(f"{where}: expected a table {{axis, pitch, turns[, point, hand, depth]}}")
    extra = sorted(set(spec) - set(SCREW_KEYS))
    if extra:
        raise TaskError(f"{where}: unknown key {extra[0]!r}; a screw has {choices(SCREW_KEYS)}")
    for key in ("axis", "pitch", "turns"):
        if key not in spec:
            raise TaskError(f"{where}.{key} is missing")
    axis = _vector(spec["axis"], f"{where}.axis")
    norm = float(np.linalg.norm(axis))
    if norm < tol.SCREW_AXIS_MIN_NORM:
        raise TaskError(f"{where}.axis has zero length")
    point = _vector(spec.get("point", [0.0, 0.0, 0.0]), f"{where}.point")
    pitch = _number(spec["pitch"], f"{where}.pitch")
    turns = _number(spec["turns"], f"{where}.turns")
    depth = _number(spec.get("depth", tol.SCREW_DEPTH), f"{where}.depth")
    for key, v, ok, want in (
        ("pitch", pitch, pitch > 0, "> 0"),
        ("turns", turns, turns > 0, "> 0"),
        ("depth", depth, depth >= 0, ">= 0"),
    ):
        if not ok:
            raise TaskError(f"{where}.{key} is {v:g}, expected {want}")
    hand = spec.get("hand", "right")
    if hand not in tuple(Hand):
        raise TaskError(f"{where}.hand is {hand!r}, expected {choices(tuple(Hand))}")
    return Screw(axis / norm, point, pitch, turns, Hand(hand), depth)
