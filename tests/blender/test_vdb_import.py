# SPDX-License-Identifier: GPL-3.0-or-later
"""Runs inside Blender: imports a .vdb written by d2vr.export_vdb and checks that the Volume
object lands exactly on the reconstruction box.

    blender -b --factory-startup -noaudio --python-exit-code 1 \
        --python tests/blender/test_vdb_import.py -- <vdb> <lo_x> <lo_y> <lo_z> <hi_x> <hi_y> <hi_z>

Blender reports a volume's bounds from voxel centres at leaf-node (8^3) granularity, so a grid
whose sizes are multiples of 8 and whose every voxel is active spans [lo + h/2, hi - h/2]: the
box itself once half a voxel is added back on each side. The grid's index->object matrix must
be the exported transform (scale h, translation lo + h/2). Any failure raises, and
--python-exit-code 1 turns it into a non-zero exit status.
"""
import sys

import bpy

# Blender stores matrices and bounds in float32: 1e-5 relative to the box size is ~100 ulp.
TOL = 1e-5


def main(argv: list[str]) -> None:
    args = argv[argv.index("--") + 1:]
    if len(args) != 7:
        raise SystemExit("usage: ... -- <vdb> lo_x lo_y lo_z hi_x hi_y hi_z")
    path = args[0]
    lo = [float(v) for v in args[1:4]]
    hi = [float(v) for v in args[4:7]]

    bpy.ops.wm.read_factory_settings(use_empty=True)  # a clean scene
    bpy.ops.object.volume_import(filepath=path, align="WORLD", location=(0.0, 0.0, 0.0))
    objs = [o for o in bpy.context.scene.objects if o.type == "VOLUME"]
    assert len(objs) == 1, f"expected one Volume object, got {[o.type for o in bpy.context.scene.objects]}"
    obj = objs[0]
    vol = obj.data
    assert vol.grids.load(), f"grids did not load: {vol.grids.error_message}"
    names = [g.name for g in vol.grids]
    assert "density" in names, f"expected a 'density' grid, got {names}"
    grid = vol.grids["density"]
    assert grid.data_type == "FLOAT", f"density is {grid.data_type}, expected FLOAT"

    m = grid.matrix_object  # index -> object space
    size = [hi[a] - lo[a] for a in range(3)]
    h = [m[a][a] for a in range(3)]
    scale = max(size)
    for a in range(3):
        for b in range(3):
            if a != b:
                assert abs(m[a][b]) < TOL * scale, f"matrix_object has shear/rotation: {m}"
        assert abs(m[a][3] - (lo[a] + 0.5 * h[a])) < TOL * scale, \
            f"axis {a}: voxel 0 centre at {m[a][3]}, expected lo + h/2 = {lo[a] + 0.5 * h[a]}"

    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    corners = [tuple(c) for c in ev.bound_box]
    bmin = [min(c[a] for c in corners) for a in range(3)]
    bmax = [max(c[a] for c in corners) for a in range(3)]
    for a in range(3):
        got_lo, got_hi = bmin[a] - 0.5 * h[a], bmax[a] + 0.5 * h[a]
        assert abs(got_lo - lo[a]) < TOL * scale and abs(got_hi - hi[a]) < TOL * scale, \
            f"axis {'xyz'[a]}: Blender box [{got_lo}, {got_hi}] (bounds +- h/2), expected [{lo[a]}, {hi[a]}]"
    assert tuple(obj.matrix_world.translation) == (0.0, 0.0, 0.0), "the object must sit at the origin"
    print(f"d2vr vdb import ok: {path} box {lo} .. {hi}, voxel {h}")


if __name__ == "__main__":  # Blender runs --python scripts as __main__; importing (pytest) does nothing
    main(sys.argv)
