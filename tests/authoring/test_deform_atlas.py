"""The motion-aware atlas's budget rules (uv/deform_atlas.py) and the bake's second layout
(bake._atlas_need): small constructed inputs, no bake."""
import numpy as np

from facelib_bake.bake import ERROR_BOUND, RELAYOUT_GROW, _atlas_need, _bound_excess
from facelib_bake.mesh.load import FaceMesh
from facelib_bake.uv import deform_atlas as da


def _res(rel_max, rel_rms, per_vertex):
    return {"err": {"rel_max": rel_max, "rel_rms": rel_rms}, "rel_vertex": np.asarray(per_vertex, np.float32)}


def test_second_layout_grows_only_the_charts_of_the_worst_vertices():
    vm_d = np.array([4, 2, 0, 2])                     # deforming atlas vertex -> render vertex (a seam copy of 2)
    fine = [_res(0.02, 0.002, [0.0, 0.01, 0.02, 0.0]), None]
    assert _atlas_need(fine, vm_d, 5, ERROR_BOUND) is None and _bound_excess(fine, ERROR_BOUND) == 0.0
    # a map over the rel max bound: its vertices over half the bound; a map over the RMS bound:
    # its vertices over 3x the RMS bound (the iris's pupil ring); the rest stay
    over = [_res(0.30, 0.004, [0.0, 0.30, 0.10, 0.0]), _res(0.05, 0.012, [0.04, 0.0, 0.0, 0.02])]
    need = _atlas_need(over, vm_d, 5, ERROR_BOUND)
    assert need.tolist() == [1.0, 1.0, RELAYOUT_GROW, 1.0, RELAYOUT_GROW]
    barely = [_res(0.26, 0.004, [0.0] * 4)] + [_res(0.02, 0.002, [0.0] * 4)] * 2
    assert _bound_excess(over, ERROR_BOUND) > _bound_excess(barely, ERROR_BOUND) > 0


def test_growth_shrinks_alike_to_fit_the_budget():
    area, grow = np.array([1.0, 3.0]), np.array([2.0, 1.5])
    assert da._within_budget(area, grow, 100.0) == 1.0
    t = da._within_budget(area, grow, 1.0)
    assert 0.0 < t < 1.0 and abs((area * (grow ** (2 * t) - 1)).sum() - 1.0) < 1e-6
    # two square charts of 4 and 1 units; the second asks for 2x (3 units more), the budget gives 10% of 5
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    tri = np.array([[0, 1, 2], [0, 2, 3]])
    charts = [(np.arange(4), tri, sq * 2.0), (np.arange(4), tri, sq.copy())]
    assert da._grow_pieces(charts, [(1, slice(None), 1.0, 2.0)], 0.1) == 1
    assert abs(np.abs(da._uv_area(charts[1][2], tri)).sum() - 1.5) < 1e-6
    assert np.abs(da._uv_area(charts[0][2], tri)).sum() == 4.0


def _sphere_cap(n=12):
    """A curved patch (a quarter sphere): its normals turn by ~90° across it."""
    t = np.linspace(0.0, 0.5 * np.pi, n)
    a, b = np.meshgrid(t, t)
    pos = np.stack([np.cos(a) * np.cos(b), np.sin(a) * np.cos(b), np.sin(b)], -1).reshape(-1, 3)
    f = [(j * n + i, j * n + i + 1, (j + 1) * n + i + 1) for j in range(n - 1) for i in range(n - 1)]
    f += [(j * n + i, (j + 1) * n + i + 1, (j + 1) * n + i) for j in range(n - 1) for i in range(n - 1)]
    return pos, np.array(f)


def test_rigid_parts_score_their_motion_not_their_curvature():
    """Teeth, gums and tongue hold their maps in the model axes, so a translated curved tooth
    asks for no texels; the same shape as skin (maps in its turning surface frame) does."""
    pos, faces = _sphere_cap()
    disp = np.tile([[0.0, 0.0, 1.0]], (len(pos), 1))[None]       # one rigid translation
    scores = {}
    for part in ("M_Teeth", "skin"):
        mesh = FaceMesh(pos, faces, None, np.zeros(len(faces), np.int32), [part], np.arange(len(pos)))
        scores[part] = float(np.median(da.motion_activity(mesh, disp)))
    assert scores["M_Teeth"] < 1e-9 < 0.05 < scores["skin"]
