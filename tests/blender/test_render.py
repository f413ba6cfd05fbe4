# SPDX-License-Identifier: GPL-3.0-or-later
"""The D2VR render engine and the render operator against the native renderer."""
from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

import bpy
import mathutils

from conftest import ROOT, add_phantom, render_to_array, set_resolution


def framed_scene(scene, mode="ISO", w=40, h=32, views=24, size=24):
    obj = add_phantom(views=views, size=size, radius_mm=1.0, mode=mode)
    obj.d2vr.iso_value = 0.5
    set_resolution(scene, w, h)
    bpy.ops.d2vr.frame_camera()
    scene.render.engine = "D2VR"
    return obj


def native_image(scene, obj):
    from d2vr_blender import camera, rendering

    cam = camera.from_blender(scene.camera, scene, obj)
    rgba, _ = rendering.render_object(obj, cam)
    return rgba


@pytest.mark.parametrize("mode", ["ISO", "DVR", "MIP"])
def test_engine_result_equals_native_render(scene, tmp_path, mode):
    obj = framed_scene(scene, mode)
    got = render_to_array(scene, str(tmp_path / "f12.exr"))
    want = native_image(scene, obj)
    assert got.shape == want.shape == (32, 40, 4)
    assert (want[..., 3] > 0).sum() > 100
    np.testing.assert_array_equal(got, want)  # float EXR of the Render Result: bit for bit


def test_f12_render_result_equals_native_render(scene, tmp_path):
    """F12 (render.render() without write_still): the Render Result image holds the engine's
    pixels; saved as a float EXR they equal the native render bit for bit."""
    import d2vr

    obj = framed_scene(scene, "DVR")
    r = scene.render
    r.image_settings.file_format, r.image_settings.color_mode, r.image_settings.color_depth = "OPEN_EXR", "RGBA", "32"
    assert bpy.ops.render.render() == {"FINISHED"}
    path = str(tmp_path / "result.exr")
    bpy.data.images["Render Result"].save_render(path)
    np.testing.assert_array_equal(d2vr.read_image(path), native_image(scene, obj))


def test_large_renders_show_a_coarse_image_first_and_end_exact(scene, tmp_path, monkeypatch):
    """From engine.COARSE_MIN_PIXELS on, F12 first puts a coarse image (every 4th pixel cast) into
    the Render Result, then the full one: the final image is still the native render exactly."""
    from d2vr_blender import engine

    written = []
    real = engine._write_result
    monkeypatch.setattr(engine, "_write_result", lambda result, image: (written.append(image.copy()), real(result, image)))
    obj = framed_scene(scene, "ISO", w=512, h=512)
    render_to_array(scene, str(tmp_path / "background.exr"))
    assert len(written) == (1 if bpy.app.background else 2)  # blender -b: nobody sees a coarse image
    written.clear()
    monkeypatch.setattr(engine, "_someone_watches", lambda: True)
    got = render_to_array(scene, str(tmp_path / "big.exr"))
    want = native_image(scene, obj)
    np.testing.assert_array_equal(got, want)
    assert len(written) == 2
    coarse, final = written
    np.testing.assert_array_equal(coarse[::4, ::4], want[::4, ::4])  # the coarse image's cast pixels
    assert not np.array_equal(coarse, final)
    written.clear()
    scene.d2vr.coarse_first = False
    render_to_array(scene, str(tmp_path / "big2.exr"))
    assert len(written) == 1
    written.clear()
    scene.d2vr.coarse_first = True
    set_resolution(scene, 256, 256)  # below COARSE_MIN_PIXELS: no coarse image
    render_to_array(scene, str(tmp_path / "small.exr"))
    assert len(written) == 1


def test_draft_pixel_stride_renders_what_the_native_draft_renders(scene, tmp_path):
    from d2vr_blender import camera, rendering

    obj = framed_scene(scene, "MIP", w=48, h=40)
    scene.d2vr.pixel_stride = 3
    scene.d2vr.refine_threshold = 0.05
    got = render_to_array(scene, str(tmp_path / "draft.exr"))
    cam = camera.from_blender(scene.camera, scene, obj)
    want, stats = rendering.render_object(obj, cam, draft=(3, 0.05))
    np.testing.assert_array_equal(got, want)
    assert stats["pixels_interpolated"] > 0
    assert not np.array_equal(want, native_image(scene, obj))  # a draft, not the exact image


