# SPDX-License-Identifier: GPL-3.0-or-later
"""Bindings of the native core: shapes, dtypes, errors as Python exceptions, GIL release."""
import math
import threading
import time

import numpy as np
import pytest

import d2vr


@pytest.fixture(scope="module")
def ml_scan():
    geom = d2vr.uniform_geometry(32, 16, 32, 1.0, -1.0, 1.0)
    return d2vr.scan(d2vr.MarschnerLobb(), geom, 16, 32)


def test_projection_set_round_trip():
    data = np.random.default_rng(0).random((4, 3, 5), dtype=np.float32)
    g = d2vr.ParallelGeometry([0.0, 0.5, 1.0, 1.5], du_mm=0.5, dv_mm=0.25, cor_offset_px=1.0)
    s = d2vr.ProjectionSet(data, g)
    assert s.shape == (4, 3, 5)
    assert s.data.dtype == np.float32 and np.array_equal(s.data, data)
    assert s.matrices.shape == (4, 3, 4)
    assert s.weights.shape == (4,)
    assert s.geometry.center_u_px == 2.5  # NaN default -> detector middle


def test_projection_set_accepts_float64_and_converts():
    s = d2vr.ProjectionSet(np.zeros((2, 2, 2)), d2vr.ParallelGeometry([0.0, 1.0]))
    assert s.data.dtype == np.float32


@pytest.mark.parametrize(
    "make, exc, fragment",
    [
        (lambda: d2vr.ProjectionSet(np.zeros((2, 2, 2), np.float32), d2vr.ParallelGeometry([0.0])), d2vr.ShapeError,
         "angles_rad has 1"),
        (lambda: d2vr.ProjectionSet(np.zeros((2, 2), np.float32), d2vr.ParallelGeometry([0.0, 1.0])), d2vr.ShapeError,
         "3 dimensions"),
        (lambda: d2vr.ProjectionSet(np.full((1, 1, 2), np.nan, np.float32), d2vr.ParallelGeometry([0.0])),
         d2vr.InvalidArgument, "data[0][0][0]"),
        (lambda: d2vr.ProjectionSet(np.zeros((2, 1, 2), np.float32), d2vr.ParallelGeometry([0.3, 0.3])),
         d2vr.GeometryError, "duplicate angle"),
        (lambda: d2vr.ProjectionSet(np.zeros((1, 1, 2), np.float32), d2vr.ParallelGeometry([0.0], du_mm=-1)),
         d2vr.GeometryError, "du_mm is -1"),
    ],
)
def test_errors_are_python_exceptions_with_messages(make, exc, fragment):
    with pytest.raises(exc, match=None) as info:
        make()
    assert fragment in str(info.value)
    assert isinstance(info.value, ValueError)  # every InvalidArgument is also a ValueError
    assert isinstance(info.value, d2vr.Error)


def test_error_hierarchy_matches_builtins():
    assert issubclass(d2vr.ShapeError, d2vr.InvalidArgument)
    assert issubclass(d2vr.IoError, OSError)
    assert issubclass(d2vr.ResourceError, MemoryError)
    assert issubclass(d2vr.Cancelled, RuntimeError)


def test_field_shapes_and_dtypes(ml_scan):
    f = d2vr.ProjectionField(ml_scan, interpolation="catmull-rom")
    pts = d2vr.random_points("cylinder", 0.8, -0.8, 0.8, 100, 3)
    assert pts.shape == (100, 3) and pts.dtype == np.float32
    v = f.values(pts)
    g = f.gradients(pts.astype(np.float64))  # float64 input is converted
    assert v.shape == (100,) and v.dtype == np.float32
    assert g.shape == (100, 3) and g.dtype == np.float32
    assert np.isfinite(v).all() and np.isfinite(g).all()
    assert f.values(np.zeros((0, 3), np.float32)).shape == (0,)
    with pytest.raises(d2vr.ShapeError, match=r"shape \(N, 3\)"):
        f.values(np.zeros((4, 2), np.float32))


