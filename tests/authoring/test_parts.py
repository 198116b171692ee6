"""The library's parts (issue 11): generated geometry, placement on the default face (and on
Lee Perry-Smith from its landmarks), the jaw fit, the model's own parts by material (ICT),
and the --parts override. Placement tolerances are stated against the opening's size."""
from __future__ import annotations

import json

import numpy as np
import pytest

from facelib_bake.errors import FaceLibError
from facelib_bake.mesh.face_region import find_face_region
from facelib_bake.mesh.load import load_mesh
from facelib_bake.parts import geometry as G
from facelib_bake.parts.materials import kind_of, model_materials
from facelib_bake.parts.place import EYES, Skin, eye_gap, fit_rotation, jaw_from_sources, jaw_pose, matrix_apply, place_parts

EYE_CENTRE_TOL = 0.10      # eyeball centre to the opening's centre, x the opening's width (across and up)


def test_eye_is_a_unit_ball_with_a_cornea_and_a_dark_pupil_in_front():
    e = G.eye()
    r = np.linalg.norm(e.positions, axis=1)
    assert abs(np.median(r) - 1.0) < 1e-9
    front = e.positions[:, 2] > np.cos(G.IRIS_ANGLE) + 0.01
    assert r[front].min() > 1.0 and 1.05 < r.max() < 1.2          # the cornea bulges out in front only
    assert np.all(np.sum(e.normals * e.positions, axis=1) > 0)    # outward normals
    tex = G.eye_texture(256).astype(float)
    centre, sclera = tex[128, 128], tex[128, 250]
    assert centre.max() < 20 and sclera.min() > 180               # black pupil, white sclera
    # the vertex at the front pole samples the pupil
    apex = np.argmax(e.positions[:, 2])
    assert np.hypot(*(e.uv[apex] - 0.5)) < 0.01


@pytest.fixture(scope="module")
def demo(demo_face_dir):
    from facelib_bake.muscles.landmarks import find_landmarks
    mesh = load_mesh(demo_face_dir / "neutral.obj")
    region = find_face_region(mesh)
    lm = find_landmarks(mesh)
    jaw_map = load_mesh(demo_face_dir / "targets" / "jawOpen.obj").positions - mesh.positions
    jaw = jaw_from_sources(mesh, ["jawOpen"], [jaw_map], [{"arkit": "jawOpen", "source": "blendshape"}])
    parts, notes = place_parts(mesh, mesh.parts, lm, region, set(), jaw, jaw_map)
    return mesh, region, lm, {p["name"]: p for p in parts}, notes, jaw, jaw_map


def test_eyes_sit_centred_in_the_openings_without_touching_the_lids(demo):
    mesh, region, _, parts, *_ = demo
    skin = mesh.positions[np.unique(mesh.faces[mesh.part_faces([mesh.parts[region.skin_part]])])]
    for name, loop in zip(EYES, region.eyes):          # region.eyes: (subject's right, left)
        P = mesh.positions[loop]
        M = np.asarray(parts[name]["matrix"]).reshape(4, 4).T
        c, r = M[:3, 3], M[0, 0]
        width = np.ptp(P[:, 0])
        mid = np.array([0.5 * (P[:, 0].min() + P[:, 0].max()), P[:, 1].mean()])
        off = np.abs(c[:2] - mid) / width
        print(f"{name}: centre off by {off[0]:.4f}, {off[1]:.4f} widths; radius {r:.3f} for width {width:.3f}")
        assert off.max() < EYE_CENTRE_TOL
        gap = eye_gap(c, r, skin)                      # every skin vertex, not only the lid margin
        print(f"{name}: nearest skin vertex {gap:.4f} outside the ball ({gap / r:.3%} of r)")
        assert gap >= 0.0
        assert gap < 0.15 * r                          # the nearest lid touches it almost
        # and it fills the opening seen from the front: every margin vertex inside its silhouette
        rho = np.hypot(P[:, 0] - c[0], P[:, 1] - c[1])
        assert rho.max() <= 1.001 * r


