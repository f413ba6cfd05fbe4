// SPDX-License-Identifier: GPL-3.0-or-later
// Flat/dark correction, clamping (counted, never silent), dead pixels, frame combining, crop/bin.
#include "io_test_util.hpp"

#include <d2vr/error.hpp>
#include <d2vr/preprocess.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace {

using namespace d2vr;
using namespace d2vr_io_test;

TEST(FlatDarkCorrect, RecoversLineIntegralsFromCounts) {
    // I = dark + (flat - dark) exp(-p) in float; the ratio carries ~2 float roundings (1.2e-7
    // relative) and -log turns a relative error into an absolute one: |dp| <= 3e-7, plus p's own
    // float rounding (p < 4: 2.4e-7). 1e-6 is a safe bound that a wrong formula cannot meet.
    const std::size_t rows = 6, cols = 9, views = 3;
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> up(0.0f, 4.0f), fl(900.0f, 1100.0f), dk(5.0f, 20.0f);
    std::vector<float> flat(rows * cols), dark(rows * cols), p(views * rows * cols), stack(p.size());
    for (auto& f : flat) f = fl(rng);
    for (auto& d : dark) d = dk(rng);
    for (std::size_t k = 0; k < p.size(); ++k) {
        p[k] = up(rng);
        const std::size_t q = k % (rows * cols);
        stack[k] = dark[q] + (flat[q] - dark[q]) * std::exp(-p[k]);
    }
    const CorrectionCounts c = flat_dark_correct_stack(stack, views, rows, cols, flat, dark);
    for (std::size_t k = 0; k < p.size(); ++k) EXPECT_NEAR(stack[k], p[k], 1e-6) << k;
    EXPECT_EQ(c.values, p.size());
    EXPECT_EQ(c.clamped_ratios, 0u);
    EXPECT_EQ(c.dead_pixels, 0u);
}

TEST(FlatDarkCorrect, ClampsRatiosAtOrBelowZeroToTheDarkestMeasuredAndCountsThem) {
    // The clamp policy (the default fills them instead: NonPositiveCountsAreFilled... below).
    std::vector<float> flat(8, 100.0f), dark(8, 10.0f);
    std::vector<float> v = {55.0f, 10.0f, 5.0f, 19.0f, 100.0f, 120.0f, 28.0f, 64.0f};  // 10 -> 0, 5 -> < 0
    const CorrectionCounts c = flat_dark_correct_stack(v, 1, 2, 4, flat, dark, 0.01, NonPositiveRatios::clamp);
    EXPECT_EQ(c.nonpositive_ratios, 2u);
    EXPECT_EQ(c.clamped_ratios, 2u);
    EXPECT_EQ(c.ratios_above_one, 1u);  // 120 > flat: kept as a negative line integral
    // Smallest positive ratio: (19 - 10) / 90 = 0.1.
    EXPECT_NEAR(c.min_ratio, 0.1, 1e-7);
    EXPECT_NEAR(v[1], -std::log(0.1f), 1e-6);
    EXPECT_NEAR(v[2], -std::log(0.1f), 1e-6);
    EXPECT_NEAR(v[5], -std::log(110.0f / 90.0f), 1e-6);
    EXPECT_LT(v[5], 0.0f);
}

TEST(FlatDarkCorrect, FillsDeadPixelsAlongTheRow) {
    // Row: live, dead, dead, live -> linear interpolation between the live neighbours.
    std::vector<float> flat = {100, 7, 7, 100, 100, 100, 100, 100}, dark(8, 7.0f);
    std::vector<float> v(8);
    const float p[8] = {1.0f, 0, 0, 2.5f, 0.3f, 0.3f, 0.3f, 0.3f};
    for (int k = 0; k < 8; ++k) v[k] = 7.0f + (flat[k] - 7.0f) * std::exp(-p[k]);
    const CorrectionCounts c = flat_dark_correct_stack(v, 1, 2, 4, flat, dark, 0.5);
    EXPECT_EQ(c.dead_pixels, 2u);
    EXPECT_EQ(c.filled_values, 2u);
    EXPECT_NEAR(v[1], 1.0f + (2.5f - 1.0f) / 3.0f, 1e-5);
    EXPECT_NEAR(v[2], 1.0f + 2.0f * (2.5f - 1.0f) / 3.0f, 1e-5);
}

