# SPDX-License-Identifier: GPL-3.0-or-later
"""View stages (native/include/d2vr/view_stages.hpp): isosurface samples stop summing views once
the views so far plus a bound of the rest decide their side of the iso value, point-classified DVR
samples once they decide the transfer function's transparent or constant range
(value_classes.hpp).

What is checked: the stage rule (ProjectionField.view_stages); that the octree's rest bounds hold
the sums over the views they bound (each against a field made of just those views, whose weights
are the full field's); and that iso and DVR renders with the sign tests are the renders without
them bit for bit, with fewer look-ups."""
from __future__ import annotations

import numpy as np
import pytest

import d2vr

K = 128
needs_stages = pytest.mark.skipif(not d2vr.view_stages_supported(),
                                  reason="built without AVX2 and FMA (the wheel's x86-64-v2): no view stages")


@pytest.fixture(scope="module")
def scan():
    return d2vr.scan(d2vr.MarschnerLobb(), d2vr.uniform_geometry(K, 24, 24, 1.1, -1.1, 1.1), 24, 24)


@pytest.fixture(scope="module")
def field(scan):
    return d2vr.ProjectionField(scan)


def views_after(scan, first: int):
    g = scan.geometry
    sub = d2vr.ParallelGeometry(g.angles_rad[first:], g.du_mm, g.dv_mm, g.cor_offset_px, g.center_u_px, g.center_v_px)
    return d2vr.ProjectionSet(np.ascontiguousarray(scan.data[first:]), sub)


def test_stage_rule(scan):
    if not d2vr.view_stages_supported():
        assert d2vr.ProjectionField(scan).view_stages == []
        return
    # Quarters of the views rounded to 32-view blocks; none for sets of one block, for other kernels,
    # float16 tables or cone beam.
    assert d2vr.ProjectionField(scan).view_stages == [32, 64, 96]
    assert d2vr.ProjectionField(views_after(scan, 64)).view_stages == [32]
    assert d2vr.ProjectionField(views_after(scan, 96)).view_stages == []
    assert d2vr.ProjectionField(scan, interpolation="catmull-rom").view_stages == []
    assert d2vr.ProjectionField(scan, storage="float16").view_stages == []
    cone = d2vr.scan(d2vr.MarschnerLobb(), d2vr.uniform_cone_geometry(K, 16, 16, 1.1, 1.1, 0.1), 16, 16)
    assert d2vr.ProjectionField(cone).view_stages == []


@needs_stages
def test_rest_bounds_hold_the_sums_they_bound(scan, field):
    depth = 4
    tree = d2vr.MinMaxOctree.build(field, depth)
    assert tree.stage_ends == field.view_stages == [32, 64, 96]
    rest = tree.stage_bounds()
    n = 2 ** depth
    assert rest.shape == (n, n, n, 3, 2)
    lo, hi = np.array(tree.box[0]), np.array(tree.box[1])
    rng = np.random.default_rng(5)
    m = 20000
    cell = rng.integers(0, n, size=(m, 3))  # x, y, z
    pts = (lo + (cell + rng.random((m, 3))) * (hi - lo) / n).astype(np.float32)
    full = field.values(pts)
    inside = np.isfinite(full)
    assert inside.mean() > 0.5
    width_full = tree.bounds(depth)[1] - tree.bounds(depth)[0]
    for j, first in enumerate(tree.stage_ends):
        tail = d2vr.ProjectionField(views_after(scan, first))
        # The tail field's weights are the full field's (uniform angles), so its values are the
        # sums over views first .. K-1.
        angles = scan.geometry.angles_rad
        assert np.allclose(d2vr.angular_weights(angles[first:]), d2vr.angular_weights(angles)[first:], rtol=1e-12)
        v = tail.values(pts)[inside]
        b = rest[cell[inside, 2], cell[inside, 1], cell[inside, 0], j]
        assert np.all(b[:, 0] <= v) and np.all(v <= b[:, 1]), f"stage {j}: a tail sum left its bound"
        # and the bound is that of the tail, not of all views: narrower than the leaf's own range
        # in proportion to the views it covers.
        w = (b[:, 1] - b[:, 0]).mean()
        wf = width_full[cell[inside, 2], cell[inside, 1], cell[inside, 0]].mean()
        assert w < (K - first) / K * wf * 1.2


def test_view_stage_bounds_can_be_left_out(field):
    tree = d2vr.MinMaxOctree.build(field, 4, view_stages=False)
    assert tree.stage_ends == []
    assert tree.memory_bytes == d2vr.MinMaxOctree.estimate_bytes(4)["held"]


