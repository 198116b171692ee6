"""The bake core: sources (per-vertex displacements) -> a complete, measured package.

A source is `(name, disp (N, 3) model space per render vertex, meta)` (docs/CONTRACTS.md).
Each one is taken into the vertex tangent frames, fitted into texels so that bilinear
sampling at each vertex's deformation UV gives it back, quantised to the stored precision
and then measured the way the runtime will read it: bilinear sample of A·RGB at the
vertex's deformation UV, back to model space through its frame, against the true
displacement, over every vertex the source moves.
"""
from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np

from .errors import FaceLibError
from .findings import Findings
from .frames import fold_weld, from_tangent, norm3, smooth_frames, smooth_normals, tangent_frames, to_tangent, vertex_normals
from .package.exr import DTYPES, write_map
from .package.glb import write_glb
from .package.schema import schema_errors
from .package.write import PackageWriter
from .parts.materials import RIGID_KINDS, kind_of
from .parts.rigid import has_loose_pieces, named_rigid, rigid_vertices
from .raster import TexelFit, bilinear_weights, dilate_ring, fit_domain, footprint_mask
from .textures import PNG_LEVEL, default_albedo_png, texture_sources, write_textures
from .uv.deform_atlas import chart_ids, deformation_uv
from .workers import Workers

MOVE_THRESHOLD = 1e-6       # |d| above this (model units) = the vertex moves (ICT midline noise ~1e-12)
ERROR_BOUND = {"rel_rms": 0.01, "rel_max": 0.25}   # issue 2's bounds; check fails a map above them
# between vertices (triangle centroids against the linear interpolation of the corners), issue 10
CENTROID_BOUND = {"rel_rms": 0.025, "rel_max": 1.0}
BETWEEN = 0.2               # weight of a centroid row in the texel fit, against a vertex row's 1 (raster.TexelFit)
INTERIOR = 1.0              # weight of a free texel's pull to the linear interpolation
OVERSHOOT = 3.9            # largest texel |RGB| allowed, x the largest vertex displacement (check warns past 4x)
# second texel fit when the first misses the bounds (_reweight)
REWEIGHT_MEDIAN = 0.05      # issue 10: the median map's rel max at level 0
REWEIGHT_GAIN, REWEIGHT_REF, REWEIGHT_CAP = 0.5, 0.02, 10.0
# second atlas layout when the first fit misses the bounds (_atlas_need): the charts of vertices
# over RELAYOUT_MAX x the rel max bound (or RELAYOUT_RMS x the rel RMS bound in a map over it) grow
RELAYOUT_MAX, RELAYOUT_RMS, RELAYOUT_GROW = 0.5, 3.0, 1.5
NAME_RE = re.compile(r"[^A-Za-z0-9_.-]")


def clean_name(name: str) -> str:
    n = NAME_RE.sub("_", str(name))[:128]
    return n if n and n[0].isalnum() else ("m" + n)[:128]


def _progress(enabled: bool):
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                    TimeElapsedColumn(), console=Console(stderr=True), disable=not enabled, transient=False)


def _mean3(v: np.ndarray) -> np.ndarray:
    """v.mean(1) of (F, 3, ...) triangle corners, the same sums bit for bit (see frames.norm3)."""
    return ((v[:, 0] + v[:, 1]) + v[:, 2]) / 3.0


def _sample_rgb(img_rgba: np.ndarray, uv: np.ndarray, footprint=None) -> np.ndarray:
    """sample_bilinear(A·RGB, uv) with A·RGB formed at the sampled texels only (the same
    products and sums, not two full-map passes per map and measure). Texels are gathered
    as whole RGBA rows and the four corners summed in order, as .sum(1) does: the same
    numbers, ~3x faster. `footprint`: bilinear_weights(uv) when the caller has it already."""
    H, W = img_rgba.shape[:2]
    ids, w = bilinear_weights(uv, (W, H)) if footprint is None else footprint
    flat = np.ascontiguousarray(img_rgba).reshape(H * W, 4)
    rows = flat.view(np.dtype((np.void, 4 * flat.itemsize))).ravel()
    t = rows[ids].view(flat.dtype).reshape(ids.shape + (4,)).astype(np.float64)
    x = (t[..., :3] * t[..., 3:4]) * w[:, :, None]
    return ((x[:, 0] + x[:, 1]) + x[:, 2]) + x[:, 3]


def measure(img_rgba: np.ndarray, duv_uv: np.ndarray, frames_v, disp: np.ndarray, moving: np.ndarray,
            covered: np.ndarray, footprint=None, dmax: float | None = None) -> dict:
    """Bake error of one stored map (H, W, 4) at the package vertices, in model units and
    relative to the largest displacement, over the moving vertices (`footprint`: the
    bilinear_weights of duv_uv, the same for every map of a bake; `dmax`: norm3(disp).max(),
    when the caller has it)."""
    got_t = _sample_rgb(img_rgba, duv_uv, footprint)
    got = from_tangent(got_t, frames_v)
    got[~covered] = 0.0          # an uncovered vertex is not moved by the runtime
    err = norm3(got - disp)
    if dmax is None:
        dmax = float(norm3(disp).max()) if len(disp) else 0.0
    e = err[moving]
    rms = float(np.sqrt(np.mean(e ** 2))) if len(e) else 0.0
    mx = float(e.max()) if len(e) else 0.0
    return {"rms": rms, "max": mx, "rel_rms": rms / dmax if dmax > 0 else 0.0,
            "rel_max": mx / dmax if dmax > 0 else 0.0, "vertices": int(moving.sum()),
            "uncovered": int((moving & ~covered).sum()), "max_vertex": int(np.flatnonzero(moving)[np.argmax(e)]) if len(e) else -1,
            "rel_vertex": np.where(moving, err, 0.0) / dmax if dmax > 0 else np.zeros(len(err))}