def test_teeth_are_behind_the_lips_and_inside_the_head(demo):
    mesh, region, lm, parts, notes, *_ = demo
    skin = Skin(mesh, [mesh.parts[region.skin_part]])
    lip_z = min(lm[62][2], lm[66][2])
    for kind in ("teeth_upper", "teeth_lower", "gums_upper", "gums_lower", "tongue", "mouth", "mouth_lower"):
        Q = matrix_apply(parts[kind]["matrix"], G.GENERATORS[kind]().positions)
        out = skin.outside(Q)
        print(f"{kind}: front {Q[:, 2].max() - lip_z:+.3f} cm from the inner lips, worst {out.max():+.3f} cm outside the skin")
        assert Q[:, 2].max() < lip_z, kind
        assert out.max() <= 0.0, kind
    # the incisors' edges meet on the lip line, within 10% of the mouth's width
    W = np.linalg.norm(lm[54] - lm[48])
    up = matrix_apply(parts["teeth_upper"]["matrix"], G.teeth(False).positions)
    assert abs(up[:, 1].min() - 0.5 * (lm[62][1] + lm[66][1])) < 0.1 * W
    assert not [n for n in notes if "still" in n], notes


def test_mouth_parts_stay_inside_the_skin_as_the_jaw_opens(demo):
    """The runtime moves the skin by w × the jaw map (a chord) and turns the lower parts by
    w × the angle (an arc): half way the chin skin comes nearer the pivot than the rigid parts.
    Checked at eighths of the jaw's range (placement checks quarters), vertices and triangle
    centres: the default face's cavity floor poked 0.056 cm through the chin at 0.5 (a dark
    line under the lower lip) before the placement checked the open jaw."""
    mesh, region, _, parts, _, jaw, jaw_map = demo
    rest = Skin(mesh, [mesh.parts[region.skin_part]])
    for w in np.arange(1, 9) / 8:
        skin = rest.moved(w * jaw_map)
        R, t = jaw_pose(jaw, w)
        worst = {}
        for name, p in parts.items():
            if p["kind"] == "eye":
                continue
            g = G.GENERATORS[p["kind"]]()
            Q = matrix_apply(p["matrix"], g.positions)
            Q = np.r_[Q, Q[g.faces].mean(1)]
            if G.FOLLOWS[p["kind"]] == "jaw":
                Q = Q @ R.T + t
            worst[name] = float(skin.outside(Q).max())
        print(f"jaw {w:.3f}: " + ", ".join(f"{k} {v:+.3f}" for k, v in worst.items()))
        assert max(worst.values()) <= 0.0, (w, worst)


def test_jaw_rotation_is_recovered_from_the_default_faces_jaw_map(demo_face_dir):
    from facelib_bake.demo_face import HINGE
    mesh = load_mesh(demo_face_dir / "neutral.obj")
    tgt = load_mesh(demo_face_dir / "targets" / "jawOpen.obj")
    d = tgt.positions - mesh.positions
    jaw = jaw_from_sources(mesh, ["jawOpen"], [d], [{"arkit": "jawOpen", "source": "blendshape"}])
    print(jaw)
    assert abs(jaw["angle_deg"] - 12.0) < 0.3                    # demo_face._jaw_open: 12° about the hinge
    assert abs(jaw["axis"][0]) > 0.999
    off = np.asarray(jaw["pivot"]) - HINGE
    assert np.hypot(off[1], off[2]) < 0.2                        # cm, across the axis
    assert jaw["fit_rel_rms"] < 0.01


def test_fit_rotation_recovers_a_known_rigid_motion():
    rng = np.random.default_rng(1)
    P = rng.normal(size=(50, 3))
    a = np.radians(17.0)
    R = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    c = np.array([0.3, -2.0, 1.0])
    Q = (P - c) @ R.T + c
    _, axis, angle, pivot, rms = fit_rotation(P, Q)
    assert abs(np.degrees(angle) - 17.0) < 1e-6 and rms < 1e-9
    assert np.linalg.norm(np.cross(pivot - c, axis)) < 1e-6


