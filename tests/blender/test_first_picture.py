# SPDX-License-Identifier: GPL-3.0-or-later
"""The first picture after an import, untouched: the camera frames the object, the transfer
function is chosen from the data (d2vr.auto_transfer), and no mode is washed out.

Figures: the mean alpha of the first DVR image over the pixels where something is visible
(alpha > 1/255, what a user sees as the object) lies in [0.2, 0.8] - not an opaque block (the
issue's vial: 0.975) and not a faint haze; no mode saturates more than 5 % of the pixels it
covers (DVR: alpha >= 0.99, opaque; MIP and DRR: value at or above the window's top).
The Savu stack and tooth.h5 come from the shared data folder (skipped without it)."""
from __future__ import annotations

import os

import numpy as np
import pytest

import bpy

from conftest import add_phantom

MEAN_ALPHA = (0.2, 0.8)
MAX_SATURATED = 0.05
VISIBLE = 1.0 / 255.0
W, H = 96, 72

#: The figures measured by test_first_picture_figures, printed for the report.
figures: dict = {}


def first_images(scene, obj) -> dict:
    """The image of each mode from the scene camera, every setting as the import left it."""
    from d2vr_blender import camera, rendering

    out = {}
    for mode in ("DVR", "MIP", "DRR"):
        obj.d2vr.mode = mode
        rgba, _ = rendering.render_object(obj, camera.from_blender(scene.camera, scene, obj, (W, H)))
        out[mode] = rgba
    obj.d2vr.mode = "DVR"
    return out


def check(name, scene, obj):
    from d2vr_blender import camera

    assert scene.camera is not None and camera.sees(scene, scene.camera, obj), name
    img = first_images(scene, obj)
    a = img["DVR"][..., 3]
    visible = a > VISIBLE
    covered = img["MIP"][..., 3] > 0  # every ray through the field's domain
    assert visible.sum() > 50 and covered.sum() >= visible.sum() * 0.9, name
    mean_alpha = float(a[visible].mean())
    sat = {"DVR": float(np.mean(a[visible] >= 0.99)),
           "MIP": float(np.mean(img["MIP"][..., 0][covered] >= 1.0)),
           "DRR": float(np.mean(img["DRR"][..., 0][covered] >= 1.0))}
    figures[name] = dict(mean_alpha=round(mean_alpha, 3), mean_alpha_covered=round(float(a[covered].mean()), 3),
                         saturated={k: round(v, 3) for k, v in sat.items()},
                         reference_mm=round(obj.d2vr.tf_reference_mm, 4), threshold=obj.d2vr.iso_value)
    print(f"first picture {name}: {figures[name]}")
    assert MEAN_ALPHA[0] <= mean_alpha <= MEAN_ALPHA[1], (name, figures[name])
    for mode, v in sat.items():
        assert v <= MAX_SATURATED, (name, mode, figures[name])


def _scene(scene):
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = W, H, 100
    assert scene.camera is None  # (an empty scene: the import makes the camera)


@pytest.mark.parametrize("phantom", ["MARSCHNER_LOBB", "SHEPP_LOGAN"])
def test_first_picture_of_a_phantom(scene, phantom):
    _scene(scene)
    obj = add_phantom(views=48, size=48, radius_mm=10.0, phantom=phantom)
    check(phantom.lower(), scene, obj)


def test_first_picture_of_the_savu_stack(scene, shared_data):
    _scene(scene)
    assert bpy.ops.d2vr.import_projections(filepath=os.path.join(shared_data, "savu_image_test")) == {"FINISHED"}
    check("savu", scene, bpy.context.view_layer.objects.active)


def test_first_picture_of_tooth_h5(scene, shared_data):
    _scene(scene)
    assert bpy.ops.d2vr.import_projections(filepath=os.path.join(shared_data, "tooth.h5")) == {"FINISHED"}
    check("tooth", scene, bpy.context.view_layer.objects.active)


def test_a_camera_the_user_placed_is_not_moved(scene):
    """The scene camera looks elsewhere: the import leaves it (Move camera is off) and says so;
    Render image then renders through a framing camera and says that too."""
    import mathutils

    cam = bpy.data.objects.new("user camera", bpy.data.cameras.new("user camera"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam.matrix_world = mathutils.Matrix.Translation((0.0, 0.0, 50.0))  # looking down -z, 50 m away
    before = cam.matrix_world.copy()
    obj = add_phantom(views=16, size=16, radius_mm=10.0)
    from d2vr_blender import camera
    from d2vr_blender.operators import render_image

    assert scene.camera is cam and cam.matrix_world == before
    assert not camera.sees(scene, cam, obj)
    _, which = render_image.data_camera(bpy.context, obj)
    assert "framing camera" in which
    assert bpy.ops.d2vr.add_phantom(views=8, size=8, move_camera=True) == {"FINISHED"}
    assert cam.matrix_world != before and camera.sees(scene, cam, bpy.context.view_layer.objects.active)


def test_the_first_ramp_is_transparent_below_the_otsu_threshold(scene):
    from d2vr import auto_transfer

    obj = add_phantom(views=24, size=24, radius_mm=10.0)
    p = obj.d2vr
    ramp = p.transfer.color_ramp
    t = (p.iso_value - p.tf_vmin) / (p.tf_vmax - p.tf_vmin)
    assert ramp.evaluate(max(0.0, t - 0.01))[3] == pytest.approx(0.0, abs=1e-6)
    assert ramp.evaluate(1.0)[3] == pytest.approx(auto_transfer.PLATEAU_ALPHA, abs=1e-6)
    assert p.tf_reference_mm > 0


def _sample(name: str):
    """A module of samples/ loaded from its file (its helpers, not a copy of them)."""
    import importlib.util

    from conftest import ROOT

    spec = importlib.util.spec_from_file_location(f"d2vr_sample_{name}", os.path.join(ROOT, "samples", f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_first_picture_of_the_cranium_scan(scene, tmp_path, d2vr):
    """Debian's Cranium CT volume (invesalius-examples), scanned as samples/cranium.py --quick does
    (binned 4x, 64 views), saved as a projection set and imported like any scan."""
    cranium = _sample("cranium")
    try:
        hu = cranium.load_cranium()
    except FileNotFoundError as e:
        pytest.skip(str(e))
    b = 4
    mu = np.clip(0.0192 * (1.0 + cranium.bin_volume(hu, b) / 1000.0), 0.0, None).astype(np.float32)
    nz, ny, nx = mu.shape
    h = [s * b for s in cranium.SPACING_XYZ]
    half = [0.5 * nx * h[0], 0.5 * ny * h[1], 0.5 * nz * h[2]]
    truth = d2vr.GridField(mu, [-x for x in half], half, "linear")
    cols, rows = int(np.ceil(np.hypot(nx, ny))) + 2, nz
    geom = d2vr.uniform_geometry(64, rows, cols, 0.5 * cols * h[0], -half[2], half[2])
    scan = d2vr.scan_volume(truth, geom, rows, cols, voxel_step=0.5)
    folder = str(tmp_path / "cranium")
    d2vr.save_projection_set(scan, folder)
    _scene(scene)
    assert bpy.ops.d2vr.import_projections(filepath=folder) == {"FINISHED"}
    check("cranium", scene, bpy.context.view_layer.objects.active)
