"""The repair's mesh operations one at a time, on hand-made meshes (the whole repair is
tests/test_repair.py)."""

import numpy as np
import pytest
import trimesh

from graspdb.parts.mesh_ops import (
    boundary_loops,
    crossing_faces,
    edge_counts,
    fill_holes,
    fix_winding,
    is_closed,
    signed_volume,
    split_sheets,
    weld,
)


def _box():
    m = trimesh.creation.box((0.1, 0.2, 0.3))
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def test_a_box_is_closed_with_its_volume():
    v, f = _box()
    assert is_closed(f) and (edge_counts(f) == 2).all()
    assert signed_volume(v, f) == pytest.approx(0.1 * 0.2 * 0.3, rel=1e-12)
    assert signed_volume(v, f[:, ::-1]) == pytest.approx(-0.006, rel=1e-12)


def test_weld_merges_within_the_radius_only():
    v, f = _box()
    soup_v = v[f].reshape(-1, 3)  # every face its own corners, as in STL
    soup_f = np.arange(len(soup_v)).reshape(-1, 3)
    soup_v = soup_v + np.random.default_rng(0).uniform(-1e-7, 1e-7, soup_v.shape)
    assert not is_closed(soup_f)
    v2, f2, n = weld(soup_v, soup_f, 1e-6)
    assert len(v2) == 8 and n == len(soup_v) - 8 and is_closed(f2)
    v3, _, n3 = weld(soup_v, soup_f, 0.0)  # exact only: the jitter keeps them apart
    assert n3 == 0 and len(v3) == len(soup_v)


def test_a_missing_face_is_one_loop_and_filling_it_restores_the_volume():
    v, f = _box()
    top = np.flatnonzero(v[f][:, :, 2].min(axis=1) > 0.1)  # the two faces of the top
    f_open = np.delete(f, top, axis=0)
    loops = boundary_loops(f_open)
    assert len(loops) == 1 and len(loops[0]) == 4
    v2, f2, filled = fill_holes(v, f_open)
    assert filled == [4] and is_closed(f2)
    assert signed_volume(v2, f2) == pytest.approx(0.006, rel=1e-9)


def test_inconsistent_winding_is_made_consistent():
    v, f = _box()
    bad = f.copy()
    bad[[0, 5]] = bad[[0, 5]][:, ::-1]
    assert not is_closed(bad)
    fixed, _ = fix_winding(v, bad)
    assert is_closed(fixed) and abs(signed_volume(v, fixed)) == pytest.approx(0.006)


def test_two_boxes_sharing_an_edge_are_two_sheets_and_crossing_ones_are_found():
    v, f = _box()
    v2 = v + [0.1, 0.2, 0.0]  # touches the first box along one vertical edge
    vv = np.vstack([v, v2])
    ff = np.vstack([f, f + len(v)])
    vv, ff, _ = weld(vv, ff, 1e-9)
    assert (edge_counts(ff) > 2).any()
    assert len(split_sheets(ff)) == 2
    assert len(crossing_faces(*_box())) == 0
    v3 = v + [0.05, 0.07, 0.09]  # overlapping: faces of one pass through the other
    assert len(crossing_faces(np.vstack([v, v3]), np.vstack([f, f + len(v)]))) > 0