def measure_between(img_rgba: np.ndarray, duv_uv: np.ndarray, faces: np.ndarray, frames_v, disp: np.ndarray,
                    moving: np.ndarray, footprint=None, dmax: float | None = None, disp_t: np.ndarray | None = None) -> dict:
    """The map between vertices: at the UV centroid of every triangle with a moving corner,
    the bilinear sample of A·RGB against the mean of its corners' own tangent-space
    displacements (what linear interpolation between the vertices gives), relative to the
    shape's largest displacement. The runtime's LODs, wrinkle derivatives and skin springs
    read the map there. `footprint`: the bilinear_weights of every face's UV centroid;
    `dmax`, `disp_t`: norm3(disp).max() and to_tangent(disp, frames_v), when the caller has them."""
    sel = moving[faces].any(1)
    f = faces[sel]
    if dmax is None:
        dmax = float(norm3(disp).max()) if len(disp) else 0.0
    if not len(f) or dmax <= 0:
        return {"rms": 0.0, "max": 0.0, "rel_rms": 0.0, "rel_max": 0.0, "triangles": 0}
    want = _mean3((to_tangent(disp, frames_v) if disp_t is None else disp_t)[f])
    fp = None if footprint is None else (footprint[0][sel], footprint[1][sel])
    e = norm3(_sample_rgb(img_rgba, None if fp is not None else _mean3(duv_uv[f]), fp) - want)
    rms, mx = float(np.sqrt(np.mean(e ** 2))), float(e.max())
    return {"rms": rms, "max": mx, "rel_rms": rms / dmax, "rel_max": mx / dmax, "triangles": int(len(f))}


def _region(rgba: np.ndarray) -> list[int] | None:
    """[x0, y0, x1, y1] of the texels with A > 0 or RGB ≠ 0 (A is 0 or 1: any non-zero
    channel; on float16/32 maps tested on the bits, ±0 alike: no float pass over the map)."""
    bits = {2: np.uint16, 4: np.uint32}.get(rgba.dtype.itemsize)
    if rgba.dtype.kind == "f" and bits is not None:
        nz = ((rgba.view(bits) << 1) != 0).any(2)
    else:
        nz = (rgba[:, :, 3] > 0) | (np.abs(rgba[:, :, :3]).max(2) > 0)
    rows, cols = np.flatnonzero(nz.any(1)), np.flatnonzero(nz.any(0))
    if not len(rows):
        return None
    return [int(cols[0]), int(rows[0]), int(cols[-1]), int(rows[-1])]


def _region_alpha(rgba: np.ndarray) -> list[int] | None:
    """_region of a _finish_map map (and of its stored copy): there RGB is set only where
    A = 1, so the texels with A > 0 are the region (A alone read, not all four channels)."""
    nz = rgba[:, :, 3] > 0
    rows, cols = np.flatnonzero(nz.any(1)), np.flatnonzero(nz.any(0))
    if not len(rows):
        return None
    return [int(cols[0]), int(rows[0]), int(cols[-1]), int(rows[-1])]


def _validation_findings(mesh, map_size, displacements=None, region=None) -> tuple[Findings, str | None]:
    from .mesh.findings import validate_mesh
    try:
        return validate_mesh(mesh, map_size=map_size, displacements=displacements, region=region), None
    except FaceLibError:
        raise
    except Exception as e:  # a checker bug must not lose the bake; say so in the report
        return Findings(), f"mesh validation failed: {type(e).__name__}: {e}"


