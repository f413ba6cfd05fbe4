// SPDX-License-Identifier: GPL-3.0-or-later
// Transfer function: LUT interpolation and clamping, opacity units, step-size independence of the
// exponential opacity model, stiff media, the exact range maximum used for DVR culling, and the
// value classes of point-classified DVR's sign tests.
#include <d2vr/error.hpp>
#include <d2vr/transfer_function.hpp>

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <random>
#include <string>

using namespace d2vr;

TEST(TransferFunction, LookupInterpolatesAndClamps) {
    // 3 entries over [0, 2]: entries at 0, 1, 2.
    TransferFunction tf({{{0, 0, 0, 0}}, {{1, 0.5f, 0, 2}}, {{1, 1, 1, 4}}}, 0.0, 2.0);
    float e[4];
    tf.lookup(0.5f, e);
    EXPECT_FLOAT_EQ(e[0], 0.5f);
    EXPECT_FLOAT_EQ(e[1], 0.25f);
    EXPECT_FLOAT_EQ(e[3], 1.0f);
    tf.lookup(1.5f, e);
    EXPECT_FLOAT_EQ(e[1], 0.75f);
    EXPECT_FLOAT_EQ(e[3], 3.0f);
    tf.lookup(-7.0f, e);  // below the window: first entry
    EXPECT_EQ(e[3], 0.0f);
    tf.lookup(9.0f, e);  // above: last entry
    EXPECT_FLOAT_EQ(e[3], 4.0f);
    tf.lookup(std::nanf(""), e);  // outside the domain: nothing
    EXPECT_EQ(e[0], 0.0f);
    EXPECT_EQ(e[3], 0.0f);
}

TEST(TransferFunction, OpacityPerStepConvertsToExtinction) {
    // a = 0.5 per 1 mm -> sigma = ln 2; a step of 1 mm has alpha 0.5, of 0.5 mm 1 - sqrt(0.5).
    TransferFunction tf({{{1, 1, 1, 0.5f}}, {{1, 1, 1, 0.5f}}}, 0.0, 1.0, OpacityUnit::opacity_per_step, 1.0);
    EXPECT_NEAR(tf.alpha(0.3f, 1.0f), 0.5f, 1e-6f);
    EXPECT_NEAR(tf.alpha(0.3f, 0.5f), 1.0f - std::sqrt(0.5f), 1e-6f);
}

TEST(TransferFunction, OneStepEqualsTwoHalfStepsComposited) {
    // alpha(ds) = 1 - exp(-sigma ds): transmittance multiplies, so one step of dt and two of dt/2
    // composite to the same colour and opacity (exactly in real arithmetic; float rounding of a
    // few operations on numbers <= 1 gives < 1e-6).
    std::mt19937 rng(3);
    std::uniform_real_distribution<float> U(0, 1);
    TransferFunction tf(0.0, 1.0, 25.0);
    for (int trial = 0; trial < 100; ++trial) {
        const float v = U(rng), dt = 0.01f + 0.2f * U(rng);
        float e[4];
        tf.lookup(v, e);
        const float a1 = tf.alpha(v, dt);
        const float c1 = a1 * e[0];
        const float a2 = tf.alpha(v, 0.5f * dt);
        const float c2 = a2 * e[0] + (1 - a2) * a2 * e[0];
        const float t2 = (1 - a2) * (1 - a2);
        EXPECT_NEAR(1 - t2, a1, 1e-6f);
        EXPECT_NEAR(c2, c1, 1e-6f);
    }
}

