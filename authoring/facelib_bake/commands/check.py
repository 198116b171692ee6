"""`facelib-bake check PACKAGE`: the CI gate for packages.

Human findings on stderr, `--json` (schemas/report.schema.json) on stdout, `--junit FILE`
a JUnit XML report with one test case per check family (schema, files, exr, regions, glb,
bake_error, textures, expressions). Exit 0 = no errors, 1 = errors, 2 = not a package.
"""
from __future__ import annotations

import os
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import click

from ..errors import FaceLibError


def write_junit(path: str, package: str, findings, seconds: float) -> None:
    from ..package.check import FAMILIES, family

    suite = ET.Element("testsuite", name="facelib-bake check", tests=str(len(FAMILIES)),
                       time=f"{seconds:.3f}")
    failures = 0
    cls = f"check.{Path(package).name}"
    for fam in FAMILIES:
        mine = [f for f in findings if family(f.code) == fam]
        case = ET.SubElement(suite, "testcase", classname=cls, name=fam)
        errs = [f for f in mine if f.severity == "error"]
        if errs:
            failures += 1
            fail = ET.SubElement(case, "failure", type=errs[0].code,
                                 message=f"{len(errs)} error(s): " + "; ".join(sorted({f.code for f in errs})))
            fail.text = "\n".join(f.human() for f in errs)
        rest = [f for f in mine if f.severity != "error"]
        if rest:
            ET.SubElement(case, "system-out").text = "\n".join(f.human() for f in rest)
    suite.set("failures", str(failures))
    suite.set("errors", "0")
    suite.set("skipped", "0")
    tree = ET.ElementTree(ET.Element("testsuites"))
    tree.getroot().append(suite)
    ET.indent(tree)
    tmp = f"{path}.tmp"
    try:
        tree.write(tmp, encoding="utf-8", xml_declaration=True)
        os.replace(tmp, path)
    except OSError as e:
        raise FaceLibError(f"--junit {path}: cannot write ({e.strerror or e})", "output.unwritable") from e


def write_junit_error(path: str, package: str, err: FaceLibError) -> None:
    suite = ET.Element("testsuite", name="facelib-bake check", tests="1", failures="0", errors="1", skipped="0")
    case = ET.SubElement(suite, "testcase", classname=f"check.{Path(package).name}", name="package")
    ET.SubElement(case, "error", type=err.code, message=str(err))
    root = ET.Element("testsuites")
    root.append(suite)
    tree = ET.ElementTree(root)
    ET.indent(tree)
    try:
        tree.write(path, encoding="utf-8", xml_declaration=True)
    except OSError:
        pass   # the original error is what the user needs to see


@click.command("check")
@click.argument("package", type=click.Path())
@click.option("--json", "as_json", is_flag=True, help="write the findings as JSON to stdout")
@click.option("--junit", "junit", type=click.Path(dir_okay=False), default=None,
              help="also write a JUnit XML report (one test case per check family)")
def cli(package, as_json, junit):
    """Check PACKAGE (a NAME.facepkg directory): schemas, files inside the package, EXR
    headers and pixels, map regions, glb attributes and counts, bake error against its
    bound. Exit 0 = no errors, 1 = errors, 2 = not a package."""
    from ..package.check import check_package

    t0 = time.perf_counter()
    try:
        findings = check_package(package)
    except FaceLibError as e:
        if junit:   # CI still gets a report that says why nothing was checked
            write_junit_error(junit, package, e)
        raise
    dt = time.perf_counter() - t0
    findings.print_human(f"check {Path(package).name}", sys.stderr)
    if junit:
        write_junit(junit, package, findings, dt)
    if as_json:
        findings.dump_json({"version": 1, "tool": "facelib-bake check", "input": str(package)})
    return findings.exit_code()
