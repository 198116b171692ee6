"""Placing the library's parts on a face at bake time, from its openings and landmarks.

- Eyes: each eye opening (the skin's eye boundary loop, else the iBUG eye landmarks 36-41 /
  42-47 on a sealed scan) gives a centre (middle of its corners across, mean height) and a
  width w. The eyeball's radius is 0.51·w, enough that its silhouette fills the opening to
  the corners, and its centre is pushed back until every skin vertex in front of it and
  within its silhouette lies at least 2% of the radius outside the ball: the lids never
  cut into it at rest. Skin facing the eye's axis deeper than 0.3 r behind the opening is the
  wall of a pocket the ball fills (sealed lids cut open) and does not push it back.
- Teeth, gums, tongue, cavity: from the mouth corners (48, 54) and the inner lip midpoints
  (62, 66). The arch (unit = its width at the molars) is 1.05 × the mouth width, the incisal
  edges sit on the lip line, the incisors' front 0.12 mouth widths behind the inner lips.
  Every part must lie inside the head: a vertex is outside when it is on the outer side of
  the skin's nearest triangle (ray parity on a closed head; on a shell whose hollow holds
  the mouth, Lee Perry-Smith, when it is not behind the face); the mouth parts shrink about
  the incisors (and the cavity about its rim) by 5% steps until none is (at most 8 steps;
  the report says). With a jaw, each part must stay inside at jaw weights ¼, ½, ¾ and 1 too:
  the runtime moves the skin by w × the jaw map (a straight chord) but turns the lower parts
  by w × the angle (an arc), so half way the chin skin lies r·(1 − cos θ/2) nearer the pivot
  than the rigid part (the default face: 0.07 cm at the cavity floor, which sat 0.013 cm
  inside at rest and poked through the chin as a dark line at jawOpen 0.5). A part inside at
  rest but not open steps back by 1% of the mouth width (at most 8 steps), its size kept:
  shrinking it instead took 5 steps and left the lower arch 77% of the upper's width. Where 8
  steps do not clear it (a sealed mouth: the jaw stretches one sheet of skin through the
  cavity) the part stays where rest put it and the report says how far out it goes. A shell
  (Lee Perry-Smith) is tested at rest only: "behind the face" fails wherever the open mouth
  shows a part, as it should.
- Jaw: the jaw map (jawOpen, or a map carrying AU26/AU27) is fitted with a rigid rotation
  over the vertices it moves by more than half its largest displacement (Kabsch, trimmed to
  the 60% it explains best, three times: the falloff into the cheeks is not rigid), giving the
  axis, the angle at full activation and the pivot (least squares of (I − R)·c = t). The
  parts marked `follows: jaw` turn with it at runtime by weight × angle about that pivot.
"""
from __future__ import annotations

import numpy as np

from ..errors import FaceLibError
from .geometry import FOLLOWS, MATERIAL

EYE_RADIUS = 0.51          # x opening width
LID_CLEARANCE = 0.02       # x eyeball radius, skin to ball at rest
POCKET_DEPTH = 0.3         # x eyeball radius: skin facing the eye's axis deeper than this is a pocket's wall
ARCH_WIDTH = 1.05          # x mouth width
TEETH_BEHIND_LIPS = 0.12   # x mouth width
SHRINK_STEPS = 8
JAW_CHECK = (0.25, 0.5, 0.75, 1.0)   # jaw weights the mouth parts must stay inside the skin at, besides rest
JAW_BACK_STEP = 0.01       # x mouth width: a part inside at rest but not with the jaw open steps back
BACK_STEPS = 8
EYES = {"eye_right": range(36, 42), "eye_left": range(42, 48)}   # iBUG: 36-41 the subject's right eye


def _matrix(R: np.ndarray, s, t) -> list[float]:
    """Column-major 4x4 of x -> R·diag(s)·x + t."""
    M = np.eye(4)
    M[:3, :3] = R @ np.diag(np.broadcast_to(np.asarray(s, float), (3,)))
    M[:3, 3] = t
    return [float(x) for x in M.T.ravel()]


