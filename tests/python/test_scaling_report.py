# SPDX-License-Identifier: GPL-3.0-or-later
"""tests/bench/scaling_report.py's arithmetic without rendering: the power-law fit recovers known
exponents and the overtake frame matches hand-computed orbits."""
from __future__ import annotations

import math

import pytest


@pytest.fixture(scope="module")
def sr(load_script):
    return load_script("tests/bench/scaling_report.py")


def test_fit_recovers_a_linear_law_in_k(sr):
    ks = [32, 64, 128, 256]
    e, c = sr.fit_power_law(ks, [3.0 * k for k in ks])
    assert abs(e - 1.0) < 1e-9
    assert abs(c - 3.0) < 1e-9


def test_fit_recovers_a_square_root_law_in_pixels_on_uneven_points(sr):
    px = [128**2, 200**2, 512**2]
    e, c = sr.fit_power_law(px, [0.02 * p**0.5 for p in px])
    assert abs(e - 0.5) < 1e-9
    assert abs(c - 0.02) < 1e-9


def test_fit_is_the_least_squares_slope_not_the_end_points(sr):
    # log y = 0, 0, 0, 3 at log x = 0, 1, 2, 3: the end points give slope 1, least squares
    # sum (dx dy) / sum dx^2 = 4.5 / 5 = 0.9.
    xs = [math.e**i for i in range(4)]
    e, _ = sr.fit_power_law(xs, [1.0, 1.0, 1.0, math.e**3])
    assert abs(e - 0.9) < 1e-12


def test_fit_refuses_bad_input(sr):
    with pytest.raises(ValueError, match="positive"):
        sr.fit_power_law([1, 2], [1.0, 0.0])
    with pytest.raises(ValueError, match="same"):
        sr.fit_power_law([2, 2], [1.0, 3.0])
    with pytest.raises(ValueError, match=">= 2 points"):
        sr.fit_power_law([2], [1.0])


def test_overtake_frame_on_hand_computed_orbits(sr):
    # Grid: 5 s once + 0.25 s a frame; D2VR: 1 s once + 0.75 s a frame. Totals 5 + N/4 and 1 + 3N/4
    # tie at N = 8 (7 s each); the grid is below from frame 9 on.
    assert sr.overtake_frame(5.0, 0.25, 1.0, 0.75) == 9
    # 4.5 s once instead: 4.5 + N/4 < 1 + 3N/4 <=> N > 7: from frame 8.
    assert sr.overtake_frame(4.5, 0.25, 1.0, 0.75) == 8
    # Cheaper once and cheaper per frame: from the first frame.
    assert sr.overtake_frame(0.5, 0.25, 1.0, 0.75) == 1
    # A grid frame as dear as D2VR's never pays its one-time cost back ...
    assert sr.overtake_frame(5.0, 0.75, 1.0, 0.75) is None
    # ... and a dearer one never stays ahead, even when its one-time cost is lower.
    assert sr.overtake_frame(0.5, 1.0, 1.0, 0.75) is None
    # Equal frames, cheaper once: ahead from frame 1 for ever.
    assert sr.overtake_frame(0.5, 0.75, 1.0, 0.75) == 1


def test_overtake_frame_agrees_with_the_totals_it_describes(sr):
    # Decimal inputs (not exact in binary): the returned frame is the first where the grid's total is
    # below, and the frame before it is not.
    for g_once, g_f, d_once, d_f in [(3.3, 0.1, 0.7, 0.6), (2.2, 0.3, 0.2, 0.7), (10.0, 0.01, 0.4, 0.21)]:
        n = sr.overtake_frame(g_once, g_f, d_once, d_f)
        assert g_once + n * g_f < d_once + n * d_f
        assert n == 1 or not (g_once + (n - 1) * g_f < d_once + (n - 1) * d_f)


def test_affine_fit_splits_a_fixed_part_from_a_per_view_part(sr):
    ks = [32, 64, 128, 256]
    a, b = sr.fit_affine(ks, [0.05 + 0.00125 * k for k in ks])
    assert abs(a - 0.05) < 1e-12
    assert abs(b - 0.00125) < 1e-12
    with pytest.raises(ValueError, match="same"):
        sr.fit_affine([3, 3], [1.0, 2.0])