def bake_package(mesh, sources, out, map_size=512, precision: str = "half", name: str | None = None,
                 units: str = "unit", skin_parts: list[str] | None = None, expressions: list | None = None,
                 scale: dict | None = None,
                 muscles: dict | None = None, lods: int = 1, force_atlas: bool = False, smooth: float = 1e-3,
                 between: float = BETWEEN,
                 threshold: float = MOVE_THRESHOLD, progress: bool = False, frame_uv: str = "auto", smooth_frame_iters: int = 20, smooth_normal_iters: int = 2, extra_findings: Findings | None = None,
                 validate: bool = True, visemes: dict | None = None, texture_maps: dict | None = None,
                 wrinkles: str = "auto", parts: str = "auto", parts_override: dict | None = None,
                 landmarks: dict | None = None, face_region=None, reweight: bool = True, relayout: bool = True,
                 find_landmarks=None) -> dict:
    """Bake `sources` on `mesh` into the package directory `out` (atomically). Returns the
    summary (also what --json prints). Raises FaceLibError for input the user can fix."""
    t_start = time.perf_counter()
    timings = {}
    size = (int(map_size), int(map_size)) if np.isscalar(map_size) else (int(map_size[0]), int(map_size[1]))
    if not (4 <= size[0] <= 8192 and 4 <= size[1] <= 8192):
        raise FaceLibError(f"map size {size} outside 4..8192", "usage")
    if precision not in DTYPES:
        raise FaceLibError(f"unknown precision {precision!r} (half, float)", "usage")
    out = Path(out)
    pkg_name = clean_name(name or out.name.removesuffix(".facepkg"))
    N = mesh.n_vertices
    if not np.isfinite(mesh.positions).all():
        raise FaceLibError(f"{mesh.source}: the mesh has NaN/Inf coordinates", "mesh.nan_coordinates")
    if not sources:
        raise FaceLibError("nothing to bake: give blend-shape targets, muscles or vector displacement maps",
                           "bake.no_sources")
    names, disp, metas = [], [], []
    for sname, d, meta in sources:
        d = np.asarray(d, dtype=np.float64)
        cn = clean_name(sname)
        if d.shape != (N, 3):
            raise FaceLibError(f"source {sname}: displacement shape {d.shape}, mesh has {N} vertices", "bake.source_shape")
        if not np.isfinite(d).all():
            raise FaceLibError(f"source {sname}: displacement holds NaN/Inf", "bake.source_nonfinite")
        if cn in names:
            raise FaceLibError(f"two sources are named {cn!r}", "bake.duplicate_name")
        names.append(cn)
        disp.append(d)
        metas.append(dict(meta or {}))
    D = np.stack(disp)                                   # (S, N, 3)
    moving_any = (np.linalg.norm(D, axis=2) > threshold).any(0)
    vpart = mesh.vertex_part()
    if skin_parts is None:
        skin_parts = [p for i, p in enumerate(mesh.parts) if moving_any[vpart == i].any()]
    else:
        unknown = [p for p in skin_parts if p not in mesh.parts]
        if unknown:
            raise FaceLibError(f"--skin-material {', '.join(unknown)}: no such material (have {', '.join(mesh.parts)})",
                               "usage")
    if not skin_parts:
        raise FaceLibError("no source moves any vertex (all displacements below "
                           f"{threshold:g} {units}); nothing to bake", "bake.nothing_moves")

    findings = Findings(extra_findings or [])
    later = Findings()           # the bake's own findings, after the validation's
    notes: list[str] = []
    timings["validate"] = 0.0
    tex = dict(texture_maps or {})
    tex_src = texture_sources(mesh, skin_parts, tex.get("color"))
    paint = tex_src[2] is None        # no --color-map, none in the model: the default albedo

    # the mouth's rigid parts (model-axis frames): by name, else the pieces behind the lips,
    # which need the landmarks before the maps (found here then, not in the worker beside)
    rigid_v, rigid_how, found = named_rigid(mesh), "names", None
    if not rigid_v.any() and has_loose_pieces(mesh):
        if find_landmarks is not None:
            found = find_landmarks()
        rigid_v, rigid_how = rigid_vertices(mesh, found[0] if found is not None else landmarks)

    def beside():
        """The landmarks and openings (find_landmarks, when given), mesh validation (texel
        conflicts on real motion), then the default albedo when the model names no colour map:
        one worker beside the atlas and the fit (about as long as they are; a third process
        would slow the atlas and fit, the longer path, by sharing the two cores three ways)."""
        lm, region = found if found is not None else (find_landmarks() if find_landmarks is not None
                                                      else (landmarks, face_region))
        return {"landmarks": (lm, region) if find_landmarks is not None else None,
                "validation": _timed(_validation_findings, mesh, size[0], dict(zip(names, disp)), region)
                if validate else None,
                "albedo": default_albedo_png(mesh, skin_parts, lm) if paint else None}

    with Workers() as vw, _progress(progress) as bar:
        side = vw.start(beside, "validate+albedo")
        albedo = _Field(side, "albedo") if paint else None
        t0 = time.perf_counter()
        ftask = bar.add_task("frames + deformation UVs", total=2)

        wr = {}        # the first layout's mm per unit: a second layout's wrinkles keep its scale

        def lay_out(need=None) -> _Layout:
            """The deformation UVs, the fit's domain over them and, in a worker beside the texel
            fit (the fit needs only the atlas: on two cores the fit and the validation worker would
            otherwise leave one idle at the end), their frames (a second time with `need`: the
            charts of a first bake's worst vertices grown)."""
            duv = deformation_uv(mesh, skin_parts, size, D, force_atlas=force_atlas, need=need)

            def frames():
                """The shading frames and what the maps hold (displacement_frames; None where they
                are the shading frames: _write_geometry tells them apart by identity, which the
                trip back from a worker would not keep); the wrinkle synthesis on them (new_synth:
                here, off the fit's path)."""
                fr, fnotes = deformation_frames(mesh, duv, frame_uv, smooth_normal_iters, smooth_frame_iters)
                dfr, rigid = displacement_frames(mesh, duv, fr, frame_uv, rigid=rigid_v)
                synth = None
                if wrinkles == "auto":
                    from .wrinkles import mm_per_unit
                    mpu_ = wr["mpu"] if "mpu" in wr else mm_per_unit(units, float(np.ptp(mesh.positions[duv.vmap],
                                                                                          axis=0).max()))[0]
                    synth = new_synth(duv, rigid, mpu_)
                return fr, fnotes, (None if dfr is fr else dfr), rigid, synth

            lay = _Layout(duv, vw.start(frames, "frames"), size)
            # the membrane stays inside each chart: where packing leaves charts side by side, it
            # would pull one chart's values into its neighbour's texels (a lid's onto the iris)
            lay.domain, lay.charts, lay.face_id = fit_domain(lay.duv_uv_d, lay.fit_faces, size, charts=True,
                                                             face_ids=True)
            return lay

        def framed(lay: _Layout) -> None:
            """The frames from their worker; the wrinkle synthesis and the per-map inputs on them."""
            lay.fr, lay.fnotes, dfr, lay.rigid, lay.synth = lay.framing.result()
            lay.dfr = lay.fr if dfr is None else dfr

        def new_fit(lay: _Layout, vertex_weight=None) -> TexelFit:
            return TexelFit(lay.duv_uv_d, size, lay.domain, labels=lay.charts, smooth=smooth, faces=lay.fit_faces,
                            between=between, interior=INTERIOR if between > 0 else 0.0, vertex_weight=vertex_weight,
                            face_id=lay.face_id)

        def new_synth(duv, rigid, mpu_):
            from .wrinkles import WrinkleSynth, texel_spacing

            # no wrinkles on the rigid parts (their maps hold a rigid motion in the model axes)
            rf = duv.faces[rigid[duv.faces].all(1)]
            rigid_tex = fit_domain(duv.uv[rigid], (np.cumsum(rigid) - 1)[rf], size) if rigid.any() else None
            return WrinkleSynth(texel_spacing(mesh.positions[duv.vmap], duv.faces, duv.uv, size), mpu_, skip=rigid_tex)

        lay = lay_out()
        bar.advance(ftask)
        timings["frames_uv"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        task = bar.add_task("texel fit (factorise)", total=1)
        lay.fit = new_fit(lay)
        bar.advance(task)
        timings["factorise"] = time.perf_counter() - t0
        if wrinkles == "auto":
            from .wrinkles import mm_per_unit
            mpu, note = mm_per_unit(units, float(np.ptp(mesh.positions[lay.vm], axis=0).max()))
            wr["mpu"] = mpu
        framed(lay)
        notes.extend(lay.fnotes)
        if lay.rigid.any():
            how = "named" if rigid_how == "names" else "found as the pieces behind the lips"
            notes.append(f"{int(lay.rigid.sum())} vertices of the mouth's rigid parts ({', '.join(RIGID_KINDS)}; {how}) and "
                         "the eyes hold their displacement in the model axes (_DNORMAL, _DTANGENT), not in their surface frame")
        bar.advance(ftask)

        t0 = time.perf_counter()
        with PackageWriter(out) as w, Workers() as mw:
            task = bar.add_task("maps", total=len(names))
            map_entries, report_maps = [], []
            dt = DTYPES[precision]
            if wrinkles == "auto" and note:
                notes.append(note)

            def one_map(si):
                """Fit, finish, measure and write map `si` on the layout `lay` (in a worker: the
                results travel back, the map itself goes to its file); None when the source moves
                nothing."""
                d = D[si][lay.vm]
                dnorm = norm3(d)
                moving = dnorm > threshold
                if not moving.any():
                    return None
                dv = lay.dv
                mag_d = dnorm[dv]
                dmax = float(dnorm.max())
                # the tangent-space displacement once: the fit's values are its deforming rows,
                # measure_between's targets all of it
                dt_all = to_tangent(d, lay.dfr)
                rgba = _finish_map(lay.fit.solve(dt_all[dv]), lay.fit, lay.duv_uv_d,
                                   mag_d > max(threshold, 1e-4 * mag_d.max()), mag_d.max(), lay.fp_d)
                stored = rgba.astype(dt)
                err = measure(stored, lay.duv.uv, lay.dfr, d, moving, dv, lay.fp, dmax=dmax)
                res = {"err": err, "rel_vertex": err.pop("rel_vertex")[dv].astype(np.float32),
                       "cen": measure_between(stored, lay.duv.uv, lay.dfaces, lay.dfr, d, moving, lay.fp_cen,
                                              dmax=dmax, disp_t=dt_all),
                       "dmax": dmax, "region": _region_alpha(rgba)}
                write_map(w.path(f"maps/{names[si]}.exr"), stored, precision)
                res["wrinkles"] = lay.synth.regions(stored) if lay.synth is not None else None
                return res

            def all_maps(label, advance=False):
                out_ = [None] * len(names)
                for si, res in mw.map(one_map, range(len(names)), label):
                    out_[si] = res
                    if advance:
                        bar.advance(task)
                return out_

            results = all_maps("maps", advance=True)
            need = _atlas_need(results, lay.vm[lay.dv], N, ERROR_BOUND) \
                if relayout and lay.duv.attribute == "TEXCOORD_1" else None
            if need is not None:
                # the first fit misses the bounds: a second layout, the charts of its worst
                # vertices grown (the share of texels a map size gives each chart is a lottery
                # of the packing: ICT at 240² and 248² missed, 256² and 264² met)
                t1 = time.perf_counter()
                first, first_lay = results, lay
                lay = lay_out(need)
                grown = lay.duv.grown     # 0: no chart could grow (the worst vertices lie on the face's main island)
                if grown:
                    lay.fit = new_fit(lay)
                    framed(lay)
                    results = all_maps("maps, second layout")
                timings["relayout"] = time.perf_counter() - t1
                second = grown and _bound_excess(results, ERROR_BOUND) < _bound_excess(first, ERROR_BOUND)
                notes.append(f"second atlas layout: the first missed the bounds (median rel max "
                             f"{100 * _median_rel_max(first):.2f}%, worst {100 * _worst_rel_max(first):.1f}%); "
                             f"{grown} charts of {int((need > 1).sum())} vertices grown" + (
                                 f", then {100 * _median_rel_max(results):.2f}%, worst {100 * _worst_rel_max(results):.1f}%"
                                 if grown else "") + (": kept" if second else ": the first kept"))
                if second:
                    notes[:] = [n for n in notes if n not in first_lay.fnotes] + lay.fnotes
                else:
                    lay, results = first_lay, first
                    if grown and not reweight:   # the maps on disk are the second layout's: solve the first's again
                        results = all_maps("maps")
            wv = _reweight(results, ERROR_BOUND) if reweight else None
            if wv is not None:
                # the first fit misses the bounds (crowded footprints at a small map size): fit
                # again with the worst vertices weighted up, one factorisation for every map
                t1 = time.perf_counter()
                lay.fit = new_fit(lay, wv)
                timings["factorise"] += time.perf_counter() - t1
                first = results
                results = all_maps("maps, reweighted")
                notes.append(f"texel fit reweighted: the first fit missed the bounds (median rel max "
                             f"{100 * _median_rel_max(first):.2f}%); {int((wv > 2).sum())} vertices weighted up "
                             f"(up to {wv.max():.3g}x), then {100 * _median_rel_max(results):.2f}%")
            duv, vm, fr, dfr, synth = lay.duv, lay.vm, lay.fr, lay.dfr, lay.synth
            for r in results:
                if r is not None:
                    r.pop("rel_vertex", None)
            for si, (mname, meta) in enumerate(zip(names, metas)):
                res = results[si]
                if res is None:
                    later.add("bake.empty_map", "warning", f"source {mname} moves no vertex; no map written",
                              "drop the source, or check that the target differs from the neutral", count=1)
                    continue
                err, cen, dmax = res["err"], res["cen"], res["dmax"]
                if synth is not None:
                    synth.add_regions(res["wrinkles"])
                entry = {"name": mname, "file": f"maps/{mname}.exr", "source": meta.get("source", "blendshape")}
                if meta.get("arkit"):
                    entry["arkit"] = meta["arkit"]
                if meta.get("facs"):
                    entry["facs"] = list(meta["facs"])
                be = {k: err[k] for k in ("rms", "max", "rel_rms", "rel_max", "vertices", "uncovered")}
                entry.update(region=res["region"], max_displacement=dmax, bake_error=be,
                             bake_error_bound=dict(ERROR_BOUND))
                map_entries.append(entry)
                report_maps.append({"name": mname, "bake_error": dict(be, units=units, worst_vertex=err["max_vertex"]),
                                    "centroid_error": dict(cen, units=units), "centroid_error_bound": dict(CENTROID_BOUND)})
                if err["rel_rms"] > ERROR_BOUND["rel_rms"] or err["rel_max"] > ERROR_BOUND["rel_max"] or err["uncovered"]:
                    later.add("bake.error_above_bound", "error",
                              f"map {mname}: bake error rel RMS {err['rel_rms']:.4f}, rel max {err['rel_max']:.4f}, "
                              f"{err['uncovered']} moving vertices uncovered (bound {ERROR_BOUND})",
                              "raise --map-size, or give the deforming parts room in UV (an atlas opens slits)",
                              count=1, vertices=[int(vm[err['max_vertex']])] if err["max_vertex"] >= 0 else [])
            timings["maps"] = time.perf_counter() - t0
            if find_landmarks is not None:
                landmarks, face_region = side.result()["landmarks"]
            # the validation's findings and note come first, as when it ran before the bake
            if validate:
                (vf, note), timings["validate"] = side.result()["validation"]
                findings.extend(vf)
                if note:
                    notes.insert(0, note)
            findings.extend(later)
            if not map_entries:
                raise FaceLibError("no source moves any vertex; nothing to bake", "bake.nothing_moves")
            # the two wrinkle maps are drawn in workers while parts, geometry and textures are made
            drawing = [mw.start(lambda k=k: _draw_wrinkles(w, synth, k), f"wrinkles-{k}")
                       for k in ("compressed", "stretched")] if synth is not None else []

            t0 = time.perf_counter()
            from .parts.write import bake_parts
            pr = bake_parts(w, mesh, skin_parts, names, D, metas, landmarks, face_region, mode=parts,
                            override=parts_override)
            lod_files, vcounts, tcounts, lod_reports = _write_geometry(w, mesh, duv, fr, dfr, lods, map_entries, names, D,
                                                                      size, precision, threshold, report_maps,
                                                                      material=pr["materials"][1] if pr["materials"] else None)
            timings["geometry"] = time.perf_counter() - t0
            textures = write_textures(w, mesh, skin_parts, notes, landmarks=landmarks, albedo=albedo, sources=tex_src,
                                      **tex)
            if synth is not None:
                textures.update(_wrinkle_textures(synth, drawing, notes))
            exprs = [{"name": e["name"], "kind": "shape", "weights": {e["name"]: 1.0}} for e in map_entries]
            # The viseme library in this package's maps (ARKit names, FACS fallback); the
            # caller's own expressions of the same name win.
            from .speech.visemes import library_for
            own = {e["name"] for e in expressions or []}
            vis, lost = library_for(map_entries, visemes)
            from .speech.closure import close_bilabials
            vis, note = close_bilabials(vis, names, D, mesh.positions, landmarks or {},
                                        face_region.mouth if face_region is not None else None,
                                        mesh.faces[mesh.part_faces(skin_parts)])
            if note:
                notes.append(note)
            exprs += [e for e in vis if e["name"] not in own]
            if lost:
                notes.append(f"viseme library: no map for {', '.join(lost)} (those terms are left out)")
            for e in expressions or []:
                exprs.append(e)
            expr_doc = {"version": 1, "expressions": exprs}
            pos = mesh.positions[vm]
            manifest = {
                "format": "facelib-package", "version": 1, "name": pkg_name, "units": units,
                "up": "+Y", "forward": "+Z", "generator": "facelib-bake",
                "geometry": {"lods": lod_files, "deformation_uv": duv.attribute, "vertex_counts": vcounts,
                             "triangle_counts": tcounts, "skin_parts": list(skin_parts),
                             "bounds": [float(x) for x in np.r_[pos.min(0), pos.max(0)]]},
                "map_resolution": [size[0], size[1]], "map_precision": precision,
                "maps": map_entries, "textures": textures,
                "expressions": "expressions.json", "report": "report.json",
            }
            if scale is not None:   # {'mm_per_unit', 'source'}: estimated for 'unit' meshes (scale.py)
                manifest["scale"] = {"mm_per_unit": float(scale["mm_per_unit"]), "source": str(scale["source"])}
            if pr["parts"]:
                manifest["parts"] = pr["parts"]
            if pr["jaw"] is not None:
                manifest["jaw"] = pr["jaw"]
            if pr["materials"]:
                manifest["geometry"]["materials"] = pr["materials"][0]
            if muscles is not None:
                manifest["muscles"] = "muscles.json"
                w.write_json("muscles.json", muscles)
            timings["total"] = time.perf_counter() - t_start
            report = {"version": 1, "tool": "facelib-bake bake", "input": str(mesh.source), "units": units,
                      "findings": findings.to_json(),
                      "deformation_uv": {"attribute": duv.attribute, "reason": duv.reason},
                      "maps": report_maps, "notes": notes, "lods": lod_reports, "parts": pr["report"],
                      "timings_s": {k: round(v, 4) for k, v in timings.items()}}
            for doc, schema in ((manifest, "package"), (expr_doc, "expressions"), (report, "report")):
                errs = schema_errors(doc, schema)
                if errs:
                    raise FaceLibError(f"internal: {schema}.json would not match its schema: {errs[:3]}", "bake.internal")
            w.write_json("expressions.json", expr_doc)
            w.write_json("report.json", report)
            w.write_json("package.json", manifest)
    rels = [m["bake_error"] for m in map_entries]
    return {"package": str(out), "name": pkg_name, "maps": len(map_entries), "deformation_uv": duv.attribute,
            "reason": duv.reason, "units": units, "scale": scale, "map_resolution": [size[0], size[1]],
            "vertices": int(len(vm)), "lods": lod_files,
            "median_rel_rms": float(np.median([r["rel_rms"] for r in rels])),
            "median_rel_max": float(np.median([r["rel_max"] for r in rels])),
            "worst_rel_rms": float(max(r["rel_rms"] for r in rels)),
            "worst_rel_max": float(max(r["rel_max"] for r in rels)),
            "uncovered": int(sum(r["uncovered"] for r in rels)),
            "errors": len(findings.errors), "findings": findings.to_json(), "notes": notes,
            "timings_s": {k: round(v, 3) for k, v in timings.items()}, "map_errors": {m["name"]: m["bake_error"] for m in map_entries},
            "centroid_errors": {r["name"]: r["centroid_error"] for r in report_maps},
            "_findings": findings}


class _Layout:
    """One deformation layout and what the maps are fitted and measured with on it:
    bake_package keeps the first while it tries a second. Set later: domain, charts, face_id (fit_domain),
    fit (TexelFit), and from the frames worker fr, fnotes, dfr, rigid, synth."""

    def __init__(self, duv, framing, size):
        self.duv, self.framing = duv, framing
        self.vm = duv.vmap
        self.dv = dv = duv.deform
        self.duv_uv_d = duv.uv[dv]
        self.dfaces = duv.faces[np.all(dv[duv.faces], axis=1)]
        self.fit_faces = (np.cumsum(dv) - 1)[self.dfaces]          # over the deforming vertices the fit sees
        # the bilinear footprints every map is finished and measured with (measure, measure_between)
        self.fp = bilinear_weights(duv.uv, size)
        self.fp_cen = bilinear_weights(_mean3(duv.uv[self.dfaces]), size)
        self.fp_d = self.fp[0][dv]              # bilinear_weights(duv_uv_d)[0]: its rows, the same ids
        self.domain = self.charts = self.face_id = self.fit = None
        self.fr = self.fnotes = self.dfr = self.rigid = self.synth = None


def _median_rel_max(results) -> float:
    return float(np.median([r["err"]["rel_max"] for r in results if r is not None]))


def _worst_rel_max(results) -> float:
    return float(max(r["err"]["rel_max"] for r in results if r is not None))


def _meets(results, bound) -> bool:
    """Every map within `bound` and the median map's rel max within REWEIGHT_MEDIAN."""
    errs = [r["err"] for r in results if r is not None]
    return (all(e["rel_rms"] <= bound["rel_rms"] and e["rel_max"] <= bound["rel_max"] for e in errs)
            and _median_rel_max(results) <= REWEIGHT_MEDIAN)


def _bound_excess(results, bound) -> float:
    """How far a bake is outside the bounds: the sum over maps of each error's excess over its
    bound, relative to it, plus the median rel max's (0 when it meets them all)."""
    errs = [r["err"] for r in results if r is not None]
    return float(sum(max(0.0, e["rel_rms"] / bound["rel_rms"] - 1) + max(0.0, e["rel_max"] / bound["rel_max"] - 1)
                     for e in errs) + max(0.0, _median_rel_max(results) / REWEIGHT_MEDIAN - 1))


def _atlas_need(results, vm_d: np.ndarray, n: int, bound) -> np.ndarray | None:
    """(n,) per render vertex, how much its atlas chart should grow for a second layout, or
    None when the first bake meets the bounds (_meets). A vertex is needy where some map's
    error there passes RELAYOUT_MAX of that map's rel max bound, or, in a map over its rel RMS
    bound, RELAYOUT_RMS x that bound; its chart then grows by RELAYOUT_GROW."""
    if not results or all(r is None for r in results) or _meets(results, bound):
        return None
    bad = np.zeros(len(vm_d), bool)
    for r in results:
        if r is None:
            continue
        rv = r["rel_vertex"]
        bad |= rv > RELAYOUT_MAX * bound["rel_max"]
        if r["err"]["rel_rms"] > bound["rel_rms"]:
            bad |= rv > RELAYOUT_RMS * bound["rel_rms"]
    if not bad.any():
        return None
    need = np.ones(n)
    need[vm_d[bad]] = RELAYOUT_GROW
    return need


def _reweight(results, bound) -> np.ndarray | None:
    """Vertex weights for a second texel fit, or None when the first one meets issue 10's
    level-0 bounds (every map within `bound`, the median map's rel max within 5%: then the
    package is the first fit's). A vertex's weight grows with the square of its worst relative
    error over the maps (REWEIGHT_GAIN x (error / REWEIGHT_REF)², at most REWEIGHT_CAP): one
    weight for every map keeps one factorisation. Crowded footprints (ICT at 256²: the lid
    and mouth corners) then share their error with neighbours that had room to spare."""
    errs = [r["err"] for r in results if r is not None]
    if not errs or _meets(results, bound):
        return None
    worst = np.max(np.stack([r["rel_vertex"] for r in results if r is not None]), 0).astype(np.float64)
    return np.minimum(1.0 + REWEIGHT_GAIN * (worst / REWEIGHT_REF) ** 2, REWEIGHT_CAP)


def _atlas_frames(mesh, duv, normal_iters: int, frame_iters: int, per_chart: bool = False):
    """Frames following the TEXCOORD_1 atlas at the package vertices, normals smoothed
    `normal_iters` times and T `frame_iters` times; and the fold-split weld they use. With
    `per_chart`, T is smoothed within each chart only (the normals still across charts)."""
    vm = duv.vmap
    fw = fold_weld(mesh.positions[vm], duv.faces, mesh.weld[vm])   # chart cuts along folds keep two frames
    nrm = vertex_normals(mesh.positions[vm], duv.faces, fw)
    if normal_iters:
        nrm = smooth_normals(nrm, duv.faces, fw, normal_iters)
    tw = fw
    if per_chart:
        tw = np.unique(np.c_[fw, chart_ids(duv.faces, len(vm))], axis=0, return_inverse=True)[1].ravel()
    fr = tangent_frames(mesh.positions[vm], duv.faces, nrm, duv.uv, weld=tw)
    if frame_iters:
        fr = smooth_frames(fr, duv.faces, tw, frame_iters)
    return fr, fw


def deformation_frames(mesh, duv, frame_uv: str = "auto", smooth_normal_iters: int = 2,
                       smooth_frame_iters: int = 20) -> tuple[tuple, list[str]]:
    """Tangent frames (T, B, N) at the package vertices `duv.vmap`, and notes for the report."""
    notes: list[str] = []
    vm = duv.vmap
    if duv.attribute == "TEXCOORD_1" and frame_uv != "texcoord0":
        # The frame follows the deformation atlas: the artist's UVs failed as deformation
        # UVs, and their mirrored halves and seams would flip T between vertices that
        # share texels in the atlas (a texel conflict in tangent space, 80% error on jawOpen).
        fr, fw = _atlas_frames(mesh, duv, smooth_normal_iters, smooth_frame_iters)
        n_fold = int(len(np.unique(fw)) - len(np.unique(mesh.weld[vm])))
        if n_fold:
            notes.append(f"{n_fold} vertices lie on a chart cut along a fold (> 90°): each side keeps its own frame")
        notes.append("tangent frames follow the deformation atlas (TEXCOORD_1): the artist's UVs cannot serve")
    else:
        frames = tangent_frames(mesh.positions, mesh.faces, None, mesh.uv, weld=mesh.weld)
        fr = tuple(a[vm] for a in frames)
    return fr, notes


# the displacement frames of an atlas package: normals smoothed 32 times, T 40 times within
# each chart (the shading frame: 2 and 20, across charts)
DISP_SMOOTH = (32, 40)
# displaced in the model axes besides the mouth's rigid parts: the eyes (a pupil's dilation
# and a turn of the ball are smooth fields in the model axes; in the iris cone's frames, which
# turn around the pupil, they are not)
AXIS_KINDS = ("eye",)


def displacement_frames(mesh, duv, fr, frame_uv: str = "auto", rigid: np.ndarray | None = None) -> tuple[tuple, np.ndarray]:
    """The frames the maps hold displacement in, at the package vertices `duv.vmap`: in an
    atlas package the surface frames smoothed further than the shading frames `fr`
    (DISP_SMOOTH), else `fr`; the model axes (T = +X, B = +Y, N = +Z) on the mouth's rigid
    parts and the eyes (AXIS_KINDS; ICT 256² PupilDilate rel RMS 0.48 -> 0.40%, centroid RMS
    1.5 -> 1.1%); and which vertices those are. Where a lid margin, a lip corner or a nostril curves within a texel, neighbours that share texels turn their frames apart
    and one texel cannot hold both tangent-space values: smoother frames turn less between
    them (ICT 256²: median rel max 5.05 -> 3.66%, worst 47 -> 9%). The shading normal keeps
    its creases. A tooth, a gum ridge curves within a texel: at ICT 256²
    vertices that share texels have surface frames up to 160° apart, so one rigid motion (the
    same model-space displacement at all of them) asks one texel for opposite tangent-space
    values (jawOpen: 51% error at a tooth). In one frame for the whole part it is one smooth
    field. The runtime displaces in these (_DNORMAL, _DTANGENT) and shades with NORMAL.
    `rigid` (per render vertex): the rigid parts when found otherwise (parts/rigid.py);
    default by part name. T is smoothed within each chart: across a chart cut the charts' u
    directions disagree, and smoothing over the cut turned T by up to 150° inside one
    triangle (a point between its vertices then reads the map in a frame none of them has:
    ICT 1024² refined 1→9, eyeLookIn 71% off with a perfect map). Within a chart the eyes
    are smoothed too (smoothed across charts, the iris had been worse than its shading frame:
    now ICT 256² PupilDilate rel RMS 0.85 -> 0.48%)."""
    vm = duv.vmap
    rigid = (named_rigid(mesh) if rigid is None else np.asarray(rigid, bool))[vm]
    rigid = rigid | np.isin(np.array([kind_of(p) for p in mesh.parts] + ["skin"])[mesh.vertex_part()[vm]], AXIS_KINDS)
    out = fr
    if duv.attribute == "TEXCOORD_1" and frame_uv != "texcoord0" and DISP_SMOOTH:
        out, _ = _atlas_frames(mesh, duv, *DISP_SMOOTH, per_chart=True)
    if not rigid.any():
        return out, rigid
    T, B, N, w = (np.array(a, dtype=np.float64) for a in out)
    T[rigid], B[rigid], N[rigid], w[rigid] = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), 1.0
    return (T, B, N, w), rigid