def matrix_apply(m: list[float], P: np.ndarray) -> np.ndarray:
    M = np.asarray(m, float).reshape(4, 4).T
    return P @ M[:3, :3].T + M[:3, 3]


class Skin:
    """The skin surface for inside/outside tests: nearest triangle's side (outward normals)."""

    def __init__(self, mesh, skin_parts, moved: np.ndarray | None = None):
        import trimesh
        self._source = (mesh, skin_parts)
        f = mesh.part_faces(skin_parts)
        P = mesh.positions if moved is None else mesh.positions + moved
        self.mesh = trimesh.Trimesh(P, mesh.faces[f], process=False)
        # a closed scan or an open face: orient outward by the signed volume of the whole
        if self.mesh.volume < 0:
            self.mesh.invert()
        # a closed head (a scan: Lee Perry-Smith) is watertight once its UV-seam copies are
        # merged: then inside is the winding number, which folds and inner surfaces cannot fool
        closed = self.mesh.copy()
        closed.merge_vertices()
        self.closed = closed if closed.is_watertight else None
        # libigl (an AABB tree built once, the winding number): trimesh's closest_point and
        # ray-parity contains answer the same 20–30× slower, and placement asks many times
        import igl
        self._VF = (np.ascontiguousarray(self.mesh.vertices, float), np.ascontiguousarray(self.mesh.faces, np.int64))
        self._tree = igl.AABB()
        self._tree.init(*self._VF)
        self._closed_VF = None if self.closed is None else (
            np.ascontiguousarray(self.closed.vertices, float), np.ascontiguousarray(self.closed.faces, np.int64))
        self.shell = False

    def moved(self, D: np.ndarray) -> "Skin":
        """The same skin with its vertices moved by D (per vertex of the mesh: a map's
        displacement × weight), inside tested the same way (shell or not)."""
        s = Skin(*self._source, moved=D)
        s.shell = self.shell
        return s

    def outside(self, P: np.ndarray) -> np.ndarray:
        """(n,) signed distance to the skin, > 0 outside (the winding number on a closed head,
        else the outer side of the nearest skin triangle; behind the face on a shell, see use_shell)."""
        import igl
        P = np.ascontiguousarray(P, float)
        sq, tri, q = self._tree.squared_distance(*self._VF, P)
        d = np.sqrt(sq)
        if self.shell:
            return np.where(self.behind_face(P), -d, d)
        if self._closed_VF is not None:
            return np.where(np.abs(igl.winding_number(*self._closed_VF, P)) > 0.5, -d, d)
        s = np.sign(np.sum((P - q) * self.mesh.face_normals[tri], axis=1))
        return s * d

    def behind_face(self, P: np.ndarray) -> np.ndarray:
        """(n,) a ray forward (+Z) from the point leaves through the skin: its last crossing
        goes out (the triangle faces along the ray)."""
        from trimesh.ray.ray_triangle import RayMeshIntersector
        loc, ray, tri = RayMeshIntersector(self.mesh).intersects_location(P, np.tile([0.0, 0.0, 1.0], (len(P), 1)))
        out = np.zeros(len(P), bool)
        if len(ray):
            last = {}
            for k in np.argsort(loc[:, 2]):   # the furthest crossing along the ray wins
                last[ray[k]] = tri[k]
            r = np.fromiter(last.keys(), int)
            out[r] = self.mesh.face_normals[np.fromiter(last.values(), int), 2] > 0
        return out

    def use_shell(self, P_inside: np.ndarray) -> bool:
        """A scan closed by a concave back is a shell (Lee Perry-Smith: the mouth lies in its
        hollow, so parity and the nearest triangle put every tooth outside): when points that
        must be inside (just behind the lips) test outside, inside means behind the face."""
        self.shell = False
        self.shell = bool((self.outside(P_inside) > 0).all() and self.behind_face(P_inside).all())
        return self.shell


