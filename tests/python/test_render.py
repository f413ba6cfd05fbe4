# SPDX-License-Identifier: GPL-3.0-or-later
"""Renderer bindings: Camera/TransferFunction/RenderSettings, render() shapes, dtypes and stats,
errors as Python exceptions, progress and cancellation, GIL release, image round trips."""
import os
import threading
import time

import numpy as np
import pytest

import d2vr


@pytest.fixture(scope="module")
def gauss_field():
    blobs = [d2vr.Gaussian([0.2, 0.0, 0.0], 0.3, 1.0), d2vr.Gaussian([-0.3, 0.2, 0.1], 0.25, 0.8)]
    phantom = d2vr.GaussianPhantom(blobs, [-1, -1, -1], [1, 1, 1])
    scan = d2vr.scan(phantom, d2vr.uniform_geometry(24, 16, 24, 1.0, -1.0, 1.0), 16, 24)
    return phantom, d2vr.ProjectionField(scan)


def camera_for(field, size=24, kind="perspective"):
    lo, hi = field.bounds
    return d2vr.Camera.frame_box(lo, hi, 0.5, 0.4, size, size, kind)


def test_camera_properties_follow_blender():
    cam = d2vr.Camera(type="ortho", ortho_scale=4.0, resolution_x=200, resolution_y=100)
    assert cam.type == "orthographic"
    assert cam.matrix_world.shape == (4, 4)
    # ortho_scale 4 over the 200 px fitted width: 0.02 mm/px; camera at the origin looking down -Z.
    x, y, depth, in_front = cam.project([1.0, 0.5, -3.0])
    assert (x, y) == pytest.approx((150.0, 25.0))
    assert depth == pytest.approx(3.0) and in_front
    o, d, t0, t1 = cam.ray(100.0, 50.0)
    assert d == pytest.approx([0.0, 0.0, -1.0])
    m = np.eye(4)
    m[:3, 3] = [1, 2, 3]
    cam.matrix_world = m
    assert cam.location == pytest.approx([1, 2, 3])
    with pytest.raises(d2vr.InvalidArgument, match="expected one of perspective, orthographic"):
        cam.type = "fisheye"
    with pytest.raises(d2vr.ShapeError):
        cam.matrix_world = np.eye(3)
    with pytest.raises(ValueError, match="lens_mm"):
        d2vr.Camera(lens_mm=-1.0).validate()


def test_transfer_function_lut_and_units():
    lut = np.array([[0, 0, 0, 0], [1, 1, 1, 0.5]], np.float32)
    tf = d2vr.TransferFunction.from_lut(lut, 0.0, 1.0, unit="opacity_per_step", reference_step_mm=1.0)
    assert tf.size == 2 and tf.table.shape == (2, 4)
    # opacity 0.5 per mm at v = 1: sigma = ln 2
    assert tf.lookup(np.array([1.0], np.float32))[0, 3] == pytest.approx(np.log(2.0), rel=1e-6)
    assert tf.alpha(1.0, 1.0) == pytest.approx(0.5, rel=1e-6)
    assert tf.max_sigma(0.0, 0.0) == 0.0
    pts = d2vr.TransferFunction.from_points([(0.0, 0, 0, 0, 0), (1.0, 1, 0, 0, 4)], n=3)
    assert pts.lookup(np.array([0.5], np.float32))[0] == pytest.approx([0.5, 0, 0, 2])
    with pytest.raises(d2vr.ShapeError, match=r"shape \(N, 4\)"):
        d2vr.TransferFunction.from_lut(np.zeros((4, 3), np.float32), 0.0, 1.0)
    with pytest.raises(ValueError, match="expected one of extinction"):
        d2vr.TransferFunction.from_lut(lut, 0.0, 1.0, unit="alpha")


def test_render_settings_keywords_and_validation():
    s = d2vr.RenderSettings(mode="dvr", step_mm=0.02, culling=False, background=[0, 0, 0, 1])
    assert s.mode == "dvr" and s.culling == "off" and s.step_mm == 0.02
    with pytest.raises(d2vr.InvalidArgument, match="expected one of iso, dvr, mip, drr"):
        s.mode = "xray"
    with pytest.raises(AttributeError):
        d2vr.RenderSettings(no_such_setting=1)


