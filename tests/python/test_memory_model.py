# SPDX-License-Identifier: GPL-3.0-or-later
"""The memory model and float16 storage from Python (docs/memory_model.md): estimate_bytes is the
formula the build checks and predicts memory_bytes; storage="float16" halves the tables and its
error stays far below the FBP error."""
import numpy as np
import pytest

import d2vr


@pytest.fixture(scope="module")
def sl_scan():
    phantom = d2vr.shepp_logan("modified")
    return phantom, d2vr.scan(phantom, d2vr.uniform_geometry(48, 32, 48, 1.1, -1.1, 1.1), 32, 48)


@pytest.fixture
def no_memory_limit():
    yield
    d2vr.set_memory_limit(0)


def test_storage_names_come_from_the_enum_table():
    assert d2vr.enum_names("TableStorage") == ["float32", "float16"]
    assert d2vr.enum_name("TableStorage", "HALF") == "float16"


@pytest.mark.parametrize("gradient", ["finite-difference", "spectral"])
@pytest.mark.parametrize("storage", ["float32", "float16"])
def test_estimate_predicts_memory_bytes(sl_scan, storage, gradient):
    _, s = sl_scan
    f = d2vr.ProjectionField(s, interpolation="catmull-rom", gradient=gradient, storage=storage)
    assert f.storage == storage
    est = d2vr.ProjectionField.estimate_bytes(s, interpolation="catmull-rom", gradient=gradient, storage=storage)
    f.ensure_gradients()
    assert f.memory_bytes == est["held"]
    # The shape form gives the same figures as the set form.
    assert d2vr.ProjectionField.estimate_bytes((48, 32, 48), gradient=gradient, storage=storage) == \
        d2vr.ProjectionField.estimate_bytes(s, gradient=gradient, storage=storage)
    e = 2 if storage == "float16" else 4
    assert est["tables"] == 48 * (32 + 6) * (48 + 8) * e + (4 if e == 2 else 0)


def test_budget_below_the_figure_is_refused_with_both_numbers(sl_scan, no_memory_limit):
    _, s = sl_scan
    peak = d2vr.ProjectionField.estimate_bytes(s, storage="float16")["build_peak"]
    budget = int(peak * 0.8)
    d2vr.set_memory_limit(budget)
    with pytest.raises(d2vr.ResourceError) as e:
        d2vr.ProjectionField(s, storage="float16")
    mib = lambda b: f"{b / 2**20:.3g} MiB"
    assert f"allocation of {mib(peak)}" in str(e.value) and f"expected at most {mib(budget)}" in str(e.value)
    d2vr.set_memory_limit(peak)  # the figure itself fits: the check is the model, not stricter
    d2vr.ProjectionField(s, storage="float16")


def test_octree_estimate(sl_scan):
    _, s = sl_scan
    field = d2vr.ProjectionField(s)
    t = d2vr.MinMaxOctree.build(field, 4)
    stages = len(field.view_stages)
    assert t.stage_ends == field.view_stages
    # 8 bytes a node, 4 a leaf and view stage (the sign tests' rest bounds, view_stages.hpp, in
    # bricks of 32 z-layers: 16 layers take a brick).
    assert (stages > 0) == d2vr.view_stages_supported()
    assert t.memory_bytes == d2vr.MinMaxOctree.estimate_bytes(4, stages)["held"] == \
        8 * (8 ** 5 - 1) // 7 + 4 * stages * 32 * 16 ** 2
    assert d2vr.MinMaxOctree.estimate_bytes(4)["held"] == 8 * (8 ** 5 - 1) // 7


def test_float16_error_is_far_below_the_fbp_error(sl_scan):
    phantom, s = sl_scan
    rng = np.random.default_rng(2)
    p = (rng.uniform(-1, 1, (3000, 3)) * [0.6, 0.8, 0.7]).astype(np.float32)
    ref = np.array([phantom.value_at(list(map(float, q))) for q in p])
    a = d2vr.ProjectionField(s, storage="float32").values(p)
    h = d2vr.ProjectionField(s, storage="float16").values(p)
    fbp = np.sqrt(np.nanmean((a - ref) ** 2))
    d = np.sqrt(np.nanmean((h.astype(np.float64) - a) ** 2))
    assert 0 < d < 1e-3 * fbp, (d, fbp)
