#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Stages the Blender add-on and packs it as an installable zip.

  stage DEST --python-package DIR   copy addon/ (sources), shaders/*.glsl and the built d2vr
                                    package (DIR = build/python/d2vr: *.py + _native*.so) into
                                    DEST (= build/addon/d2vr_blender), removing stale files
  zip DEST.zip --staged DIR --wheel WHEEL
                                    the release zip: the staged add-on's sources as d2vr_blender/...
                                    with the self-contained wheel (scripts/build_wheel.py) in
                                    d2vr_blender/wheels/ and listed in blender_manifest.toml, instead
                                    of the build tree's d2vr/ (installable with Blender 4.2+'s
                                    Install from Disk, and in 3.4 as a legacy add-on: addon/native.py
                                    unpacks the wheel there)
  zip DEST.zip --staged DIR         the development zip: the staged add-on as it is (its d2vr/
                                    needs the build machine's libraries)

Layout of the staged add-on (the add-on's module name is d2vr_blender):
  d2vr_blender/__init__.py, props.py, operators/, panels.py, preview/, engine.py, ...
  d2vr_blender/shaders/*.glsl
  d2vr_blender/d2vr/__init__.py, _native.cpython-311-x86_64-linux-gnu.so   (staged, development)
  d2vr_blender/wheels/d2vr-<version>-cp311-cp311-manylinux_*.whl           (release zip)
"""
from __future__ import annotations

import argparse
import filecmp
import os
import shutil
import sys
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ADDON_NAME = "d2vr_blender"
SKIP_DIRS = {"__pycache__", "d2vr"}
SKIP_FILES = {"CMakeLists.txt"}


def _wanted(rel: str) -> bool:
    parts = rel.split(os.sep)
    if any(p in SKIP_DIRS or p.startswith(".") for p in parts[:-1]):
        return False
    name = parts[-1]
    return name not in SKIP_FILES and not name.endswith((".pyc", "~")) and not name.startswith(".")


def _files(dest_root: str, python_package: str) -> dict[str, str]:
    """dest relative path -> source path."""
    out: dict[str, str] = {}
    src = os.path.join(ROOT, "addon")
    for dirpath, dirnames, filenames in os.walk(src):
        dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS and not d.startswith(".")]
        for f in filenames:
            rel = os.path.relpath(os.path.join(dirpath, f), src)
            if _wanted(rel):
                out[rel] = os.path.join(dirpath, f)
    shaders = os.path.join(ROOT, "shaders")
    for f in sorted(os.listdir(shaders)) if os.path.isdir(shaders) else []:
        if f.endswith(".glsl"):
            out[os.path.join("shaders", f)] = os.path.join(shaders, f)
    if python_package:
        for f in sorted(os.listdir(python_package)):
            if f.endswith(".py") or (f.startswith("_native") and f.endswith(".so")):
                out[os.path.join("d2vr", f)] = os.path.join(python_package, f)
    return out


def stage(dest: str, python_package: str) -> int:
    files = _files(dest, python_package)
    os.makedirs(dest, exist_ok=True)
    for rel, src in files.items():
        d = os.path.join(dest, rel)
        os.makedirs(os.path.dirname(d), exist_ok=True)
        if not (os.path.exists(d) and filecmp.cmp(src, d, shallow=False)):
            tmp = d + ".tmp"
            shutil.copy2(src, tmp)
            os.replace(tmp, d)  # atomic: a running Blender never sees half a module
    for dirpath, dirnames, filenames in os.walk(dest, topdown=False):
        for f in filenames:
            rel = os.path.relpath(os.path.join(dirpath, f), dest)
            if rel not in files and not rel.endswith(".pyc"):
                os.remove(os.path.join(dirpath, f))
        if dirpath != dest and not os.listdir(dirpath):
            os.rmdir(dirpath)
    return 0


MANIFEST = "blender_manifest.toml"
WHEELS_DIR = "wheels"


def manifest_with_wheels(text: str, wheels: list[str]) -> str:
    """The extension manifest listing the bundled wheels (Blender installs them on install)."""
    if any(line.strip().startswith("wheels") for line in text.splitlines()):
        raise SystemExit(f"addon_package: addon/{MANIFEST} already lists wheels; the packer adds them")
    listed = ", ".join(f'"./{WHEELS_DIR}/{w}"' for w in wheels)
    marker = "\n[permissions]"
    if marker not in text:
        raise SystemExit(f"addon_package: addon/{MANIFEST} has no [permissions] table to insert before")
    return text.replace(marker, f"\nwheels = [{listed}]\n{marker}", 1)


def make_zip(path: str, staged: str, wheel: str = "") -> int:
    if not os.path.isfile(os.path.join(staged, "__init__.py")):
        print(f"addon_package: {staged} is not a staged add-on (no __init__.py); run `make build` first",
              file=sys.stderr)
        return 2
    if wheel and os.path.isdir(wheel):
        found = sorted(f for f in os.listdir(wheel) if f.startswith("d2vr-") and f.endswith(".whl"))
        if len(found) != 1:
            print(f"addon_package: expected one d2vr wheel in {wheel}, found {found}", file=sys.stderr)
            return 2
        wheel = os.path.join(wheel, found[0])
    if wheel:
        if not os.path.isfile(wheel):
            print(f"addon_package: wheel {wheel} not found; run scripts/build_wheel.py", file=sys.stderr)
            return 2
        return _write_zip(path, staged, skip_top={"d2vr"}, wheel=wheel)
    if not any(f.startswith("_native") for f in os.listdir(os.path.join(staged, "d2vr"))
               if os.path.isdir(os.path.join(staged, "d2vr"))):
        print(f"addon_package: {staged}/d2vr has no native module; run `make build` first", file=sys.stderr)
        return 2
    return _write_zip(path, staged, skip_top=set(), wheel="")


def _write_zip(path: str, staged: str, skip_top: set[str], wheel: str) -> int:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for dirpath, dirnames, filenames in os.walk(staged):
            top = dirpath == staged
            dirnames[:] = sorted(d for d in dirnames if d != "__pycache__" and not (top and d in skip_top)
                                 and not (top and d == WHEELS_DIR))
            for f in sorted(filenames):
                if f.endswith(".pyc"):
                    continue
                full = os.path.join(dirpath, f)
                rel = os.path.relpath(full, staged)
                if wheel and rel == MANIFEST:
                    with open(full, encoding="utf-8") as m:
                        text = manifest_with_wheels(m.read(), [os.path.basename(wheel)])
                    z.writestr(os.path.join(ADDON_NAME, rel), text)
                else:
                    z.write(full, os.path.join(ADDON_NAME, rel))
        if wheel:
            # Stored, not deflated: a wheel is already a zip, and Blender reads it as a file.
            z.write(wheel, os.path.join(ADDON_NAME, WHEELS_DIR, os.path.basename(wheel)),
                    compress_type=zipfile.ZIP_STORED)
    with open(tmp, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    print(f"addon_package: wrote {path} ({os.path.getsize(path) / 1e6:.1f} MB)")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("stage")
    s.add_argument("dest")
    s.add_argument("--python-package", default="")
    z = sub.add_parser("zip")
    z.add_argument("path")
    z.add_argument("--staged", required=True)
    z.add_argument("--wheel", default="", help="the self-contained d2vr wheel, or the folder holding it (release zip)")
    a = ap.parse_args(argv)
    if a.cmd == "stage":
        return stage(a.dest, a.python_package)
    return make_zip(a.path, a.staged, a.wheel)


if __name__ == "__main__":
    sys.exit(main())
