#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender as a Python module (`bpy` from the package index) in virtual environments of the build.

    /usr/bin/python3 scripts/bpy_env.py ensure 4.5 [--build build] [--find-links DIR]
    /usr/bin/python3 scripts/bpy_env.py python 5.0 [--build build]     # prints the venv's python
    /usr/bin/python3 scripts/bpy_env.py pins                           # the pinned versions

This file is the one place where the tested Blender versions and every package of their venvs
are pinned (PINS). `ensure` downloads the pinned wheels once into BUILD/bpy/wheels (`pip download
--no-deps`, only the files not there yet), makes BUILD/bpy/venv-<series> with
`/usr/bin/python3 -m venv` and installs from that cache only (`--no-index`). The set installed
is recorded in the venv (d2vr-pins.txt): a rerun with the same pins downloads nothing and
installs nothing. --find-links DIR (or D2VR_BPY_FIND_LINKS) offers a folder of already downloaded
wheels to `pip download`, which takes a matching local file before the index.

Each bpy release supports exactly one CPython: 4.2-5.0 are CPython 3.11 wheels (the Python this
build targets), 5.1 and later are CPython 3.13 only (see docs/blender_versions.md).
"""
from __future__ import annotations

import argparse
import fcntl
import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BASE_PYTHON = "/usr/bin/python3"  # Debian's CPython 3.11, the one bpy 4.5 and 5.0 are built for
BPY_PYTHON = (3, 11)

#: Tested Blender series -> the bpy release pinned for it.
BPY_VERSIONS = {"4.5": "4.5.18", "5.0": "5.0.1"}

#: Everything else in each venv, pinned with its dependencies (bpy's own requirements: cython,
#: numpy<2 (>=1.26), requests, zstandard; the test runner: pytest).
PINS = [
    "numpy==1.26.4", "cython==3.3.2", "requests==2.34.2", "zstandard==0.26.0",
    "certifi==2026.10.19.post1", "charset_normalizer==3.5.3", "idna==3.22", "urllib3==2.8.1",
    "pytest==9.2.0", "iniconfig==2.3.1", "packaging==26.4", "pluggy==1.7.0", "pygments==2.21.0",
]

STAMP = "d2vr-pins.txt"


def pins_for(series: str) -> list[str]:
    if series not in BPY_VERSIONS:
        raise SystemExit(f"bpy_env: series {series!r} is not pinned; expected one of {sorted(BPY_VERSIONS)}")
    return [f"bpy=={BPY_VERSIONS[series]}", *PINS]


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "_", name).lower()


def cached_wheel(wheels: str, pin: str) -> str | None:
    """The file in `wheels` for `name==version` (wheel names use the normalised name), or None."""
    name, version = pin.split("==")
    prefix = f"{_norm(name)}-{version}-"
    if os.path.isdir(wheels):
        for f in os.listdir(wheels):
            if f.endswith(".whl") and (_norm(f.split("-")[0]) + "-" + f.split("-")[1] + "-") == prefix:
                return os.path.join(wheels, f)
    return None


def download(wheels: str, pins: list[str], find_links: str = "") -> None:
    if all(cached_wheel(wheels, p) is not None for p in pins):
        return
    os.makedirs(wheels, exist_ok=True)
    # One download at a time into the shared cache: ctest runs the 4.5 and 5.0 set-ups in parallel,
    # and two pips saving the same wheel (numpy, pytest) replace each other's file mid-copy.
    with open(os.path.join(wheels, ".lock"), "w", encoding="utf-8") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        missing = [p for p in pins if cached_wheel(wheels, p) is None]  # what the other one left to do
        if not missing:
            return
        cmd = [BASE_PYTHON, "-m", "pip", "download", "--disable-pip-version-check", "--no-deps",
               "--only-binary", ":all:", "--python-version", "%d.%d" % BPY_PYTHON, "--dest", wheels]
        if find_links:
            cmd += ["--find-links", find_links]
        print(f"bpy_env: downloading {', '.join(missing)} into {wheels}", flush=True)
        subprocess.run(cmd + missing, check=True)


def venv_dir(build: str, series: str) -> str:
    return os.path.join(os.path.abspath(build), "bpy", f"venv-{series}")


def venv_python(build: str, series: str) -> str:
    return os.path.join(venv_dir(build, series), "bin", "python")


def ensure(build: str, series: str, find_links: str = "") -> str:
    """Makes (or keeps) the venv of `series`; returns its python."""
    pins = pins_for(series)
    wheels = os.path.join(os.path.abspath(build), "bpy", "wheels")
    venv = venv_dir(build, series)
    stamp = os.path.join(venv, STAMP)
    want = "\n".join(pins) + "\n"
    py = venv_python(build, series)
    if os.path.isfile(stamp) and os.path.exists(py) and open(stamp, encoding="utf-8").read() == want:
        return py
    download(wheels, pins, find_links)
    if not os.path.exists(py):
        subprocess.run([BASE_PYTHON, "-m", "venv", venv], check=True)
    files = [cached_wheel(wheels, p) for p in pins]
    print(f"bpy_env: installing bpy {BPY_VERSIONS[series]} into {venv}", flush=True)
    subprocess.run([py, "-m", "pip", "install", "--disable-pip-version-check", "--no-index", "--no-deps",
                    "--find-links", wheels, *files], check=True)
    with open(stamp + ".tmp", "w", encoding="utf-8") as f:
        f.write(want)
    os.replace(stamp + ".tmp", stamp)
    return py


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("ensure", "python"):
        s = sub.add_parser(name)
        s.add_argument("series", choices=sorted(BPY_VERSIONS))
        s.add_argument("--build", default=os.path.join(ROOT, "build"))
        if name == "ensure":
            s.add_argument("--find-links", default=os.environ.get("D2VR_BPY_FIND_LINKS", ""),
                           help="a folder of downloaded wheels pip may take instead of the index")
    sub.add_parser("pins")
    a = ap.parse_args(argv)
    if a.cmd == "pins":
        for series, v in BPY_VERSIONS.items():
            print(f"{series}: bpy=={v} (CPython {BPY_PYTHON[0]}.{BPY_PYTHON[1]})")
        print("\n".join(PINS))
        return 0
    if a.cmd == "python":
        print(venv_python(a.build, a.series))
        return 0
    print(ensure(a.build, a.series, a.find_links))
    return 0


if __name__ == "__main__":
    sys.exit(main())
