# SPDX-License-Identifier: GPL-3.0-or-later
"""ctest driver (label blender): reconstructs a small grid with d2vr, exports it as .vdb, then
runs tests/blender/test_vdb_import.py inside `blender -b` with Blender's and Mesa's caches and
config kept in a temporary folder (BLENDER.md). Exit status: Blender's, 77 (skip) if no Blender.
"""
import os
import shutil
import subprocess
import sys
import tempfile

import d2vr

HERE = os.path.dirname(os.path.abspath(__file__))


def make_vdb(path: str) -> tuple[list[float], list[float]]:
    """A Marschner-Lobb scan reconstructed onto 16 x 24 x 8 voxels over an off-centre, non-cubic
    box inside the reconstruction cylinder (every voxel finite, so every voxel is active)."""
    geom = d2vr.uniform_geometry(48, 16, 48, 1.0, -1.0, 1.0)
    scan = d2vr.scan(d2vr.MarschnerLobb(), geom, 16, 48)
    field = d2vr.ProjectionField(scan)
    lo, hi = [-0.6, -0.5, -0.4], [0.2, 0.7, 0.4]  # voxels 0.05 x 0.05 x 0.1 mm
    grid = d2vr.GridField.reconstruct(field, (16, 24, 8), lo, hi)
    rep = d2vr.export_vdb(grid, path, metadata={"d2vr_source": "marschner-lobb scan", "d2vr_views": 48})
    if rep["active_voxels"] != 16 * 24 * 8:
        raise SystemExit(f"expected every voxel active, got {rep['active_voxels']}")
    return lo, hi


def main() -> int:
    blender = shutil.which("blender") or ("/usr/bin/blender" if os.path.exists("/usr/bin/blender") else None)
    if blender is None:
        print("SKIP: blender is not installed")
        return 77
    with tempfile.TemporaryDirectory(prefix="d2vr-blender-") as tmp:
        vdb = os.path.join(tmp, "recon.vdb")
        lo, hi = make_vdb(vdb)
        env = dict(os.environ)
        for k in ("HOME", "XDG_CACHE_HOME", "XDG_CONFIG_HOME", "MESA_SHADER_CACHE_DIR", "TMPDIR",
                  "BLENDER_USER_CONFIG", "BLENDER_USER_SCRIPTS"):
            env[k] = tmp
        cmd = [blender, "-b", "--factory-startup", "-noaudio", "--python-exit-code", "1",
               "--python", os.path.join(HERE, "test_vdb_import.py"), "--", vdb, *map(repr, lo), *map(repr, hi)]
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
        out = r.stdout + r.stderr
        print(out[-4000:])
        if r.returncode == 0 and "d2vr vdb import ok" not in out:
            print("FAIL: Blender exited 0 without the success line")
            return 1
        return r.returncode


if __name__ == "__main__":
    sys.exit(main())