def test_outside_coverage_is_nan(ml_scan):
    f = d2vr.ProjectionField(ml_scan)
    v = f.values(np.array([[0, 0, 0], [0, 0, 5.0]], np.float32))
    assert math.isfinite(v[0]) and math.isnan(v[1])
    assert f.coverage(np.array([[0, 0, 5.0]], np.float32))[0] == 0.0


def test_unknown_names_list_the_accepted_ones(ml_scan):
    with pytest.raises(ValueError, match="nearest, linear"):
        d2vr.ProjectionField(ml_scan, interpolation="sinc")
    with pytest.raises(ValueError, match="ram-lak"):
        d2vr.ProjectionField(ml_scan, filter="butterworth")


def test_direct_beats_grid_on_marschner_lobb(ml_scan):
    ml = d2vr.MarschnerLobb()
    f = d2vr.ProjectionField(ml_scan)
    grid = d2vr.GridField.reconstruct(f, 32, lo=[-1, -1, -1], hi=[1, 1, 1])
    pts = d2vr.random_points("cylinder", 0.8, -0.8, 0.8, 5000, 1)
    e_direct = d2vr.field_error(f, ml, pts)
    e_grid = d2vr.field_error(grid, ml, pts)
    assert e_direct["count"] == 5000
    assert e_direct["rms"] < e_grid["rms"]
    assert grid.data.shape == (32, 32, 32)
    assert grid.reconstruction_seconds > 0


def test_reconstruct_progress_and_cancel(ml_scan):
    f = d2vr.ProjectionField(ml_scan)
    seen = []
    d2vr.GridField.reconstruct(f, 16, progress=lambda x: seen.append(x))
    assert seen and seen[-1] == pytest.approx(1.0)
    with pytest.raises(d2vr.Cancelled):
        d2vr.GridField.reconstruct(f, 16, progress=lambda x: False)
    with pytest.raises(ZeroDivisionError):  # a callback's own exception propagates
        d2vr.GridField.reconstruct(f, 16, progress=lambda x: 1 / 0)


def test_sampling_releases_the_gil(ml_scan):
    # Two threads sampling concurrently must both make progress while the other is inside C++:
    # a Python thread spinning a counter runs during a long native call only if the GIL is free.
    f = d2vr.ProjectionField(ml_scan, interpolation="catmull-rom")
    pts = d2vr.random_points("cylinder", 0.8, -0.8, 0.8, 400000, 2)
    ticks = []
    done = threading.Event()

    def spin():
        while not done.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0)

    t = threading.Thread(target=spin)
    t.start()
    results = []
    workers = [threading.Thread(target=lambda: results.append(f.values(pts))) for _ in range(2)]
    start = time.perf_counter()
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    end = time.perf_counter()
    done.set()
    t.join()
    assert len(results) == 2 and np.array_equal(results[0], results[1])
    inside = [x for x in ticks if start < x < end]
    assert len(inside) > 10, "the spinning thread never ran: the GIL was held during sampling"


def test_analytic_line_integrals():
    sphere = d2vr.EllipsoidPhantom([d2vr.Ellipsoid([0, 0, 0], [0.5, 0.5, 0.5], 0.0, 2.0)])
    assert sphere.line_integral([0, 0, 0], [1, 0, 0]) == pytest.approx(2.0)
    assert sphere.line_integral([0, 0.3, 0], [1, 0, 0]) == pytest.approx(2.0 * 2 * math.sqrt(0.25 - 0.09))
    sl = d2vr.shepp_logan("modified")
    assert sl.value_at([0, 0, 0]) == pytest.approx(0.2)
    with pytest.raises(ValueError, match="modified, kak-slaney"):
        d2vr.shepp_logan("bogus")


def test_filter_projections_layout(ml_scan):
    out = d2vr.filter_projections(ml_scan, d2vr.FilterOptions("hann", 0.8, True))
    assert out["q"].shape == (32, 16, 32 + 2 * out["apron"])
    assert out["dq_du"].shape == out["q"].shape
    assert d2vr.filter_projections(ml_scan)["dq_du"] is None
