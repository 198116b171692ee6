"""Half-edge collapse: a coarser level made of a subset of the finer level's vertices.

A collapse u -> v removes u and fans its triangles from v; it never makes a new position or
UV. Every vertex of every level is then one of level 0's, with its UVs and tangent frame:
the deformation maps read there give exactly level 0's displacement, so a level's bake error
at each of its vertices is level 0's (optimal placement leaves vertices between level-0
vertices, where the map is only interpolated, through frames blended from corners that
disagree, at a UV point that is not quite the vertex's surface point: on ICT at 512² those
made level 1's median rel max 14-24% against level 0's ~1%).

Quadric error (Garland & Heckbert, area-weighted face planes) orders the collapses, each
quadric read as a mean squared distance (divided by its weight): the area-weighted sum made
small dense triangles (lips, nostrils) cheap for the same distance, and ICT's level 2 chorded
the lower lip's front (a 5.5 mm notch). What the maps were fitted on is kept:
- UV seams and part borders: every render copy of u must share an edge with one copy of v,
  so a seam vertex moves only along its seam onto the next one, and where three charts meet
  (three copies) nothing moves;
- open borders and part borders never move: they are the slits (eye and mouth holes; on ICT
  the lid and lip margins are where the face meets the sockets of the back of the head), whose
  every vertex the blink and the mouth's closure move, so they keep the outline the maps were
  fitted on;
- a seam vertex with other than two seam edges is a corner and stays; so do locked vertices
  (shared with another group);
- no collapse folds a triangle in UV, turns it over in 3D or makes a sliver, and the link
  condition keeps the surface manifold.
Planes through each border and seam edge, perpendicular to its face, join the quadrics so that
those curves keep their shape, and so do the face planes of the surface deformed by each pose
given (lods.principal_poses): a collapse costs what it loses in the neutral and in every pose.
"""
from __future__ import annotations

import heapq
import math

import numpy as np

FEATURE_WEIGHT = 10.0   # a border/seam edge's perpendicular plane, against a face plane of the same area
MIN_QUALITY = 0.1       # 4√3·area / Σ edge² (1 = equilateral): no collapse makes a triangle worse than this
MIN_COS = 0.2           # a triangle's normal may turn by up to ~78° in one collapse, never over
UV_ZERO = 1e-12         # twice the UV area below which a triangle covers no texel (uv/overlap.ZERO_AREA)


def _plane_quadrics(P, F):
    """Per-face area-weighted plane quadric as 10 coefficients (a², ab, ac, ad, b², bc, bd, c², cd, d²)."""
    n = np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])
    area2 = np.linalg.norm(n, axis=1)
    n = n / np.maximum(area2, 1e-300)[:, None]
    return _quadric(n, -(n * P[F[:, 0]]).sum(1), 0.5 * area2)


def _quadric(n, d, w):
    a, b, c = n[:, 0], n[:, 1], n[:, 2]
    return w[:, None] * np.stack([a * a, a * b, a * c, a * d, b * b, b * c, b * d, c * c, c * d, d * d], axis=1)


def _cost(q, p):
    x, y, z = p
    return (q[0] * x * x + 2 * q[1] * x * y + 2 * q[2] * x * z + 2 * q[3] * x + q[4] * y * y + 2 * q[5] * y * z
            + 2 * q[6] * y + q[7] * z * z + 2 * q[8] * z + q[9])


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _tri(P, a, b, c):
    """(normal (not unit), quality) of the 3D triangle a b c."""
    pa, pb, pc = P[a], P[b], P[c]
    e1 = (pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2])
    e2 = (pc[0] - pa[0], pc[1] - pa[1], pc[2] - pa[2])
    e3 = (pc[0] - pb[0], pc[1] - pb[1], pc[2] - pb[2])
    n = _cross(e1, e2)
    s = sum(v * v for v in e1) + sum(v * v for v in e2) + sum(v * v for v in e3)
    return n, (2 * math.sqrt(3) * math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) / s if s > 0 else 0.0)


def _uv2(U, a, b, c):
    """Twice the signed UV area of a b c."""
    ua, ub, uc = U[a], U[b], U[c]
    return (ub[0] - ua[0]) * (uc[1] - ua[1]) - (ub[1] - ua[1]) * (uc[0] - ua[0])


