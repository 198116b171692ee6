"""The skin the muscles act on: welded positions of the skin parts, their normals, ray and
closest-point queries for projecting template points onto the surface.

Fields are computed once per welded position (FaceMesh.weld) so that seam-split copies of one
position get the same displacement; `Skin.scatter` spreads them back to render vertices.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from ..errors import FaceLibError
from ..mesh.load import FaceMesh

# Rigid parts the jaw carries (the lower teeth, gums, tongue): matched by material name.
JAW_PART = re.compile(r"teeth|tooth|gum|tongue", re.I)


@dataclass
class Skin:
    mesh: FaceMesh
    parts: list[str]          # names of the skin parts
    jaw_parts: list[str]      # names of the rigid parts the jaw may carry
    wid: np.ndarray           # (W,) welded ids handled (skin + jaw parts), sorted
    rep: np.ndarray           # (W,) a render vertex for each
    P: np.ndarray             # (W, 3) positions
    N: np.ndarray             # (W, 3) unit normals (skin: area-weighted; jaw parts: same way)
    is_skin: np.ndarray       # (W,) bool
    comp: np.ndarray          # (W,) connected-component id within the welded mesh (rigid pieces)
    F: np.ndarray             # (T, 3) skin triangles in local (0..W-1) indices
    follower_parts: list[str] = ()        # small parts glued to the skin (lashes, tear line): they follow it
    is_rigid: np.ndarray | None = None    # (W,) bool: carried whole by the jaw (teeth, gums, tongue)
    follow_v: np.ndarray | None = None    # (K,) their render vertices
    follow_w: np.ndarray | None = None    # (K,) the nearest skin position of each (index into wid)

    def scatter(self, d: np.ndarray) -> np.ndarray:
        """(W, 3) per welded position -> (n_render, 3); follower vertices take the displacement
        of their nearest skin position, every other vertex zero."""
        out = np.zeros((self.mesh.n_vertices, 3))
        lookup = np.full(int(self.mesh.weld.max()) + 1, -1, dtype=np.int64)
        lookup[self.wid] = np.arange(len(self.wid))
        li = lookup[self.mesh.weld]
        ok = li >= 0
        out[ok] = d[li[ok]]
        if self.follow_v is not None and len(self.follow_v):
            out[self.follow_v] = d[self.follow_w]
        return out

    @cached_property
    def trimesh(self):
        import trimesh
        return trimesh.Trimesh(self.P, self.F, process=False)

    def project(self, q: np.ndarray, toward: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
        """Surface point for template point q: the ray hit along -toward (from in front) nearest to
        q, else the closest surface point; returns (point, outward unit normal there)."""
        tm = self.trimesh
        origin = q + toward * reach
        locs, _, tri = tm.ray.intersects_location([origin], [-toward], multiple_hits=True)
        if len(locs):
            k = int(np.argmin(np.linalg.norm(locs - q, axis=1)))
            if np.linalg.norm(locs[k] - q) < reach:
                return locs[k], tm.face_normals[int(tri[k])]
        pt, _, tri = tm.nearest.on_surface([q])
        return pt[0], tm.face_normals[int(tri[0])]

    def uv_of(self, pts: np.ndarray, toward: np.ndarray | None = None, reach: float = 0.0) -> np.ndarray:
        """UV (OBJ convention) of the skin under points `pts`: the render triangle hit by a ray
        along -toward that is seen first from the front within `reach` of each point (so a mouth
        corner maps to the lips, not to the mouth's inside), else the closest render triangle."""
        import trimesh
        tm = self.render_trimesh
        pts = np.atleast_2d(np.asarray(pts, dtype=np.float64))
        pt, _, tri = tm.nearest.on_surface(pts)
        if toward is not None and reach > 0:
            origins = pts + toward * reach
            locs, ray, hit = tm.ray.intersects_location(origins, np.tile(-toward, (len(pts), 1)), multiple_hits=True)
            for i in range(len(pts)):
                k = np.nonzero(ray == i)[0]
                k = k[np.linalg.norm(locs[k] - pts[i], axis=1) < reach]
                if len(k):   # the first surface seen from the front
                    j = k[np.argmin(np.linalg.norm(locs[k] - origins[i], axis=1))]
                    pt[i], tri[i] = locs[j], hit[j]
        bary = trimesh.triangles.points_to_barycentric(tm.triangles[tri], pt)
        f = self.render_faces[tri]
        return np.einsum("ij,ijk->ik", bary, self.mesh.uv[f])

    @cached_property
    def render_faces(self) -> np.ndarray:
        return self.mesh.faces[self.mesh.part_faces(self.parts)]

    @cached_property
    def render_trimesh(self):
        import trimesh
        return trimesh.Trimesh(self.mesh.positions, self.render_faces, process=False)


def skin_parts_near(mesh: FaceMesh, points: np.ndarray) -> list[str]:
    """The parts holding the render vertex nearest to each landmark (at least 3 landmarks each)."""
    vp = mesh.vertex_part()
    _, idx = cKDTree(mesh.positions).query(points)
    counts = np.bincount(vp[idx][vp[idx] >= 0], minlength=len(mesh.parts))
    names = [mesh.parts[i] for i in np.nonzero(counts >= min(3, len(points)))[0]]
    if not names:
        raise FaceLibError("no mesh part lies under the landmarks: are they in this mesh's units?", "muscles.landmarks_off_mesh")
    return names


def _part_areas(mesh: FaceMesh) -> np.ndarray:
    P, F = mesh.positions, mesh.faces
    a = 0.5 * np.linalg.norm(np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]]), axis=1)
    return np.bincount(mesh.face_part, weights=a, minlength=len(mesh.parts))