def place_eye(opening: np.ndarray, skin_P: np.ndarray, skin_N: np.ndarray | None = None) -> tuple[np.ndarray, float, float]:
    """-> (centre, radius, width) of an eyeball for an opening given by its points. With the
    skin's normals, the walls of a pocket behind the lids (Lee Perry-Smith's sealed eyes, cut
    open: skin facing the eye's axis, deeper than 0.3 r behind the opening) are left to the
    ball to fill: they would push it 0.75 r back, out of sight behind the slit."""
    lo, hi = opening.min(0), opening.max(0)
    w = float(hi[0] - lo[0])
    if not w > 0:
        raise FaceLibError("an eye opening has no width; give landmarks 36-47 or cut the eye holes", "parts.eye_opening")
    r = EYE_RADIUS * w
    c = np.array([0.5 * (lo[0] + hi[0]), float(opening[:, 1].mean()), float(opening[:, 2].mean())])
    rho2 = (skin_P[:, 0] - c[0]) ** 2 + (skin_P[:, 1] - c[1]) ** 2
    near = (rho2 < r * r) & (skin_P[:, 2] > c[2] - r) & (np.abs(skin_P[:, 2] - c[2]) < 2 * r)
    if skin_N is not None:
        inward = (skin_N[:, 0] * (skin_P[:, 0] - c[0]) + skin_N[:, 1] * (skin_P[:, 1] - c[1])) < 0
        near &= ~(inward & (skin_P[:, 2] < c[2] - POCKET_DEPTH * r))
    if near.any():
        lim = skin_P[near, 2] - np.sqrt(np.maximum(r * r * (1 + LID_CLEARANCE) ** 2 - rho2[near], 0.0))
        c[2] = min(c[2], float(lim.min()))
    return c, r, w


def eye_gap(centre: np.ndarray, radius: float, skin_P: np.ndarray) -> float:
    """Smallest distance from a skin vertex to the eyeball surface, negative = inside the ball."""
    return float((np.linalg.norm(skin_P - centre, axis=1) - radius).min())


def fit_rotation(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, float]:
    """Rigid fit Q ≈ R·P + t (Kabsch) -> (R, axis, angle rad, pivot, rms residual)."""
    pc, qc = P.mean(0), Q.mean(0)
    H = (P - pc).T @ (Q - qc)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1, 1, d]) @ U.T
    t = qc - R @ pc
    angle = float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    axis = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 1e-12 else np.array([1.0, 0, 0])
    # pivot: (I − R) c = t has a line of solutions (along the axis); take the one nearest pc
    A = np.eye(3) - R
    c, *_ = np.linalg.lstsq(np.r_[A, 1e-3 * np.outer(axis, axis)], np.r_[t, 1e-3 * axis * (axis @ pc)], rcond=None)
    rms = float(np.sqrt(np.mean(np.sum((P @ R.T + t - Q) ** 2, axis=1))))
    return R, axis, angle, c, rms


