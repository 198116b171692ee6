"""Finer geometry that reads the same maps: a package's level 0 split 1→9, as its own package.

The paper's point about texture space: the maps hold the deformation independently of the
mesh that samples them, so a finer mesh over the same deformation UVs needs no new bake.
`refine_package` splits every triangle of a baked package's level 0 into 9 (edges in thirds,
one centre point; the points of an edge shared by its two triangles), interpolates every
vertex attribute linearly (positions, both UV sets; normals and tangents renormalised,
tangents made ⟂ their normal again (_DTANGENT ⟂ _DNORMAL); _DEFORM only where every parent deforms; _MATERIAL from the
nearest parent), copies the maps, textures and expressions byte for byte, and measures each
map's bake error at the new vertices the way the bake does (bake.measure, bake.measure_between),
against the truth interpolated the same way: the sources' displacement at the parents (the
displacement of the subdivided target minus the subdivided neutral). scripts/levels_bake.py
builds the Ultra level of the levels benchmark with it (ICT-FaceKit, ~470k triangles).
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from .errors import FaceLibError
from .package.write import PackageWriter

FRAME_ATTRS = ("TANGENT", "_TANGENT0", "_DTANGENT")
LINEAR_ATTRS = ("POSITION", "TEXCOORD_0", "TEXCOORD_1")
KNOWN_ATTRS = set(FRAME_ATTRS + LINEAR_ATTRS + ("NORMAL", "_DNORMAL", "_DEFORM", "_MATERIAL"))


def subdivide3(n_vertices: int, faces: np.ndarray):
    """Split each triangle into 9 (edge points at 1/3 and 2/3, one centre point), sharing the
    edge points between the triangles that share an edge. Returns (S, faces'): S is the
    sparse (N', N) matrix that gives any per-vertex attribute of the new mesh (S @ A)."""
    from scipy import sparse

    F = len(faces)
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    # point ids on the 10-point barycentric grid (i toward b, j toward c), i + j <= 3
    grid = {}
    grid[(0, 0)], grid[(3, 0)], grid[(0, 3)] = a, b, c
    rows, cols, vals = [np.arange(n_vertices)], [np.arange(n_vertices)], [np.ones(n_vertices)]
    next_id = n_vertices
    # edge points: key (min, max, k) with the point at k/3 from min toward max
    keys, spots = [], []
    for (u, v, pts) in ((a, b, [(1, 0, 1), (2, 0, 2)]), (b, c, [(2, 1, 1), (1, 2, 2)]), (c, a, [(0, 2, 1), (0, 1, 2)])):
        lo, hi = np.minimum(u, v), np.maximum(u, v)
        for i, j, k in pts:   # k/3 of the way from u to v
            kk = np.where(u < v, k, 3 - k)
            keys.append((lo.astype(np.int64) * n_vertices + hi) * 3 + kk)
            spots.append((i, j))
    allkeys = np.concatenate(keys)
    uniq, inv = np.unique(allkeys, return_inverse=True)
    ids = next_id + inv.ravel()
    next_id += len(uniq)
    lo = uniq // 3 // n_vertices
    hi = uniq // 3 % n_vertices
    kk = uniq % 3
    rows += [np.arange(len(uniq)) + n_vertices] * 2
    cols += [lo, hi]
    vals += [(3 - kk) / 3.0, kk / 3.0]
    for s, (i, j) in enumerate(spots):
        grid[(i, j)] = ids[s * F:(s + 1) * F]
    centre = next_id + np.arange(F)
    next_id += F
    grid[(1, 1)] = centre
    for col in (a, b, c):
        rows.append(centre)
        cols.append(col)
        vals.append(np.full(F, 1.0 / 3.0))
    tris = []
    for i in range(3):
        for j in range(3 - i):
            tris.append(np.stack([grid[(i, j)], grid[(i + 1, j)], grid[(i, j + 1)]], 1))
            if i + j <= 1:
                tris.append(np.stack([grid[(i + 1, j)], grid[(i + 1, j + 1)], grid[(i, j + 1)]], 1))
    new_faces = np.stack(tris, 1).reshape(-1, 3)   # the 9 pieces of face f stay together
    S = sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(next_id, n_vertices))
    return S, new_faces


def _unit(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=1)
    bad = n < 1e-12
    out = v / np.where(bad, 1.0, n)[:, None]
    out[bad] = fallback[bad]
    return out


def refine_attributes(attrs: dict, faces: np.ndarray) -> tuple[dict, np.ndarray, object]:
    """(the attributes of the split mesh, its faces, S) for a glb level's attributes
    (read_glb's: TEXCOORD_n with v up) and faces."""
    from .bake import _orthogonal_to

    unknown = set(attrs) - KNOWN_ATTRS
    if unknown:
        raise FaceLibError(f"cannot refine attributes {sorted(unknown)}", "usage")
    S, new_faces = subdivide3(len(attrs["POSITION"]), faces)
    nearest = np.asarray(S.argmax(axis=1)).ravel()            # the parent of largest weight
    out = {k: S @ attrs[k] for k in LINEAR_ATTRS if k in attrs}
    N = _unit(S @ attrs["NORMAL"], attrs["NORMAL"][nearest])
    out["NORMAL"] = N
    if "_DNORMAL" in attrs:
        out["_DNORMAL"] = _unit(S @ attrs["_DNORMAL"], attrs["_DNORMAL"][nearest])
    for k in FRAME_ATTRS:
        if k in attrs:
            T = _orthogonal_to(S @ attrs[k][:, :3], out["_DNORMAL"] if k == "_DTANGENT" else N)
            w = np.sign(S @ attrs[k][:, 3])
            w = np.where(w == 0, attrs[k][nearest, 3], w)
            out[k] = np.c_[T, w]
    if "_DEFORM" in attrs:
        still = (attrs["_DEFORM"].reshape(-1) < 0.5).astype(np.float64)
        out["_DEFORM"] = ((S @ still) == 0).astype(np.float64)     # only where every parent deforms
    if "_MATERIAL" in attrs:
        out["_MATERIAL"] = attrs["_MATERIAL"].reshape(-1)[nearest].astype(np.float64)
    return out, new_faces, S


def package_vertices(attrs: dict, mesh, materials: list | None = None) -> np.ndarray:
    """(the render vertex of `mesh` each vertex of a package level is, a second candidate or
    -1): the one with its position (as the glb stores it, float32), its part (_MATERIAL
    through `materials`, the manifest's geometry.materials, when the package has them) and
    the nearest TEXCOORD_0 (the glb's v flip rounds it); a second one where two render
    vertices agree on all three in float32 (the caller checks they move alike). FaceLibError
    where a vertex has none (the package was not baked from this mesh)."""
    if mesh.uv is None or "TEXCOORD_0" not in attrs:
        raise FaceLibError("refine: the package and the mesh need TEXCOORD_0 to be matched", "usage")
    mpart = mesh.vertex_part().astype(np.float32)
    if "_MATERIAL" in attrs and materials:
        index = {p: i for i, p in enumerate(mesh.parts)}
        of = np.array([index.get(str(m.get("part")).split(" (")[0], -2) for m in materials], np.float32)
        ppart = of[np.clip(attrs["_MATERIAL"].reshape(-1).astype(np.int64), 0, len(of) - 1)]
    else:
        mpart = np.zeros(len(mpart), np.float32)
        ppart = np.zeros(len(attrs["POSITION"]), np.float32)

    def keys(pos, part):
        return np.ascontiguousarray(np.c_[np.asarray(pos, np.float32) + np.float32(0), part]).view(
            np.dtype((np.void, 16))).ravel()

    u, inv = np.unique(keys(mesh.positions, mpart), return_inverse=True)
    inv = inv.ravel()
    order = np.argsort(inv, kind="stable")
    start = np.searchsorted(inv[order], np.arange(len(u)))
    count = np.bincount(inv, minlength=len(u))
    pk = keys(attrs["POSITION"], ppart)
    g = np.minimum(np.searchsorted(u, pk), len(u) - 1)
    found = u[g] == pk
    best, alt = np.full(len(pk), -1), np.full(len(pk), -1)
    d1, d2 = np.full(len(pk), np.inf), np.full(len(pk), np.inf)
    for k in range(int(count.max())):
        has = found & (k < count[g])
        cand = order[np.minimum(start[g] + k, len(order) - 1)]
        d = np.where(has, np.abs(mesh.uv[cand] - attrs["TEXCOORD_0"]).max(1), np.inf)
        closer, second = d < d1, (d >= d1) & (d < d2)
        alt, d2 = np.where(closer, best, np.where(second, cand, alt)), np.where(closer, d1, np.minimum(d2, d))
        best, d1 = np.where(closer, cand, best), np.where(closer, d, d1)
    if not (d1 < 1e-4).all():
        raise FaceLibError(f"refine: {int((d1 >= 1e-4).sum())} of the package's vertices match no vertex of the "
                           "mesh (a package baked from another mesh?)", "usage")
    return best, np.where(d2 < 1e-4, alt, -1)


def refine_package(base: str | Path, out: str | Path, mesh, sources, name: str | None = None) -> dict:
    """Write `out`: `base`'s level 0 split 1→9, reading `base`'s maps; each map's bake error
    measured at the new vertices against `sources` (the bake's (name, displacement per
    `mesh` render vertex, meta)) interpolated linearly. Returns a summary."""
    from .bake import CENTROID_BOUND, ERROR_BOUND, MOVE_THRESHOLD, clean_name, measure, measure_between
    from .frames import norm3
    from .package.exr import read_map
    from .package.glb import displacement_frame, read_glb
    from .package.schema import read_json, schema_errors

    base, out = Path(base), Path(out)
    manifest = read_json(base / "package.json", "package manifest", "input.unreadable")
    report = read_json(base / manifest["report"], "report", "input.unreadable") if manifest.get("report") else None
    geo = manifest["geometry"]
    attrs, faces, _ = read_glb(base / geo["lods"][0])
    vm, alt = package_vertices(attrs, mesh, geo.get("materials"))
    fine, fine_faces, S = refine_attributes(attrs, faces)
    duv = fine["TEXCOORD_1" if geo["deformation_uv"] == "TEXCOORD_1" else "TEXCOORD_0"]
    frames = displacement_frame(fine)
    N = frames[2]
    covered = fine["_DEFORM"] > 0.5 if "_DEFORM" in fine else np.ones(len(N), bool)
    by_name = {clean_name(n): d for n, d, _ in sources}
    units = manifest.get("units", "unit")
    entries, report_maps = [], []
    for e in manifest["maps"]:
        if e["name"] not in by_name:
            raise FaceLibError(f"refine: no source for map {e['name']}", "usage")
        img = read_map(base / e["file"])[0]
        src = np.asarray(by_name[e["name"]], np.float64)
        two = alt >= 0
        if two.any() and norm3(src[vm[two]] - src[alt[two]]).max() > 1e-6 * max(float(norm3(src).max()), 1e-30):
            raise FaceLibError(f"refine: map {e['name']}: package vertices that match two mesh vertices moving "
                               "differently", "usage")
        d = S @ src[vm]
        moving = norm3(d) > MOVE_THRESHOLD
        err = measure(img, duv, frames, d, moving, covered)
        cen = measure_between(img, duv, fine_faces, frames, d, moving)
        be = {k: err[k] for k in ("rms", "max", "rel_rms", "rel_max", "vertices", "uncovered")}
        entry = {k: v for k, v in e.items() if k != "lod_errors"}
        entry.update(bake_error=be, bake_error_bound=dict(ERROR_BOUND))
        entries.append(entry)
        report_maps.append({"name": e["name"], "bake_error": dict(be, units=units, worst_vertex=err["max_vertex"]),
                            "centroid_error": dict(cen, units=units), "centroid_error_bound": dict(CENTROID_BOUND)})
    pos = fine["POSITION"]
    new = dict(manifest, name=clean_name(name or out.name.removesuffix(".facepkg")), maps=entries)
    new["geometry"] = dict(geo, lods=["geometry/lod0.glb"], vertex_counts=[int(len(pos))],
                           triangle_counts=[int(len(fine_faces))],
                           bounds=[float(x) for x in np.r_[pos.min(0), pos.max(0)]])
    note = (f"refined: {base.name}'s level 0 ({len(faces)} triangles) split 1→9 into {len(fine_faces)}: positions, "
            f"UVs and frames interpolated linearly, its maps read as they are (facelib_bake/refine.py); bake error at "
            f"the new vertices against the targets' displacement interpolated the same way")
    rep = dict(report or {"version": 1, "findings": []}, tool="facelib-bake refine", maps=report_maps, lods=[])
    rep["notes"] = [note] + list(rep.get("notes", []))
    rep.pop("timings_s", None)
    for doc, schema in ((new, "package"), (rep, "report")):
        errs = schema_errors(doc, schema)
        if errs:
            raise FaceLibError(f"internal: refined {schema}.json would not match its schema: {errs[:3]}", "bake.internal")
    from .package.glb import write_glb
    skip = {"package.json", manifest.get("report")} | set(geo["lods"])
    with PackageWriter(out) as wr:
        for f in sorted(p for p in base.rglob("*") if p.is_file()):
            rel = f.relative_to(base).as_posix()
            if rel not in skip:
                shutil.copyfile(f, wr.path(rel))
        write_glb(wr.path("geometry/lod0.glb"), fine, fine_faces)
        if manifest.get("report"):
            wr.write_json(manifest["report"], rep)
        wr.write_json("package.json", new)
    rels = [m["bake_error"] for m in entries]
    return {"package": str(out), "vertices": int(len(pos)), "triangles": int(len(fine_faces)), "maps": len(entries),
            "median_rel_rms": float(np.median([r["rel_rms"] for r in rels])),
            "median_rel_max": float(np.median([r["rel_max"] for r in rels])),
            "worst_rel_rms": float(max(r["rel_rms"] for r in rels)),
            "worst_rel_max": float(max(r["rel_max"] for r in rels)),
            "uncovered": int(sum(r["uncovered"] for r in rels)),
            "map_errors": {m["name"]: m["bake_error"] for m in entries}}
