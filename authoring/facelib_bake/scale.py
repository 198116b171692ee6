"""The model's scale in millimetres, for what the runtime measures on the surface (the skin's
scattering profile is in mm). Known units give it exactly; for 'unit' (an OBJ says nothing)
it is estimated from the face: the adult inter-ocular (pupil-to-pupil) distance is about
63 mm (Dodgson 2004, mean 63.4 mm), taken between the landmark eye centres of a muscle rig
when there is one, else between the centres of the eye openings."""
from __future__ import annotations

INTEROCULAR_MM = 63.0
MM_PER_UNIT = {"mm": 1.0, "cm": 10.0, "dm": 100.0, "m": 1000.0, "in": 25.4}


def estimate_scale(mesh, rig: dict | None = None) -> dict | None:
    """{'mm_per_unit': x, 'source': '...'} for a mesh in arbitrary units, or None when the
    face gives no eye distance (no rig, no eye openings)."""
    iod, where = 0.0, ""
    if rig:
        iod = float(rig.get("frame", {}).get("iod", 0.0) or 0.0)
        where = "the muscle rig's landmark eye centres"
    if not iod > 0.0:
        from .mesh.face_region import find_face_region
        try:
            iod = float(find_face_region(mesh).eye_distance)
        except Exception:   # no openings found: the caller says the scale is unknown
            iod = 0.0
        where = "the centres of the eye openings"
    if not iod > 0.0:
        return None
    return {"mm_per_unit": INTEROCULAR_MM / iod,
            "source": f"estimated: inter-ocular distance {iod:.4g} units between {where} = {INTEROCULAR_MM:g} mm"}