def jaw_from_sources(mesh, names, D, metas) -> dict | None:
    """The jaw's rotation at full activation, fitted to the jaw map's displacement."""
    def is_jaw(i):
        m = metas[i]
        return (m.get("arkit") == "jawOpen" or names[i] == "jawOpen"
                or bool({"AU26", "AU27"} & set(m.get("facs", []))))
    cands = [i for i in range(len(names)) if is_jaw(i)]
    if not cands:
        return None
    # a blend shape first (the artist's own jaw), then the jaw drop (AU26) over the stretch
    # (AU27, the mouth forced wide open), then the largest
    i = max(cands, key=lambda i: (metas[i].get("source") == "blendshape", names[i] == "jawOpen",
                                  "AU26" in metas[i].get("facs", []),
                                  float(np.linalg.norm(D[i], axis=1).max())))
    d = D[i]
    mag = np.linalg.norm(d, axis=1)
    sel = mag > 0.5 * mag.max()
    if sel.sum() < 4:
        return None
    # trimmed fit: the jaw's falloff into cheeks and neck is not rigid; keep the 60% of the
    # vertices the rotation explains best, three times over
    idx = np.flatnonzero(sel)
    for _ in range(3):
        P = mesh.positions[idx]
        R, axis, angle, pivot, rms = fit_rotation(P, P + d[idx])
        res = np.linalg.norm(P @ R.T + (pivot - R @ pivot) - (P + d[idx]), axis=1)
        if len(idx) < 40:
            break
        idx = idx[res <= np.quantile(res, 0.6)]
    P = mesh.positions[idx]
    R, axis, angle, pivot, rms = fit_rotation(P, P + d[idx])
    # opening the mouth turns the chin down and back: about +X seen from the +X side
    if axis[0] < 0:
        axis, angle = -axis, -angle
    return {"map": names[i], "pivot": [float(x) for x in pivot], "axis": [float(x) for x in axis],
            "angle_deg": float(np.degrees(angle)), "fit_rel_rms": rms / float(mag.max())}