TEST(FlatDarkCorrect, RefusesAFlatMostlyAtOrBelowDark) {
    std::vector<float> flat(6, 5.0f), dark(6, 9.0f), v(6, 7.0f);
    expect_error<InvalidArgument>([&] { flat_dark_correct_stack(v, 1, 2, 3, flat, dark); },
                                  {"flat <= dark at 6 of 6 pixels", "swapped"});
}

TEST(FlatDarkCorrect, RefusesNonFiniteInput) {
    std::vector<float> flat(4, 100.0f), dark(4, 1.0f), v = {50.0f, NAN, 50.0f, 50.0f};
    expect_error<InvalidArgument>([&] { flat_dark_correct_stack(v, 1, 2, 2, flat, dark); },
                                  {"stack[0][0][1]", "nan"});
    std::vector<float> v2(4, 50.0f);
    flat[3] = INFINITY;
    expect_error<InvalidArgument>([&] { flat_dark_correct_stack(v2, 1, 2, 2, flat, dark); }, {"flat[1][1]", "inf"});
}

TEST(FlatDarkCorrect, RefusesAViewEntirelyAtOrBelowDark) {
    std::vector<float> flat(4, 100.0f), dark(4, 10.0f), v = {50.0f, 50.0f, 50.0f, 50.0f, 3.0f, 10.0f, 2.0f, 9.0f};
    expect_error<InvalidArgument>([&] { flat_dark_correct_stack(v, 2, 2, 2, flat, dark); }, {"at or below dark"});
}

TEST(CombineFrames, MeanAndMedian) {
    // Three frames of two pixels; pixel 1 has an outlier (a zinger) that only the median ignores.
    const std::vector<float> f = {1.0f, 10.0f, 2.0f, 1000.0f, 3.0f, 12.0f};
    const auto mean = combine_frames(f, 3, 2, FrameCombine::mean);
    const auto med = combine_frames(f, 3, 2, FrameCombine::median);
    EXPECT_FLOAT_EQ(mean[0], 2.0f);
    EXPECT_FLOAT_EQ(mean[1], 1022.0f / 3.0f);
    EXPECT_FLOAT_EQ(med[0], 2.0f);
    EXPECT_FLOAT_EQ(med[1], 12.0f);
    const std::vector<float> g = {4.0f, 1.0f, 3.0f, 2.0f};  // even count: mean of the middle two
    EXPECT_FLOAT_EQ(combine_frames(g, 4, 1, FrameCombine::median)[0], 2.5f);
}

TEST(CropBin, BlocksAreMeansAndRemaindersDropped) {
    std::vector<float> in(5 * 7);
    for (std::size_t k = 0; k < in.size(); ++k) in[k] = static_cast<float>(k);
    std::vector<float> c(3 * 4);
    crop_view(in.data(), 5, 7, {1, 4}, {2, 6}, c.data());
    EXPECT_FLOAT_EQ(c[0], 9.0f);   // row 1, col 2
    EXPECT_FLOAT_EQ(c[11], 26.0f);  // row 3, col 5
    std::vector<float> b(2 * 3);
    bin_view(in.data(), 5, 7, 2, 2, b.data());  // 5 x 7 -> 2 x 3, last row and column dropped
    EXPECT_FLOAT_EQ(b[0], (0 + 1 + 7 + 8) / 4.0f);
    EXPECT_FLOAT_EQ(b[5], (18 + 19 + 25 + 26) / 4.0f);
    EXPECT_THROW(crop_view(in.data(), 5, 7, {1, 6}, {0, 7}, c.data()), ShapeError);
}

