"""Does the template hold on faces it was not tuned on (issue 10)? ICT-FaceKit's neutral and
identity-like variants of it (variants.py), each with the artist's expression deltas added as
the truth, measured where each shape really moves:

- per AU row of compare.ICT_PAIRS: the cosine (k fitted, NNLS) between the muscle's
  displacement and the blend shape's over every render vertex (all parts) the shape moves
  more than 10% of its largest displacement;
- the blink: the largest distance left between the upper lid margin at full weight and the
  lower margin (compare.lid_gap), in mm;
- optionally the same from a package baked at a given map size, the maps read back at the
  glb's vertices through their tangent frames, as the runtime sees them.
"""
from __future__ import annotations

import json
import shutil
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..mesh.load import load_mesh, obj_positions
from . import compare
from .fields import muscle_fields, rig_skin
from .frame import fit_frame
from .landmarks import read_landmarks
from .place import place
from .template import load_template
from .variants import Variant, random_variants, warp

CM = 10.0     # ICT-FaceKit is in cm: mm per model unit
# the bounds: the required rows of issue 3, the jaw, the lids
BOUNDS = {"AU1": 0.7, "AU2": 0.7, "AU4": 0.7, "AU12": 0.7, "AU15": 0.7, "AU26": 0.85, "AU27": 0.85, "AU45": 0.7, "AU5": 0.7}
LID_GAP_MM = 0.5


def write_variant(ict: Path, v: Variant | None, out: Path, with_mtl: bool = False) -> Path:
    """The ICT neutral OBJ with its `v` lines warped (faces, UVs, usemtl lines unchanged), in
    `out`; without its .mtl unless with_mtl (the part names then come from usemtl)."""
    src = ict / "generic_neutral_mesh.obj"
    out.mkdir(parents=True, exist_ok=True)
    dst = out / src.name
    if v is None:
        shutil.copy(src, dst)
    else:
        P = obj_positions(src)
        mesh = load_mesh(src)
        lm = read_landmarks(ict / "vertex_indices.json", mesh)
        W = warp(P, v, fit_frame(lm), lm)
        lines, k = [], 0
        with open(src) as fh:
            for line in fh:
                if line.startswith("v "):
                    line = f"v {W[k, 0]:.6f} {W[k, 1]:.6f} {W[k, 2]:.6f}\n"
                    k += 1
                lines.append(line)
        dst.write_text("".join(lines))
    if with_mtl:
        for mtl in ict.glob("*.mtl"):
            shutil.copy(mtl, out / mtl.name)
    return dst


@lru_cache(maxsize=None)
def _ict_positions(path: str, mtime_ns: int) -> np.ndarray:
    """An ICT OBJ's `v` lines, read once per process (every face measured takes ICT's deltas:
    the same ~40 target files for the neutral and each variant); keyed by mtime too."""
    P = obj_positions(path)
    P.flags.writeable = False
    return P


def _ict_obj(path: Path) -> np.ndarray:
    return _ict_positions(str(path), path.stat().st_mtime_ns)


def _truth(ict: Path, mesh, shapes) -> dict[str, np.ndarray]:
    """shape -> ICT's delta per render vertex of `mesh` (a variant keeps ICT's vertex order)."""
    base = _ict_obj(ict / "generic_neutral_mesh.obj")
    idx = cKDTree(obj_positions(mesh.source)).query(mesh.positions)[1]
    return {s: (_ict_obj(ict / f"{s}.obj") - base)[idx] for s in shapes}


def package_displacements(pkg: Path, positions: np.ndarray) -> dict[str, np.ndarray]:
    """Map name -> model-space displacement at each of `positions` (the mesh's render vertices),
    read back from the package: glb lod0 displacement frames and deformation UVs, EXR texels
    (bilinear, weighted by alpha), taken at the glb vertex at the same position."""
    from ..frames import from_tangent
    from ..package.exr import read_map
    from ..package.glb import displacement_frame, read_glb
    from ..raster import sample_bilinear
    man = json.loads((pkg / "package.json").read_text())
    attrs, _, _ = read_glb(pkg / man["geometry"]["lods"][0])
    duv = attrs[man["geometry"]["deformation_uv"]]
    T, B, N = displacement_frame(attrs)
    near = cKDTree(attrs["POSITION"]).query(positions)[1]
    out = {}
    for e in man["maps"]:
        rgba, _ = read_map(pkg / e["file"])
        d = from_tangent(sample_bilinear(rgba[:, :, :3] * rgba[:, :, 3:4], duv), (T, B, N))
        out[e["name"]] = d[near]
    return out


BLINK = {"orbicularis_oculi_palpebral_upper_R": [36, 37, 38, 39], "orbicularis_oculi_palpebral_upper_L": [45, 44, 43, 42]}


def lid_gaps(skin, lm, disp: dict, positions) -> dict[str, float]:
    """Blink muscle -> lid gap at full weight (mm), the margins taken from the skin's eye
    openings (not from the rig, so a rig that misplaces them cannot hide it)."""
    from .frame import fit_frame
    from .openings import lid_margins
    fr = fit_frame(lm)
    out = {}
    for name, ids in BLINK.items():
        upper, lower, _ = lid_margins(skin, ids, lm, fr)
        out[name] = CM * compare.lid_gap(upper, lower, disp[name], positions)
    return out