def touching_parts(mesh: FaceMesh, parts: list[str], exclude: list[str]) -> list[str]:
    """Parts (not in `parts` or `exclude`) that share at least TOUCH_MIN positions with `parts`:
    the skin continued in another material (the inside of the lids and lips, the back of the
    head) or small pieces glued to it (lashes, tear line)."""
    vp = mesh.vertex_part()
    used = vp >= 0
    _, key = np.unique(mesh.positions[used], axis=0, return_inverse=True)
    key, vpu = key.ravel(), vp[used]
    ids = [mesh.parts.index(p) for p in parts]
    skin_keys = np.zeros(key.max() + 1, dtype=bool)
    skin_keys[key[np.isin(vpu, ids)]] = True
    out = []
    for i, name in enumerate(mesh.parts):
        if name in parts or name in exclude:
            continue
        if np.unique(key[(vpu == i) & skin_keys[key]]).size >= TOUCH_MIN:
            out.append(name)
    return out


TOUCH_MIN = 8           # shared positions that make a part part of the skin
SKIN_AREA_FRACTION = 0.25  # a touching part this large (vs the skin near the landmarks) is skin; smaller ones follow


def check_part_names(mesh: FaceMesh, names, what: str) -> None:
    bad = [n for n in names if n not in mesh.parts]
    if bad:
        raise FaceLibError(f"{what} names parts {bad} this mesh does not have; its parts are {mesh.parts}",
                           "muscles.unknown_part")