@pytest.mark.parametrize("mode", ["iso", "dvr", "mip", "drr"])
def test_render_shapes_dtypes_and_stats(gauss_field, mode):
    _, field = gauss_field
    s = d2vr.RenderSettings(mode=mode, iso_value=0.4,
                            transfer=d2vr.TransferFunction.from_points([(0.0, 0, 0, 0, 0), (0.2, 0, 0, 0, 0),
                                                                        (1.0, 1, 1, 1, 20)]))
    rgba, stats = d2vr.render(field, camera_for(field, 20), s)
    assert rgba.shape == (20, 20, 4) and rgba.dtype == np.float32 and rgba.flags["C_CONTIGUOUS"]
    assert np.isfinite(rgba).all()
    assert stats["rays"] == 400 and stats["mode"] == mode
    assert stats["samples"] > 0
    assert stats["projection_lookups"] == pytest.approx(stats["samples"] * field.lookups_per_value)
    assert set(stats["stages"]) >= {"render", "octree build", "derivative projections"}
    if mode in ("mip", "drr"):
        assert stats["gradient_evaluations"] == 0
        assert any("gradients: not needed" in x for x in stats["skipped"])
    if mode == "drr":
        assert any("octree: not useful" in x for x in stats["skipped"])
    else:  # MIP culls under auto too (seeded: pixel_passes.hpp)
        assert stats["octree_depth"] > 0


def test_unshaded_mip_never_makes_gradients():
    blob = d2vr.Gaussian([0.0, 0.0, 0.0], 0.3)
    phantom = d2vr.GaussianPhantom([blob], [-1, -1, -1], [1, 1, 1])
    field = d2vr.ProjectionField(d2vr.scan(phantom, d2vr.uniform_geometry(16, 12, 16, 1.0, -1.0, 1.0), 12, 16))
    _, st = d2vr.render(field, camera_for(field, 12), d2vr.RenderSettings(mode="mip"))
    assert st["gradient_evaluations"] == 0 and not field.has_gradients
    assert st["stages"]["derivative projections"]["skipped"]


def test_octree_is_cached_per_field_and_culling_keeps_the_image(gauss_field):
    _, field = gauss_field
    field.render_context.clear()
    cam = camera_for(field, 24)
    s = d2vr.RenderSettings(mode="iso", iso_value=0.5)
    a, st1 = d2vr.render(field, cam, s)
    b, st2 = d2vr.render(field, cam, s)
    assert not st1["stages"]["octree build"]["skipped"]
    assert "built depth" in st1["stages"]["octree build"]["note"]
    assert "cached" in st2["stages"]["octree build"]["note"]
    assert st2["stages"]["octree build"]["seconds"] == 0.0
    # The cache is the field's: its context holds the one octree, at the depth render() picked.
    assert field.render_context.octree_depths == [st1["octree_depth"]]
    # A render that reused the tree grows the budget: the next may deepen it (never shallower).
    assert field.render_context.octree_depth(cam, s) >= st1["octree_depth"]
    s.culling = "off"
    c, st3 = d2vr.render(field, cam, s)
    assert np.array_equal(a, b) and np.array_equal(a, c)
    assert st3["samples"] >= st1["samples"] - 2 * st1["cells_culled"]
    tree = d2vr.MinMaxOctree.build(field, depth=3)
    lo, hi = tree.bounds(3)
    assert lo.shape == (8, 8, 8) and tree.depth == 3
    s.culling = "on"
    d, _ = d2vr.render(field, cam, s, octree=tree)
    assert np.array_equal(a, d)


def test_render_context_lives_with_its_field_object():
    """Each field object has its own context (a second field of the same data builds its own
    octree), and dropping the field drops its octrees (no global cache keeps them)."""
    import gc
    import weakref

    blob = d2vr.Gaussian([0.0, 0.0, 0.0], 0.3)
    phantom = d2vr.GaussianPhantom([blob], [-1, -1, -1], [1, 1, 1])
    scan = d2vr.scan(phantom, d2vr.uniform_geometry(12, 10, 12, 1.0, -1.0, 1.0), 10, 12)
    f1, f2 = d2vr.ProjectionField(scan), d2vr.ProjectionField(scan)
    cam = camera_for(f1, 12)
    s = d2vr.RenderSettings(mode="iso", iso_value=0.3)
    _, st1 = d2vr.render(f1, cam, s)
    _, st2 = d2vr.render(f2, cam, s)
    assert not st1["stages"]["octree build"]["skipped"] and not st2["stages"]["octree build"]["skipped"]
    assert f1.render_context is f1.render_context
    ctx = weakref.ref(f1.render_context)
    del f1
    gc.collect()
    assert ctx() is None


def test_iso_depth_output(gauss_field):
    phantom, field = gauss_field
    rgba, depth, st = d2vr.render(field, camera_for(field, 16), d2vr.RenderSettings(mode="iso", iso_value=0.5),
                                  return_depth=True)
    assert depth.shape == (16, 16) and depth.dtype == np.float32
    hit = rgba[..., 3] > 0
    assert np.isfinite(depth[hit]).all() and np.isinf(depth[~hit]).all()
    _, none, _ = d2vr.render(field, camera_for(field, 16), d2vr.RenderSettings(mode="mip"), return_depth=True)
    assert none is None