TEST(TransferFunction, StiffMediumIsOpaqueWithoutNaN) {
    // Opacity 1 per step means sigma = inf, stored as kMaxSigma: alpha = 1 exactly, and the
    // interpolation towards a zero entry never makes inf * 0.
    TransferFunction tf({{{0, 0, 0, 0}}, {{1, 1, 1, 1}}}, 0.0, 1.0, OpacityUnit::opacity_per_step, 0.1);
    for (float v : {1.0f, 0.5f, 1e-6f, 2.0f}) {
        const float a = tf.alpha(v, 1e-3f);
        EXPECT_FALSE(std::isnan(a));
        EXPECT_EQ(a, 1.0f) << v;
    }
    EXPECT_EQ(tf.alpha(0.0f, 1e-3f), 0.0f);
    TransferFunction ext({{{1, 1, 1, 1e38f}}, {{1, 1, 1, INFINITY}}}, 0.0, 1.0, OpacityUnit::extinction);
    EXPECT_EQ(ext.alpha(0.5f, 1e-3f), 1.0f);
}

TEST(TransferFunction, MaxSigmaIsExactOverRanges) {
    // A LUT with zeros and bumps; for random ranges, max_sigma must be >= every looked-up value in
    // the range (dense sampling), and 0 exactly when all of them are 0.
    std::vector<std::array<float, 4>> lut(64, {0, 0, 0, 0});
    for (int k : {10, 11, 30, 50, 51, 52}) lut[k][3] = float(k);
    TransferFunction tf(lut, -1.0, 3.0);
    std::mt19937 rng(11);
    std::uniform_real_distribution<float> U(-1.5f, 3.5f);
    for (int trial = 0; trial < 300; ++trial) {
        float a = U(rng), b = U(rng);
        if (a > b) std::swap(a, b);
        const float m = tf.max_sigma(a, b), lo = tf.min_sigma(a, b);
        float seen = 0;
        for (int s = 0; s <= 2000; ++s) {
            float e[4];
            tf.lookup(a + (b - a) * float(s) / 2000.0f, e);
            seen = std::max(seen, e[3]);
            ASSERT_LE(e[3], m * (1 + 1e-6f)) << a << " " << b;
            ASSERT_GE(e[3], lo * (1 - 1e-6f)) << a << " " << b;  // min_sigma bounds from below
        }
        if (m == 0.0f) {
            EXPECT_EQ(seen, 0.0f);
        }
    }
    EXPECT_EQ(tf.max_sigma(1.0f, 0.0f), 0.0f);  // empty range
    EXPECT_GT(tf.max_sigma(-INFINITY, INFINITY), 0.0f);
}

TEST(TransferFunction, FromPointsAndErrors) {
    const auto tf = TransferFunction::from_points({{0.2, {0, 0, 0, 0}}, {0.6, {1, 0, 0, 8}}}, 5);
    EXPECT_DOUBLE_EQ(tf.vmin(), 0.2);
    EXPECT_DOUBLE_EQ(tf.vmax(), 0.6);
    float e[4];
    tf.lookup(0.4f, e);
    EXPECT_NEAR(e[3], 4.0f, 1e-5f);
    EXPECT_THROW(TransferFunction({{{0, 0, 0, 0}}}, 0.0, 1.0), InvalidArgument);
    EXPECT_THROW(TransferFunction(1.0, 0.0), InvalidArgument);
    EXPECT_THROW(TransferFunction({{{0, 0, 0, -1}}, {{0, 0, 0, 0}}}, 0.0, 1.0), InvalidArgument);
    EXPECT_THROW(TransferFunction({{{0, 0, 0, 1.5f}}, {{0, 0, 0, 0}}}, 0.0, 1.0, OpacityUnit::opacity_per_step),
                 InvalidArgument);
    EXPECT_THROW(parse_enum<OpacityUnit>("alpha?"), InvalidArgument);
}

TEST(TransferFunction, LookupWithAnOverflowingIndexScaleStaysInTheTable) {
    // (N - 1) / (vmax - vmin) overflows float here, so the position of v = vmin is 0 * inf = NaN;
    // d2vr_tf_entry must still pick an entry of the table (the last pair, as before it was
    // shared with the GLSL), not convert NaN to an int (found by PropertySweep).
    const TransferFunction tf({{{1, 0, 0, 1}}, {{0, 1, 0, 2}}, {{0, 0, 1, 3}}}, 0.0, 1e-40);
    ASSERT_TRUE(std::isinf(TransferFunction::index_scale(3, 0.0, 1e-40)));
    float out[4] = {-1, -1, -1, -1};
    tf.lookup(0.0f, out);  // reads entries 1 and 2 (out of bounds before the fix: a crash)
    tf.lookup(1.0f, out);
    EXPECT_EQ(out[3], 3.0f);
}