def build_skin(mesh: FaceMesh, landmark_points: np.ndarray, skin_parts: list[str] | None = None,
               jaw_parts: list[str] | None = None, frame=None, mouth: np.ndarray | None = None) -> Skin:
    """The skin under the landmarks. skin_parts / jaw_parts: named by the user (or a rig);
    otherwise the parts under the landmarks plus the large parts they continue into, and the
    parts named like teeth, gums or tongue; a mesh with none of those has its teeth and tongue
    found as pieces behind the lips (needs the face `frame` and the `mouth` centre)."""
    jaw_all = list(jaw_parts) if jaw_parts else [p for p in mesh.parts if JAW_PART.search(p)]
    near = skin_parts_near(mesh, landmark_points)
    if skin_parts:
        parts = list(skin_parts)
    else:
        parts = list(near)
        area = _part_areas(mesh)
        base = sum(area[mesh.parts.index(p)] for p in parts)
        parts += [p for p in touching_parts(mesh, parts, jaw_all) if area[mesh.parts.index(p)] >= SKIN_AREA_FRACTION * base]
    jaw_parts = [p for p in jaw_all if p not in parts]
    followers = touching_parts(mesh, parts, jaw_parts)
    vp = mesh.vertex_part()
    names = np.array(mesh.parts + ["<unused>"], dtype=object)
    vname = names[vp]
    use = np.isin(vname, parts + jaw_parts)
    wid, first = np.unique(mesh.weld[use], return_index=True)
    rep = np.nonzero(use)[0][first]
    lookup = np.full(int(mesh.weld.max()) + 1, -1, dtype=np.int64)
    lookup[wid] = np.arange(len(wid))
    P = mesh.positions[rep]
    is_skin = np.isin(vname[rep], parts)
    fw_all = lookup[mesh.weld[mesh.faces]]
    fpart = names[mesh.face_part]
    F_skin = fw_all[np.isin(fpart, parts)]
    F_use = fw_all[np.isin(fpart, parts + jaw_parts)]
    F_use = F_use[(F_use >= 0).all(1)]
    # normals per position, not per part: where the skin continues in another material (the
    # inside of the lids, the mouth) both copies of a seam position must move alike, or the
    # seam opens; there the face's own parts (under the landmarks) give the normal
    _, pk = np.unique(P, axis=0, return_inverse=True)
    pk = pk.ravel()
    Pk = P[np.unique(pk, return_index=True)[1]]
    primary = fpart[(fw_all >= 0).all(1)]
    primary = np.isin(primary[np.isin(primary, parts + jaw_parts)], near)
    Nk_all = _vertex_normals(Pk, pk[F_use])
    Nk_face = _vertex_normals(Pk, pk[F_use[primary]])
    has = np.linalg.norm(Nk_face, axis=1) > 0
    N = np.where(has[:, None], Nk_face, Nk_all)[pk]
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    e = np.concatenate([F_use[:, [0, 1]], F_use[:, [1, 2]], F_use[:, [2, 0]]])
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(P), len(P)))
    _, comp = connected_components(g, directed=False)
    is_rigid = ~is_skin
    if not jaw_all and frame is not None and mouth is not None:
        inner, loose = pieces_behind_lips(P, pk, F_use, mouth, frame)
        is_skin &= ~(inner | loose)
        is_rigid = inner
        F_skin = F_skin[is_skin[F_skin].all(1)]
    follow_v = np.nonzero(np.isin(vname, followers))[0]
    follow_w = np.nonzero(is_skin)[0][cKDTree(P[is_skin]).query(mesh.positions[follow_v])[1]] if len(follow_v) else follow_v
    return Skin(mesh, parts, jaw_parts, wid, rep, P, N, is_skin, comp, F_skin, follower_parts=followers,
                follow_v=follow_v, follow_w=follow_w, is_rigid=is_rigid)


LOOSE_PIECE = 0.35  # pieces below this fraction of the skin's size are not skin (eyeballs, teeth, gums and tongue)


def position_pieces(pk, F) -> np.ndarray:
    """(W,) the connected piece of each vertex, vertices joined by their position key `pk`
    (np.unique's inverse over the positions) and by the faces F."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    n = int(pk.max()) + 1
    e = np.concatenate([pk[F[:, [0, 1]]], pk[F[:, [1, 2]]], pk[F[:, [2, 0]]]])
    _, cp = connected_components(coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)), directed=False)
    return cp[pk]


def pieces_behind_lips(P, pk, F, mouth, frame) -> tuple[np.ndarray, np.ndarray]:
    """For a mesh that does not name its teeth: ((W,) True on the teeth and tongue, (W,) True on
    other loose pieces). Loose pieces are connected pieces (by position) much smaller than the
    largest (the skin); teeth and tongue are those whose centre lies behind the lips, within the
    mouth's width and height, no larger than a mouth. Loose pieces elsewhere (eyeballs) stay put."""
    cw = position_pieces(pk, F)
    sizes = np.bincount(cw)
    main = int(np.argmax(sizes))
    q = frame.to_frame(P)
    mouth = frame.to_frame(mouth)
    inner = np.zeros(len(P), dtype=bool)
    loose = np.zeros(len(P), dtype=bool)
    for c in np.nonzero(sizes < LOOSE_PIECE * sizes[main])[0]:
        s = cw == c
        if not s.any():
            continue
        lo, hi = q[s].min(0), q[s].max(0)
        cen = 0.5 * (lo + hi) - mouth
        if abs(cen[0]) < 0.6 and -0.7 < cen[1] < 0.4 and -1.5 < cen[2] < 0.0 and (hi - lo).max() < 2.0:
            inner |= s
        else:
            loose |= s
    return inner, loose


def _vertex_normals(P: np.ndarray, F: np.ndarray) -> np.ndarray:
    fn = np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])   # area-weighted
    N = np.zeros_like(P)
    for k in range(3):
        np.add.at(N, F[:, k], fn)
    ln = np.linalg.norm(N, axis=1, keepdims=True)
    return np.divide(N, ln, out=np.zeros_like(N), where=ln > 0)