def test_analytic_fields_render_without_octree(gauss_field):
    phantom, _ = gauss_field
    rgba, st = d2vr.render(phantom, camera_for(phantom, 12), d2vr.RenderSettings(mode="iso", iso_value=0.5))
    assert any("octree: not available" in x for x in st["skipped"])
    with pytest.raises(d2vr.InvalidArgument, match="has no min-max octree"):
        d2vr.render(phantom, camera_for(phantom, 12), d2vr.RenderSettings(culling="on"))


def test_progress_is_called_and_can_cancel(gauss_field):
    _, field = gauss_field
    seen = []
    d2vr.render(field, camera_for(field, 32), d2vr.RenderSettings(tile_size=8), progress=seen.append)
    assert len(seen) == 16 and seen[-1] == pytest.approx(1.0) and seen == sorted(seen)
    with pytest.raises(d2vr.Cancelled):
        d2vr.render(field, camera_for(field, 32), d2vr.RenderSettings(tile_size=8), progress=lambda f: False)
    flag = d2vr.CancelFlag()
    flag.set()
    with pytest.raises(d2vr.Cancelled):
        d2vr.render(field, camera_for(field, 32), cancel=flag)
    ev = threading.Event()
    ev.set()
    with pytest.raises(RuntimeError):  # Cancelled is a RuntimeError
        d2vr.render(field, camera_for(field, 32), d2vr.RenderSettings(tile_size=8), cancel=ev)
    with pytest.raises(d2vr.InvalidArgument, match="cancel must be"):
        d2vr.render(field, camera_for(field, 8), cancel=3)


def test_progress_exception_propagates(gauss_field):
    _, field = gauss_field

    def boom(fraction):
        raise KeyError("from progress")

    with pytest.raises(KeyError, match="from progress"):
        d2vr.render(field, camera_for(field, 16), d2vr.RenderSettings(tile_size=8), progress=boom)


def test_render_releases_the_gil(gauss_field):
    # Two threads render at once and get the same image as a lone render; while they run, this
    # thread keeps executing Python (it could not if render() held the GIL).
    _, field = gauss_field
    cam = camera_for(field, 64)
    s = d2vr.RenderSettings(mode="dvr", step_mm=0.004,
                            transfer=d2vr.TransferFunction.from_points([(0.0, 0, 0, 0, 0), (1.0, 1, 1, 1, 2)]))
    ref, _ = d2vr.render(field, cam, s)
    out = [None, None]

    def work(k):
        out[k] = d2vr.render(field, cam, s)[0]

    threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
    ticks = 0
    for t in threads:
        t.start()
    while any(t.is_alive() for t in threads):
        ticks += 1
        time.sleep(0.001)
    for t in threads:
        t.join()
    assert np.array_equal(out[0], ref) and np.array_equal(out[1], ref)
    assert ticks > 5


def test_write_image_round_trips(tmp_path, gauss_field):
    rgba = np.zeros((6, 5, 4), np.float32)
    rgba[..., 0] = np.linspace(0, 1, 5)[None, :]
    rgba[..., 1] = 0.25
    rgba[..., 3] = 1.0
    rgba[0, 0] = [0.3, 0.2, 0.1, 0.5]  # premultiplied, half transparent
    for name, bits, tol in [("a.png", 8, 0.5 / 255 + 1e-6), ("b.png", 16, 0.5 / 65535 + 1e-6),
                            ("c.exr", 32, 0.0), ("d.exr", 16, 1e-3)]:
        path = str(tmp_path / name)
        d2vr.write_image(path, rgba, bits=bits)
        back = d2vr.read_image(path, normalize=True)  # PNG: 8/16-bit integers back to [0, 1]
        assert back.shape == (6, 5, 4) and back.dtype == np.float32
        # PNG stores straight alpha: the half-transparent pixel is un- and re-premultiplied, which
        # can cost one more quantisation step (half a step each way, doubled by the alpha of 1/2).
        t = 2.0 / (2 ** bits - 1) if name.endswith(".png") else tol
        np.testing.assert_allclose(back, rgba, atol=t, err_msg=name)
    assert not [p for p in os.listdir(tmp_path) if "tmp" in p]  # no temporary files left
    with pytest.raises(d2vr.IoError, match="does not exist"):
        d2vr.write_image(str(tmp_path / "missing" / "x.png"), rgba)
    with pytest.raises(d2vr.InvalidArgument, match="expected 8 or 16"):
        d2vr.write_image(str(tmp_path / "x.png"), rgba, bits=32)
    with pytest.raises(d2vr.InvalidArgument, match="unsupported extension"):
        d2vr.write_image(str(tmp_path / "x.jpg2"), rgba)
    with pytest.raises(d2vr.IoError):
        d2vr.read_image(str(tmp_path / "nothing.png"))