def test_model_parts_by_material_name():
    assert [kind_of(n) for n in ("M_Face", "M_BackHead", "M_GumsTongue", "M_Teeth", "M_ScleraLeft", "M_IrisRight",
                                 "M_LacrimalFluid", "M_EyeBlend", "M_EyeOcclusion", "M_EyeLashes")] == \
        ["skin", "skin", "gums", "teeth", "eye", "eye", "hidden", "hidden", "hidden", "hidden"]


def test_ict_eyes_get_centres_and_sides(ict_dir):
    mesh = load_mesh(ict_dir / "generic_neutral_mesh.obj")
    entries, per_vertex = model_materials(mesh)
    eyes = {e["part"]: e for e in entries if e["material"] == "eye"}
    assert eyes["M_ScleraLeft"]["side"] == "left" and eyes["M_IrisRight"]["side"] == "right"
    cl, cr = np.asarray(eyes["M_ScleraLeft"]["centre"]), np.asarray(eyes["M_ScleraRight"]["centre"])
    print("ICT eyeball centres", cl, cr, "apart", np.linalg.norm(cl - cr))
    vp = mesh.vertex_part()
    for name, c in (("M_ScleraLeft", cl), ("M_ScleraRight", cr)):
        P = mesh.positions[vp == mesh.parts.index(name)]
        box = 0.5 * (P.min(0) + P.max(0))
        r, axis = eyes[name]["radius"], np.asarray(eyes[name]["axis"])
        assert np.linalg.norm((c - box)[:2]) < 0.05 and r == pytest.approx(0.5 * np.ptp(P[:, 1]), rel=0.05)
        # the centre of rotation: the ball outside the cornea's cap lies on the sphere (1.0% of r
        # rms; fitted with the cornea it was 3.8%, the centre 0.09 cm forward), so the gaze turns
        # the eye in its socket; the cornea stands proud of it in front
        Q = P - c
        d = np.linalg.norm(Q, axis=1) - r
        back = Q @ axis < np.cos(np.radians(45)) * np.linalg.norm(Q, axis=1)
        rms = np.sqrt(np.mean(d[back] ** 2)) / r
        print(f"{name}: centre {np.round(c, 3)}, r {r:.3f}, axis {np.round(axis, 3)}, ball rms {100 * rms:.2f}% of r, "
              f"cornea {d[~back].max():.3f} proud")
        assert rms < 0.015 and d[~back].max() > 0.1 * r and c[2] < box[2] - 0.05
        assert np.linalg.norm(axis) == pytest.approx(1.0) and axis[2] > 0.9      # forward, toed out a little
    assert cl[0] > 0 > cr[0] and eyes["M_IrisLeft"]["centre"] == eyes["M_ScleraLeft"]["centre"]
    assert eyes["M_IrisLeft"]["axis"] == eyes["M_ScleraLeft"]["axis"]
    assert per_vertex.max() < len(entries)
    # the sclera's front (ICT's cornea, densely meshed) is hidden so the iris shows; its back stays
    cornea = [i for i, e in enumerate(entries) if e["part"].endswith("(cornea)")]
    assert len(cornea) == 2 and all("centre" in entries[i] and "side" in entries[i] for i in cornea)  # turns with the ball
    vp = mesh.vertex_part()
    for i in cornea:
        n_c = int((per_vertex == i).sum())
        n_s = int((vp == mesh.parts.index(entries[i]["part"].split(" ")[0])).sum())
        assert 0 < n_c < 0.7 * n_s, (n_c, n_s)
    # the untextured iris mesh: a pupil at its centre, sclera past a human iris radius
    for side in ("Left", "Right"):
        names = {e["part"]: e for e in entries}
        assert f"M_Iris{side} (pupil)" in names and f"M_Iris{side} (sclera)" in names
        assert names[f"M_Iris{side} (pupil)"]["colour"][0] < 0.1 and names[f"M_Iris{side} (sclera)"]["colour"][0] > 0.8
        # the rest axis points at the pupil (the iris mesh's own mean lies ~4° off it)
        k = [i for i, e in enumerate(entries) if e["part"] == f"M_Iris{side} (pupil)"][0]
        d = mesh.positions[per_vertex == k].mean(0) - np.asarray(names[f"M_Iris{side}"]["centre"])
        off = np.degrees(np.arccos(d @ np.asarray(names[f"M_Iris{side}"]["axis"]) / np.linalg.norm(d)))
        print(f"M_Iris{side}: pupil centroid {off:.3f} degrees off the rest axis")
        assert off < 1.0


