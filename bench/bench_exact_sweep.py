"""The insertion sweep of a CAD pair on its meshes (graspdb/geometry/exact_sweep.py) against the
pieces' sweep (graspdb/geometry/sweep.py), on the 10k-triangle plug and socket of
``bench.cad_pair``.

    python -m bench.bench_exact_sweep [--segments 240] [--clearance 0.1] [--directions 64]

The exact pieces of both parts are computed (the pieces' path, what such a pair gets
today); the mesh path is what a pair whose pieces bulge past CAD_CONTACT_TOL (coacd's)
gets instead, forced here on the same meshes. Prints each path's wall and CPU seconds
for both base choices (the standard candidate directions), the poses the mesh path
evaluated and whether the two agree on the valid directions. Nothing asserts times.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bench.cad_pair import plug, socket
from graspdb.geometry import exact_sweep
from graspdb.geometry.decompose import decompose
from graspdb.geometry.sweep import candidate_directions, evaluate_directions
from graspdb.pairs.pairparams import AssemblyParams


def _timed(fn, *args):
    w, c = time.perf_counter(), time.process_time()
    out = fn(*args)
    return out, time.perf_counter() - w, time.process_time() - c


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--segments", type=int, default=240)
    ap.add_argument("--clearance", type=float, default=0.1, help="[mm]")
    ap.add_argument("--directions", type=int, default=64, help="Fibonacci points (+6 axes)")
    args = ap.parse_args(argv)
    s = socket(clearance=args.clearance, segments=args.segments)
    p = plug(clearance=args.clearance, segments=args.segments)
    print(f"socket {len(s.faces)} triangles, plug {len(p.faces)}; {args.clearance} mm clearance")
    (ds, dp), w, c = _timed(lambda: (decompose(s), decompose(p)))
    print(f"exact pieces: {len(ds.pieces)} + {len(dp.pieces)} ({w:.1f} s wall, {c:.1f} s CPU)")
    params = AssemblyParams(n_directions=args.directions)
    D = candidate_directions(params.n_directions, None)
    rel = np.eye(4)
    a, b = (s.vertices, s.faces), (p.vertices, p.faces)
    for label, base, other, T in (("A", ds, dp, rel), ("B", dp, ds, np.linalg.inv(rel))):
        (vp, rp), wp, cp = _timed(evaluate_directions, base.pieces, other.pieces, T, D, params)
        Da = D if label == "A" else -(D @ rel[:3, :3].T)  # as pair_directions sweeps it
        ls, wm, cm = _timed(
            exact_sweep.line_sweep, a, b, rel, Da, params.contact_tol, params.clear_gap
        )
        vm, rm = exact_sweep.pair_directions(a, b, rel, D, params, base=label)  # memoised
        print(
            f"base {label}: pieces {wp:.2f} s wall ({cp:.2f} CPU), {int(vp.sum())} valid; "
            f"meshes {wm:.2f} s wall ({cm:.2f} CPU), {int(vm.sum())} valid, "
            f"{ls.samples} poses, {ls.uncertified} uncertified; same valid set: "
            f"{bool((vp == vm).all())}; retract of the first valid: pieces "
            f"{np.round(rp[vp][:1], 4)}, meshes {np.round(rm[vm][:1], 4)}"
        )


if __name__ == "__main__":
    main()
