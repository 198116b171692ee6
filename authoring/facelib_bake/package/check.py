"""The package gate behind `facelib-bake check`: every rule of docs/DESIGN.md §2 and
docs/CONTRACTS.md that can be verified from the package alone.

Each finding's code names its family (the JUnit test case it lands in):

| family      | codes |
|---|---|
| schema      | pkg.json, pkg.schema |
| files       | pkg.missing_file, pkg.path_escape, pkg.duplicate_name, pkg.unreferenced, pkg.jaw_map |
| exr         | exr.unreadable, exr.layout, exr.window, exr.size, exr.channels, exr.type, exr.nan, exr.alpha_range |
| regions     | map.region, map.region_loose, map.empty, map.max_displacement |
| glb         | glb.invalid, glb.attribute, glb.deformation_uv, glb.count, glb.nan, glb.frame, glb.uv_range, glb.bounds, glb.deform_flag |
| bake_error  | bake.error_bound, bake.uncovered, bake.no_bound, bake.report_mismatch, bake.between_vertices, bake.lod_error_bound, bake.lod_uncovered |
| textures    | tex.unreadable |
| expressions | expr.unknown_map |
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FaceLibError
from ..findings import Findings
from .read import MANIFEST, open_package, read_exr_raw, read_json, resolve_inside
from .schema import schema_errors

FAMILIES = ("schema", "files", "exr", "regions", "glb", "bake_error", "textures", "expressions")
_PREFIX = {"pkg.json": "schema", "pkg.schema": "schema", "pkg": "files", "exr": "exr", "map": "regions",
           "glb": "glb", "bake": "bake_error", "tex": "textures", "expr": "expressions"}
REQUIRED_ATTRIBUTES = ("POSITION", "NORMAL", "TANGENT", "TEXCOORD_0")
FRAME_TOL = 1e-3


def family(code: str) -> str:
    return _PREFIX.get(code) or _PREFIX.get(code.split(".")[0], "files")


class _Checker:
    def __init__(self, root: Path):
        self.root = root
        self.f = Findings()
        self.manifest: dict = {}

    # --- helpers ---------------------------------------------------------------------
    def add(self, code, severity, message, fix, file=None, count=1, **kw):
        self.f.add(code, severity, message, fix, count=count, file=file, **kw)

    def path(self, rel, what: str) -> Path | None:
        """A referenced file, or None after reporting why it cannot be used (a value that is
        not a string at all is the schema's finding, not a path's)."""
        if not isinstance(rel, str):
            return None
        p, escape, missing = resolve_inside(self.root, rel)
        if escape:
            self.add("pkg.path_escape", "error", f"{what} {rel!r}: {escape}",
                     "give a relative path inside the package, without '..' and without links that leave it",
                     file=str(rel))
            return None
        if missing:
            self.add("pkg.missing_file", "error", f"{what} {rel!r}: {missing}",
                     "re-bake the package, or remove the entry from package.json", file=str(rel))
            return None
        return p

    def json_file(self, rel: str, schema: str | None, what: str):
        p = self.path(rel, what)
        if p is None:
            return None
        doc, why = read_json(p)
        if why:
            self.add("pkg.json", "error", f"{rel}: {why}", "re-bake the package (the file is damaged)", file=rel)
            return None
        if schema:
            try:
                errs = schema_errors(doc, schema)
            except Exception as e:      # fail closed: a check that cannot run is an error finding
                self.add("pkg.schema_missing", "error", f"{rel}: cannot check against {schema}.schema.json ({e})",
                         "reinstall facelib-bake: its schemas ship inside the Python package", file=rel)
                return doc
            if errs:
                shown = "; ".join(errs[:3]) + (f"; … ({len(errs) - 3} more)" if len(errs) > 3 else "")
                self.add("pkg.schema", "error", f"{rel} breaks schemas/{schema}.schema.json: {shown}",
                         "fix the listed fields (the schema is the contract the runtime reads)", file=rel, count=len(errs))
        return doc

    # --- the checks ----------------------------------------------------------------------
    def run(self) -> Findings:
        m = self.json_file(MANIFEST, "package", "the manifest")
        if not isinstance(m, dict):
            return self.f
        self.manifest = m
        maps = [e for e in m.get("maps", []) if isinstance(e, dict)] if isinstance(m.get("maps"), list) else []
        self.check_names(maps)
        referenced = {MANIFEST}
        for key, schema in (("expressions", "expressions"), ("report", "report"), ("muscles", "muscles")):
            if isinstance(m.get(key), str):
                referenced.add(m[key])
                doc = self.json_file(m[key], schema, f"{key} file")
                if key == "expressions" and isinstance(doc, dict):
                    self.check_expressions(doc, maps, m[key])
                if key == "report" and isinstance(doc, dict):
                    self.check_report(doc, maps, m[key])
        tex = m.get("textures") if isinstance(m.get("textures"), dict) else {}
        for kind, rel in tex.items():
            referenced.add(rel)
            p = self.path(rel, f"texture {kind}")
            if p is not None:
                self.check_texture(p, rel)
        for part in m.get("parts", []) if isinstance(m.get("parts"), list) else []:
            for key in ("file", "texture"):
                if isinstance(part, dict) and isinstance(part.get(key), str):
                    referenced.add(part[key])
                    self.path(part[key], f"part {part.get('name', '?')} {key}")
        jaw = m.get("jaw")
        names = {e.get("name") for e in maps if isinstance(e.get("name"), str)}
        if isinstance(jaw, dict) and isinstance(jaw.get("map"), str) and jaw["map"] not in names:
            self.add("pkg.jaw_map", "error", f"jaw.map {jaw['map']!r} is not one of the package's maps",
                     "re-bake, or name the jaw map in the --parts file's \"jaw\"", file=MANIFEST)
        geo = m.get("geometry") if isinstance(m.get("geometry"), dict) else {}
        lods = geo.get("lods") if isinstance(geo.get("lods"), list) else []
        for i, rel in enumerate(lods):
            referenced.add(rel)
            p = self.path(rel, f"level of detail {i}")
            if p is not None:
                self.check_glb(p, rel, i, geo)
        res = m.get("map_resolution")
        prec = m.get("map_precision")
        for e in maps:
            referenced.add(e.get("file"))
            p = self.path(e.get("file"), f"map {e.get('name', '?')}")
            if p is not None:
                self.check_map(p, e, res, prec)
            self.check_bake_error(e)
        # the package's own JSON files are checked even when the manifest does not name them
        for rel, schema in (("expressions.json", "expressions"), ("report.json", "report"), ("muscles.json", "muscles")):
            if rel not in referenced and (self.root / rel).is_file():
                self.json_file(rel, schema, f"{schema} file")
                referenced.add(rel)
                self.add("pkg.unreferenced", "warning", f"{rel} is in the package but package.json does not name it",
                         f"add \"{schema}\": \"{rel}\" to package.json, or remove the file", file=rel)
        self.check_unreferenced(referenced)
        return self.f

    def check_names(self, maps):
        seen: dict[str, int] = {}
        for e in maps:
            if isinstance(e.get("name"), str):
                seen[e["name"]] = seen.get(e["name"], 0) + 1
        dup = [n for n, k in seen.items() if k > 1]
        if dup:
            self.add("pkg.duplicate_name", "error", f"map names used more than once: {', '.join(map(str, dup))}",
                     "give every map its own name (expressions address maps by name)", file=MANIFEST, count=len(dup))

    def check_unreferenced(self, referenced):
        ref = {str(r) for r in referenced if isinstance(r, str)}
        extra = []
        for sub in ("maps", "geometry"):
            d = self.root / sub
            if d.is_dir():
                extra += [str(p.relative_to(self.root)) for p in sorted(d.rglob("*")) if p.is_file()
                          and str(p.relative_to(self.root)) not in ref]
        if extra:
            self.add("pkg.unreferenced", "warning", f"{len(extra)} file(s) the manifest does not name: {', '.join(extra[:5])}",
                     "remove them or add them to package.json", count=len(extra), file=extra[0])

    def check_texture(self, p: Path, rel: str):
        from PIL import Image

        try:
            with Image.open(p) as im:
                im.verify()
        except Exception as e:
            self.add("tex.unreadable", "error", f"{rel}: not a readable image ({e})",
                     "re-export the texture as PNG", file=rel)

    def check_map(self, p: Path, e: dict, res, prec):
        rel = e.get("file")
        name = e.get("name", "?")
        try:
            x = read_exr_raw(p)
        except FaceLibError as err:
            self.add("exr.unreadable", "error", f"map {name}: {err}", "re-bake the map (the EXR is damaged)", file=rel)
            return
        if x.tiled:
            self.add("exr.layout", "error", f"map {name}: tiled EXR; the runtime reads scanline EXR",
                     "write scanline EXR (facelib-bake does)", file=rel)
        if x.data_origin != (0, 0) or x.size != x.display:
            self.add("exr.window", "error",
                     f"map {name}: data window {x.size} at {x.data_origin} differs from the display window {x.display} at (0, 0)",
                     "write the whole map: data window = display window = (0,0)-(W-1,H-1)", file=rel)
        if isinstance(res, list) and len(res) == 2 and all(isinstance(v, int) for v in res) and tuple(x.size) != tuple(res):
            self.add("exr.size", "error", f"map {name}: {x.size[0]}x{x.size[1]} texels, the manifest says {res[0]}x{res[1]}",
                     "re-bake: every map of a package has the manifest's map_resolution", file=rel)
        names = sorted(x.channels)
        if names != ["A", "B", "G", "R"]:
            self.add("exr.channels", "error", f"map {name}: channels {','.join(names) or 'none'}, not exactly R,G,B,A",
                     "store RGB = tangent-space displacement and A = weight, nothing else", file=rel)
        kinds = set(x.types.values())
        want = {"half": "half", "float": "float"}.get(prec)
        if len(kinds) > 1 or (want and kinds and kinds != {want}):
            desc = ", ".join(f"{c} {t}" for c, t in sorted(x.types.items()))
            self.add("exr.type", "error", f"map {name}: channel types {desc}; the manifest says all {prec}",
                     "write every channel with the manifest's map_precision", file=rel)
        rgba = np.zeros((x.size[1], x.size[0], 4), np.float32)
        for k, c in enumerate("RGBA"):
            if c in x.channels and x.channels[c].shape == rgba.shape[:2]:
                rgba[:, :, k] = x.channels[c].astype(np.float32)
        bad = ~np.isfinite(rgba)
        if bad.any():
            ys, xs = np.nonzero(bad.any(axis=2))
            self.add("exr.nan", "error", f"map {name}: {int(bad.any(axis=2).sum())} texels hold NaN or Inf (first at x={xs[0]}, y={ys[0]})",
                     "re-bake the map; a map must be finite everywhere", file=rel, count=int(bad.any(axis=2).sum()),
                     uv=[((xs[0] + 0.5) / x.size[0], 1 - (ys[0] + 0.5) / x.size[1])])
            rgba = np.where(bad, 0.0, rgba)
        a = rgba[:, :, 3]
        if (a < 0).any() or (a > 1).any():
            self.add("exr.alpha_range", "error", f"map {name}: weight A outside [0, 1] (min {a.min():.3g}, max {a.max():.3g})",
                     "A is a weight in [0, 1]", file=rel, count=int(((a < 0) | (a > 1)).sum()))
        self.check_region(rgba, e, rel)

    def check_region(self, rgba, e, rel):
        name = e.get("name", "?")
        region = e.get("region")
        nz = (rgba[:, :, 3] != 0) | (np.abs(rgba[:, :, :3]).max(axis=2) > 0)
        h, w = nz.shape
        if not nz.any():
            self.add("map.empty", "warning", f"map {name}: no texel is non-zero", "drop the map, it does nothing", file=rel)
            return
        ys, xs = np.nonzero(nz)
        actual = [int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())]
        if not (isinstance(region, list) and len(region) == 4 and all(isinstance(v, int) for v in region)):
            return   # the schema reports it
        x0, y0, x1, y1 = region
        if x0 > x1 or y0 > y1 or x1 >= w or y1 >= h:
            self.add("map.region", "error", f"map {name}: region {region} is not a box inside the {w}x{h} map",
                     f"set region to the texel bounding box of the map's non-zero texels, {actual}", file=rel)
            return
        outside = nz.copy()
        outside[y0:y1 + 1, x0:x1 + 1] = False
        if outside.any():
            k = int(outside.sum())
            oy, ox = np.nonzero(outside)
            self.add("map.region", "error",
                     f"map {name}: {k} non-zero texels lie outside the region {region} (the pixels span {actual}); "
                     "the runtime skips them", f"set region to {actual}", file=rel, count=k,
                     uv=[((ox[0] + 0.5) / w, 1 - (oy[0] + 0.5) / h)])
        elif actual != list(region):
            self.add("map.region_loose", "warning", f"map {name}: region {region} is larger than the pixels' box {actual}",
                     f"set region to {actual} so composition skips more", file=rel)
        md = e.get("max_displacement")
        if isinstance(md, (int, float)) and md > 0:
            enc = float(np.linalg.norm(rgba[:, :, :3] * rgba[:, :, 3:4], axis=2).max())
            # bilinear sampling cannot exceed the largest texel; a fitted map may overshoot a little
            if enc < 0.75 * md or enc > 4.0 * md:
                self.add("map.max_displacement", "warning",
                         f"map {name}: the largest |A·RGB| is {enc:.4g}, the manifest says max_displacement {md:.4g}",
                         "re-bake so the manifest describes the map", file=rel)

    def check_bake_error(self, e):
        name = e.get("name", "?")
        be = e.get("bake_error") if isinstance(e.get("bake_error"), dict) else None
        bound = e.get("bake_error_bound") if isinstance(e.get("bake_error_bound"), dict) else None
        if be is None:
            return   # schema
        if bound is None:
            self.add("bake.no_bound", "info", f"map {name}: no bake_error_bound stored; its bake error is not gated",
                     "bake with facelib-bake, which stores the bound", file=MANIFEST)
        else:
            over = [f"{k} {be[k]:.4g} > {bound[k]:.4g}" for k in ("rel_rms", "rel_max")
                    if isinstance(be.get(k), (int, float)) and isinstance(bound.get(k), (int, float)) and be[k] > bound[k]]
            if over:
                self.add("bake.error_bound", "error", f"map {name}: bake error above its bound ({'; '.join(over)})",
                         "raise --map-size, or give the deforming parts room in UV (a deformation atlas)", file=MANIFEST)
        if isinstance(be.get("uncovered"), int) and be["uncovered"] > 0:
            self.add("bake.uncovered", "error", f"map {name}: {be['uncovered']} moving vertices are reached by no texel",
                     "re-bake with a deformation atlas (--atlas) so every moving vertex is covered", file=MANIFEST,
                     count=be["uncovered"])
        n_lods = len(self.manifest.get("geometry", {}).get("lods", []) or []) if isinstance(
            self.manifest.get("geometry"), dict) else 0
        for le in e.get("lod_errors", []) if isinstance(e.get("lod_errors"), list) else []:
            if not isinstance(le, dict) or not isinstance(le.get("error"), dict):
                continue   # schema
            lod, err, lb = le.get("lod"), le["error"], le.get("bound")
            if isinstance(lod, int) and lod >= n_lods:
                self.add("bake.lod_error_bound", "error", f"map {name}: lod_errors names level {lod}, the package has "
                         f"{n_lods} levels", "re-bake: the errors are measured on the levels written", file=MANIFEST)
                continue
            if isinstance(lb, dict):
                over = [f"{k} {err[k]:.4g} > {lb[k]:.4g}" for k in ("rel_rms", "rel_max")
                        if isinstance(err.get(k), (int, float)) and isinstance(lb.get(k), (int, float)) and err[k] > lb[k]]
                if over:
                    self.add("bake.lod_error_bound", "error",
                             f"map {name}: bake error on level of detail {lod} above its bound ({'; '.join(over)})",
                             "bake fewer --lods, or raise --map-size", file=MANIFEST)
            if isinstance(err.get("uncovered"), int) and err["uncovered"] > 0:
                self.add("bake.lod_uncovered", "error", f"map {name}: {err['uncovered']} moving vertices of level of "
                         f"detail {lod} are reached by no texel", "re-bake the levels", file=MANIFEST,
                         count=err["uncovered"])

    def check_report(self, doc, maps, rel):
        got = {r["name"]: r.get("bake_error") for r in doc.get("maps", []) if isinstance(r, dict) and isinstance(r.get("name"), str)}
        for e in maps:
            r = got.get(e["name"]) if isinstance(e.get("name"), str) else None
            be = e.get("bake_error") if isinstance(e.get("bake_error"), dict) else {}
            if not isinstance(r, dict):
                continue
            diff = [k for k in ("rms", "max", "rel_rms", "rel_max") if isinstance(r.get(k), (int, float))
                    and isinstance(be.get(k), (int, float)) and abs(r[k] - be[k]) > 1e-9 + 1e-6 * abs(be[k])]
            if diff:
                self.add("bake.report_mismatch", "warning",
                         f"map {e.get('name')}: report.json and package.json disagree on {', '.join(diff)}",
                         "re-bake: both are written by the same bake", file=rel)
        for r in doc.get("maps", []) if isinstance(doc.get("maps"), list) else []:
            ce, cb = (r.get(k) if isinstance(r, dict) else None for k in ("centroid_error", "centroid_error_bound"))
            if isinstance(ce, dict) and isinstance(cb, dict):
                over = [f"{k} {ce[k]:.4g} > {cb[k]:.4g}" for k in ("rel_rms", "rel_max")
                        if isinstance(ce.get(k), (int, float)) and isinstance(cb.get(k), (int, float)) and ce[k] > cb[k]]
                if over:
                    self.add("bake.between_vertices", "warning",
                             f"map {r.get('name')}: between vertices (triangle centroids) the map is off the linear "
                             f"interpolation of its vertices ({'; '.join(over)}); LODs, wrinkles and skin springs read it there",
                             "raise --map-size, or give the crowded parts room in the deformation atlas", file=rel)

    def check_expressions(self, doc, maps, rel):
        names = {e["name"] for e in maps if isinstance(e.get("name"), str)}
        exprs = doc.get("expressions") if isinstance(doc.get("expressions"), list) else []
        unknown = sorted({w for ex in exprs if isinstance(ex, dict) and isinstance(ex.get("weights"), dict)
                          for w in ex["weights"] if w not in names})
        if unknown:
            self.add("expr.unknown_map", "error", f"{rel}: expressions weight maps the package does not have: {', '.join(unknown[:8])}",
                     "weights are map names from package.json; remove or rename these", file=rel, count=len(unknown))

    def check_glb(self, p: Path, rel: str, lod: int, geo: dict):
        from .glb import read_glb

        try:
            attrs, tris, _ = read_glb(p)
        except FaceLibError as err:
            self.add("glb.invalid", "error", f"level of detail {lod}: {err}",
                     "re-bake (facelib-bake writes the glb subset of docs/CONTRACTS.md)", file=rel)
            return
        missing = [a for a in REQUIRED_ATTRIBUTES if a not in attrs]
        if missing:
            self.add("glb.attribute", "error", f"level of detail {lod}: no {', '.join(missing)}",
                     "the runtime needs POSITION, NORMAL, TANGENT and TEXCOORD_0 (the baker's tangent frame)", file=rel)
        duv = geo.get("deformation_uv")
        if isinstance(duv, str) and duv not in attrs:
            self.add("glb.deformation_uv", "error",
                     f"level of detail {lod}: the manifest addresses the maps with {duv}, which the glb does not have",
                     "re-bake, or set geometry.deformation_uv to an attribute the glb has", file=rel)
        n, nt = len(attrs.get("POSITION", [])), len(tris)
        for key, have, what in (("vertex_counts", n, "vertices"), ("triangle_counts", nt, "triangles")):
            want = geo.get(key)
            if isinstance(want, list) and all(isinstance(v, int) for v in want):
                if lod >= len(want):
                    self.add("glb.count", "error", f"geometry.{key} has {len(want)} entries for {len(geo.get('lods', []))} levels",
                             "one count per level of detail", file=MANIFEST)
                elif want[lod] != have:
                    self.add("glb.count", "error", f"level of detail {lod}: {have} {what}, the manifest says {want[lod]}",
                             "re-bake so package.json describes the glb", file=rel)
        for name, a in attrs.items():
            if not np.isfinite(a).all():
                self.add("glb.nan", "error", f"level of detail {lod}: {name} holds NaN or Inf",
                         "re-bake; every attribute must be finite", file=rel, count=int((~np.isfinite(a)).any(axis=-1).sum()) if a.ndim > 1 else int((~np.isfinite(a)).sum()))
        keys = [k for k in ("TANGENT", "_TANGENT0", "_DTANGENT") if k in attrs]   # _TANGENT0: the TEXCOORD_0 frame of atlas packages
        if ("_DNORMAL" in attrs) != ("_DTANGENT" in attrs):
            self.add("glb.frame", "error", f"level of detail {lod}: _DNORMAL and _DTANGENT come together (the displacement frame)",
                     "re-bake: the baker writes both or neither", file=rel)
            keys = [k for k in keys if k != "_DTANGENT"]
        if "NORMAL" in attrs and keys and all(np.isfinite(attrs[k]).all() for k in ["NORMAL", *keys, *(["_DNORMAL"] if "_DNORMAL" in attrs else [])]):
            bad, which = np.zeros(len(attrs["NORMAL"]), bool), []
            for tkey in keys:
                tan, nrm = attrs[tkey], attrs["_DNORMAL" if tkey == "_DTANGENT" else "NORMAL"]
                if nrm.ndim != 2 or nrm.shape[1] != 3:
                    self.add("glb.frame", "error", f"level of detail {lod}: _DNORMAL is not VEC3", "re-bake", file=rel)
                    continue
                if tan.ndim != 2 or tan.shape[1] != 4:
                    self.add("glb.frame", "error", f"level of detail {lod}: {tkey} is not VEC4", "re-bake", file=rel)
                    continue
                b_k = ((np.abs(np.linalg.norm(nrm, axis=1) - 1) > FRAME_TOL) | (np.abs(np.linalg.norm(tan[:, :3], axis=1) - 1) > FRAME_TOL)
                       | (np.abs(np.einsum("ij,ij->i", nrm, tan[:, :3])) > FRAME_TOL) | (np.abs(np.abs(tan[:, 3]) - 1) > FRAME_TOL))
                if b_k.any():
                    which.append(tkey)
                bad |= b_k
            if bad.any():
                self.add("glb.frame", "error",
                         f"level of detail {lod}: {int(bad.sum())} vertices have a tangent frame ({', '.join(which)}) that is not unit N, unit T ⟂ N, w = ±1",
                         "re-bake: the baker computes the frame, the runtime never recomputes it", file=rel,
                         count=int(bad.sum()), vertices=np.flatnonzero(bad))
        if isinstance(duv, str) and duv in attrs:
            uv = attrs[duv]
            deform = attrs.get("_DEFORM")
            sel = np.ones(len(uv), bool) if deform is None else np.asarray(deform).reshape(-1) > 0.5
            out = sel & ((uv < 0) | (uv > 1)).any(axis=1)
            if out.any():
                self.add("glb.uv_range", "error", f"level of detail {lod}: {int(out.sum())} deforming vertices have {duv} outside [0, 1]",
                         "deformation UVs must lie in one tile", file=rel, count=int(out.sum()), vertices=np.flatnonzero(out))
        if "_DEFORM" in attrs:
            d = np.asarray(attrs["_DEFORM"]).reshape(-1)
            if not np.isin(d, (0.0, 1.0)).all():
                self.add("glb.deform_flag", "error", f"level of detail {lod}: _DEFORM holds values other than 0 and 1",
                         "_DEFORM is 1 (the maps deform the vertex) or 0 (static)", file=rel)
        bounds = geo.get("bounds")
        if (lod == 0 and isinstance(bounds, list) and len(bounds) == 6 and n and np.isfinite(attrs["POSITION"]).all()
                and all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in bounds)):
            have_b = np.r_[attrs["POSITION"].min(0), attrs["POSITION"].max(0)]
            span = max(float(np.ptp(attrs["POSITION"], axis=0).max()), 1e-9)
            if np.abs(have_b - np.asarray(bounds, float)).max() > 1e-4 * span + 1e-6:
                self.add("glb.bounds", "error", f"geometry.bounds {bounds} differ from lod0's positions {np.round(have_b, 4).tolist()}",
                         "re-bake so package.json describes the glb", file=MANIFEST)


def check_package(path) -> Findings:
    """All findings for the package at `path`. FaceLibError (exit 2) if it is no package."""
    root = open_package(path)
    return _Checker(root).run()