def test_preview_params_block_layout_is_the_packing():
    # The preview's uniform block: glsl_struct() and pack() come from one C++ table, so the
    # member order the shader declares is where pack() writes each field (std140 with vec4/mat4
    # only: member i starts at the sum of the earlier sizes, 16 floats a mat4, 4 a vec4).
    import re
    text = d2vr.PreviewParams.glsl_struct()
    members = re.findall(r"^\s*(mat4|vec4)\s+(\w+);", text, re.M)
    assert text.startswith("struct D2vrParams {") and len(members) == 13
    offset, at = {}, 0
    for kind, name in members:
        offset[name] = at
        at += 16 if kind == "mat4" else 4
    p = d2vr.PreviewParams()
    mvp = np.arange(16, dtype=np.float64).reshape(4, 4)
    p.mvp = mvp.ravel()
    p.eye, p.perspective = (1.0, 2.0, 3.0), True
    p.view_dir, p.slice_spacing_mm = (0.0, 0.0, -1.0), 0.25
    p.light, p.iso_value = (0.0, 1.0, 0.0), 0.5
    p.surface_color, p.shade = (0.1, 0.2, 0.3), False
    p.shading = (0.15, 0.75, 0.25, 32.0)
    p.grid_size = (4.0, 5.0, 6.0)
    p.tf = (0.0, 0.3, 256.0, 0.0)  # DVR: the shader gets the transfer function's own index scale
    b = p.pack()
    assert b.dtype == np.float32 and b.size == at
    assert np.array_equal(b[offset["mvp"]:offset["mvp"] + 16], mvp.T.ravel().astype(np.float32))  # columns
    assert list(b[offset["eye"]:offset["eye"] + 4]) == [1, 2, 3, 1]
    assert list(b[offset["view_dir"]:offset["view_dir"] + 4]) == [0, 0, -1, 0.25]
    assert list(b[offset["light"]:offset["light"] + 4]) == [0, 1, 0, 0.5]
    assert np.allclose(b[offset["surface"]:offset["surface"] + 4], [0.1, 0.2, 0.3, 0.0])
    assert np.allclose(b[offset["shading"]:offset["shading"] + 4], [0.15, 0.75, 0.25, 32.0])
    assert list(b[offset["grid_size"]:offset["grid_size"] + 4]) == [4, 5, 6, 0]
    assert b[offset["tf"] + 3] == np.float32(255.0 / 0.3)


def test_pixel_stride_casts_a_lattice_and_reports_what_it_interpolated(gauss_field):
    _, field = gauss_field
    cam = camera_for(field, size=33)
    s = d2vr.RenderSettings(mode="mip")
    full, st_full = d2vr.render(field, cam, s)
    assert st_full["pixels_interpolated"] == 0 and st_full["rays"] == 33 * 33
    s.pixel_stride = 4
    s.refine_threshold = -1.0  # no refinement: the lattice (every 4th pixel and the last) only
    coarse, st = d2vr.render(field, cam, s)
    assert coarse.shape == full.shape
    assert st["rays"] == 9 * 9 and st["rays"] + st["pixels_interpolated"] == 33 * 33
    assert st["blocks"] == 64 and st["blocks_refined"] == 0
    np.testing.assert_array_equal(coarse[::4, ::4], full[::4, ::4])  # the lattice is cast exactly
    s.refine_threshold = 1.0 / 64
    fine, st = d2vr.render(field, cam, s)
    assert 0 < st["blocks_refined"] < st["blocks"]
    assert np.abs(fine - full).max() <= np.abs(coarse - full).max()
    assert "pixel stride 4" in st["stages"]["render"]["note"]
    with pytest.raises(d2vr.InvalidArgument, match="pixel_stride must be in 1..64"):
        s.pixel_stride = 0
        d2vr.render(field, cam, s)


def test_octree_tightened_keeps_the_image_and_narrows_the_leaves(gauss_field):
    _, field = gauss_field
    tree = d2vr.MinMaxOctree.build(field, 4)
    tight = tree.tightened(field)
    assert not tree.tight and tight.tight
    assert not tree.narrowed and tight.narrowed
    lo, hi = tree.bounds(4)
    tlo, thi = tight.bounds(4)
    ok = lo <= hi
    assert (tlo[ok] >= lo[ok]).all() and (thi[ok] <= hi[ok]).all()
    assert (thi - tlo)[ok].sum() < (hi - lo)[ok].sum()
    cam = camera_for(field, size=20)
    s = d2vr.RenderSettings(mode="iso", culling="on")
    s.iso_value = 0.3
    a, _ = d2vr.render(field, cam, s, octree=tree)
    b, _ = d2vr.render(field, cam, s, octree=tight)
    np.testing.assert_array_equal(a, b)
