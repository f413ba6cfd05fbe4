# SPDX-License-Identifier: GPL-3.0-or-later
"""d2vr.auto_transfer: Otsu's threshold, the first ramp's opacity and the per-mode windows."""
from __future__ import annotations

import math

import numpy as np
import pytest

import d2vr
from d2vr import auto_transfer as at


def test_otsu_splits_two_well_separated_classes_between_them():
    rng = np.random.default_rng(1)
    v = np.concatenate([rng.normal(0.0, 0.05, 6000), rng.normal(1.0, 0.05, 4000)])
    t = at.otsu_threshold(v)
    # Equal spreads: the between-class variance peaks in the gap; 10 sigma of gap, so any edge
    # within 3 sigma of either mean would misclassify > 0.1 % of one class. The bin width
    # (range / 256 ~ 0.005) bounds how close to the ideal split the returned edge is.
    assert 0.15 < t < 0.85
    assert np.mean(v[:6000] > t) < 1e-3 and np.mean(v[6000:] <= t) < 1e-3


def test_otsu_of_a_constant_and_of_nothing():
    assert at.otsu_threshold(np.full(10, 2.5)) == 2.5
    with pytest.raises(ValueError):
        at.otsu_threshold([np.nan])


def test_mean_chord_is_cauchys_4v_over_s():
    r, h = 3.0, 5.0
    assert at.mean_chord_mm(r, h) == pytest.approx(4 * math.pi * r * r * h / (2 * math.pi * r * r + 2 * math.pi * r * h))


def test_reference_step_puts_the_median_ray_at_the_target_and_caps_the_opaque_ones():
    rng = np.random.default_rng(2)
    depths = np.concatenate([np.zeros(100), rng.uniform(1.0, 2.0, 901)])  # rays missing material: D = 0; odd: one median
    ref = at.reference_step_for(depths, target=0.8, opaque_fraction=0.5)
    alpha = 1.0 - np.exp(-depths[depths > 0] / ref)
    assert float(np.median(alpha)) == pytest.approx(0.8, rel=1e-9)
    # A long tail: 10 % of the rays 20x deeper. The median would make them opaque; the cap keeps
    # 97 % of the rays below 0.99 (the 97th percentile lands on it).
    tail = np.concatenate([rng.uniform(1.0, 2.0, 900), rng.uniform(20.0, 40.0, 100)])
    ref = at.reference_step_for(tail)
    alpha = 1.0 - np.exp(-tail / ref)
    assert float(np.mean(alpha >= at.OPAQUE_ALPHA)) <= at.OPAQUE_FRACTION + 1e-3
    assert float(np.median(alpha)) < 0.8


def test_clip_to_cylinder_gives_the_chords_of_known_lines():
    o = np.array([[-10.0, 0.0, 0.5], [-10.0, 3.0, 0.5], [0.0, 0.0, -5.0], [0.0, 0.0, 0.5]])
    d = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    t0, t1 = at.clip_to_cylinder(o, d, 2.0, 0.0, 1.0)
    assert (t0[0], t1[0]) == pytest.approx((8.0, 12.0))   # across the axis: the diameter
    assert t1[1] <= t0[1]                                 # passes beside it
    assert (t0[2], t1[2]) == pytest.approx((5.0, 6.0))    # along the axis: the height
    assert (t0[3], t1[3]) == pytest.approx((0.0, 2.0))    # from inside: clipped at the origin


def test_ramp_is_transparent_below_the_threshold_and_rises_above():
    pts = at.ramp_points(0.3)
    a = at.ramp_alpha(pts, [0.0, 0.29, 0.3, 0.3 + at.RISE_FRACTION, 1.0])
    assert a[0] == a[1] == a[2] == 0.0
    assert a[3] == pytest.approx(at.PLATEAU_ALPHA) and a[4] == pytest.approx(at.PLATEAU_ALPHA)


def test_first_picture_of_a_phantom_is_in_each_modes_units():
    ml = d2vr.MarschnerLobb(6.0, 0.25, 10.0)
    s = d2vr.scan(ml, d2vr.uniform_geometry(24, 24, 24, 11.0, -11.0, 11.0), 24, 24)
    f = d2vr.ProjectionField(s)
    fp = at.first_picture(f, s)
    lo, hi = fp.ramp_window
    assert lo < fp.threshold < hi and fp.iso_value == fp.threshold
    assert 0.05 < fp.material_fraction < 0.95
    # f of Marschner-Lobb is in [0, 1]; a line integral through ~20 mm of it is tens of mm x f.
    assert fp.mip_window[1] < 2.0 < fp.drr_window[1]
    assert fp.reference_step_mm > 0 and fp.chord_mm == pytest.approx(at.mean_chord_mm(
        s.covered_radius_mm, s.covered_z_mm[1] - s.covered_z_mm[0]))
