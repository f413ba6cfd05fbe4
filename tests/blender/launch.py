#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Runs the Blender tests in an isolated Blender (what ctest calls; also usable by hand).

    /usr/bin/python3 tests/blender/launch.py --addon build/addon/d2vr_blender [--gpu] [-- PYTEST ARGS]

Keeps Blender and Mesa out of the user's home: HOME, XDG_*, TMPDIR, BLENDER_USER_* and the Mesa
shader cache point into a temporary folder (the Mesa cache is kept in the build folder between
runs when --cache is given, so the first GPU draw does not pay a cold shader compile each time).
The staged add-on is linked into the temporary user scripts folder as `d2vr_blender`.
Without --gpu: `blender -b --factory-startup` (background; GPU tests are skipped). With --gpu:
`xvfb-run blender --factory-startup` (Mesa llvmpipe OpenGL), running only tests marked gpu.
With --script: runs that script instead (the samples' ctest entries), same isolation.
Exit code 77 (ctest: skipped) when blender or xvfb-run is not installed.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
SKIP = 77


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--addon", required=True, help="the staged add-on folder (build/addon/d2vr_blender)")
    ap.add_argument("--blender", default=shutil.which("blender") or "", help="blender executable")
    ap.add_argument("--gpu", action="store_true", help="run the GPU tests under xvfb-run")
    ap.add_argument("--cache", default="", help="folder to keep the Mesa shader cache in between runs")
    ap.add_argument("--timeout", type=float, default=600.0)
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder")
    ap.add_argument("--script", default="", help="run this Blender Python script (with the arguments after --) "
                                                  "instead of the tests, e.g. samples/blender_render.py")
    ap.add_argument("--blender-arg", action="append", default=[],
                    help="an extra Blender argument (repeatable), e.g. --enable-event-simulate")
    ap.add_argument("--screen", default="1280x1024x24", help="Xvfb screen (with --gpu)")
    ap.add_argument("pytest_args", nargs="*")
    a = ap.parse_args(argv)
    if not a.blender or not os.path.exists(a.blender):
        print("launch.py: blender not found; skipping (install it with `make deps`)")
        return SKIP
    xvfb = shutil.which("xvfb-run")
    if a.gpu and not xvfb:
        print("launch.py: xvfb-run not found; skipping the GPU tests")
        return SKIP
    addon = os.path.abspath(a.addon)
    if not os.path.isfile(os.path.join(addon, "__init__.py")):
        print(f"launch.py: {addon} is not a staged add-on; run `make build` (or cmake --build) first")
        return 2
    tmp = tempfile.mkdtemp(prefix="d2vr_blender_test_")
    try:
        env = dict(os.environ)
        dirs = {k: os.path.join(tmp, v) for k, v in (("HOME", "home"), ("XDG_CACHE_HOME", "cache"),
                                                      ("XDG_CONFIG_HOME", "config"), ("XDG_DATA_HOME", "data"),
                                                      ("TMPDIR", "tmp"), ("BLENDER_USER_CONFIG", "config/blender"),
                                                      ("BLENDER_USER_SCRIPTS", "scripts"))}
        dirs["MESA_SHADER_CACHE_DIR"] = os.path.abspath(a.cache) if a.cache else os.path.join(tmp, "cache", "mesa")
        for k, d in dirs.items():
            os.makedirs(d, exist_ok=True)
            env[k] = d
        addons = os.path.join(dirs["BLENDER_USER_SCRIPTS"], "addons")
        os.makedirs(addons, exist_ok=True)
        os.symlink(addon, os.path.join(addons, "d2vr_blender"))
        env["D2VR_TEST_ADDON"] = addon
        env["D2VR_TEST_GPU"] = "1" if a.gpu else "0"
        env.pop("PYTHONPATH", None)  # the add-on must find its own bundled d2vr
        run_py = os.path.abspath(a.script) if a.script else os.path.join(HERE, "run.py")
        cmd = [a.blender, "--factory-startup", "-noaudio", *a.blender_arg, "--python-exit-code", "1",
               "--python", run_py, "--"]
        if a.gpu:
            cmd = [xvfb, "-a", "-s", f"-screen 0 {a.screen}"] + cmd
        else:
            cmd.insert(1, "-b")
        cmd += a.pytest_args
        try:
            return subprocess.run(cmd, env=env, timeout=a.timeout).returncode
        except subprocess.TimeoutExpired:
            print(f"launch.py: Blender did not finish in {a.timeout:.0f} s")
            return 124
    finally:
        if not a.keep:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
