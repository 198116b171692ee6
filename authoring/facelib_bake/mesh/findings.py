"""The registry of mesh checks behind `facelib-bake validate` (and the bake's report.json).

Each check is a function of the loaded mesh (and the options) returning Findings; they run
in registry order. Checks that need clean input are skipped when an earlier error makes
them meaningless (no UVs: no UV checks; NaN coordinates: no geometry on those faces).

Severity rule: `error` = the mesh cannot be baked or rendered correctly as it is (NaN, no
UVs, UVs mirrored as a whole, normals pointing both ways); `warning` = the baker works
around it (TEXCOORD_1 atlas, skipped faces) or the result degrades locally (seams, texel
conflicts); `info` = worth knowing, nothing to do.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..findings import Finding, Findings
from .load import GLTF_SUFFIXES, FaceMesh, check_obj_materials


@dataclass
class Check:
    name: str
    needs_uv: bool
    run: Callable[..., list[Finding]]


def _checks() -> list[Check]:
    from . import topology as t
    from ..uv import overlap as o
    from ..uv import seams as s
    from ..uv import density as d
    from . import face_region as r
    return [
        Check("materials", False, lambda m, ctx: check_obj_materials(m)),
        Check("nan", False, lambda m, ctx: t.check_nan(m)),
        Check("degenerate", False, lambda m, ctx: t.check_degenerate(m)),
        Check("duplicate", False, lambda m, ctx: t.check_duplicate(m)),
        Check("edges", False, lambda m, ctx: t.check_edges(m)),
        Check("coincident", False, lambda m, ctx: t.check_coincident(m)),
        Check("holes", False, lambda m, ctx: r.check_holes(m, ctx.region(m))),
        Check("uv_present", False, lambda m, ctx: o.check_uv_present(m)),
        Check("tiles", True, lambda m, ctx: o.check_tiles(m)),
        Check("orientation", True, lambda m, ctx: o.check_orientation(m, ctx.is_gltf)),
        Check("overlap", True, lambda m, ctx: o.check_overlap(m)),
        Check("seams", True, lambda m, ctx: s.check_seams_in_face(m, ctx.region(m))),
        Check("texel_density", True, lambda m, ctx: d.check_texel_conflicts(m, ctx.map_size, ctx.region(m),
                                                                              ctx.displacements)
              if ctx.map_size else []),
    ]


class _Context:
    def __init__(self, mesh: FaceMesh, map_size: int | None, displacements=None):
        self.map_size = map_size
        self.displacements = displacements
        self.is_gltf = str(mesh.source).lower().endswith(tuple(GLTF_SUFFIXES))
        self._region = None

    def region(self, mesh):
        if self._region is None:
            from .face_region import find_face_region
            self._region = find_face_region(mesh)
        return self._region


def _drop_bad_faces(mesh: FaceMesh) -> FaceMesh:
    """The mesh without faces that touch NaN positions or UVs (reported separately)."""
    ok = np.isfinite(mesh.positions).all(axis=1)
    if mesh.uv is not None:
        ok &= np.isfinite(mesh.uv).all(axis=1)
    keep = ok[mesh.faces].all(axis=1)
    if keep.all():
        return mesh
    from dataclasses import replace
    return replace(mesh, faces=mesh.faces[keep], face_part=mesh.face_part[keep])


def validate_mesh(mesh: FaceMesh, map_size: int | None = None,
                  displacements: dict[str, np.ndarray] | None = None, region=None) -> Findings:
    """Every check of the registry on `mesh`; `map_size` adds the texel-density check for
    deformation maps of that size (uv.texel_conflict). `displacements` {shape name: (N, 3)
    target − neutral per render vertex} lets that check measure which vertices move
    differently instead of guessing it from the geometry. `region`: find_face_region(mesh),
    when the caller has it already (the bake: ~1 s on ICT)."""
    out = Findings()
    ctx = _Context(mesh, map_size, displacements)
    checks = _checks()
    # NaN positions/UVs are reported on the mesh as loaded; every other check runs on the
    # faces that remain without them.
    first = {c.name: c.run(mesh, ctx) for c in checks if c.name in ("nan", "uv_present")}
    clean = _drop_bad_faces(mesh)
    if region is not None and clean is mesh:
        ctx._region = region
    for c in checks:
        if c.name in first:
            out.extend(first[c.name])
        elif len(clean.faces) and not (c.needs_uv and mesh.uv is None):
            out.extend(c.run(clean, ctx))
    return out