def _finish_map(rgb: np.ndarray, fit: TexelFit, uv_d: np.ndarray, moving_d: np.ndarray, dmax: float,
                ids_d: np.ndarray | None = None) -> np.ndarray:
    """The fitted texels `rgb` (H, W, 3; capped in place) as the stored RGBA map: weight A = 1
    where the field is defined for this map (texels the moving vertices read, and fitted
    texels above noise; a vertex moving less than 1e-4 of the largest displacement counts as
    still), RGB zero elsewhere; then one ring of dilation so neighbourhood stages (skin
    springs, wrinkle derivatives) see values past the border. `ids_d`: the bilinear footprints'
    texels of uv_d (bilinear_weights(uv_d)[0]), the same for every map of a bake."""
    # where neighbours that move differently share texels, least squares can push a texel far
    # past any vertex's displacement (17 cm on ICT jawOpen's 4.2): cap texels at OVERSHOOT x dmax
    norm = norm3(rgb)
    over = norm > OVERSHOOT * dmax
    rgb[over] *= (OVERSHOOT * dmax / norm[over])[:, None]
    a = np.abs(rgb)
    mag = np.maximum(np.maximum(a[:, :, 0], a[:, :, 1]), a[:, :, 2])
    peak = float(mag.max()) if mag.size else 0.0
    keep = fit.domain & (mag > 1e-4 * peak)
    if ids_d is None:
        keep |= footprint_mask(uv_d[moving_d], fit.size)
    else:
        keep.ravel()[ids_d[moving_d].ravel()] = True
    out = np.zeros(rgb.shape[:2] + (4,))
    np.copyto(out[:, :, :3], rgb, where=keep[:, :, None])
    out[:, :, 3] = keep
    # only outside the fitted domain: inside, fitted values stand (the ring reads kept texels only)
    ring, grown = dilate_ring(rgb, keep, ~fit.domain)
    flat = out.reshape(-1, 4)
    flat[ring, :3] = grown
    flat[ring, 3] = 1.0
    return out