TEST(CropBin, ColumnIndexMapsThroughCropAndBin) {
    // Index c is the pixel centre u = c + 0.5. Bin 2 from column 0: raw columns 0 and 1 form binned
    // column 0, whose centre is at raw index 0.5.
    EXPECT_DOUBLE_EQ(column_after_crop_bin(0.5, 0, 2), 0.0);
    EXPECT_DOUBLE_EQ(column_after_crop_bin(85.8, 10, 1), 75.8);
    EXPECT_DOUBLE_EQ(column_after_crop_bin(85.8, 10, 4), (85.8 - 10 + 0.5) / 4 - 0.5);
    for (double c : {0.0, 3.3, 85.8, 295.6})
        EXPECT_NEAR(column_before_crop_bin(column_after_crop_bin(c, 7, 3), 7, 3), c, 1e-12);
}

}  // namespace

// ---------------------------------------------------------------- issue 13: stages

namespace {

/// Line integrals of the test blobs on one detector row per view: a sinogram views x cols.
std::vector<float> blob_sinogram(std::size_t views, std::size_t rows, std::size_t cols) {
    return blob_set(views, rows, cols, 0.0).data();
}

double rms(const std::vector<float>& a, const std::vector<float>& b) {
    double s = 0.0;
    for (std::size_t k = 0; k < a.size(); ++k) s += (double(a[k]) - b[k]) * (double(a[k]) - b[k]);
    return std::sqrt(s / static_cast<double>(a.size()));
}

}  // namespace

TEST(FlatDarkCorrect, NonPositiveCountsAreFilledFromNeighboursNotClampedIntoABrightArc) {
    // A detector pixel stuck at zero counts in every view (flat and dark fine, so not "dead" by
    // flat <= dark): clamping gives it the view's largest line integral (a bright ring arc);
    // filling gives it the mean of its row neighbours. Known answer for the fill: exactly
    // (p[c-1] + p[c+1]) / 2 of the corrected neighbours (float rounding of one mean, 1 ulp).
    const std::size_t views = 16, rows = 3, cols = 48, c0 = 20;
    const std::vector<float> p = blob_sinogram(views, rows, cols);
    const float flat = 1000.0f, dark = 10.0f;
    std::vector<float> raw(p.size());
    for (std::size_t k = 0; k < p.size(); ++k) raw[k] = dark + (flat - dark) * std::exp(-p[k]);
    for (std::size_t i = 0; i < views; ++i) raw[(i * rows + 1) * cols + c0] = 0.0f;  // row 1, column c0
    std::vector<float> f(rows * cols, flat), d(rows * cols, dark);
    std::vector<float> filled = raw, clamped = raw;
    const CorrectionCounts cf = flat_dark_correct_stack(filled, views, rows, cols, f, d, 0.01, NonPositiveRatios::fill);
    const CorrectionCounts cc = flat_dark_correct_stack(clamped, views, rows, cols, f, d, 0.01, NonPositiveRatios::clamp);
    EXPECT_EQ(cf.nonpositive_ratios, views);
    EXPECT_EQ(cf.clamped_ratios, 0u);
    EXPECT_EQ(cf.filled_values, views);
    EXPECT_EQ(cc.clamped_ratios, views);
    for (std::size_t i = 0; i < views; ++i) {
        const float* row = filled.data() + (i * rows + 1) * cols;
        EXPECT_NEAR(row[c0], 0.5f * (row[c0 - 1] + row[c0 + 1]), 1e-6f) << "view " << i;
        // No bright arc: the filled value lies between its neighbours.
        EXPECT_LE(row[c0], std::max(row[c0 - 1], row[c0 + 1]) + 1e-6f);
    }
    const double e_fill = rms(filled, p), e_clamp = rms(clamped, p);
    std::printf("stuck-at-zero pixel: RMS vs ground truth, fill %.3g, clamp %.3g\n", e_fill, e_clamp);
    EXPECT_LT(e_fill * 10.0, e_clamp);  // the clamp error is the view's whole range at one pixel
}