def test_parts_override_wins_and_typos_fail(demo_face_dir, tmp_path):
    from facelib_bake.cli import main
    moved = [1.2, 0, 0, 0, 0, 1.2, 0, 0, 0, 0, 1.2, 0, 3.0, 0.5, 5.0, 1]
    ov = tmp_path / "parts.json"
    ov.write_text(json.dumps({"parts": [{"name": "eye_left", "matrix": moved}, {"name": "tongue", "drop": True}]}))
    pkg = tmp_path / "o.facepkg"
    args = ["bake", str(demo_face_dir / "neutral.obj"), "-b", str(demo_face_dir / "targets" / "jawOpen.obj"),
            "--out", str(pkg), "--map-size", "64", "-q", "--units", "cm"]
    assert main(args + ["--parts", str(ov)]) in (0, 1)
    man = json.loads((pkg / "package.json").read_text())
    by = {p["name"]: p for p in man["parts"]}
    assert by["eye_left"]["matrix"] == moved
    assert "tongue" not in by and "eye_right" in by
    assert man["jaw"]["map"] == "jawOpen" and man["parts"][0]["file"].startswith("parts/")
    assert main(["check", str(pkg)]) == 0
    ov.write_text(json.dumps({"parts": [{"name": "eye_middle", "matrix": moved}]}))
    bad = args[:args.index("--out")] + ["--out", str(tmp_path / "bad.facepkg")] + args[args.index("--out") + 2:]
    assert main(bad + ["--parts", str(ov)]) == 2                  # parts.override: no such part
    assert not (tmp_path / "bad.facepkg").exists()


def test_open_cuts_lee_perry_smiths_sealed_mouth(lps_dir, tmp_path):
    from facelib_bake.cli import main
    from facelib_bake.muscles.landmarks import read_landmarks
    from pathlib import Path
    src = load_mesh(lps_dir / "LeePerrySmith.glb", uv_convention="obj")
    assert find_face_region(src).mouth is None                 # sealed: validate says face.no_mouth_hole
    lm_file = Path(__file__).parents[1] / "data" / "lee-perry-smith.landmarks.json"
    out = tmp_path / "lps_open.obj"
    assert main(["open", str(lps_dir / "LeePerrySmith.glb"), "--uv-convention", "obj", "--landmarks", str(lm_file),
                 "--texture", str(lps_dir / "color.jpg"), "--out", str(out)]) == 0
    m = load_mesh(out)
    region = find_face_region(m)
    assert region.mouth is not None                            # the cut is a real boundary loop now
    lm = read_landmarks(lm_file, m)
    P = m.positions[region.mouth]
    W = np.linalg.norm(lm[64] - lm[60])
    # the opening runs corner to corner along the lip line
    assert abs(P[:, 0].min() - lm[60][0]) < 0.1 * W and abs(P[:, 0].max() - lm[64][0]) < 0.1 * W
    assert np.ptp(P[:, 1]) < 0.5 * W
    # nothing else moved: every source position is still there
    n = len(src.positions)
    assert len(m.positions) > n and len(m.faces) == len(src.faces)
    moved = np.linalg.norm(m.positions[:n] - src.positions, axis=1)
    assert (moved > 1e-6).sum() < 60 and moved.max() < 0.02 * W