def collapse(positions, faces, uv, weld, locked, target: int, part=None, poses=None):
    """Decimate a triangle mesh of render vertices to about `target` triangles by half-edge
    collapse. positions (n, 3) and uv (n, 2) per render vertex, faces (m, 3) over them,
    weld (n,) the welded vertex each copy belongs to, locked (n,) copies that may not move,
    part (m,) each face's part (default: one), poses (K, n, 3) displacements the level must
    also follow: each pose's deformed surface adds its own face-plane quadrics, so a collapse
    costs what it loses in the neutral and in every pose (where the face moves differently,
    the lid and lip slits and the jaw line, vertices stay).
    Returns (faces (k, 3) over the same render vertices, (k,) index of the input face each
    one comes from): a triangle keeps its identity (and its part) through the collapses,
    only its corners change."""
    faces = np.asarray(faces, dtype=np.int64)
    P = np.asarray(positions, dtype=np.float64)
    m = len(faces)
    wid = np.unique(np.asarray(weld), return_inverse=True)[1].reshape(-1)
    nw = int(wid.max()) + 1 if len(wid) else 0
    FW = wid[faces]
    wpos = np.zeros((nw, 3))
    wpos[wid] = P
    lock = np.zeros(nw, bool)
    lock[wid[np.asarray(locked, bool)]] = True
    # quadrics: face planes, planes along the border and seam edges, and a faint pull to the
    # vertex itself (flat regions otherwise cost nothing whatever the collapse does)
    Qf = _plane_quadrics(wpos, FW)
    Q = np.zeros((nw, 10))
    for k in range(3):
        np.add.at(Q, FW[:, k], Qf)
    e = np.concatenate([FW[:, [0, 1]], FW[:, [1, 2]], FW[:, [2, 0]]])
    er = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    ef = np.tile(np.arange(m), 3)
    key = np.sort(e, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    # an edge is a feature when one face has it (border) or its two faces name different copies (seam)
    srt = np.sort(er, axis=1)
    first = np.full(len(cnt), -1)
    first[inv[::-1]] = np.arange(len(inv))[::-1]
    feature = (cnt[inv] == 1) | (cnt[inv] > 2) | (srt != srt[first[inv]]).any(1)
    lock[e[cnt[inv] != 2].ravel()] = True          # open borders (and non-manifold edges) stay
    if part is not None:                            # and so do part borders
        fp = np.tile(np.asarray(part), 3)
        other = np.zeros(len(cnt), bool)
        np.logical_or.at(other, inv, fp != fp[first[inv]])
        lock[e[other[inv]].ravel()] = True
    fn = np.cross(wpos[FW[:, 1]] - wpos[FW[:, 0]], wpos[FW[:, 2]] - wpos[FW[:, 0]])
    fn /= np.maximum(np.linalg.norm(fn, axis=1), 1e-300)[:, None]
    a, b = wpos[e[feature, 0]], wpos[e[feature, 1]]
    mvec = np.cross(b - a, fn[ef[feature]])
    ln = np.linalg.norm(mvec, axis=1)
    ok = ln > 1e-300
    mvec = mvec[ok] / ln[ok][:, None]
    qe = _quadric(mvec, -(mvec * a[ok]).sum(1), FEATURE_WEIGHT * ((b - a)[ok] ** 2).sum(1))
    np.add.at(Q, e[feature, 0][ok], qe)
    np.add.at(Q, e[feature, 1][ok], qe)
    # each pose's deformed surface: its face planes, evaluated at the pose's own positions
    D = np.zeros((0, nw, 3)) if poses is None else np.zeros((len(poses), nw, 3))
    for k in range(len(D)):
        D[k][wid] = np.asarray(poses[k], dtype=np.float64)
    Qp = np.zeros((len(D), nw, 10))
    for k in range(len(D)):
        Qk = _plane_quadrics(wpos + D[k], FW)
        for c in range(3):
            np.add.at(Qp[k], FW[:, c], Qk)
    eps = 1e-3 * float(np.median(0.5 * np.linalg.norm(np.cross(wpos[FW[:, 1]] - wpos[FW[:, 0]],
                                                                  wpos[FW[:, 2]] - wpos[FW[:, 0]]), axis=1))) if m else 0.0
    ones = np.full(nw, eps)
    z = np.zeros(nw)
    Q += np.stack([ones, z, z, -eps * wpos[:, 0], ones, z, -eps * wpos[:, 1], ones, -eps * wpos[:, 2],
                   eps * (wpos ** 2).sum(1)], axis=1)

    # per welded vertex: the neutral's and every pose's quadric, one flat list, and positions
    Qall = np.concatenate([Q[:, None], Qp.transpose(1, 0, 2)], axis=1).reshape(nw, -1)
    Wall = np.concatenate([wpos[:, None], (wpos[None] + D).transpose(1, 0, 2)], axis=1).reshape(nw, -1)
    n_q = 1 + len(D)
    Pl = P.tolist()
    U = np.asarray(uv, dtype=np.float64).tolist()
    W = Wall.tolist()
    Ql = Qall.tolist()
    F = faces.tolist()
    FWl = FW.tolist()
    alive = [True] * m
    vf = [set() for _ in range(nw)]
    for f, (x, y, w) in enumerate(FWl):
        vf[x].add(f)
        vf[y].add(f)
        vf[w].add(f)
    lockl = lock.tolist()
    qver = [0] * nw        # bumped when a vertex's quadric grows: its collapses' costs change
    n_alive = m

    def neighbours(u):
        s = set()
        for f in vf[u]:
            s.update(FWl[f])
        s.discard(u)
        return s

    def error(q, w):
        """Σ over the neutral and the poses of quadric q at positions w, each as a mean squared
        distance (divided by the quadric's weight)."""
        return sum(_cost(q[10 * j:10 * j + 10], w[3 * j:3 * j + 3]) / (q[10 * j] + q[10 * j + 4] + q[10 * j + 7])
                   for j in range(n_q))

    own = [error(Ql[w], W[w]) for w in range(nw)]     # each vertex's quadric at itself

    def entry(u, v):
        """Heap entry of the collapse u -> v: its cost, (Q_u + Q_v) at v, and what it was computed from."""
        return (error(Ql[u], W[v]) + own[v], u, v, qver[u], qver[v])

    def plan(u, v):
        """The corner changes of collapsing u into v, or None where it may not."""
        star = {}          # neighbour -> [(face, u's copy, neighbour's copy)]
        for f in vf[u]:
            fw, fr = FWl[f], F[f]
            k = fw.index(u)
            for j in (1, 2):
                star.setdefault(fw[(k + j) % 3], []).append((f, fr[k], fr[(k + j) % 3]))
        if v not in star:
            return None
        feats = [x for x, es in star.items() if len(es) != 2 or es[0][1] != es[1][1] or es[0][2] != es[1][2]]
        if feats:
            if len(feats) != 2 or v not in feats:
                return None
            if any(len(star[x]) != 2 for x in feats):      # a border (or a non-manifold) edge
                return None
        # every copy of u goes to the one copy of v it shares an edge with
        to = {}
        shared = set()
        for f, ru, rv in star[v]:
            if to.setdefault(ru, rv) != rv:
                return None
            shared.add(f)
        # link condition: u and v share no neighbour but the third corners of their triangles
        third = set()
        for f in shared:
            third.update(FWl[f])
        third.discard(u)
        third.discard(v)
        nv = neighbours(v)
        if (set(star) & nv) - third:
            return None
        change = []
        for f in vf[u]:
            if f in shared:
                continue
            fr = F[f]
            k = FWl[f].index(u)
            ru = fr[k]
            if ru not in to:
                return None
            new = list(fr)
            new[k] = to[ru]
            n0, q0 = _tri(Pl, *fr)
            n1, q1 = _tri(Pl, *new)
            dot = n0[0] * n1[0] + n0[1] * n1[1] + n0[2] * n1[2]
            l0 = math.sqrt(n0[0] ** 2 + n0[1] ** 2 + n0[2] ** 2)
            l1 = math.sqrt(n1[0] ** 2 + n1[1] ** 2 + n1[2] ** 2)
            if dot <= MIN_COS * l0 * l1 or q1 < min(MIN_QUALITY, q0):
                return None
            s0, s1 = _uv2(U, *fr), _uv2(U, *new)
            if abs(s0) >= UV_ZERO and (s1 * s0 <= 0 or abs(s1) < UV_ZERO):
                return None
            change.append((f, k, to[ru]))
        return shared, change

    heap = [entry(u, v) for u in range(nw) if not lockl[u] for v in neighbours(u)]
    heapq.heapify(heap)
    blocked = [[] for _ in range(nw)]     # collapses refused as they stand: tried again when the star changes
    while n_alive > target and heap:
        item = heapq.heappop(heap)
        _, u, v, qu, qv = item
        if qu != qver[u] or qv != qver[v] or not vf[u] or not vf[v]:
            continue
        p = plan(u, v)
        if p is None:
            blocked[u].append(item)
            continue
        shared, change = p
        for f in shared:
            alive[f] = False
            for x in FWl[f]:
                vf[x].discard(f)
        n_alive -= len(shared)
        for f, k, r in change:
            FWl[f][k] = v
            F[f][k] = r
            vf[v].add(f)
        vf[u] = set()
        Ql[v] = [a + b for a, b in zip(Ql[u], Ql[v])]
        qver[v] += 1
        own[v] = error(Ql[v], W[v])
        # only collapses into or out of v cost anything new; around v what was refused may pass now
        around = neighbours(v)
        for x in around:
            if not lockl[x]:
                heapq.heappush(heap, entry(x, v))
            if not lockl[v]:
                heapq.heappush(heap, entry(v, x))
        for x in around | {v}:
            for it in blocked[x]:
                heapq.heappush(heap, it)
            blocked[x] = []
    keep = np.flatnonzero(alive)
    return np.asarray(F, dtype=np.int64).reshape(-1, 3)[keep], keep

