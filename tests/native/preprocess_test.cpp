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
    std::vector<float> flat(8, 100.0f), dark(8, 10.0f);
    std::vector<float> v = {55.0f, 10.0f, 5.0f, 19.0f, 100.0f, 120.0f, 28.0f, 64.0f};  // 10 -> 0, 5 -> < 0
    const CorrectionCounts c = flat_dark_correct_stack(v, 1, 2, 4, flat, dark);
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