WRINKLE_FILES = {"compressed": "textures/wrinkle_compress.png", "stretched": "textures/wrinkle_stretch.png"}


def _draw_wrinkles(w, synth, kind: str) -> None:
    """Draw one synthesised wrinkle map (wrinkles.py) into its PNG."""
    from PIL import Image

    Image.fromarray(synth.draw(kind)).save(w.path(WRINKLE_FILES[kind]), compress_level=PNG_LEVEL)


def _wrinkle_textures(synth, drawing, notes: list[str]) -> dict:
    """Wait for the wrinkle maps `drawing` (workers.Task per map); their manifest entries."""
    for t in drawing:
        t.result()
    summary = synth.summary()
    notes.append(f"wrinkle maps synthesised from the deformation maps (--wrinkles auto): "
                 f"{summary['compressed_regions']} compressed and {summary['stretched_regions']} stretched regions, "
                 f"grooves {summary['spacing_mm']} mm apart and {summary['depth_mm']} mm deep, "
                 f"{summary['resolution'][0]}x{summary['resolution'][1]} on the deformation UV")
    return {"wrinkle_compress": WRINKLE_FILES["compressed"], "wrinkle_stretch": WRINKLE_FILES["stretched"]}


class _Field:
    """task.result()[key], when asked (write_textures takes the albedo this way)."""

    def __init__(self, task, key):
        self.task, self.key = task, key

    def result(self):
        return self.task.result()[self.key]


