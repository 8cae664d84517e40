"""Reading a linkage gripper (:class:`graspdb.grippers.linkage.LinkageGripper`) from a URDF.

Every link below the hand link is the hand: the links welded to it are the palm, the
links a joint moves are fingers, each with its collision hull and its chain of joints
from the hand frame. The joints that ``<mimic>`` the driving joint (directly or through
another mimic joint) follow it as ``mult * q + offset``; any other moving joint below the
hand is refused. The pads are the rectangles between the two straight long edges of
the named fingertips' flat inner faces. The chains are checked against pinocchio's
forward kinematics of the whole robot (``mimic=True``) before the record is returned.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from graspdb.errors import BuildError
from graspdb.grippers.linkage import _KINDS, FIXED, FingerLink, LinkageGripper, Pad
from graspdb.grippers.urdf import collision_meshes, hull_vertices, origin_matrix, parse_urdf

_FACE_TOL = 1e-6  # [m] mesh vertices this close to the extreme plane are on the face
_KIN_TOL = 1e-9  # [m] the chains must agree with pinocchio this well


def linkage_from_urdf(
    urdf_path: str | os.PathLike,
    *,
    name: str,
    hand_link: str,
    finger_joint: str,
    closing_axis,
    pads,
    share_dir: str | os.PathLike,
) -> LinkageGripper:
    """Build a :class:`LinkageGripper` from a URDF.

    hand_link : the hand frame (the robot's ee link); every link below it is the hand.
    finger_joint : the driving joint; the joints that ``<mimic>`` it (directly or through
        another mimic joint) move with it, and every other joint below the hand link
        must be fixed. closing_axis : (3,) the closing axis in the hand frame.
    pads : the two fingertip links whose flat inner faces are the pads.
    The chains are checked against pinocchio's kinematics. BuildError on anything else.
    """
    urdf_path, share = Path(urdf_path), Path(share_dir)
    root = parse_urdf(urdf_path)
    links = {e.get("name"): e for e in root.findall("link")}
    joints = {e.get("name"): e for e in root.findall("joint")}
    if hand_link not in links or finger_joint not in joints:
        raise BuildError(f"URDF {urdf_path} has no link {hand_link!r} or joint {finger_joint!r}")
    drive = _mimic_closure(joints, finger_joint)
    lim = joints[finger_joint].find("limit")
    if lim is None or lim.get("lower") is None or lim.get("upper") is None:
        raise BuildError(f"{finger_joint!r} has no position limits")
    palm, moving = [], []
    for link, path in _subtree(joints, hand_link):
        steps = []
        for j in path:
            kind = _KINDS.get(joints[j].get("type"))
            if kind is None or (kind != FIXED and j not in drive):
                raise BuildError(
                    f"joint {j!r} moves part of the hand but is neither fixed nor driven by "
                    f"{finger_joint!r} (directly or through <mimic>)"
                )
            ax = joints[j].find("axis")
            a = np.array([float(v) for v in (ax.get("xyz") if ax is not None else "1 0 0").split()])
            m, o = drive.get(j, (0.0, 0.0))
            steps.append(
                (origin_matrix(joints[j].find("origin")), kind, a / np.linalg.norm(a), m, o)
            )
        meshes = collision_meshes(links[link], share, urdf_path.parent)
        if not any(s[1] != FIXED for s in steps):
            T = np.eye(4)
            for A, *_ in steps:
                T = T @ A
            palm += [hull_vertices(v) @ T[:3, :3].T + T[:3, 3] for v in meshes]
            continue
        for i, v in enumerate(meshes):
            arrays = [np.array([s[k] for s in steps]) for k in range(5)]
            moving.append(FingerLink(link if i == 0 else f"{link}#{i}", hull_vertices(v), *arrays))
    if not palm or not moving:
        raise BuildError(f"{hand_link!r}: the hand needs fixed and moving collision geometry")
    lo, hi = float(lim.get("lower")), float(lim.get("upper"))
    closing = np.asarray(closing_axis, dtype=np.float64)
    closing = closing / np.linalg.norm(closing)
    names = [k.name for k in moving]
    if len(pads) != 2 or any(p not in names for p in pads):
        raise BuildError(f"pads must be two finger links with collision meshes (of {names})")
    idx = [names.index(p) for p in pads]
    made = [_pad(moving, i, idx[1 - n], closing, (lo + hi) / 2) for n, i in enumerate(idx)]
    made.sort(key=lambda p: -p[1])  # the pad pushing along +closing first
    g = LinkageGripper(
        name,
        hand_link,
        finger_joint,
        lo,
        hi,
        closing,
        tuple(palm),
        tuple(moving),
        tuple(p for p, _ in made),
    )
    _check_with_pinocchio(g, urdf_path, hand_link)
    return g


def _mimic_closure(joints: dict, driving: str) -> dict[str, tuple[float, float]]:
    """Joint name -> (mult, offset): its value is ``mult * q + offset`` of the driving q."""
    drive = {driving: (1.0, 0.0)}
    grown = True
    while grown:
        grown = False
        for name, j in joints.items():
            mim = j.find("mimic")
            if name in drive or mim is None or mim.get("joint") not in drive:
                continue
            m0, o0 = drive[mim.get("joint")]
            m, o = float(mim.get("multiplier", 1.0)), float(mim.get("offset", 0.0))
            drive[name] = (m * m0, m * o0 + o)
            grown = True
    return drive


def _subtree(joints: dict, top: str) -> list[tuple[str, list[str]]]:
    """[(link, joint names from ``top`` down to it)] for every link below ``top``."""
    out, frontier = [], [(top, [])]
    while frontier:
        link, path = frontier.pop(0)
        out.append((link, path))
        for name, j in joints.items():
            if j.find("parent").get("link") == link:
                frontier.append((j.find("child").get("link"), [*path, name]))
    return out


def _pad(links, k: int, other: int, closing: np.ndarray, q_mid: float) -> tuple[Pad, float]:
    """The pad on link k's flat face towards link ``other``, and its normal . closing."""
    Tk, To = links[k].poses([q_mid])[0], links[other].poses([q_mid])[0]
    ck = Tk[:3, :3] @ links[k].vertices.mean(axis=0) + Tk[:3, 3]
    co = To[:3, :3] @ links[other].vertices.mean(axis=0) + To[:3, 3]
    inward = closing * np.sign((co - ck) @ closing)  # hand frame
    d = Tk[:3, :3].T @ inward  # link frame
    axis = int(np.argmax(np.abs(d)))
    if abs(abs(d[axis]) - 1.0) > 1e-6:
        raise BuildError(f"pad {links[k].name!r}: its face is not across one of its link's axes")
    sign = float(np.sign(d[axis]))
    V = links[k].vertices
    h = sign * V[:, axis]
    face = V[h >= h.max() - _FACE_TOL]
    u, w = [a for a in range(3) if a != axis]
    best = None
    for a, b in ((u, w), (w, u)):  # the rectangle between the face's two long straight edges
        lo_e, hi_e = face[:, a].min(), face[:, a].max()
        e0 = face[np.abs(face[:, a] - lo_e) <= _FACE_TOL, b]
        e1 = face[np.abs(face[:, a] - hi_e) <= _FACE_TOL, b]
        b0, b1 = max(e0.min(), e1.min()), min(e0.max(), e1.max())
        area = (hi_e - lo_e) * (b1 - b0)
        if b1 > b0 and (best is None or area > best[0]):
            best = (area, {a: (lo_e, hi_e), b: (b0, b1)})
    if best is None:
        raise BuildError(f"pad {links[k].name!r}: no rectangle on its flat face")
    ext = best[1]
    center = np.zeros(3)
    center[axis] = sign * h.max()
    for a in (u, w):
        center[a] = sum(ext[a]) / 2.0
    half = np.array([(ext[a][1] - ext[a][0]) / 2.0 for a in (u, w)])
    return Pad(k, center, axis, sign, half), float(inward @ closing)


def _check_with_pinocchio(g: LinkageGripper, urdf_path: Path, hand_link: str) -> None:
    """The record's chains against pinocchio (mimic joints on) at a few joint values."""
    # heavy: pinocchio only for the one cross-check when a linkage gripper is read
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(urdf_path), mimic=True)
    data = model.createData()
    jid = model.getJointId(g.joint)
    if jid >= model.njoints:
        raise BuildError(f"pinocchio does not see the joint {g.joint!r}")
    qs = np.linspace(g.lower, g.upper, 7)
    mine = g.link_poses(qs)
    for n, v in enumerate(qs):
        x = pin.neutral(model)
        x[model.idx_qs[jid]] = v
        pin.forwardKinematics(model, data, x)
        pin.updateFramePlacements(model, data)
        H = data.oMf[model.getFrameId(hand_link)].homogeneous
        for i, k in enumerate(g.links):
            L = data.oMf[model.getFrameId(k.name.split("#")[0])].homogeneous
            err = np.abs(np.linalg.solve(H, L) - mine[n, i]).max()
            if err > _KIN_TOL:
                raise BuildError(
                    f"gripper {g.name!r}: link {k.name!r} at {g.joint} = {v:.3f} is "
                    f"{err:.2e} from pinocchio's pose (mimic joints misread?)"
                )