// Class k of tf.point_classes() holds its proxy and follows class k - 1, and every value of `vs`
// (values in its range) looks up what the proxy does: in all four channels, or in the extinction
// of a transparent range. Returns the proxy's look-up.
namespace {
std::array<float, 4> expect_class_looks_up_its_proxy(const TransferFunction& tf, std::size_t k,
                                                     const std::vector<float>& vs, const std::string& what) {
    const ValueClasses& c = tf.point_classes();
    EXPECT_LE(c.lo[k], c.proxy[k]) << what;
    EXPECT_LE(c.proxy[k], c.hi[k]) << what;
    if (k > 0) {
        EXPECT_LT(c.hi[k - 1], c.lo[k]) << what;
    }
    std::array<float, 4> want;
    tf.lookup(c.proxy[k], want.data());
    const int c0 = want[3] == 0.0f ? 3 : 0;
    for (float v : vs) {
        float got[4];
        tf.lookup(v, got);
        for (int ch = c0; ch < 4; ++ch) {
            if (got[ch] != want[ch]) {
                ADD_FAILURE() << what << " class " << k << " v " << v << " channel " << ch << ": " << got[ch]
                              << " vs " << want[ch];
                return want;
            }
        }
    }
    return want;
}
}  // namespace

// point_classes (value_classes.hpp): every value in a class's range looks up what its proxy looks
// up, bit for bit (all four channels, or the extinction of a transparent range), at the ranges'
// ends, just inside them and at random values in them; the ranges are the LUT's runs (here a
// transparent start with varying colour, an interior constant plateau, a constant top and single
// entries that are no runs); a degenerate window has none.
TEST(TransferFunction, PointClassesLookUpTheirProxies) {
    std::vector<std::array<float, 4>> lut(40);
    for (std::size_t k = 0; k < lut.size(); ++k) lut[k] = {float(k) / 40.0f, 0.5f, 0.1f, float(k) * 0.3f};
    for (std::size_t k = 0; k <= 9; ++k) lut[k] = {float(k) / 10.0f, 0.2f, 0.3f, 0.0f};  // transparent
    for (std::size_t k = 15; k <= 20; ++k) lut[k] = {0.7f, 0.6f, 0.5f, 4.0f};             // plateau
    lut[25][3] = 0.0f;                                                                   // one entry: no run
    for (std::size_t k = 33; k < lut.size(); ++k) lut[k] = {1, 1, 1, 9};                  // constant top
    const TransferFunction tf(lut, -0.3, 2.7);
    const ValueClasses& c = tf.point_classes();
    ASSERT_EQ(c.n, 3u);
    const double step = 3.0 / 39.0;  // value between entries
    EXPECT_EQ(c.lo[0], -INFINITY);
    EXPECT_NEAR(c.hi[0], -0.3 + 9 * step, 1e-6);
    EXPECT_NEAR(c.lo[1], -0.3 + 15 * step, 1e-6);
    EXPECT_NEAR(c.hi[1], -0.3 + 20 * step, 1e-6);
    EXPECT_NEAR(c.lo[2], -0.3 + 33 * step, 1e-6);
    EXPECT_EQ(c.hi[2], INFINITY);
    std::mt19937 rng(3);
    for (std::size_t k = 0; k < c.n; ++k) {
        const float a = std::max(c.lo[k], -1.0f), b = std::min(c.hi[k], 4.0f);
        std::vector<float> vs = {c.lo[k], c.hi[k], std::nextafter(c.lo[k], INFINITY), std::nextafter(c.hi[k], -INFINITY)};
        std::uniform_real_distribution<float> U(a, b);
        for (int s = 0; s < 2000; ++s) vs.push_back(U(rng));
        const std::array<float, 4> want = expect_class_looks_up_its_proxy(tf, k, vs, "fixed LUT");
        // Just outside a finite end the function changes (these runs end where the LUT changes).
        if (std::isfinite(c.hi[k])) {
            float out[4];
            tf.lookup(std::nextafter(c.hi[k] + float(step) / 2, INFINITY), out);
            EXPECT_NE(out[3], want[3]) << k;
        }
    }
    // The bench's function: transparent below 0.4, constant white above 0.6.
    const TransferFunction ml = TransferFunction::from_points(
        {{0.0, {0, 0, 0, 0}}, {0.4, {0.8f, 0.3f, 0.1f, 0}}, {0.5, {1.0f, 0.7f, 0.3f, 8}}, {0.6, {1, 1, 1, 20}}, {1.0, {1, 1, 1, 20}}});
    ASSERT_EQ(ml.point_classes().n, 2u);
    EXPECT_NEAR(ml.point_classes().hi[0], 0.4, 1e-6);
    EXPECT_NEAR(ml.point_classes().lo[1], 0.6, 1e-6);
    // A grey ramp has only its first entry (below the window, transparent).
    const TransferFunction ramp(0.0, 1.0, 10.0);
    ASSERT_EQ(ramp.point_classes().n, 1u);
    EXPECT_EQ(ramp.point_classes().hi[0], 0.0f);
    // (N - 1) / (vmax - vmin) overflows: positions can be NaN, no classes.
    EXPECT_EQ(TransferFunction({{{0, 0, 0, 0}}, {{0, 0, 0, 0}}, {{0, 0, 1, 3}}}, 0.0, 1e-40).point_classes().n, 0u);
}