def _timed(fn, *args):
    """(fn(*args), seconds it took): a worker's own time for report.json's timings."""
    t0 = time.perf_counter()
    return fn(*args), time.perf_counter() - t0


def _orthogonal_to(T, N):
    """T made unit and ⟂ N (Gram-Schmidt; the fallback tangent where T ∥ N)."""
    from .frames import _fallback_tangent
    T = T - (T * N).sum(1, keepdims=True) * N
    ln = np.linalg.norm(T, axis=1)
    bad = ln < 1e-9
    T[bad] = _fallback_tangent(N[bad])
    ln[bad] = 1.0
    return T / ln[:, None]


def uv0_frames(mesh, vm, N):
    """The TEXCOORD_0 frame (T0, B0, N, w0) of the package vertices `vm` in an atlas package:
    the same T and handedness a TEXCOORD_0 package of this mesh has in TANGENT (tangent_frames
    over the artist's UVs, on the mesh's own vertices), made ⟂ this package's NORMAL `N`.
    Normal maps painted on TEXCOORD_0 are read in it, so they shade the same in both kinds."""
    T, _, _, w = tangent_frames(mesh.positions, mesh.faces, None, mesh.uv, weld=mesh.weld)
    T0 = _orthogonal_to(T[vm], N)
    return T0, w[vm, None] * np.cross(N, T0), N, w[vm]


