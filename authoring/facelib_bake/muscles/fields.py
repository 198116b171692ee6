"""Muscle displacement fields at full contraction (k = 1), the sources the baker bakes.

Each field is evaluated once per welded position of the skin (and, for the jaw, of the rigid
teeth/gum/tongue pieces), then spread to the render vertices, so seam-split copies of one
position move together and no vertex is displaced twice.
"""
from __future__ import annotations

import numpy as np

from ..errors import FaceLibError
from ..mesh.load import FaceMesh
from . import jaw, lid, linear, sheet, sphincter
from .frame import FaceFrame
from .skin import Skin, build_skin

FIELDS = {"linear": linear.field, "sheet": sheet.field, "sphincter": sphincter.field, "lid": lid.field}


def _geometry(m: dict) -> dict:
    def arr(v):
        if isinstance(v, dict):
            return {k: arr(x) for k, x in v.items()}
        if isinstance(v, list) and v and not isinstance(v[0], str):
            return np.asarray(v, dtype=np.float64)
        return v
    return arr(m["geometry"])


def rig_skin(mesh: FaceMesh, rig: dict) -> Skin:
    from ..package.schema import schema_errors
    errs = schema_errors(rig, "muscles")
    if errs:
        raise FaceLibError("the muscle rig fails schemas/muscles.schema.json: " + "; ".join(errs[:3]), "muscles.rig_schema")
    missing = [p for p in rig["skin_parts"] + rig["jaw_parts"] if p not in mesh.parts]
    if missing:
        raise FaceLibError(f"the muscle rig names skin parts {missing} this mesh does not have (placed on another mesh?)",
                           "muscles.rig_mismatch")
    pts = np.array(list(rig["landmarks"]["points"].values()), dtype=np.float64)
    from scipy.spatial import cKDTree
    diag = float(np.linalg.norm(mesh.positions.max(0) - mesh.positions.min(0)))
    if cKDTree(mesh.positions).query(pts)[0].max() > 0.02 * diag:
        raise FaceLibError("the muscle rig's landmarks lie off this mesh: it was placed on another mesh "
                           "(run `facelib-bake muscles` on this one)", "muscles.rig_mismatch")
    from .place import mouth_centre
    lm = {int(k): np.asarray(v, dtype=np.float64) for k, v in rig["landmarks"]["points"].items()}
    return build_skin(mesh, pts, skin_parts=rig["skin_parts"], jaw_parts=rig["jaw_parts"] or None,
                      frame=FaceFrame.from_json(rig["frame"]), mouth=mouth_centre(lm))


def muscle_fields(skin: Skin, rig: dict) -> dict[str, np.ndarray]:
    """name -> (W, 3) displacement per welded position of `skin` at k = 1; raises for an empty zone."""
    frame = FaceFrame.from_json(rig["frame"])
    out = {}
    for m in rig["muscles"]:
        g = _geometry(m)
        if m["type"] == "jaw":
            d = jaw.field(skin.P, skin.N, g, frame, None, comp=skin.comp, is_skin=skin.is_skin, is_rigid=skin.is_rigid)
        else:
            d = FIELDS[m["type"]](skin.P, skin.N, g, frame, m.get("strength")) * skin.is_skin[:, None]
        if not np.isfinite(d).all():
            raise FaceLibError(f"muscle {m['name']}: its field is not finite on this mesh", "muscles.degenerate")
        if not (np.linalg.norm(d, axis=1) > 0).any():
            raise FaceLibError(f"muscle {m['name']}: its zone covers no vertex of this mesh; check the landmarks "
                               "and the template's geometry for it", "muscles.empty_zone")
        out[m["name"]] = d
    return out


def muscle_sources(mesh: FaceMesh, rig: dict) -> list[tuple[str, np.ndarray, dict]]:
    """(name, (N, 3) model-space displacement per render vertex at k = 1, meta) per muscle."""
    skin = rig_skin(mesh, rig)
    fields = muscle_fields(skin, rig)
    by_name = {m["name"]: m for m in rig["muscles"]}
    return [(name, skin.scatter(d), {"source": "muscle", "facs": list(by_name[name]["facs"]), "arkit": by_name[name]["arkit"]})
            for name, d in fields.items()]