TEST(FlatDarkCorrect, BeforeAndAfterFlatsInterpolateALinearDriftExactly) {
    // The flat drifts linearly with view index from F0 (before) to F1 (after): the interpolated
    // flat of view i is F0 + (F1 - F0) i / (K - 1) to float rounding, so p is recovered to the
    // same 1e-6 as RecoversLineIntegralsFromCounts. The before flat alone leaves the drift
    // (here up to log(1.2) = 0.18) in p.
    const std::size_t views = 9, rows = 2, cols = 12, n = rows * cols;
    const std::vector<float> p = blob_sinogram(views, rows, cols);
    std::vector<float> f0(n), f1(n), dark(n, 7.0f);
    for (std::size_t k = 0; k < n; ++k) {
        f0[k] = 1000.0f + static_cast<float>(k);
        f1[k] = 1.2f * f0[k];
    }
    std::vector<float> raw(p.size()), flat_i(n);
    for (std::size_t i = 0; i < views; ++i) {
        interpolate_frame(f0.data(), f1.data(), n, after_weight(i, views), flat_i.data());
        for (std::size_t k = 0; k < n; ++k) raw[i * n + k] = dark[k] + (flat_i[k] - dark[k]) * std::exp(-p[i * n + k]);
    }
    EXPECT_EQ(after_weight(0, views), 0.0);
    EXPECT_EQ(after_weight(views - 1, views), 1.0);
    std::vector<float> with = raw, without = raw;
    const auto dead = dead_pixel_mask(f0.data(), dark.data(), rows, cols);
    CorrectionCounts c;
    for (std::size_t i = 0; i < views; ++i) {
        interpolate_frame(f0.data(), f1.data(), n, after_weight(i, views), flat_i.data());
        flat_dark_correct(with.data() + i * n, flat_i.data(), dark.data(), dead.data(), rows, cols, c);
        flat_dark_correct(without.data() + i * n, f0.data(), dark.data(), dead.data(), rows, cols, c);
    }
    double worst_with = 0.0, worst_without = 0.0;
    for (std::size_t k = 0; k < p.size(); ++k) {
        worst_with = std::max(worst_with, std::abs(double(with[k]) - p[k]));
        worst_without = std::max(worst_without, std::abs(double(without[k]) - p[k]));
    }
    EXPECT_LE(worst_with, 1e-6);
    EXPECT_GT(worst_without, 0.1);
}

TEST(Zingers, AKnownZingerIsRemovedAndNothingElseChanges) {
    // Smooth line integrals plus Gaussian noise (sigma 0.05, seeded) and one zinger of +2 at
    // (10, 30). The robust sigma of the 3 x 3 median differences is about 0.05; a non-zinger value
    // exceeds 6 of them with probability ~2e-9 per value (Gaussian tail), so over 2304 values none
    // is expected to change: every other value is compared exactly. The zinger's replacement is
    // its window's median, which (one outlier among 9) lies within the range of the 8
    // neighbours: its error is at most the largest |neighbour - clean centre|, computed here.
    const std::size_t rows = 24, cols = 96;
    const std::vector<float> clean = blob_set(1, rows, cols, 0.0, 180.0, false, 2.4 / 96.0, 0.05).data();
    std::mt19937 rng(13);
    std::normal_distribution<float> noise(0.0f, 0.05f);
    std::vector<float> v(clean.size());
    for (std::size_t k = 0; k < v.size(); ++k) v[k] = clean[k] + noise(rng);
    const std::size_t zy = 10, zx = 30, zk = zy * cols + zx;
    const std::vector<float> noisy = v;
    v[zk] += 2.0f;
    double bound = 0.0;
    for (std::size_t y = zy - 1; y <= zy + 1; ++y)
        for (std::size_t x = zx - 1; x <= zx + 1; ++x)
            if (y * cols + x != zk) bound = std::max(bound, std::abs(double(noisy[y * cols + x]) - clean[zk]));
    ZingerOptions o;
    o.enabled = true;
    const ZingerCounts z = remove_zingers(v.data(), rows, cols, o);
    EXPECT_EQ(z.replaced, 1u);
    EXPECT_NEAR(z.sigma, 0.05, 0.025);  // the robust spread of median differences is of the noise's size
    EXPECT_LE(std::abs(double(v[zk]) - clean[zk]), bound + 1e-6);
    EXPECT_LT(bound, 0.5);  // so the zinger (+2) is gone
    for (std::size_t k = 0; k < v.size(); ++k)
        if (k != zk) {
            ASSERT_EQ(v[k], noisy[k]) << "value " << k << " changed";
        }
}