def lod_bound(level: int) -> dict:
    """Level `level`'s per-map bound: level 0's. Every vertex of a coarser level is a level-0
    vertex with its UVs and frame (lods.py), so the maps give each exactly what they give it on
    level 0 and no level has a reason to be worse (CONTRACTS.md). (Until session 4 levels were
    placed between level-0 vertices and got level 0's bound doubled per level.)"""
    return dict(ERROR_BOUND)


def _write_geometry(w, mesh, duv, fr, dfr, lods, map_entries, names, D, size, precision, threshold, report_maps,
                    material=None):
    """geometry/lod0.glb (the measured mesh) and, with lods > 1, the coarser levels. `fr`: the
    shading frames (NORMAL, TANGENT), `dfr` the displacement frames (written as _DNORMAL,
    _DTANGENT where they are not `fr`). `material`: (N,) index into geometry.materials per mesh
    vertex, written to every level as _MATERIAL (a coarser level's vertex takes its level-0
    source's, Lod.pick)."""
    vm = duv.vmap
    T, B, N, wsign = fr
    uv0 = mesh.uv[vm] if mesh.uv is not None else duv.uv
    attrs = {"POSITION": mesh.positions[vm], "NORMAL": N, "TANGENT": np.c_[T, wsign], "TEXCOORD_0": uv0}
    if dfr is not fr:
        attrs["_DNORMAL"], attrs["_DTANGENT"] = dfr[2], np.c_[dfr[0], dfr[3]]
    fr0 = None
    if duv.attribute == "TEXCOORD_1":
        attrs["TEXCOORD_1"] = duv.uv
        if mesh.uv is not None:
            fr0 = uv0_frames(mesh, vm, N)
            attrs["_TANGENT0"] = np.c_[fr0[0], fr0[3]]
    if not duv.deform.all():
        attrs["_DEFORM"] = duv.deform.astype(np.float64)
    if material is not None:
        attrs["_MATERIAL"] = np.asarray(material, dtype=np.float64)[vm]
    write_glb(w.path("geometry/lod0.glb"), attrs, duv.faces)
    files, vcounts, tcounts = ["geometry/lod0.glb"], [int(len(vm))], [int(len(duv.faces))]
    lod_reports = []
    if lods and lods > 1:
        from .lods import carried_frames, make_lods
        levels = make_lods(mesh, duv, lods, motion=D)
        from .package.exr import read_map
        maps = {m["name"]: read_map(w.dir / m["file"])[0] for m in map_entries}
        for li, lod in enumerate(levels[1:] if len(levels) == lods else levels, start=1):
            lmesh, lduv = lod
            # level 0's frames carried over: the maps hold displacements in them (lods.py)
            lvm = lduv.vmap
            lfr = tuple(a[lvm] for a in carried_frames(lod, fr))
            ldfr = lfr if dfr is fr else tuple(a[lvm] for a in carried_frames(lod, dfr))
            la = {"POSITION": lmesh.positions[lvm], "NORMAL": lfr[2], "TANGENT": np.c_[lfr[0], lfr[3]],
                  "TEXCOORD_0": (lmesh.uv[lvm] if lmesh.uv is not None else lduv.uv)}
            if dfr is not fr:
                la["_DNORMAL"], la["_DTANGENT"] = ldfr[2], np.c_[ldfr[0], ldfr[3]]
            if duv.attribute == "TEXCOORD_1":
                la["TEXCOORD_1"] = lduv.uv
                if fr0 is not None:
                    l0 = carried_frames(lod, (fr0[0], fr0[1], N, fr0[3]))
                    la["_TANGENT0"] = np.c_[_orthogonal_to(l0[0][lvm], lfr[2]), l0[3][lvm]]
            if not lduv.deform.all():
                la["_DEFORM"] = lduv.deform.astype(np.float64)
            if material is not None:
                la["_MATERIAL"] = np.asarray(lod.pick(material), dtype=np.float64)[lvm]
            rel = f"geometry/lod{li}.glb"
            write_glb(w.path(rel), la, lduv.faces)
            files.append(rel)
            vcounts.append(int(len(lvm)))
            tcounts.append(int(len(lduv.faces)))
            lod_reports.append({"file": rel, "vertices": int(len(lvm)), "triangles": int(len(lduv.faces)),
                                "on_level0": round(float(lod.on_level0().mean()), 4),
                                "notes": list(getattr(lod, "notes", []))})
            # the LOD's own error needs its vertices' true displacement: level 0's field at the
            # level-0 surface point each stands for (Lod.truth); relative to level 0's largest
            # displacement, gated like level 0's (check) against lod_bound(li)
            for rm, m in zip(report_maps, map_entries):
                si = names.index(m["name"])
                d = lod.truth(D[si])[lvm]
                moving = np.linalg.norm(d, axis=1) > threshold
                e = measure(maps[m["name"]], lduv.uv, ldfr, d, moving, lduv.deform)
                dmax = m["max_displacement"]
                be = {k: e[k] for k in ("rms", "max", "vertices", "uncovered")}
                be.update(rel_rms=e["rms"] / dmax if dmax > 0 else 0.0, rel_max=e["max"] / dmax if dmax > 0 else 0.0)
                rm.setdefault("lod_errors", []).append({"lod": li, **be})
                m.setdefault("lod_errors", []).append({"lod": li, "error": be, "bound": lod_bound(li)})
    return files, vcounts, tcounts, lod_reports