def test_open_eyes_cuts_lee_perry_smiths_sealed_lids(lps_dir, tmp_path):
    from facelib_bake.cli import main
    from facelib_bake.muscles.landmarks import read_landmarks
    from pathlib import Path
    src = load_mesh(lps_dir / "LeePerrySmith.glb", uv_convention="obj")
    assert find_face_region(src).eyes == []                     # scanned with the lids shut
    lm_file = Path(__file__).parents[1] / "data" / "lee-perry-smith.landmarks.json"
    out = tmp_path / "lps_eyes.obj"
    assert main(["open", str(lps_dir / "LeePerrySmith.glb"), "--uv-convention", "obj", "--landmarks", str(lm_file),
                 "--eyes", "--no-mouth", "--out", str(out)]) == 0
    m = load_mesh(out)
    region = find_face_region(m)
    assert len(region.eyes) == 2 and region.mouth is None       # the lids are real boundary loops, the mouth stays shut
    lm = read_landmarks(lm_file, m)
    for loop, (a, b) in zip(sorted(region.eyes, key=lambda e: m.positions[e][:, 0].mean()), ((36, 39), (42, 45))):
        P = m.positions[loop]
        W = np.linalg.norm(lm[b] - lm[a])
        lo, hi = sorted((lm[a][0], lm[b][0]))
        print(f"eye {a}-{b}: opening x {P[:, 0].min():.3f}..{P[:, 0].max():.3f}, corners {lo:.3f}..{hi:.3f}, "
              f"height {np.ptp(P[:, 1]):.3f} (width {W:.3f})")
        # corner to corner along the lid margin (the inner end runs 0.17 W past 42 on the left eye)
        assert abs(P[:, 0].min() - lo) < 0.25 * W and abs(P[:, 0].max() - hi) < 0.25 * W
        assert np.ptp(P[:, 1]) < 0.4 * W
    n = len(src.positions)
    moved = np.linalg.norm(m.positions[:n] - src.positions, axis=1)
    assert len(m.positions) > n and len(m.faces) == len(src.faces)
    assert (moved > 1e-6).sum() < 80 and moved.max() < 0.02 * np.linalg.norm(lm[45] - lm[36])
    # the library's eyeball fills the pocket behind the slit: its front 0.24 r behind the
    # opening (the pocket's walls pushed it 0.75 r back, out of sight)
    from facelib_bake.parts.place import place_eye
    skin = Skin(m, list(m.parts))
    for loop in region.eyes:
        c, r, _ = place_eye(m.positions[loop], skin.mesh.vertices, skin.mesh.vertex_normals)
        sunk = (m.positions[loop][:, 2].mean() - c[2] - r) / r
        print(f"eyeball r {r:.3f}: front {sunk:.2f} r behind its opening")
        assert sunk < 0.3


def test_mouth_parts_fill_lee_perry_smiths_mouth_after_open(lps_dir):
    """Lee Perry-Smith is a shell closed by a concave back, its mouth in the hollow: parity put
    every tooth outside the head and they shrank 8 times (to 0.66); behind the face they are
    kept at full size (the lower arch one 5% step: it touches the chin)."""
    from pathlib import Path
    from facelib_bake.mesh.open_lips import open_mesh
    from facelib_bake.muscles.landmarks import read_landmarks
    from facelib_bake.parts.place import ARCH_WIDTH, Skin, place_mouth_parts
    lm_file = Path(__file__).parents[1] / "data" / "lee-perry-smith.landmarks.json"
    src = load_mesh(lps_dir / "LeePerrySmith.glb", uv_convention="obj")
    m, _ = open_mesh(src, read_landmarks(lm_file, src))
    lm = read_landmarks(lm_file, m)
    skin = Skin(m, list(m.parts))
    parts, notes = place_mouth_parts(lm, skin)
    W = np.linalg.norm(np.asarray(lm[54]) - np.asarray(lm[48]))
    scale = {p["name"]: np.linalg.norm(p["matrix"][:3]) / (ARCH_WIDTH * W) for p in parts}
    print("LPS mouth parts, scale of full size:", {k: round(v, 3) for k, v in scale.items()}, notes)
    assert skin.shell and scale["teeth_upper"] == pytest.approx(1.0) and min(scale.values()) >= 0.9
    for p in parts:   # and each is behind the face
        from facelib_bake.parts.geometry import GENERATORS
        from facelib_bake.parts.place import matrix_apply
        P = matrix_apply(p["matrix"], GENERATORS[p["kind"]]().positions)
        assert skin.outside(P).max() <= 0, p["name"]
