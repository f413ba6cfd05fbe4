// SPDX-License-Identifier: GPL-3.0-or-later
// The AVX2 window look-up loop (native/src/window_lookup.hpp) against the vectorised loop it
// replaces (accumulate_chunk_shared_rows<linear, float>), on synthetic tables: the same values up
// to float rounding of the sum, the same misses, and a point's value independent of which branch
// (window or gather) its neighbours send it down; and in_z_order, which sorts every sampler chunk
// by z, hands each result back to its own point.
#include "projection_sampler.hpp"

#include <d2vr/projection_field.hpp>

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

namespace {

using namespace d2vr;
using namespace d2vr::sampler;

// A parallel-beam field's flattened tables, filled with random values: cols x rows detector,
// aprons as ProjectionField lays them out (4 columns, kApronV rows), K views over 180 degrees.
struct Tables {
    std::size_t cols = 48, rows = 40, apron_u = 4, apron_v = 3, views = 37;  // 37: not a multiple of 8 or 32
    std::vector<float> q;
    std::vector<ViewMatrix> mats;
    std::vector<float> weights;
    Geometry1 g{};

    explicit Tables(std::size_t views_ = 37) : views(views_) {
        const std::size_t pitch = cols + 2 * apron_u, rows_padded = rows + 2 * apron_v;
        q.resize(views * rows_padded * pitch);
        std::mt19937 rng(7);
        std::uniform_real_distribution<float> U(-1.0f, 1.0f);
        for (float& x : q) x = U(rng);
        // u = s (x cos + y sin) + cols / 2, v = s z + rows / 2 for a unit cube of size s = cols / 2.
        const float s = float(cols) / 2.0f;
        for (std::size_t i = 0; i < views; ++i) {
            const float th = float(M_PI) * float(i) / float(views);
            mats.push_back({s * std::cos(th), s * std::sin(th), 0.0f, float(cols) / 2.0f, 0.0f, 0.0f, s,
                            float(rows) / 2.0f, 0.0f, 0.0f, 0.0f, 1.0f});
            weights.push_back(float(M_PI) / float(views));
        }
        g.q = q.data();
        g.pitch = pitch;
        g.rows_padded = rows_padded;
        g.view_stride = rows_padded * pitch;
        g.apron_u = float(apron_u);
        g.apron_v = float(apron_v);
        g.cols = float(cols);
        g.rows = float(rows);
        g.max_base_u = int(pitch) - 2;
        g.max_base_v = int(rows_padded) - 2;
    }
    // sum_i w_i max|Q_i| (|Q| <= 1): a bound on every partial sum.
    double magnitude() const { return double(views) * weights[0]; }
};

// Points along rays, as a wavefront round lists them: a few rays' runs of consecutive samples,
// and a share of points scattered over the volume (which no window covers).
std::vector<float> round_points(std::size_t n, unsigned seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> U(-0.95f, 0.95f);
    std::vector<float> p;
    while (p.size() < 3 * n) {
        const float x = U(rng) * 0.7f, y = U(rng) * 0.7f, z = U(rng) * 0.9f, a = U(rng) * 3.0f;
        const float dx = 0.01f * std::cos(a), dy = 0.01f * std::sin(a), dz = 0.004f * U(rng);
        for (int k = 0; k < 11 && p.size() < 3 * n; ++k) p.insert(p.end(), {x + k * dx, y + k * dy, z + k * dz});
        if (p.size() < 3 * n) p.insert(p.end(), {U(rng), U(rng), U(rng)});
    }
    return p;
}

TEST(WindowLookup, AgreesWithTheVectorisedLoopPointForPoint) {
#if !defined(D2VR_WINDOW_LOOKUP)
    GTEST_SKIP() << "built without AVX2 and FMA";
#else
    const Tables t;
    for (std::size_t n : {std::size_t(1), std::size_t(7), std::size_t(64), std::size_t(101), kChunk}) {
        const std::vector<float> p = round_points(n, unsigned(n));
        std::vector<float> ref(n), got(n);
        accumulate_chunk_shared_rows<Interpolation::linear, float>(t.g, t.mats, t.weights, p.data(), n, ref.data());
        WindowCounts c;
        window_values(t.g, t.mats, t.weights, p.data(), n, got.data(), &c);
        // Both sum the same products in the same view order; they may differ only in how the
        // compiler contracted products into FMAs: per view, up to 8 roundings of w |Q| in the
        // term (w |Q| <= w, |Q| <= 1) and one of the float partial sum (<= sum_i w_i).
        const double tol = double(t.views) * 0x1p-24 * (8.0 * t.weights[0] + t.magnitude());
        for (std::size_t k = 0; k < n; ++k) {
            ASSERT_EQ(std::isnan(ref[k]), std::isnan(got[k])) << "point " << k << " of " << n;
            if (!std::isnan(ref[k])) {
                EXPECT_NEAR(got[k], ref[k], tol) << "point " << k << " of " << n;
            }
        }
        EXPECT_EQ(c.windowed + c.gathered, ((n + 7) / 8) * 8 * t.views);
    }
#endif
}

TEST(WindowLookup, PointsOffTheDetectorAreMisses) {
#if !defined(D2VR_WINDOW_LOOKUP)
    GTEST_SKIP() << "built without AVX2 and FMA";
#else
    const Tables t;
    // In the cube's corner (outside the detector's reach for diagonal views), above the
    // detector's top row, and inside.
    const std::vector<float> p = {0.99f, 0.99f, 0.0f, 0.0f, 0.0f, 1.2f, 0.1f, -0.2f, 0.3f};
    std::vector<float> got(3);
    window_values(t.g, t.mats, t.weights, p.data(), 3, got.data());
    EXPECT_TRUE(std::isnan(got[0]));
    EXPECT_TRUE(std::isnan(got[1]));
    EXPECT_FALSE(std::isnan(got[2]));
#endif
}

TEST(WindowLookup, AValueDoesNotDependOnItsNeighbours) {
#if !defined(D2VR_WINDOW_LOOKUP)
    GTEST_SKIP() << "built without AVX2 and FMA";
#else
    const Tables t;
    const std::size_t n = kChunk;
    const std::vector<float> p = round_points(n, 11);
    std::vector<float> together(n);
    WindowCounts c;
    window_values(t.g, t.mats, t.weights, p.data(), n, together.data(), &c);
    // The round must have sent look-ups down every branch, or this test would show nothing.
    ASSERT_GT(c.windowed - c.two_rows, 0u);
    ASSERT_GT(c.two_rows, 0u);
    ASSERT_GT(c.gathered, 0u);
    WindowCounts alone_counts;
    for (std::size_t k = 0; k < n; ++k) {
        float alone = 0.0f;  // alone, its padding lanes repeat it: every look-up is a window
        window_values(t.g, t.mats, t.weights, p.data() + 3 * k, 1, &alone, &alone_counts);
        if (std::isnan(together[k])) {
            EXPECT_TRUE(std::isnan(alone)) << k;
        } else {
            EXPECT_EQ(std::memcmp(&alone, &together[k], sizeof alone), 0) << k << ": " << alone << " vs " << together[k];
        }
    }
    EXPECT_GT(alone_counts.windowed, alone_counts.gathered);
#endif
}

// window_values_sided (view stages): with rest bounds that hold each point's sum over the views
// after each stage (its exact tail, widened by random slack), every point gets its value bit for
// bit, or +inf / -inf where it is at or above / below the threshold (or a transfer function's
// class proxy where its value lies in that class's range), or NaN where a view misses it; a bound that decides nothing changes nothing, and decided points sum fewer views.
TEST(WindowLookup, SidedValuesAreTheValuesOrTheirSides) {
#if !defined(D2VR_WINDOW_LOOKUP)
    GTEST_SKIP() << "built without AVX2 and FMA";
#else
    const Tables t(100);  // three 32-view blocks and a partial one: stages after 32 and 64 views
    const std::vector<std::size_t> ends = {32, 64};
    const std::size_t T = ends.size();
    for (unsigned seed : {1u, 2u, 3u}) {
        const std::size_t n = kChunk;
        std::vector<float> p = round_points(n, 20 + seed);
        p[3 * 4] = 0.99f, p[3 * 4 + 1] = 0.99f;  // off the detector for some views: NaN
        p[3 * 5] = 0.99f, p[3 * 5 + 1] = -0.99f;  // the same, but only for views after the first stage
        std::vector<float> full(n);
        window_values(t.g, t.mats, t.weights, p.data(), n, full.data());
        // Each point's exact tails: the full double sum less the sum over the first ends[j] views.
        WindowLanes all, head[2];
        all.load(t.g, AffineView<float>(t.mats[0]), p.data(), nullptr, n, nullptr, nullptr);
        window_views(t.g, t.mats, t.weights, 0, t.views, all, nullptr);
        for (std::size_t j = 0; j < T; ++j) {
            head[j].load(t.g, AffineView<float>(t.mats[0]), p.data(), nullptr, n, nullptr, nullptr);
            window_views(t.g, t.mats, t.weights, 0, ends[j], head[j], nullptr);
        }
        std::mt19937 rng(seed);
        std::uniform_real_distribution<double> slack(0.0, 0.3 * t.magnitude());
        std::vector<float> rest(2 * T * n);
        for (std::size_t k = 0; k < n; ++k)
            for (std::size_t j = 0; j < T; ++j) {
                const double tail = all.total[k] - head[j].total[k];
                rest[2 * (T * k + j)] = std::nextafter(float(tail - slack(rng)), -1e30f);
                rest[2 * (T * k + j) + 1] = std::nextafter(float(tail + slack(rng)), 1e30f);
            }
        // Thresholds: the median value, and a point's own value (a tie counts as at or above).
        std::vector<float> finite;
        for (float v : full)
            if (!std::isnan(v)) finite.push_back(v);
        std::sort(finite.begin(), finite.end());
        for (float thr : {finite[finite.size() / 2], finite[finite.size() / 3], finite.front() - 1.0f}) {
            std::vector<float> got(n);
            const std::size_t terms = window_values_sided(t.g, t.mats, t.weights, p.data(), n, rest.data(), ends,
                                                          ValueClasses::sides(thr), got.data());
            std::size_t decided = 0;
            for (std::size_t k = 0; k < n; ++k) {
                if (std::isnan(full[k])) {
                    EXPECT_TRUE(std::isnan(got[k])) << k;
                } else if (got[k] == std::numeric_limits<float>::infinity()) {
                    EXPECT_GE(full[k], thr) << k;
                    ++decided;
                } else if (got[k] == -std::numeric_limits<float>::infinity()) {
                    EXPECT_LT(full[k], thr) << k;
                    ++decided;
                } else {
                    EXPECT_EQ(std::memcmp(&got[k], &full[k], sizeof(float)), 0) << k << ": " << got[k] << " vs " << full[k];
                }
            }
            EXPECT_GT(decided, 0u) << thr;
            EXPECT_LT(terms, n * t.views) << thr;
        }
        // Classes of a transfer function (value_classes.hpp): ranges at the ends and inside; a
        // point decided gets its class's proxy, and its value lies in that class's range. (Sums
        // of 100 random texels spread far less than the slack above: narrower bounds here.)
        std::uniform_real_distribution<double> narrow(0.0, 1e-3 * t.magnitude());
        for (std::size_t k = 0; k < n; ++k)
            for (std::size_t j = 0; j < T; ++j) {
                const double tail = all.total[k] - head[j].total[k];
                rest[2 * (T * k + j)] = std::nextafter(float(tail - narrow(rng)), -1e30f);
                rest[2 * (T * k + j) + 1] = std::nextafter(float(tail + narrow(rng)), 1e30f);
            }
        ValueClasses classes;
        const std::size_t m = finite.size();
        const float q[4] = {finite[m * 15 / 100], finite[m / 4], finite[m * 3 / 4], finite[m * 85 / 100]};
        classes.n = 3;
        classes.lo = {-1e30f, q[1], q[3]}, classes.hi = {q[0], q[2], 1e30f}, classes.proxy = {-7.0f, 77.0f, 777.0f};
        {
            std::vector<float> got(n);
            window_values_sided(t.g, t.mats, t.weights, p.data(), n, rest.data(), ends, classes, got.data());
            std::size_t decided[3] = {0, 0, 0};
            for (std::size_t k = 0; k < n; ++k) {
                if (std::isnan(full[k])) {
                    EXPECT_TRUE(std::isnan(got[k])) << k;
                    continue;
                }
                bool proxy = false;
                for (std::size_t c = 0; c < classes.n; ++c)
                    if (got[k] == classes.proxy[c]) {
                        EXPECT_LE(classes.lo[c], full[k]) << k;
                        EXPECT_LE(full[k], classes.hi[c]) << k;
                        ++decided[c], proxy = true;
                    }
                if (!proxy) {
                    EXPECT_EQ(std::memcmp(&got[k], &full[k], sizeof(float)), 0) << k;
                }
            }
            for (std::size_t c = 0; c < classes.n; ++c) EXPECT_GT(decided[c], 0u) << "class " << c;
        }
        // Bounds that decide nothing: every value, bit for bit.
        std::vector<float> wide(2 * T * n);
        for (std::size_t x = 0; x < wide.size(); ++x) wide[x] = x % 2 ? 1e30f : -1e30f;
        std::vector<float> got(n);
        window_values_sided(t.g, t.mats, t.weights, p.data(), n, wide.data(), ends,
                            ValueClasses::sides(finite[finite.size() / 2]), got.data());
        EXPECT_EQ(std::memcmp(got.data(), full.data(), sizeof(float) * n), 0);
    }
#endif
}

TEST(InZOrder, TheKernelSeesPointsByZAndEachResultReturnsToItsPoint) {
    std::vector<float> p = round_points(kChunk, 3);
    p[3 * 5 + 2] = std::numeric_limits<float>::quiet_NaN();  // a NaN z sorts last, still returned
    p[3 * 9 + 2] = -0.0f;
    p[3 * 10 + 2] = 0.0f;
    std::vector<float> out(3 * kChunk, -1.0f);
    bool sorted = true;
    in_z_order<3>(p.data(), kChunk, out.data(), [&](const float* sp, std::size_t m, float* so) {
        for (std::size_t k = 0; k < m; ++k) {
            if (k > 0 && sp[3 * k + 2] < sp[3 * k - 1]) sorted = false;
            for (int a = 0; a < 3; ++a) so[3 * k + a] = sp[3 * k + a];
        }
        EXPECT_TRUE(std::isnan(sp[3 * (m - 1) + 2]));
    });
    EXPECT_TRUE(sorted);
    EXPECT_EQ(std::memcmp(out.data(), p.data(), sizeof(float) * p.size()), 0);
}

}  // namespace