// The same property over random LUTs: runs of random lengths (some transparent, some with varying
// colour under zero extinction), random sizes and value windows, including windows far from 0
// (where a float's spacing is coarse against an entry's width).
TEST(TransferFunction, PointClassesHoldForRandomLuts) {
    std::mt19937 rng(17);
    std::uniform_int_distribution<int> run_len(1, 12), kind(0, 3);
    std::uniform_real_distribution<float> U(0.0f, 1.0f);
    std::size_t classes_seen = 0;
    for (int trial = 0; trial < 60; ++trial) {
        const std::size_t n = 2 + std::size_t(rng() % 200);
        std::vector<std::array<float, 4>> lut;
        while (lut.size() < n) {
            const int k = kind(rng), len = run_len(rng);
            const std::array<float, 4> c{U(rng), U(rng), U(rng), k == 0 ? 0.0f : 10.0f * U(rng)};
            for (int e = 0; e < len && lut.size() < n; ++e) {
                std::array<float, 4> x = c;
                if (k == 1) x[0] = U(rng);  // transparent, colour varying
                if (k == 1) x[3] = 0.0f;
                if (k == 3) x[3] = 10.0f * U(rng);  // no run
                lut.push_back(x);
            }
        }
        const double vmin = trial % 3 == 0 ? 1000.0 + U(rng) : -1.0 + U(rng), vmax = vmin + 0.01 + 3.0 * U(rng);
        const TransferFunction tf(lut, vmin, vmax);
        const ValueClasses& c = tf.point_classes();
        classes_seen += c.n;
        for (std::size_t k = 0; k < c.n; ++k) {
            const double a = std::isfinite(c.lo[k]) ? c.lo[k] : vmin - 1.0, b = std::isfinite(c.hi[k]) ? c.hi[k] : vmax + 1.0;
            std::uniform_real_distribution<double> V(a, b);
            std::vector<float> vs = {c.lo[k], c.hi[k]};
            for (int s = 0; s < 300; ++s) vs.push_back(std::clamp(float(V(rng)), c.lo[k], c.hi[k]));
            expect_class_looks_up_its_proxy(tf, k, vs, "trial " + std::to_string(trial));
        }
    }
    EXPECT_GT(classes_seen, 60u);
}