def test_engine_matches_samples_render_py(scene, tmp_path, d2vr):
    """The same scan and camera as `samples/render.py --phantom ml --views 24 --detector 24 --mode iso`.

    The Blender camera stores its matrix in float32, so its rays differ from render.py's
    (float64) by ~1e-7 relative (4e-7 mm at the 4 mm camera distance). A sample moves by that
    much, a value by |grad f| 4e-7 < 1e-5, and an iso hit (refined to 1e-4 of the step) by far
    less than a pixel: images agree to 1e-4 except at most a few silhouette pixels."""
    lo, hi = [-1.0] * 3, [1.0] * 3  # render.py frames the phantom's own bounds (ML: the unit cube)
    w, h = 40, 32
    data_cam = d2vr.Camera.frame_box(lo, hi, math.radians(35), math.radians(25), w, h, "perspective", 50.0, 1.05)
    obj = add_phantom(views=24, size=24, radius_mm=1.0, mode="ISO", set_scene_units=True)  # camera in mm
    obj.d2vr.iso_value = 0.5
    set_resolution(scene, w, h)
    cam_data = bpy.data.cameras.new("cam")
    cam_obj = bpy.data.objects.new("cam", cam_data)
    scene.collection.objects.link(cam_obj)
    cam_obj.matrix_world = mathutils.Matrix(np.array(data_cam.matrix_world).tolist())
    cam_data.lens, cam_data.sensor_width, cam_data.sensor_fit = 50.0, 36.0, "AUTO"
    cam_data.clip_start, cam_data.clip_end = data_cam.clip_start_mm, data_cam.clip_end_mm
    scene.camera = cam_obj
    scene.render.engine = "D2VR"
    got = render_to_array(scene, str(tmp_path / "engine.exr"))
    out = tmp_path / "render_py.exr"
    env = dict(os.environ, PYTHONPATH=os.path.dirname(os.path.dirname(d2vr.__file__)))
    subprocess.run(["/usr/bin/python3",  # Debian's Python (Blender's sys.executable may be another)
                    os.path.join(ROOT, "samples", "render.py"), "--phantom", "ml", "--views", "24", "--detector", "24",
                    "--mode", "iso", "--iso", "0.5", "--size", str(w), str(h), "--quiet", "--out", str(out)],
                   check=True, env=env, timeout=120)
    want = d2vr.read_image(str(out))
    assert want.shape == got.shape
    assert (want[..., 3] > 0).sum() > 100
    bad = np.abs(got - want).max(axis=2) > 1e-4
    assert bad.sum() <= 3, (bad.sum(), np.abs(got - want).max())


def test_property_change_updates_the_next_render(scene, tmp_path):
    obj = framed_scene(scene, "ISO")
    a = render_to_array(scene, str(tmp_path / "a.exr"))
    obj.d2vr.iso_value = 0.3
    b = render_to_array(scene, str(tmp_path / "b.exr"))
    assert np.abs(a - b).max() > 0.05
    obj.d2vr.iso_value = 0.5
    obj.d2vr.filter = "HANN"
    c = render_to_array(scene, str(tmp_path / "c.exr"))
    assert np.abs(a - c).max() > 0.01
    obj.d2vr.filter = "RAM_LAK"
    np.testing.assert_array_equal(render_to_array(scene, str(tmp_path / "d.exr")), a)


def test_render_active_operator_fills_an_image(scene):
    obj = framed_scene(scene, "DVR")
    assert bpy.ops.d2vr.render_active() == {"FINISHED"}
    from d2vr_blender import images

    img = bpy.data.images["D2VR Render"]
    assert tuple(img.size) == (40, 32)
    np.testing.assert_allclose(images.from_image(img), native_image(scene, obj), atol=1e-6)


def test_grid_source_renders_the_fbp_grid(scene, d2vr):
    obj = framed_scene(scene, "DVR")
    from d2vr_blender import cache, camera, rendering

    cam = camera.from_blender(scene.camera, scene, obj)
    rgba, stats = rendering.render_object(obj, cam, source="GRID", grid_size=16)
    assert stats["field_name"].startswith("grid") or "grid" in stats["field_name"].lower()
    assert (rgba[..., 3] > 0).sum() > 100
    assert 16 in {k[0] for k in cache.entry(obj).grids}


def test_cancel_stops_a_render(scene, d2vr):
    obj = framed_scene(scene, "DVR")
    from d2vr_blender import camera, rendering

    flag = d2vr.CancelFlag()
    flag.set()
    with pytest.raises(d2vr.Cancelled):
        rendering.render_object(obj, camera.from_blender(scene.camera, scene, obj), cancel=flag)


@pytest.mark.blender_binary
def test_command_line_frame_and_animation(scene, tmp_path):
    """blender -b scene.blend -E D2VR -f 1 and -a (a turntable): rendered by the add-on, with the
    data re-loaded from the object's source in the new process."""
    obj = framed_scene(scene, "DVR", w=24, h=20, views=16, size=16)
    pivot = bpy.data.objects.new("pivot", None)
    scene.collection.objects.link(pivot)
    cam = scene.camera
    cam.parent = pivot
    # (Marschner-Lobb is symmetric about z: turn about x so the frames differ.)
    for frame, angle in ((1, 0.0), (3, math.pi / 2)):
        pivot.rotation_euler = (angle, 0.0, 0.0)
        pivot.keyframe_insert("rotation_euler", frame=frame)
    scene.frame_start, scene.frame_end = 1, 3
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.frame_set(1)
    first = native_image(scene, obj)
    assert (first[..., 3] > 0).sum() > 50
    blend = str(tmp_path / "turntable.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    env = dict(os.environ)
    base = [bpy.app.binary_path, "-b", "--factory-startup", "-noaudio", "--addons", "d2vr_blender", blend,
            "-E", "D2VR", "-o", str(tmp_path / "frame_#")]
    # One process (one start-up): -f 1 renders frame 1, then -a the whole range, in argument order.
    r = subprocess.run(base + ["-f", "1", "-a"], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Error" not in r.stdout, r.stdout
    assert r.stdout.count("frame_1.exr") == 2, r.stdout
    frames = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("frame_"))
    assert frames == ["frame_1.exr", "frame_2.exr", "frame_3.exr"], frames
    import d2vr

    imgs = [d2vr.read_image(str(tmp_path / f)) for f in frames]
    np.testing.assert_array_equal(imgs[0], first)
    assert np.abs(imgs[0] - imgs[2]).max() > 1e-3  # the camera turned
