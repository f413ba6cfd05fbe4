# SPDX-License-Identifier: GPL-3.0-or-later
"""The GPU backend's binding (d2vr.DeviceRenderer): the host target's images and values against
d2vr.render and Field.values, its refusals as Python exceptions, and the CUDA target's reason for
not running where no build or GPU allows it (the native suite holds the kernel to the renderer)."""
import numpy as np
import pytest

import d2vr


@pytest.fixture(scope="module")
def field():
    blobs = [d2vr.Gaussian([0.2, 0.0, 0.0], 0.3, 1.0), d2vr.Gaussian([-0.3, 0.2, 0.1], 0.25, 0.8)]
    phantom = d2vr.GaussianPhantom(blobs, [-1, -1, -1], [1, 1, 1])
    scan = d2vr.scan(phantom, d2vr.uniform_geometry(24, 16, 24, 1.0, -1.0, 1.0), 16, 24)
    return d2vr.ProjectionField(scan)


def camera(field, size=24):
    lo, hi = field.bounds
    return d2vr.Camera.frame_box(lo, hi, 0.5, 0.4, size, size, "perspective")


@pytest.mark.parametrize("mode", ["iso", "dvr", "mip", "drr"])
def test_host_target_renders_what_render_renders(field, mode):
    s = d2vr.RenderSettings(mode=mode, iso_value=0.3)
    dev = d2vr.DeviceRenderer(field, "host")
    assert dev.target == "host"
    img, timing = dev.render(camera(field), s)
    ref, _ = d2vr.render(field, camera(field), s)
    assert img.shape == ref.shape == (24, 24, 4) and img.dtype == np.float32
    assert timing["kernel_seconds"] > 0 and timing["total_seconds"] >= timing["kernel_seconds"]
    # Float rounding of the same sums (device_renderer_test.cpp derives the bound): far below a level.
    assert np.abs(img - ref).max() < 1e-4
    assert (img[..., 3] > 0).any()


def test_host_target_values_are_the_fields(field):
    rng = np.random.default_rng(3)
    p = rng.uniform(-1.05, 1.05, (500, 3)).astype(np.float32)
    a, b = field.values(p), d2vr.DeviceRenderer(field).values(p)
    assert np.array_equal(np.isnan(a), np.isnan(b)) and (~np.isnan(a)).sum() > 100
    inside = ~np.isnan(a)
    assert np.abs(a[inside] - b[inside]).max() < 1e-5


def test_progress_and_cancel(field):
    dev = d2vr.DeviceRenderer(field)
    seen = []
    dev.render(camera(field, 32), d2vr.RenderSettings(mode="mip"), progress=lambda x: seen.append(x))
    assert len(seen) == 32 and seen[-1] == 1.0
    with pytest.raises(d2vr.Cancelled):
        dev.render(camera(field, 32), d2vr.RenderSettings(mode="mip"), progress=lambda x: x < 0.5)


def test_refusals_name_the_setting(field):
    dev = d2vr.DeviceRenderer(field)
    with pytest.raises(d2vr.InvalidArgument, match="RenderSettings.pixel_stride"):
        dev.render(camera(field), d2vr.RenderSettings(mode="mip", pixel_stride=2))
    with pytest.raises(d2vr.InvalidArgument, match="unknown name 'tpu'"):
        d2vr.DeviceRenderer(field, "tpu")
    assert "DeviceTarget" in d2vr.enum_kinds() and d2vr.enum_names("DeviceTarget") == ["host", "cuda"]


def test_cuda_target_says_why_it_cannot_run(field):
    why = d2vr.DeviceRenderer.cuda_unavailable_reason()
    if not why:
        pytest.skip("a CUDA device is present: the native suite's Cuda* tests cover it")
    with pytest.raises(d2vr.ResourceError, match="CUDA target is not available"):
        d2vr.DeviceRenderer(field, "cuda")
