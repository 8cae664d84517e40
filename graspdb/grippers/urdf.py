"""Reading robot and gripper descriptions: installed packages, URDF elements, meshes.

Shared by the gripper records (:mod:`graspdb.grippers.parallel`, :mod:`graspdb.grippers.linkage`);
the
planner reads its robots through pinocchio, not through this module.
"""

from __future__ import annotations

import os
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from graspdb.errors import BuildError, NotFoundError
from graspdb.transforms import rpy_matrix


def package_share(package: str, share: str = "cmeel.prefix/share") -> Path:
    """The folder ``share`` inside the installed PyPI distribution ``package``.

    Robot and gripper descriptions name the package that ships their URDF (for the
    Panda: example-robot-data); ``package://`` mesh URIs resolve against this folder.
    Raises NotFoundError with the install command when the package is missing.
    """
    root = _installed_at(package)
    if root is None:  # not a plain .dist-info on sys.path: ask importlib.metadata
        from importlib.metadata import PackageNotFoundError, distribution

        try:
            root = Path(str(distribution(package).locate_file("")))
        except PackageNotFoundError:
            root = None
    path = None if root is None else root / share
    if path is None or not path.is_dir():
        raise NotFoundError(
            f"the package {package!r} (with {share}/) is not installed: pip install {package}"
        )
    return path


def _installed_at(package: str) -> Path | None:
    """The sys.path folder holding the distribution's ``NAME-VERSION.dist-info`` (where
    ``importlib.metadata`` would find it), or None. Looked up without importing
    importlib.metadata (email, zipfile, csv: 25-35 ms of a 0.4 s ``graspdb plan``)."""
    prefix = re.sub(r"[-_.]+", "_", package).lower() + "-"
    for entry in sys.path:
        try:
            with os.scandir(entry or ".") as it:
                if any(
                    e.name.lower().startswith(prefix) and e.name.endswith(".dist-info") for e in it
                ):
                    return Path(entry or ".")
        except OSError:  # a zip, a path hook, a missing folder
            continue
    return None


def robot_share_dir() -> Path:
    """The cmeel ``share/`` folder of example-robot-data (the Panda's files)."""
    return package_share("example-robot-data")


def parse_urdf(path: Path) -> ET.Element:
    """The URDF's root element; BuildError when it cannot be read."""
    try:
        return ET.parse(path).getroot()
    except (OSError, ET.ParseError) as e:
        raise BuildError(f"cannot read URDF {path}: {e}") from e


def resolve(uri: str, share: Path, urdf_dir: Path) -> Path:
    """A mesh URI (``package://``, ``file://`` or a path) as a file path."""
    if uri.startswith("package://"):
        return share / uri[len("package://") :]
    p = Path(uri[len("file://") :] if uri.startswith("file://") else uri)
    return p if p.is_absolute() else urdf_dir / p


def origin(el) -> tuple[np.ndarray, np.ndarray]:
    """(xyz (3,), rpy (3,)) of an ``<origin>`` element (zeros when absent)."""
    if el is None:
        return np.zeros(3), np.zeros(3)
    xyz = np.array([float(v) for v in el.get("xyz", "0 0 0").split()])
    rpy = np.array([float(v) for v in el.get("rpy", "0 0 0").split()])
    return xyz, rpy


def origin_matrix(el) -> np.ndarray:
    """(4, 4) pose of an ``<origin>`` element."""
    xyz, rpy = origin(el)
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(rpy)
    T[:3, 3] = xyz
    return T


def collision_meshes(link: ET.Element, share: Path, urdf_dir: Path) -> list[np.ndarray]:
    """Vertices (k, 3) [m] of each collision mesh of a link, in the link frame (scale and
    origin applied). Empty meshes are skipped; a collision that is not a mesh raises."""
    # trimesh-heavy: only when a gripper is read from its URDF, never on the online path
    import trimesh

    out = []
    for c in link.findall("collision"):
        mesh_el = c.find("geometry").find("mesh")
        if mesh_el is None:
            raise BuildError(f"{link.get('name')!r}: only mesh collision geometry is supported")
        m = trimesh.load(resolve(mesh_el.get("filename"), share, urdf_dir), force="mesh")
        v = np.asarray(m.vertices, dtype=np.float64)
        if not len(v):
            continue
        scale = np.array([float(s) for s in mesh_el.get("scale", "1 1 1").split()])
        T = origin_matrix(c.find("origin"))
        out.append((v * scale) @ T[:3, :3].T + T[:3, 3])
    return out


def hull_vertices(points: np.ndarray) -> np.ndarray:
    """Vertices (k, 3) of the convex hull of ``points (n, 3)``, in qhull's order."""
    # trimesh-heavy: only when a gripper is read from its URDF, never on the online path
    import trimesh

    return np.asarray(trimesh.convex.convex_hull(points).vertices, dtype=np.float64)