TEST(Zingers, OneRowViewsAreFilteredAlongTheRow) {
    // A 1-row view: the window is the 3 values of the row (no replicated rows, which would make
    // the centre its own median and hide every zinger).
    std::vector<float> v = {1.0f, 1.1f, 1.2f, 9.0f, 1.4f, 1.5f, 1.6f, 1.7f};
    ZingerOptions o;
    o.enabled = true;
    o.min_difference = 0.5;  // noise-free data: a floor above the ramp's 0.05 median differences
    const ZingerCounts z = remove_zingers(v.data(), 1, v.size(), o);
    EXPECT_EQ(z.replaced, 1u);
    EXPECT_FLOAT_EQ(v[3], 1.4f);  // median of {1.2, 9, 1.4}
}

namespace {
/// |median - centre| of a window lies within the range of the window's other values: the
/// per-value bound of what a median across columns of the sorted sinogram can change, taken
/// over the window of each (sorted rank, column) with `skip` (a stripe column) left out.
std::vector<double> sorted_window_bound(const std::vector<float>& sino, std::size_t views, std::size_t cols,
                                        std::size_t size, std::size_t skip) {
    std::vector<float> sorted(sino.size());
    std::vector<float> col(views);
    for (std::size_t c = 0; c < cols; ++c) {
        for (std::size_t v = 0; v < views; ++v) col[v] = sino[v * cols + c];
        std::sort(col.begin(), col.end());
        for (std::size_t v = 0; v < views; ++v) sorted[v * cols + c] = col[v];
    }
    std::vector<double> bound(sino.size(), 0.0);
    const std::ptrdiff_t half = static_cast<std::ptrdiff_t>(size / 2), n = static_cast<std::ptrdiff_t>(cols);
    for (std::size_t k = 0; k < views; ++k)
        for (std::ptrdiff_t c = 0; c < n; ++c)
            for (std::ptrdiff_t j = c - half; j <= c + half; ++j) {
                const std::ptrdiff_t q = j < 0 ? -j - 1 : j >= n ? 2 * n - j - 1 : j;
                if (static_cast<std::size_t>(q) == skip) continue;
                bound[k * cols + c] = std::max(bound[k * cols + c], std::abs(double(sorted[k * cols + q]) - sorted[k * cols + c]));
            }
    return bound;
}
}  // namespace