def measure_face(name: str, obj: Path, ict: Path, describe: str = "", package_size: int = 0, workdir: Path | None = None,
                 rows: list | None = None):
    """One face (an OBJ in ICT's vertex order): cosines per row (default: every ICT pair), lid
    gaps, and with package_size the same from a package baked into workdir."""
    from ..cli import main as cli
    mesh = load_mesh(obj)
    lm = read_landmarks(ict / "vertex_indices.json", mesh)
    rig = place(mesh, load_template(), lm, "vertex_indices.json")
    skin = rig_skin(mesh, rig)
    fields = {n: skin.scatter(d) for n, d in muscle_fields(skin, rig).items()}
    rows = rows or list(compare.expand())
    truth = _truth(ict, mesh, {s for _, _, s in rows})
    res = {"face": name, "describe": describe, "iod_mm": rig["frame"]["iod"] * CM,
           "fields": compare.render_similarity(rows, fields, truth),
           "lid_gap_mm": lid_gaps(skin, lm, fields, mesh.positions),
           "rigid_positions": skin.P[skin.is_rigid]}
    if package_size:
        rig_path = workdir / f"{name}.muscles.json"
        rig_path.write_text(json.dumps(rig))
        pkg = workdir / f"{name}.facepkg"
        # the bake's own error bounds are the bake's business (issue 10's 256² part): a package
        # written above them is still measured here, its return code reported beside
        res["bake_rc"] = cli(["bake", str(obj), "--muscles", str(rig_path), "--out", str(pkg), "--map-size",
                              str(package_size), "-q"])
        if not (pkg / "package.json").is_file():
            raise RuntimeError(f"bake of {name} wrote no package (rc {res['bake_rc']})")
        back = package_displacements(pkg, mesh.positions)
        res["package_size"] = package_size
        res["package"] = compare.render_similarity(rows, back, truth)
        res["package_lid_gap_mm"] = lid_gaps(skin, lm, back, mesh.positions)
    res["failures"] = failures(res)
    res["ok"] = not res["failures"]
    return res


def failures(res: dict) -> list[str]:
    bad = []
    for key in ("fields", "package"):
        for r in res.get(key, []):
            b = BOUNDS.get(r["au"].rstrip("RL"))
            if b is not None and r["cosine"] < b:
                bad.append(f"{key} {r['au']} {r['shape']} {r['cosine']:.3f} < {b}")
    for key in ("lid_gap_mm", "package_lid_gap_mm"):
        for m, g in res.get(key, {}).items():
            if g > LID_GAP_MM:
                bad.append(f"{key} {m} {g:.2f} mm > {LID_GAP_MM}")
    return bad


def evaluate(ict: Path, n_variants: int, seed: int = 10, package_size: int = 0, workdir: Path = Path("."),
             package_faces: set[str] | None = None) -> list[dict]:
    """ICT-FaceKit's neutral (copied without its .mtl) and n variants; package_size > 0 also
    bakes and reads back the faces named in package_faces (default: all)."""
    faces = [("ict", None)] + [(v.name, v) for v in random_variants(n_variants, seed)]
    out = []
    for name, v in faces:
        obj = write_variant(ict, v, workdir / name)
        size = package_size if package_faces is None or name in package_faces else 0
        out.append(measure_face(name, obj, ict, v.describe() if v else "ICT-FaceKit generic neutral (OBJ without its .mtl)",
                                size, workdir))
    return out


def table(results: list[dict]) -> str:
    rows = [r["au"] + " " + r["shape"] for r in results[0]["fields"]]
    lines = []
    for key in ("fields", "package"):
        have = [res for res in results if key in res]
        if not have:
            continue
        size = f", maps read back at {have[0]['package_size']}²" if key == "package" else ""
        lines.append(f"cosine over vertices moved > 10% ({key}{size})")
        lines.append(f"{'AU shape':26}" + "".join(f"{res['face'][:9]:>10}" for res in have))
        for i, label in enumerate(rows):
            au = label.split()[0].rstrip("RL")
            mark = "*" if au in BOUNDS else " "
            lines.append(f"{label:25}{mark}" + "".join(f"{res[key][i]['cosine']:10.3f}" for res in have))
    for key in ("lid_gap_mm", "package_lid_gap_mm"):
        have = [res for res in results if key in res]
        for m in (have[0][key] if have else []):
            lines.append(f"{key + ' ' + m[-8:]:28}" + "".join(f"{res[key][m]:10.2f}" for res in have))
    for res in results:
        lines.append(f"{res['describe']} (IOD {res['iod_mm']:.1f} mm): " + ("ok" if res["ok"] else "; ".join(res["failures"])))
    lines.append("* = bounded (AU1/2/4/12/15/5/45 >= 0.7, AU26/27 jaw >= 0.85), lid gap <= 0.5 mm")
    return "\n".join(lines)
