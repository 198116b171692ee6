"""Track importers: each sample file (tests/data/tracks/, written from the formats' public
descriptions) round-trips, and malformed files fail with FILE:LINE, exit 2, nothing written."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from facelib_bake.cli import main
from facelib_bake.commands.track import export_doc, import_file
from facelib_bake.track.arkit import ARKIT_SHAPES

DATA = Path(__file__).resolve().parents[1] / "data" / "tracks"
SAMPLES = {"arkit-csv": "sample-arkit.csv", "rhubarb-tsv": "sample-rhubarb.tsv",
           "rhubarb-json": "sample-rhubarb.json", "visemes": "sample-visemes.csv"}


@pytest.mark.parametrize("fmt", list(SAMPLES))
def test_import_export_round_trip(fmt, tmp_path):
    src = DATA / SAMPLES[fmt]
    out = tmp_path / "track.json"
    assert main(["track", "import", str(src), "--format", fmt, "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    back = tmp_path / ("back" + src.suffix)
    assert main(["track", "export", str(out), "--format", fmt, "--out", str(back)]) == 0
    again = import_file(back, fmt)
    strip = lambda d: {k: v for k, v in d.items() if k != "source"}
    assert strip(again) == strip(doc)       # import(export(import(file))) == import(file)
    if fmt == "rhubarb-tsv":                 # Rhubarb's own text, byte for byte
        assert back.read_text() == src.read_text()
    if fmt == "rhubarb-json":
        assert json.loads(back.read_text())["mouthCues"] == json.loads(src.read_text())["mouthCues"]


def test_arkit_values_as_recorded():
    doc = import_file(DATA / SAMPLES["arkit-csv"], "arkit-csv")
    lines = (DATA / SAMPLES["arkit-csv"]).read_text().splitlines()
    header = lines[0].split(",")
    cap, head, gaze = doc["channels"]
    assert len(cap["keys"]) == len(lines) - 1 == len(head["keys"]) == len(gaze["keys"])
    for row, key, hk in zip(lines[1:], cap["keys"], head["keys"]):
        vals = dict(zip(header, row.split(",")))
        for name in ARKIT_SHAPES:
            assert key["weights"][name] == pytest.approx(float(vals[name[0].upper() + name[1:]]), abs=1e-6)
        assert hk["pose"][0] == pytest.approx(math.degrees(float(vals["HeadYaw"])), abs=1e-3)
    assert cap["keys"][1]["t"] == pytest.approx(1 / 60, abs=1e-6)     # timecode frames at 60 fps


def test_rhubarb_shapes_become_visemes():
    doc = import_file(DATA / SAMPLES["rhubarb-tsv"], "rhubarb-tsv")
    names = [k["expressions"][0]["name"] for k in doc["channels"][0]["keys"]]
    assert names[0] == "viseme_sil" and "viseme_PP" in names and "viseme_ou" in names
    assert doc["duration"] == pytest.approx(1.60)


def _variants():
    ark = (DATA / SAMPLES["arkit-csv"]).read_text().splitlines()
    tsv = (DATA / SAMPLES["rhubarb-tsv"]).read_text().splitlines()
    rj = (DATA / SAMPLES["rhubarb-json"]).read_text()
    vis = (DATA / SAMPLES["visemes"]).read_text().splitlines()

    def cut_col(lines, i):
        return [",".join(c for j, c in enumerate(ln.split(",")) if j != i) for ln in lines]

    def swap(lines, a, b):
        lines = list(lines)
        lines[a], lines[b] = lines[b], lines[a]
        return lines

    def setcell(lines, r, c, v):
        lines = list(lines)
        cells = lines[r].split(",")
        cells[c] = v
        lines[r] = ",".join(cells)
        return lines

    j = lambda ls: "\n".join(ls) + "\n"
    rj_doc = json.loads(rj)
    return [
        ("arkit-csv", "missing column", j([ark[0]] + cut_col(ark, 5)[1:]), 2, "values"),
        ("arkit-csv", "unknown name", j([ark[0].replace("JawOpen", "JawOpn")] + ark[1:]), 1, "unknown column 'JawOpn'"),
        ("arkit-csv", "backwards", j(swap(ark, 3, 4)), 5, "does not come after"),
        ("arkit-csv", "NaN", j(setcell(ark, 6, 5, "nan")), 7, "not a finite number"),
        ("arkit-csv", "empty", "", None, "empty file"),
        ("arkit-csv", "no timecode", j(cut_col(ark, 0)), 1, "first column must be Timecode"),
        ("rhubarb-tsv", "missing column", j(tsv[:3] + ["0.30"] + tsv[4:]), 4, "TIME<TAB>SHAPE"),
        ("rhubarb-tsv", "unknown name", j(tsv[:5] + ["0.83\tQ"] + tsv[6:]), 6, "unknown mouth shape 'Q'"),
        ("rhubarb-tsv", "backwards", j(swap(tsv, 2, 3)), 4, "does not come after"),
        ("rhubarb-tsv", "NaN", j(tsv[:2] + ["nan\tC"] + tsv[3:]), 3, "not a finite number"),
        ("rhubarb-tsv", "empty", "\n\n", None, "empty file"),
        ("rhubarb-json", "missing column", rj.replace('"value": "D"', '"valu": "D"', 1), 23, "needs start, end and value"),
        ("rhubarb-json", "unknown name", rj.replace('"value": "D"', '"value": "Z"', 1), 23, "unknown mouth shape 'Z'"),
        ("rhubarb-json", "backwards", rj.replace('"start": 0.41', '"start": 0.2', 1), 23, "go backwards"),
        ("rhubarb-json", "NaN", rj.replace('"start": 0.41', '"start": NaN', 1), 23, "not a finite number"),
        ("rhubarb-json", "empty", " ", None, "empty file"),
        ("visemes", "missing column", j([vis[0]] + cut_col(vis, 3)[1:]), 2, "values, expected 16"),
        ("visemes", "unknown name", j([vis[0].replace(",ou", ",uu")] + vis[1:]), 1, "unknown viseme column(s) uu"),
        ("visemes", "backwards", j(swap(vis, 5, 6)), 7, "does not come after"),
        ("visemes", "NaN", j(setcell(vis, 9, 4, "NaN")), 10, "not a finite number"),
        ("visemes", "empty", "", None, "empty file"),
    ]


@pytest.mark.parametrize("fmt,case,text,line,msg", _variants(), ids=lambda v: v if isinstance(v, str) and len(v) < 20 else "")
def test_malformed_files(fmt, case, text, line, msg, tmp_path, capsys):
    src = tmp_path / ("bad" + Path(SAMPLES[fmt]).suffix)
    src.write_text(text)
    out = tmp_path / "track.json"
    assert main(["track", "import", str(src), "--format", fmt, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    where = f"{src}:{line}:" if line else f"{src}:"
    assert where in err and msg in err, err
    assert not out.exists() and not list(tmp_path.glob(".track.json*"))   # nothing written


def test_export_needs_a_matching_channel(tmp_path):
    doc = import_file(DATA / SAMPLES["visemes"], "visemes")
    from facelib_bake.errors import FaceLibError
    with pytest.raises(FaceLibError, match="rhubarb-tsv"):
        export_doc(doc, "rhubarb-tsv")