def jaw_pose(jaw: dict, weight: float) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of x -> R·x + t: the jaw turned by weight × its angle about its pivot, as the
    runtime turns the parts that follow it (fl_part_matrix)."""
    k = np.asarray(jaw["axis"], float)
    a = np.radians(weight * float(jaw["angle_deg"]))
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    R = np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K
    c = np.asarray(jaw["pivot"], float)
    return R, c - R @ c


def place_mouth_parts(lm: dict, skin: Skin, jaw: dict | None = None,
                      jaw_map: np.ndarray | None = None) -> tuple[list[dict], list[str]]:
    """Teeth, gums, tongue and cavity from the mouth landmarks; -> (parts, notes). With the
    jaw (its fit and its map's displacement per mesh vertex) every part stays inside the skin
    at each weight of JAW_CHECK too, the skin moved by the map, the lower parts by the jaw."""
    from .geometry import GENERATORS
    need = [48, 54, 62, 66]
    if any(k not in lm for k in need):
        return [], [f"no mouth parts: landmarks {[k for k in need if k not in lm]} missing"]
    rc, lc, up, lo = (np.asarray(lm[k], float) for k in need)
    W = float(np.linalg.norm(lc - rc))
    lip_y = 0.5 * (up[1] + lo[1])
    lip_z = min(up[2], lo[2])
    front = np.array([0.5 * (rc[0] + lc[0]), lip_y, lip_z - TEETH_BEHIND_LIPS * W])
    notes, out = [], []
    behind = front - np.array([0.0, 0.0, 0.05 * W])
    if skin.use_shell(behind[None]):
        notes.append("the head is a shell (the mouth lies in its hollow): the mouth parts are kept behind the face")
    # (skin, jaw pose) at each open weight the parts are tested at, besides rest. Not on a
    # shell: there inside means "behind the face", and an opening mouth shows the teeth by
    # design (Lee Perry-Smith after `open`: every part 'outside' by 0.45-0.58 with the jaw open)
    opened_poses = [] if jaw is None or jaw_map is None or skin.shell else \
        [(skin.moved(w * jaw_map), jaw_pose(jaw, w)) for w in JAW_CHECK]

    def outside(k, Q):
        """-> (how far the part's vertex furthest outside is at rest, and at the open jaw; the
        open jaw only asked once it is inside at rest: a shrink step needs no more)."""
        d = [float(skin.outside(Q).max())]
        for sk, (R, t) in opened_poses if d[0] <= 0 else ():
            d.append(float(sk.outside(Q @ R.T + t if FOLLOWS[k] == "jaw" else Q).max()))
        return d[0], max(d[1:], default=-np.inf)
    # groups share one scale (a tooth row and its gums must stay together): kind -> offset
    # from the incisors' front in arch units; the group shrinks about that front
    groups = [
        {"teeth_upper": (0, 0.004, 0), "gums_upper": (0, 0.004, 0)},
        {"teeth_lower": (0, -0.004, -0.02), "gums_lower": (0, -0.004, -0.02)},
        {"tongue": (0, -0.12, -0.03)},
        {"mouth": (0, 0.0, 0.03)},
        {"mouth_lower": (0, 0.0, 0.03)},
    ]
    def matrices(g, s, back):
        t = front - np.array([0.0, 0.0, back * JAW_BACK_STEP * W])
        return {k: _matrix(np.eye(3), s, t + np.asarray(off) * s) for k, off in g.items()}

    for g in groups:
        P0 = {k: GENERATORS[k]().positions for k in g}
        s = ARCH_WIDTH * W
        steps = back = 0
        while True:
            ms = matrices(g, s, back)
            d = [outside(k, matrix_apply(ms[k], P0[k])) for k in g]
            at_rest, opened = max(x[0] for x in d), max(x[1] for x in d)
            # outside at rest: shrink (as ever); inside at rest but not with the jaw open (the
            # chin's chord cuts the part's arc): step back, the size kept
            if at_rest > 0 and steps < SHRINK_STEPS:
                s *= 0.95
                steps += 1
            elif at_rest <= 0 and opened > 0 and back < BACK_STEPS:
                back += 1
            else:
                break
        if back == BACK_STEPS and opened > 0:
            # stepping back did not clear it (a sealed mouth's sheet sweeps through): stay put
            back = 0
            ms = matrices(g, s, back)
            opened = max(outside(k, matrix_apply(ms[k], P0[k]))[1] for k in g)
        worst = max(at_rest, opened)
        if steps:
            notes.append(f"{'+'.join(g)}: shrunk {steps}× by 5% to stay inside the head")
        if back:
            notes.append(f"{'+'.join(g)}: moved {back * JAW_BACK_STEP * W:.3g} back to stay inside the skin with the jaw open")
        if worst > 0:
            notes.append(f"{'+'.join(g)}: still {worst:.3g} outside the skin" + (" with the jaw open" if at_rest <= 0 else ""))
        out += [{"name": k, "kind": k, "matrix": ms[k]} for k in g]
    return out, notes


def place_parts(mesh, skin_parts, lm: dict, region, have: set[str], jaw: dict | None = None,
                jaw_map: np.ndarray | None = None) -> tuple[list[dict], list[str]]:
    """Every generated part the model lacks (`have`: materials of its own parts), placed
    (the mouth parts inside the skin over the jaw's range where the jaw and its map are given)."""
    skin = Skin(mesh, skin_parts)
    skin_P = skin.mesh.vertices
    parts, notes = [], []
    if "eye" not in have:
        loops = list(region.eyes) if region is not None and region.eyes else []
        for i, (name, ids) in enumerate(EYES.items()):
            if loops:   # region.eyes is (subject's right, left)
                opening = mesh.positions[loops[i]]
            elif all(k in lm for k in ids):
                opening = np.array([lm[k] for k in ids], float)
            else:
                notes.append(f"no {name}: no eye opening and no landmarks {list(ids)}")
                continue
            c, r, w = place_eye(opening, skin_P, skin.mesh.vertex_normals)
            parts.append({"name": name, "kind": "eye", "matrix": _matrix(np.eye(3), r, c),
                          "opening": {"centre": [float(x) for x in opening.mean(0)], "width": w}})
    if "teeth" not in have:
        mp, n = place_mouth_parts(lm, skin, jaw, jaw_map)
        parts += mp
        notes += n
    for p in parts:
        p["material"] = MATERIAL[p["kind"]]
        p["follows"] = FOLLOWS[p["kind"]]
    return parts, notes