TEST(Stripes, SortingFilterRemovesAColumnOffsetAndBarelyTouchesARingFreeSinogram) {
    // One sinogram (1 row) of the blobs. Sorting each column along the views keeps each value's
    // rank; the median across 9 columns of the sorted sinogram then changes a value by at most
    // the range of its window (sorted_window_bound): that is the stated bound for the ring-free
    // sinogram, value by value. With a stripe (a constant offset in column c0, in every view)
    // the stripe column is one outlier in each window, so the same bound without c0 holds and
    // the offset is reduced by at least delta / max(bound in column c0).
    const std::size_t views = 90, cols = 64, c0 = 30;
    RingOptions o;
    o.enabled = true;
    o.size = 9;
    const std::vector<float> clean = blob_sinogram(views, 1, cols);
    const std::size_t none = cols;  // skip no column
    const auto bound = sorted_window_bound(clean, views, cols, o.size, none);
    std::vector<float> out = clean;
    const std::size_t changed = remove_stripes_sorting(out, views, 1, cols, o);
    double worst = 0.0, signal = 0.0, change = 0.0;
    for (std::size_t v = 0; v < views; ++v)
        for (std::size_t c = 0; c < cols; ++c) {
            const std::size_t k = v * cols + c;
            signal += double(clean[k]) * clean[k];
            change += (double(out[k]) - clean[k]) * (double(out[k]) - clean[k]);
            worst = std::max(worst, std::abs(double(out[k]) - clean[k]));
        }
    // Per value: the change is at most the window range at the value's sorted rank; check it
    // through the sorted order of each column (sorting commutes with the change only in rank).
    for (std::size_t c = 0; c < cols; ++c) {
        std::vector<float> a(views), b(views);
        for (std::size_t v = 0; v < views; ++v) {
            a[v] = clean[v * cols + c];
            b[v] = out[v * cols + c];
        }
        std::sort(a.begin(), a.end());
        std::sort(b.begin(), b.end());
        for (std::size_t k = 0; k < views; ++k) ASSERT_LE(std::abs(double(b[k]) - a[k]), bound[k * cols + c] + 1e-6) << c;
    }
    std::printf("ring-free sinogram: %zu values changed, RMS change %.3g of RMS signal, worst %.3g\n", changed,
                std::sqrt(change / signal), worst);

    double max_bound_c0 = 0.0;
    const auto bound_skip = sorted_window_bound(clean, views, cols, o.size, c0);
    for (std::size_t k = 0; k < views; ++k) max_bound_c0 = std::max(max_bound_c0, bound_skip[k * cols + c0]);
    const float delta = static_cast<float>(20.0 * max_bound_c0);
    std::vector<float> striped = clean;
    for (std::size_t v = 0; v < views; ++v) striped[v * cols + c0] += delta;
    remove_stripes_sorting(striped, views, 1, cols, o);
    double before = 0.0, after = 0.0;
    for (std::size_t v = 0; v < views; ++v) {
        before += double(delta) * delta;
        const double e = double(striped[v * cols + c0]) - clean[v * cols + c0];
        after += e * e;
    }
    const double factor = std::sqrt(before / after);
    std::printf("stripe of %.3g in column %zu: reduced by a factor %.3g (bound: >= 20)\n", delta, c0, factor);
    EXPECT_GE(factor, 20.0 - 1e-6);
}

TEST(Stripes, SeparableSinogramIsUnchangedAndItsStripeRemovedExactly) {
    // s(view, c) = f(view) + 0.01 c: every sorted column is the same sorted f plus a linear term,
    // so away from the edges (>= size/2 columns in) the median of the window is its centre:
    // unchanged bit for bit. A stripe in column c0 is then removed up to one column step (the
    // median moves by one rank when the outlier leaves the window's middle): error <= 0.01.
    const std::size_t views = 40, cols = 32, c0 = 15;
    RingOptions o;
    o.enabled = true;
    o.size = 5;
    std::vector<float> s(views * cols);
    for (std::size_t v = 0; v < views; ++v)
        for (std::size_t c = 0; c < cols; ++c) s[v * cols + c] = std::sin(0.37f * float(v)) + 0.01f * float(c);
    std::vector<float> out = s;
    remove_stripes_sorting(out, views, 1, cols, o);
    for (std::size_t v = 0; v < views; ++v)
        for (std::size_t c = 2; c + 2 < cols; ++c) ASSERT_EQ(out[v * cols + c], s[v * cols + c]) << v << " " << c;
    std::vector<float> striped = s;
    for (std::size_t v = 0; v < views; ++v) striped[v * cols + c0] += 0.5f;
    remove_stripes_sorting(striped, views, 1, cols, o);
    for (std::size_t v = 0; v < views; ++v) EXPECT_LE(std::abs(striped[v * cols + c0] - s[v * cols + c0]), 0.01f + 1e-6f);
}

TEST(Stripes, RefusesWindowsThatAreEvenTooSmallOrWiderThanTheDetector) {
    std::vector<float> s(4 * 8, 1.0f);
    RingOptions o;
    o.enabled = true;
    for (std::size_t size : {std::size_t(4), std::size_t(1), std::size_t(9)}) {
        o.size = size;
        expect_error<InvalidArgument>([&] { remove_stripes_sorting(s, 4, 1, 8, o); }, {"rings.size", "odd"});
    }
}
