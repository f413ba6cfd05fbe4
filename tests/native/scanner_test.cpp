// SPDX-License-Identifier: GPL-3.0-or-later
// The virtual scanner: pixel/ray convention against the view matrices, COR offset, Poisson
// noise statistics, voxel-volume scans, cancellation and option validation.
#include <d2vr/error.hpp>
#include <d2vr/scanner.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <string>
#include <vector>

namespace {

using d2vr::Ellipsoid;
using d2vr::EllipsoidPhantom;
using d2vr::ScanOptions;
constexpr double kPi = std::numbers::pi;

ScanOptions options(std::size_t rows, std::size_t cols) {
    ScanOptions o;
    o.rows = rows;
    o.cols = cols;
    return o;
}

TEST(Scanner, CentredSphereProjectsTheChordInEveryView) {
    const double R = 0.8, rho = 1.25;
    const EllipsoidPhantom sphere({Ellipsoid{{0, 0, 0}, {R, R, R}, 0.0, rho}});
    const auto geom = d2vr::uniform_geometry(8, 9, 32, 1.0, -1.0, 1.0);
    const auto set = d2vr::scan(sphere, geom, options(9, 32));
    ASSERT_EQ(set.views(), 8u);
    ASSERT_EQ(set.rows(), 9u);
    ASSERT_EQ(set.cols(), 32u);
    const double du = 2.0 / 32, dv = 2.0 / 9;
    for (std::size_t i = 0; i < 8; ++i)
        for (std::size_t r = 0; r < 9; ++r)
            for (std::size_t c = 0; c < 32; ++c) {
                // Pixel centre (c + 0.5, r + 0.5): t = (c + 0.5 - 16) du, z = -1 + (r + 0.5) dv.
                const double t = (c + 0.5 - 16.0) * du, z = -1.0 + (r + 0.5) * dv;
                const double q = R * R - t * t - z * z;
                const double expect = q > 0 ? 2.0 * std::sqrt(q) * rho : 0.0;
                // float storage: relative 6e-8 of a value <= 2.
                ASSERT_NEAR(set.view(i)[r * 32 + c], expect, 3e-7) << i << " " << r << " " << c;
            }
}

TEST(Scanner, OffCentreGaussianFollowsTheViewMatrices) {
    // A Gaussian of sigma 1.6 px: the centroid of its samples is its centre to within
    // ~exp(-2 pi^2 sigma^2) ~ 1e-22 px (Poisson summation), so the centroid of each view is
    // where the view matrix maps the blob centre; tolerance 1e-3 px covers float data sums.
    const std::array<double, 3> c{0.3, -0.2, 0.1};
    const d2vr::GaussianPhantom blob({d2vr::Gaussian{c, 0.05, 1.0}}, d2vr::Aabb{{-1, -1, -1}, {1, 1, 1}});
    auto geom = d2vr::uniform_geometry(12, 64, 64, 1.0, -1.0, 1.0, 2.0 * kPi);
    geom.cor_offset_px = 1.75;
    const auto set = d2vr::scan(blob, geom, options(64, 64));
    for (std::size_t i = 0; i < set.views(); ++i) {
        double s = 0, su = 0, sv = 0;
        for (std::size_t r = 0; r < 64; ++r)
            for (std::size_t col = 0; col < 64; ++col) {
                const double p = set.view(i)[r * 64 + col];
                s += p;
                su += p * (col + 0.5);
                sv += p * (r + 0.5);
            }
        const auto& m = set.matrices()[i];
        const double u_mat = m[0] * c[0] + m[1] * c[1] + m[2] * c[2] + m[3];
        const double v_mat = m[4] * c[0] + m[5] * c[1] + m[6] * c[2] + m[7];
        // And the formula of geometry.hpp, in double.
        const double th = geom.angles_rad[i];
        const double u_formula = (c[0] * std::cos(th) + c[1] * std::sin(th)) / (2.0 / 64) + 32.0 + 1.75;
        EXPECT_NEAR(su / s, u_mat, 1e-3) << "view " << i;
        EXPECT_NEAR(su / s, u_formula, 1e-3) << "view " << i;
        EXPECT_NEAR(sv / s, v_mat, 1e-3) << "view " << i;
        EXPECT_NEAR(sv / s, 0.1 / (2.0 / 64) + 32.0, 1e-3) << "view " << i;
    }
}

TEST(Scanner, CorOffsetShiftsTheProjectionByExactlyTheOffset) {
    const auto sl = EllipsoidPhantom::shepp_logan(d2vr::SheppLoganVariant::modified);
    auto geom = d2vr::uniform_geometry(5, 4, 48, 1.2, -0.5, 0.5);
    const auto base = d2vr::scan(sl, geom, options(4, 48));
    geom.cor_offset_px = 3.0;
    const auto shifted = d2vr::scan(sl, geom, options(4, 48));
    // Column c with the offset sees the ray of column c - 3 without it: t is the same double.
    for (std::size_t i = 0; i < 5; ++i)
        for (std::size_t r = 0; r < 4; ++r)
            for (std::size_t col = 3; col < 48; ++col)
                ASSERT_EQ(shifted.view(i)[r * 48 + col], base.view(i)[r * 48 + col - 3]) << i << " " << r << " " << col;
    // And the offset reaches the matrices: u of the axis moves by 3.
    EXPECT_NEAR(shifted.matrices()[0][3] - base.matrices()[0][3], 3.0, 1e-5);
}

TEST(Scanner, PoissonNoiseIsUnbiasedAndReproducible) {
    // p = 1, N0 = 1e4: counts ~ Poisson(lambda = N0/e = 3679). -log(I/N0) has variance
    // ~1/lambda = 2.7e-4 (sd 0.0165) and bias ~ +1/(2 lambda) = 1.4e-4. Over n = 20000 pixels the
    // mean's sd is 1.2e-4: tolerance bias + 5 sd = 7e-4. The variance estimate has relative sd
    // sqrt(2/n) = 1 %: tolerance 10 %.
    const std::size_t n = 20000;
    std::vector<float> p(n, 1.0f);
    d2vr::add_poisson_noise(p, 1e4, 42);
    double mean = 0, sq = 0;
    for (float x : p) mean += x;
    mean /= n;
    for (float x : p) sq += (x - mean) * (x - mean);
    const double var = sq / (n - 1), lambda = 1e4 * std::exp(-1.0);
    EXPECT_NEAR(mean, 1.0, 7e-4);
    EXPECT_NEAR(var, 1.0 / lambda, 0.1 / lambda);
    // Same seed, same noise; another seed, other noise.
    std::vector<float> a(100, 0.5f), b(100, 0.5f), c(100, 0.5f);
    d2vr::add_poisson_noise(a, 1e3, 7);
    d2vr::add_poisson_noise(b, 1e3, 7);
    d2vr::add_poisson_noise(c, 1e3, 8);
    EXPECT_EQ(a, b);
    EXPECT_NE(a, c);
    // Photon-starved pixel: zero counts are floored at half a photon: -log(0.5 / 10) = log 20.
    std::vector<float> starved(10, 60.0f);
    d2vr::add_poisson_noise(starved, 10.0, 1);
    for (float x : starved) EXPECT_NEAR(x, std::log(20.0), 1e-6);
    // photons = 0 is noiseless; negative is an error.
    std::vector<float> same(3, 0.7f);
    d2vr::add_poisson_noise(same, 0.0, 1);
    EXPECT_EQ(same, std::vector<float>(3, 0.7f));
    EXPECT_THROW(d2vr::add_poisson_noise(same, -1.0, 1), d2vr::InvalidArgument);
}

TEST(Scanner, NoisyScanIsSeededAndCloseToTheNoiselessOne) {
    const d2vr::GaussianPhantom blob({d2vr::Gaussian{{0, 0, 0}, 0.4, 1.0}}, d2vr::Aabb{{-1, -1, -1}, {1, 1, 1}});
    const auto geom = d2vr::uniform_geometry(4, 8, 16, 1.0, -1.0, 1.0);
    auto opt = options(8, 16);
    const auto clean = d2vr::scan(blob, geom, opt);
    opt.noise_photons = 1e6;
    opt.seed = 99;
    const auto n1 = d2vr::scan(blob, geom, opt);
    const auto n2 = d2vr::scan(blob, geom, opt);
    EXPECT_EQ(n1.data(), n2.data());
    EXPECT_NE(n1.data(), clean.data());
    // Per pixel sd = 1/sqrt(N0 e^-p) <= 1/sqrt(1e6 e^-1.01) = 1.7e-3 (p <= sqrt(2 pi) 0.4 = 1.003):
    // 6 sd = 0.01 bounds every one of the 512 pixels (P(|z| > 6) * 512 ~ 1e-6).
    for (std::size_t k = 0; k < clean.data().size(); ++k) ASSERT_NEAR(n1.data()[k], clean.data()[k], 0.01) << k;
}

TEST(Scanner, VolumeScanOfAConstantBlockGivesItsChordLengths) {
    // 16^3 voxels of h = 0.125 over [-1, 1]^3; voxels 4..11 on every axis hold 1, the rest 0.
    // Pixel centres are put on voxel centres (du = dv = h, 16 x 16 detector), so along a ray of
    // view 0 (direction +y) or view 90 degrees (direction -x) the trilinear field is 1 on the 8
    // block voxel centres and ramps linearly to 0 at the neighbouring centres: the integral is
    // 7 h + 2 (h / 2) = 8 h = 1 inside the block's shadow, 0 outside. The trapezoid rule with
    // step h/4 is exact on linear pieces; each of the 4 kinks (slope jump 1/h) costs at most
    // step^2 / (8 h) = h / 128, so the tolerance is 4 h / 128 = 0.004.
    const std::size_t n = 16;
    std::vector<float> data(n * n * n, 0.0f);
    for (std::size_t z = 4; z < 12; ++z)
        for (std::size_t y = 4; y < 12; ++y)
            for (std::size_t x = 4; x < 12; ++x) data[(z * n + y) * n + x] = 1.0f;
    const d2vr::GridField grid(data, {n, n, n}, d2vr::Aabb{{-1, -1, -1}, {1, 1, 1}});
    d2vr::ParallelGeometry geom;
    geom.angles_rad = {0.0, kPi / 2};
    geom.du_mm = geom.dv_mm = 0.125;
    auto opt = options(16, 16);
    opt.voxel_step = 0.25;
    const auto set = d2vr::scan(grid, geom, opt);
    for (std::size_t i = 0; i < 2; ++i)
        for (std::size_t r = 0; r < 16; ++r)
            for (std::size_t c = 0; c < 16; ++c) {
                const bool in = r >= 4 && r < 12 && c >= 4 && c < 12;
                ASSERT_NEAR(set.view(i)[r * 16 + c], in ? 1.0 : 0.0, 0.004) << i << " " << r << " " << c;
            }

    // A grid of ones seen obliquely: the trapezoid rule is exact on a constant, so each pixel is
    // the chord of the square [-1, 1]^2 at distance t from the axis (tolerance: float storage
    // and the 1e-9 inset of the clipping).
    const d2vr::GridField ones(std::vector<float>(n * n * n, 1.0f), {n, n, n}, d2vr::Aabb{{-1, -1, -1}, {1, 1, 1}});
    d2vr::ParallelGeometry tilted;
    tilted.angles_rad = {kPi / 6};
    tilted.du_mm = 0.1;
    tilted.dv_mm = 0.25;
    const auto chords = d2vr::scan(ones, tilted, options(4, 24));
    const double th = kPi / 6, cth = std::cos(th), sth = std::sin(th);
    for (std::size_t c = 0; c < 24; ++c) {
        const double t = (c + 0.5 - 12.0) * 0.1;
        // Line t (cos, sin) + s (-sin, cos): clip |x| <= 1, |y| <= 1.
        double s0 = -1e9, s1 = 1e9;
        const double ox = t * cth, oy = t * sth;
        const double ax = (-1 - ox) / -sth, bx = (1 - ox) / -sth;
        s0 = std::max(s0, std::min(ax, bx));
        s1 = std::min(s1, std::max(ax, bx));
        const double ay = (-1 - oy) / cth, by = (1 - oy) / cth;
        s0 = std::max(s0, std::min(ay, by));
        s1 = std::min(s1, std::max(ay, by));
        const double expect = s1 > s0 ? s1 - s0 : 0.0;
        for (std::size_t r = 0; r < 4; ++r) ASSERT_NEAR(chords.view(0)[r * 24 + c], expect, 1e-6) << c;
    }
}

TEST(Scanner, ProgressCanCancel) {
    const auto sl = EllipsoidPhantom::shepp_logan();
    const auto geom = d2vr::uniform_geometry(16, 16, 16, 1.0, -1.0, 1.0);
    double last = -1.0;
    int calls = 0;
    d2vr::scan(sl, geom, options(16, 16), [&](double f) {
        ++calls;
        last = std::max(last, f);
        return true;
    });
    EXPECT_GT(calls, 2);
    EXPECT_EQ(last, 1.0);
    int seen = 0;
    EXPECT_THROW(d2vr::scan(sl, geom, options(16, 16), [&](double) { return ++seen < 3; }), d2vr::Cancelled);
    const d2vr::GridField ones(std::vector<float>(8, 1.0f), {2, 2, 2}, d2vr::Aabb{{-1, -1, -1}, {1, 1, 1}});
    EXPECT_THROW(d2vr::scan(ones, geom, options(16, 16), [](double) { return false; }), d2vr::Cancelled);
}

TEST(Scanner, InvalidOptionsNameTheField) {
    const auto sl = EllipsoidPhantom::shepp_logan();
    const auto geom = d2vr::uniform_geometry(2, 4, 4, 1.0, -1.0, 1.0);
    auto expect_message = [&](ScanOptions o, const std::string& field) {
        try {
            d2vr::scan(sl, geom, o);
            ADD_FAILURE() << "no throw for " << field;
        } catch (const d2vr::InvalidArgument& e) {
            EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
        }
    };
    ScanOptions o = options(4, 4);
    o.rows = 0;
    expect_message(o, "options.rows");
    o = options(4, 4);
    o.cols = 0;
    expect_message(o, "options.cols");
    o = options(4, 4);
    o.noise_photons = -1;
    expect_message(o, "options.noise_photons");
    o.noise_photons = NAN;
    expect_message(o, "options.noise_photons");
    o = options(4, 4);
    o.voxel_step = 0;
    expect_message(o, "options.voxel_step");
    auto bad = geom;
    bad.angles_rad.clear();
    EXPECT_THROW(d2vr::scan(sl, bad, options(4, 4)), d2vr::GeometryError);
    bad = geom;
    bad.du_mm = -1;
    EXPECT_THROW(d2vr::scan(sl, bad, options(4, 4)), d2vr::GeometryError);
}

TEST(Scanner, UniformGeometryCoversTheRequestedRegion) {
    const auto g = d2vr::uniform_geometry(90, 10, 40, 2.0, -1.0, 3.0);
    ASSERT_EQ(g.angles_rad.size(), 90u);
    EXPECT_NEAR(g.angles_rad[1], kPi / 90, 1e-15);
    EXPECT_NEAR(g.du_mm, 0.1, 1e-15);
    EXPECT_NEAR(g.dv_mm, 0.4, 1e-15);
    const d2vr::ProjectionSet set(std::vector<float>(90 * 10 * 40, 0.0f), 90, 10, 40, g);
    EXPECT_NEAR(set.covered_radius_mm(), 2.0, 1e-12);
    EXPECT_NEAR(set.covered_z_mm()[0], -1.0, 1e-12);
    EXPECT_NEAR(set.covered_z_mm()[1], 3.0, 1e-12);
    // A range starting at z = 0 must not fall back to the "0 = detector centre" default.
    const auto g0 = d2vr::uniform_geometry(4, 10, 40, 2.0, 0.0, 3.0);
    const d2vr::ProjectionSet set0(std::vector<float>(4 * 10 * 40, 0.0f), 4, 10, 40, g0);
    EXPECT_NEAR(set0.covered_z_mm()[0], 0.0, 1e-12);
    EXPECT_NEAR(set0.covered_z_mm()[1], 3.0, 1e-12);
    EXPECT_THROW(d2vr::uniform_geometry(0, 10, 40, 2.0, 0.0, 3.0), d2vr::InvalidArgument);
    EXPECT_THROW(d2vr::uniform_geometry(4, 10, 40, 2.0, 3.0, 3.0), d2vr::InvalidArgument);
}

}  // namespace
