"""Mesh repair: graspdb.parts.repair against trimesh's repair and pymeshfix, on real broken meshes.

    python -m bench.bench_repair [--repeat 3]

For each mesh (robosuite's broken object meshes and three synthetic defects) and
each method: whether the result is closed and consistently wound, the two-sided
Hausdorff distance to the input surface (``graspdb.parts.repair.measure``, the same
measure for every method), the volume and the median time. pymeshfix (AGPL-3.0,
so not a dependency of this BSD-3 project) is measured only if it is importable.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import trimesh

from graspdb.errors import MeshError
from graspdb.parts.mesh_ops import weld
from graspdb.parts.repair import measure, repair_mesh

ROOT = Path(__file__).resolve().parents[1]
THIRD = ROOT / "assets" / "thirdparty" / "robosuite"


def _cases() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    out = {}
    for name in ("cereal", "milk", "bottle", "can"):
        m = trimesh.load(THIRD / f"{name}.stl", force="mesh", process=False)
        out[f"robosuite/{name}"] = (np.asarray(m.vertices, float), np.asarray(m.faces))
    box = trimesh.creation.box([0.04, 0.03, 0.02])
    top = box.triangles_center[:, 2] > 0.0099
    out["box, top face removed"] = (np.asarray(box.vertices), np.asarray(box.faces[~top]))
    a, b = trimesh.creation.box([0.04] * 3), trimesh.creation.box([0.04] * 3)
    b.apply_translation([0.02, 0.01, 0.005])
    two = trimesh.util.concatenate([a, b])
    out["two overlapping boxes"] = (np.asarray(two.vertices), np.asarray(two.faces))
    fine = trimesh.creation.box([0.1] * 3).subdivide_to_size(0.007)
    out["fine box, one triangle removed"] = (np.asarray(fine.vertices), np.asarray(fine.faces[1:]))
    return out


def graspdb_repair(v, f):
    rv, rf, _, _ = repair_mesh(v, f, max_distance=np.inf, soup=True)
    return rv, rf


def trimesh_repair(v, f):
    """What graspdb did before: merge, fill_holes (triangles and quads only), fix_winding."""
    m = trimesh.Trimesh(v, f, process=True, validate=True)
    m.merge_vertices()
    trimesh.repair.fill_holes(m)
    trimesh.repair.fix_winding(m)
    trimesh.repair.fix_inversion(m)
    return np.asarray(m.vertices), np.asarray(m.faces)


def pymeshfix_repair(v, f):
    import pymeshfix

    mv, mf = weld(np.asarray(v, float), np.asarray(f, np.int64), 0.0)[:2]
    return pymeshfix.clean_from_arrays(mv, mf)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    methods = {"graspdb": graspdb_repair, "trimesh": trimesh_repair}
    try:
        import pymeshfix  # noqa: F401

        methods["pymeshfix"] = pymeshfix_repair
    except ImportError:
        print("(pymeshfix not installed: not compared)")
    print(f"{'mesh':32s} {'method':10s} closed  Hausdorff mm  volume cm^3  seconds")
    for case, (v, f) in _cases().items():
        mv, mf, _ = weld(v, np.asarray(f, np.int64), 0.0)
        for label, fn in methods.items():
            times = []
            try:
                for _ in range(args.repeat):
                    t = time.perf_counter()
                    rv, rf = fn(v, f)
                    times.append(time.perf_counter() - t)
            except MeshError as exc:
                print(f"{case:32s} {label:10s} refused: {exc}")
                continue
            rv, rf = np.asarray(rv, float), np.asarray(rf, np.int64)
            m = trimesh.Trimesh(rv, rf, process=False)
            closed = bool(len(rf)) and m.is_watertight and m.is_winding_consistent
            if closed:
                rep = measure(mv[mf], rv, rf, ("compared",))
                hd, vol = f"{rep.hausdorff * 1e3:12.3f}", f"{m.volume * 1e6:11.2f}"
            else:
                hd, vol = f"{'-':>12s}", f"{'-':>11s}"
            print(
                f"{case:32s} {label:10s} {'yes' if closed else 'NO ':6s} {hd}  {vol}  "
                f"{statistics.median(times):7.3f}"
            )


if __name__ == "__main__":
    main()
