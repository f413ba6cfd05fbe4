#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Builds the self-contained wheel of the d2vr package that the Blender extension bundles.

  build_wheel.py --build build     -> build/wheel/dist/d2vr-<v>-cp311-cp311-manylinux_*.whl
                                      build/wheel/dist/bundle.json (bundled libraries, sizes)

Steps, each skipped when its output is up to date:
  1. tools: a venv (build/wheel/venv) with the pinned scikit-build-core, auditwheel, patchelf,
     pybind11
     (scripts/wheel-tools.txt; pip's cache makes a rebuild of the venv download nothing);
  2. OpenImageIO: scripts/oiio_sdk.py (the OIIO project's wheel library + its headers);
  3. the wheel: scikit-build-core drives CMake (pyproject.toml: portable -march, no tests) in
     build/wheel/cmake, so a rerun recompiles only what changed;
  4. repair: auditwheel copies every library outside the manylinux policy into d2vr.libs/ and
     points the module's RUNPATH there; the result needs nothing from the build machine.
"""
from __future__ import annotations

import argparse
import glob
import hashlib
import json
import os
import shutil
import subprocess
import sys
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TOOLS = os.path.join(ROOT, "scripts", "wheel-tools.txt")
BASE_PYTHON = "/usr/bin/python3"  # Debian's CPython 3.11: the ABI of Blender 4.2-5.0 (cp311)


def _run(cmd: list[str], **kw) -> None:
    print("+ " + " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, **kw)


def _digest(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def tools_venv(wheel_dir: str) -> str:
    venv = os.path.join(wheel_dir, "venv")
    stamp = os.path.join(venv, "tools.sha256")
    want = _digest(TOOLS)
    if os.path.isfile(stamp) and open(stamp).read().strip() == want:
        return venv
    if not os.path.isfile(os.path.join(venv, "bin", "python")):
        _run([BASE_PYTHON, "-m", "venv", venv])
    _run([os.path.join(venv, "bin", "pip"), "install", "-q", "-r", TOOLS])
    with open(stamp, "w") as f:
        f.write(want + "\n")
    return venv


def build_raw_wheel(venv: str, wheel_dir: str, sdk: str, jobs: int) -> str:
    raw = os.path.join(wheel_dir, "raw")
    shutil.rmtree(raw, ignore_errors=True)
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    env["CMAKE_BUILD_PARALLEL_LEVEL"] = str(jobs)
    pybind11_dir = subprocess.run([os.path.join(venv, "bin", "python"), "-m", "pybind11", "--cmakedir"],
                                  check=True, capture_output=True, text=True).stdout.strip()
    _run([os.path.join(venv, "bin", "pip"), "wheel", ROOT, "--no-build-isolation", "--no-deps",
          "-w", raw,
          "--config-settings", f"cmake.define.pybind11_DIR={pybind11_dir}",
          "--config-settings", f"build-dir={os.path.join(wheel_dir, 'cmake')}",
          "--config-settings", f"cmake.define.D2VR_OIIO_SDK_DIR={sdk}"], env=env)
    wheels = glob.glob(os.path.join(raw, "d2vr-*.whl"))
    if len(wheels) != 1:
        raise SystemExit(f"build_wheel: expected one wheel in {raw}, got {wheels}")
    return wheels[0]


def _contents_digest(wheel: str) -> str:
    """Changes when a file in the wheel does (not when only its zip timestamps do)."""
    with zipfile.ZipFile(wheel) as zf:
        items = sorted((i.filename, i.CRC, i.file_size) for i in zf.infolist()
                       if not i.filename.endswith("/RECORD"))
    return hashlib.sha256(repr(items).encode()).hexdigest()


def repair(venv: str, raw_wheel: str, wheel_dir: str, sdk: str) -> str:
    dist = os.path.join(wheel_dir, "dist")
    stamp = os.path.join(wheel_dir, "raw.sha256")
    digest = _contents_digest(raw_wheel)
    done = glob.glob(os.path.join(dist, "d2vr-*.whl"))
    if len(done) == 1 and os.path.isfile(stamp) and open(stamp).read().strip() == digest:
        print(f"build_wheel: {done[0]} is up to date", flush=True)
        return done[0]
    shutil.rmtree(dist, ignore_errors=True)
    env = dict(os.environ)
    env["LD_LIBRARY_PATH"] = os.path.join(sdk, "lib")  # where auditwheel finds libOpenImageIO
    env["PATH"] = os.path.join(venv, "bin") + os.pathsep + env.get("PATH", "")
    _run([os.path.join(venv, "bin", "auditwheel"), "repair", raw_wheel, "-w", dist], env=env)
    wheels = glob.glob(os.path.join(dist, "d2vr-*.whl"))
    if len(wheels) != 1:
        raise SystemExit(f"build_wheel: expected one repaired wheel in {dist}, got {wheels}")
    with open(stamp, "w") as f:
        f.write(digest + "\n")
    return wheels[0]


def bundle_report(wheel: str) -> dict:
    """What the wheel carries: its platform tag and every bundled library with its size."""
    with zipfile.ZipFile(wheel) as zf:
        libs = sorted((os.path.basename(i.filename), i.file_size, i.compress_size)
                      for i in zf.infolist() if i.filename.startswith("d2vr.libs/"))
        native = [(i.filename, i.file_size, i.compress_size) for i in zf.infolist()
                  if os.path.basename(i.filename).startswith("_native")]
    return {
        "wheel": os.path.basename(wheel),
        "wheel_bytes": os.path.getsize(wheel),
        "native_module": [{"name": n, "bytes": b, "compressed": c} for n, b, c in native],
        "bundled_libraries": [{"name": n, "bytes": b, "compressed": c} for n, b, c in libs],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--build", default=os.path.join(ROOT, "build"), help="build tree (default: build)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 2)
    a = ap.parse_args(argv)
    wheel_dir = os.path.join(os.path.abspath(a.build), "wheel")
    os.makedirs(wheel_dir, exist_ok=True)
    venv = tools_venv(wheel_dir)
    sdk = os.path.join(wheel_dir, "oiio-sdk")
    _run([BASE_PYTHON, os.path.join(ROOT, "scripts", "oiio_sdk.py"), sdk])
    wheel = repair(venv, build_raw_wheel(venv, wheel_dir, sdk, a.jobs), wheel_dir, sdk)
    report = bundle_report(wheel)
    with open(os.path.join(os.path.dirname(wheel), "bundle.json"), "w") as f:
        json.dump(report, f, indent=1)
    total = sum(x["bytes"] for x in report["bundled_libraries"])
    print(f"build_wheel: {wheel} ({report['wheel_bytes'] / 1e6:.1f} MB; "
          f"{len(report['bundled_libraries'])} bundled libraries, {total / 1e6:.1f} MB unpacked)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