def with_and_without_stages(field, s, projection="perspective"):
    """The render of s over a depth-5 tree with view-stage codes and over the same tree without:
    (image, stats) of each, the images checked equal bit for bit."""
    cam = d2vr.Camera.frame_box([-0.82] * 3, [0.82] * 3, 0.6, 0.45, 64, 64, projection, 50.0, 1.0)
    img_a, st_a = d2vr.render(field, cam, s, octree=d2vr.MinMaxOctree.build(field, 5))
    img_b, st_b = d2vr.render(field, cam, s, octree=d2vr.MinMaxOctree.build(field, 5, view_stages=False))
    assert np.array_equal(img_a, img_b, equal_nan=True)
    assert st_b["sign_test_samples"] == 0
    return st_a, st_b


@needs_stages
@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
@pytest.mark.parametrize("shade", [True, False])
@pytest.mark.parametrize("stride", [1, 2])
def test_iso_renders_with_sign_tests_are_the_renders_without(field, projection, shade, stride):
    s = d2vr.RenderSettings(mode="iso", culling="on")
    s.iso_value = 0.5
    s.shade = shade
    s.pixel_stride = stride
    st_a, st_b = with_and_without_stages(field, s, projection)
    assert st_b["bracket_resolves"] == 0
    assert st_a["sign_test_samples"] > 0 and st_a["bracket_resolves"] > 0
    # The same samples plus the bracket ends evaluated again; fewer look-ups.
    assert st_a["samples"] == st_b["samples"] + st_a["bracket_resolves"]
    assert st_a["projection_lookups"] < 0.9 * st_b["projection_lookups"]
    assert st_b["projection_lookups"] == st_b["samples"] * field.lookups_per_value


def ml_transfer():
    """render_bench's function: transparent below 0.4, constant white from 0.6."""
    return d2vr.TransferFunction.from_points([(0.0, 0, 0, 0, 0), (0.4, 0.8, 0.3, 0.1, 0), (0.5, 1.0, 0.7, 0.3, 8),
                                              (0.6, 1, 1, 1, 20), (1.0, 1, 1, 1, 20)])


@needs_stages
@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
@pytest.mark.parametrize("shade", [True, False])
@pytest.mark.parametrize("stride", [1, 2])
def test_dvr_renders_with_sign_tests_are_the_renders_without(field, projection, shade, stride):
    # Point classification: a sample whose bounds put it in the transfer function's transparent
    # range (below 0.4) or its constant one (from 0.6) needs no more views.
    s = d2vr.RenderSettings(mode="dvr", culling="on")
    s.transfer = ml_transfer()
    s.dvr_shade = shade
    s.pixel_stride = stride
    st_a, st_b = with_and_without_stages(field, s, projection)
    assert st_a["samples"] == st_b["samples"]
    assert 0.5 * st_a["samples"] < st_a["sign_test_samples"] <= st_a["samples"]
    assert st_a["projection_lookups"] < 0.9 * st_b["projection_lookups"]


@needs_stages
def test_tiles_where_the_sign_tests_do_not_pay_stop_taking_them(field):
    # A grey ramp has no transparent or constant range but its first entry (values <= 0): each
    # tile stops the tests once its first samples saved too little, and nothing changes.
    s = d2vr.RenderSettings(mode="dvr", culling="on")
    s.transfer = d2vr.TransferFunction(0.0, 1.0, 20.0)
    assert s.transfer.point_classes == [(float("-inf"), 0.0, 0.0)]
    st_a, st_b = with_and_without_stages(field, s)
    # Each tile tests at least 1024 samples (tile_walker.hpp, kSidedProbe) and then finishes its
    # round (at most 256 samples or one a ray); without the switch every sample would be tested.
    assert 0 < st_a["sign_test_samples"] <= st_a["tiles"] * (1024 + 256) + st_a["rays"] < st_a["samples"]
    assert st_a["projection_lookups"] > 0.95 * st_b["projection_lookups"]


def test_other_modes_take_no_sign_tests(field):
    # MIP and DRR need every value; pre-integrated DVR both values of each step.
    cam = d2vr.Camera.frame_box([-0.82] * 3, [0.82] * 3, 0.6, 0.45, 32, 32, "perspective", 50.0, 1.0)
    for mode, pre in (("mip", False), ("drr", False), ("dvr", True)):
        s = d2vr.RenderSettings(mode=mode, culling="on")
        s.transfer = ml_transfer()
        s.preintegrated = pre
        _, st = d2vr.render(field, cam, s)
        assert st["sign_test_samples"] == 0
        assert st["projection_lookups"] == st["samples"] * field.lookups_per_value
