// SPDX-License-Identifier: GPL-3.0-or-later
// Analytic phantoms: values, gradients and line integrals against hand values, closed forms,
// finite differences and independent quadrature; and the Gauss-Kronrod integrator itself.
#include <d2vr/error.hpp>
#include <d2vr/phantom.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>
#include <vector>

namespace {

using d2vr::Ellipsoid;
using d2vr::EllipsoidPhantom;
using d2vr::Gaussian;
using d2vr::GaussianPhantom;
using d2vr::MarschnerLobb;
using Vec3 = std::array<double, 3>;
constexpr double kPi = std::numbers::pi;

Vec3 normalized(Vec3 v) {
    const double n = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    return {v[0] / n, v[1] / n, v[2] / n};
}

/// Midpoint-rule integral of f.value_at along o + s d (d unit), s in [-half, half], step h.
double midpoint_line(const d2vr::AnalyticField& f, const Vec3& o, const Vec3& d, double half, double h) {
    const auto n = static_cast<std::size_t>(std::ceil(2.0 * half / h));
    const double step = 2.0 * half / static_cast<double>(n);
    double sum = 0.0;
    for (std::size_t k = 0; k < n; ++k) {
        const double s = -half + (static_cast<double>(k) + 0.5) * step;
        sum += f.value_at({o[0] + s * d[0], o[1] + s * d[1], o[2] + s * d[2]});
    }
    return sum * step;
}

// ---------------------------------------------------------------- IntegrateAdaptive

TEST(IntegrateAdaptive, MonomialsUpToDegree22AreExact) {
    // K15 is exact for degree <= 22 (3n + 1, n = 7) and G7 for degree <= 13, so x^k integrates to
    // 1/(k+1) up to rounding (a few ulps); one wrong node or weight digit breaks this.
    for (int k = 0; k <= 22; ++k) {
        const double got = d2vr::integrate_adaptive([k](double x) { return std::pow(x, k); }, 0.0, 1.0, 1e-12);
        EXPECT_NEAR(got, 1.0 / (k + 1), 4e-16) << "k = " << k;
    }
}

TEST(IntegrateAdaptive, SmoothIntegrandsReachTheTolerance) {
    EXPECT_NEAR(d2vr::integrate_adaptive([](double x) { return std::sin(x); }, 0.0, kPi, 1e-12), 2.0, 2e-12);
    EXPECT_NEAR(d2vr::integrate_adaptive([](double x) { return std::exp(x); }, 0.0, 1.0, 1e-12), std::exp(1.0) - 1.0,
                2e-12);
}

TEST(IntegrateAdaptive, PeakedIntegrandNeedsAndGetsSubdivision) {
    // 1/(e^2 + x^2) on [-1, 1]: peak of height 1e4 and width 1e-2; exact 2 atan(1/e)/e.
    const double e = 1e-2;
    const double exact = 2.0 * std::atan(1.0 / e) / e;
    int calls = 0;
    const double got = d2vr::integrate_adaptive(
        [&](double x) {
            ++calls;
            return 1.0 / (e * e + x * x);
        },
        -1.0, 1.0, 1e-10);
    EXPECT_NEAR(got, exact, 1e-10 * exact);
    EXPECT_GT(calls, 15);  // a single panel cannot resolve the peak
}

TEST(IntegrateAdaptive, EmptyAndReversedIntervals) {
    EXPECT_EQ(d2vr::integrate_adaptive([](double) { return 1.0; }, 0.3, 0.3), 0.0);
    EXPECT_NEAR(d2vr::integrate_adaptive([](double x) { return x; }, 1.0, 0.0), -0.5, 1e-15);
}

TEST(IntegrateAdaptive, RejectsBadArguments) {
    auto g = [](double x) { return x; };
    EXPECT_THROW(d2vr::integrate_adaptive(g, 0.0, 1.0, 0.0), d2vr::InvalidArgument);
    EXPECT_THROW(d2vr::integrate_adaptive(g, 0.0, INFINITY), d2vr::InvalidArgument);
    EXPECT_THROW(d2vr::integrate_adaptive(g, 0.0, 1.0, 1e-9, -1), d2vr::InvalidArgument);
}

// ---------------------------------------------------------------- MarschnerLobb

TEST(MarschnerLobb, HandComputedValues) {
    const MarschnerLobb ml;  // f_M = 6, alpha = 0.25
    // Origin: r = 0 -> cos(2 pi 6 cos 0) = cos(12 pi) = 1; z = 0 -> sin 0 = 0:
    // (1 - 0 + 0.25 (1 + 1)) / (2 * 1.25) = 1.5 / 2.5 = 0.6.
    EXPECT_NEAR(ml.value_at({0, 0, 0}), 0.6, 1e-15);
    // Top (z = 1): sin(pi/2) = 1 -> (0 + 0.5) / 2.5 = 0.2.
    EXPECT_NEAR(ml.value_at({0, 0, 1}), 0.2, 1e-15);
    // r = 1/3: cos(pi/6) = sqrt(3)/2, rho_r = cos(6 pi sqrt 3); z = -1/3: sin(-pi/6) = -1/2.
    const double rho_r = std::cos(6.0 * kPi * std::sqrt(3.0));
    EXPECT_NEAR(ml.value_at({0, 1.0 / 3.0, -1.0 / 3.0}), (1.5 + 0.25 * (1 + rho_r)) / 2.5, 1e-14);
    // Outside the support.
    EXPECT_EQ(ml.value_at({0.8, 0.7, 0}), 0.0);
    EXPECT_EQ(ml.value_at({0, 0, 1.01}), 0.0);
    // scale_mm stretches the unit cylinder.
    const MarschnerLobb big(6.0, 0.25, 10.0);
    EXPECT_NEAR(big.value_at({0, 0, 10}), 0.2, 1e-15);
    EXPECT_NEAR(big.value_at({0, 10.0 / 3.0, -10.0 / 3.0}), (1.5 + 0.25 * (1 + rho_r)) / 2.5, 1e-14);
    EXPECT_EQ(big.bounds().hi[2], 10.0);
}

TEST(MarschnerLobb, ValuesStayInUnitIntervalAndBatchMatches) {
    const MarschnerLobb ml;
    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> u(-1.2, 1.2);
    const std::size_t n = 5000;  // above the serial batch size, so TBB runs
    std::vector<float> pts(3 * n), vals(n);
    for (std::size_t i = 0; i < n; ++i)
        for (int k = 0; k < 3; ++k) pts[3 * i + k] = static_cast<float>(u(rng));
    ml.values(pts.data(), n, vals.data());
    for (std::size_t i = 0; i < n; ++i) {
        const double v = ml.value_at({pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]});
        ASSERT_GE(v, 0.0);
        ASSERT_LE(v, 1.0);
        ASSERT_NEAR(vals[i], v, 1e-7);  // float rounding of a value <= 1
    }
}

TEST(MarschnerLobb, GradientMatchesCentralDifferences) {
    // Central differences with step h have truncation error h^2/6 |f'''|. The radial term
    // alpha/(2(1+alpha)) cos(phi(r)), phi = 2 pi f cos(pi r/2), has |phi'| <= pi^2 f ~ 59, so
    // |f'''| <~ 0.1 * 59^3 * 1.5 ~ 3e4; with h = 1e-5: 1e-10/6 * 3e4 = 5e-7. Rounding adds
    // eps/h ~ 1e-11. Tolerance 1e-6 (gradients are up to ~6).
    for (double scale : {1.0, 10.0}) {
        const MarschnerLobb ml(6.0, 0.25, scale);
        std::mt19937_64 rng(11);
        std::uniform_real_distribution<double> ang(0.0, 2.0 * kPi), rad(0.0, 0.95), zz(-0.95, 0.95);
        const double h = 1e-5 * scale;
        for (int i = 0; i < 200; ++i) {
            const double r = i < 3 ? 1e-9 * i : rad(rng), a = ang(rng);
            const Vec3 p{scale * r * std::cos(a), scale * r * std::sin(a), scale * zz(rng)};
            const Vec3 g = ml.gradient_at(p);
            for (int k = 0; k < 3; ++k) {
                Vec3 lo = p, hi = p;
                lo[k] -= h;
                hi[k] += h;
                const double fd = (ml.value_at(hi) - ml.value_at(lo)) / (2.0 * h);
                ASSERT_NEAR(g[k], fd, 1e-6 / scale) << "scale " << scale << " point " << i << " axis " << k;
            }
        }
        const Vec3 g0 = ml.gradient_at({0, 0, 0});
        EXPECT_EQ(g0[0], 0.0);
        EXPECT_EQ(g0[1], 0.0);
    }
}

TEST(MarschnerLobb, LineIntegralMatchesClosedFormsWithoutRadialOscillation) {
    // With rho_r constant (alpha = 0, or f_M = 0 where rho_r = 1) the integrand depends on z only.
    // Horizontal line at height z0, distance b from the axis: value(z0) * chord 2 sqrt(1 - b^2).
    const MarschnerLobb flat(6.0, 0.0, 1.0);
    const double z0 = 0.4, b = 0.3;
    const double expect_h = (1.0 - std::sin(kPi * z0 / 2.0)) / 2.0 * 2.0 * std::sqrt(1.0 - b * b);
    EXPECT_NEAR(flat.line_integral({b, -5.0, z0}, {0, 2.0, 0}), expect_h, 1e-12 * expect_h);
    // The same in mm: the integral scales with scale_mm.
    const MarschnerLobb flat_mm(6.0, 0.0, 25.0);
    EXPECT_NEAR(flat_mm.line_integral({25 * b, 0.0, 25 * z0}, {0, -1, 0}), 25 * expect_h, 1e-12 * 25 * expect_h);

    // Oblique line through (0, 0, 0.3) in the xz plane at elevation beta, exiting through the
    // wall (|s| <= 1/cos beta): with f_M = 0, alpha = 0.25, the integrand is
    // (1 + 2a - sin(pi z/2)) / (2(1 + a)), z = 0.3 + s sin beta, whose integral is
    // [(1 + 2a) L + 2 (cos(pi z1/2) - cos(pi z0/2)) / (pi sin beta)] / (2(1 + a)).
    const MarschnerLobb no_ripple(0.0, 0.25, 1.0);
    const double beta = 0.2, a = 0.25;
    const double half = 1.0 / std::cos(beta);
    const double za = 0.3 - half * std::sin(beta), zb = 0.3 + half * std::sin(beta);
    const double expect_o =
        ((1 + 2 * a) * 2 * half + 2 * (std::cos(kPi * zb / 2) - std::cos(kPi * za / 2)) / (kPi * std::sin(beta))) /
        (2 * (1 + a));
    EXPECT_NEAR(no_ripple.line_integral({0, 0, 0.3}, {std::cos(beta), 0, std::sin(beta)}), expect_o, 1e-10 * expect_o);

    // Vertical line at radius r0 (full ripple): the sine integrates to 0 over z in [-1, 1], so
    // the integral is (2 + 2 a (1 + rho_r(r0))) / (2 (1 + a)).
    const MarschnerLobb ml;
    const double r0 = 0.37, rho_r = std::cos(2 * kPi * 6 * std::cos(kPi * r0 / 2));
    const double expect_v = (2 + 2 * a * (1 + rho_r)) / (2 * (1 + a));
    EXPECT_NEAR(ml.line_integral({0, r0, 7.0}, {0, 0, -3.0}), expect_v, 1e-10 * expect_v);
    // Nearly horizontal lines take the closed-form z-part's small-slope branch: continuous.
    const double h0 = ml.line_integral({0.2, -3, 0.5}, {0, 1, 0});
    EXPECT_NEAR(ml.line_integral({0.2, -3, 0.5}, {0, 1, 1e-12}), h0, 1e-9 * h0);
    EXPECT_NEAR(ml.line_integral({0.2, -3, 0.5}, {0, 1, 1e-6}), h0, 1e-5 * h0);
    // Lines that miss the support.
    EXPECT_EQ(ml.line_integral({0, 1.1, 0}, {0, 0, 1}), 0.0);
    EXPECT_EQ(ml.line_integral({0, 0, 1.2}, {1, 0, 0}), 0.0);
    EXPECT_EQ(ml.line_integral({1.2, 0, 0}, {0, 1, 0}), 0.0);
    EXPECT_THROW(ml.line_integral({0, 0, 0}, {0, 0, 0}), d2vr::InvalidArgument);
}

TEST(MarschnerLobb, LineIntegralIsAccurateToOneInAMillion) {
    // The contract: quadrature line integrals are accurate to 1e-6 relative. Reference: composite
    // Simpson with N = 2e5 panels over the analytically clipped chord; its error is
    // L^5 max|f''''| / (180 N^4) <= 3^5 * 1.2e6 / (180 * 1.6e21) ~ 1e-15 (f'''' <~ 0.1 (pi^2 f)^4),
    // so the comparison measures the adaptive result alone.
    const MarschnerLobb ml;
    std::mt19937_64 rng(3);
    std::uniform_real_distribution<double> u(-0.9, 0.9), ang(0.0, 2.0 * kPi), el(-0.6, 0.6);
    for (int i = 0; i < 8; ++i) {
        const Vec3 o{u(rng), u(rng), u(rng)};
        const double phi = ang(rng), theta = el(rng);
        const Vec3 d{std::cos(theta) * std::cos(phi), std::cos(theta) * std::sin(phi), std::sin(theta)};
        // Clip to r <= 1 and |z| <= 1.
        const double A = d[0] * d[0] + d[1] * d[1], B = o[0] * d[0] + o[1] * d[1],
                     C = o[0] * o[0] + o[1] * o[1] - 1.0;
        double s0 = (-B - std::sqrt(B * B - A * C)) / A, s1 = (-B + std::sqrt(B * B - A * C)) / A;
        double t0 = (-1.0 - o[2]) / d[2], t1 = (1.0 - o[2]) / d[2];
        if (t0 > t1) std::swap(t0, t1);
        s0 = std::max(s0, t0);
        s1 = std::min(s1, t1);
        const int n = 200000;
        const double h = (s1 - s0) / n;
        auto f = [&](double s) { return ml.value_at({o[0] + s * d[0], o[1] + s * d[1], o[2] + s * d[2]}); };
        // Evaluate end points just inside (value_at is 0 outside and the end is on the surface).
        auto fi = [&](double s) { return f(std::clamp(s, s0 + 1e-13, s1 - 1e-13)); };
        double simpson = fi(s0) + fi(s1);
        for (int k = 1; k < n; ++k) simpson += (k % 2 ? 4.0 : 2.0) * f(s0 + k * h);
        simpson *= h / 3.0;
        const double got = ml.line_integral(o, d);
        EXPECT_NEAR(got, simpson, 1e-6 * std::abs(simpson)) << "line " << i;
        EXPECT_NEAR(got, simpson, 1e-9 * std::abs(simpson)) << "line " << i << " (far better than promised)";
    }
}

// ---------------------------------------------------------------- EllipsoidPhantom

TEST(EllipsoidPhantom, SphereChordLengths) {
    const double R = 0.7, rho = 1.5;
    const EllipsoidPhantom sphere({Ellipsoid{{0.1, 0.2, -0.3}, {R, R, R}, 0.4, rho}});
    std::mt19937_64 rng(5);
    std::normal_distribution<double> n01;
    for (int i = 0; i < 20; ++i) {
        const Vec3 d = normalized({n01(rng), n01(rng), n01(rng)});
        // Through the centre: 2 R rho (d scaled: the result is per unit length).
        EXPECT_NEAR(sphere.line_integral({0.1 + 3 * d[0], 0.2 + 3 * d[1], -0.3 + 3 * d[2]},
                                         {2 * d[0], 2 * d[1], 2 * d[2]}),
                    2 * R * rho, 1e-12);
        // Offset by dist along a perpendicular: 2 sqrt(R^2 - dist^2) rho.
        const Vec3 w = normalized({d[1], -d[0], 0.0});
        const double dist = 0.5;
        EXPECT_NEAR(sphere.line_integral({0.1 + dist * w[0], 0.2 + dist * w[1], -0.3 + dist * w[2]}, d),
                    2 * std::sqrt(R * R - dist * dist) * rho, 1e-12);
        EXPECT_EQ(sphere.line_integral({0.1 + 0.71 * w[0], 0.2 + 0.71 * w[1], -0.3 + 0.71 * w[2]}, d), 0.0);
    }
}

TEST(EllipsoidPhantom, AngleTurnsTheAAxisCounterClockwise) {
    // a = 0.5 along x before rotation, then 30 degrees counter-clockwise about +z.
    const double th = kPi / 6.0;
    const EllipsoidPhantom e({Ellipsoid{{0, 0, 0}, {0.5, 0.1, 0.1}, th, 1.0}});
    EXPECT_EQ(e.value_at({0.45 * std::cos(th), 0.45 * std::sin(th), 0}), 1.0);
    EXPECT_EQ(e.value_at({0.45 * std::cos(th), -0.45 * std::sin(th), 0}), 0.0);
    // Bounding box of the rotated ellipse: half-x = hypot(a cos, b sin).
    const auto box = e.bounds();
    EXPECT_NEAR(box.hi[0], std::hypot(0.5 * std::cos(th), 0.1 * std::sin(th)), 1e-15);
    EXPECT_NEAR(box.hi[1], std::hypot(0.5 * std::sin(th), 0.1 * std::cos(th)), 1e-15);
    EXPECT_NEAR(box.lo[2], -0.1, 1e-15);
}

TEST(EllipsoidPhantom, RotatedEllipsoidMatchesNumericalIntegration) {
    // The integrand is a step function: the midpoint rule with step h misjudges at most h * rho
    // at each of the two boundary crossings, so |error| <= 2 h rho.
    const double rho = 0.8, h = 1e-4;
    const EllipsoidPhantom e({Ellipsoid{{0.1, -0.2, 0.05}, {0.5, 0.2, 0.3}, 0.6, rho}});
    std::mt19937_64 rng(9);
    std::normal_distribution<double> n01;
    std::uniform_real_distribution<double> u(-0.15, 0.15);
    for (int i = 0; i < 10; ++i) {
        const Vec3 d = normalized({n01(rng), n01(rng), n01(rng)});
        const Vec3 o{0.1 + u(rng), -0.2 + u(rng), 0.05 + u(rng)};
        const double exact = e.line_integral(o, d);
        EXPECT_GT(exact, 0.0);
        EXPECT_NEAR(exact, midpoint_line(e, o, d, 1.0, h), 2 * h * rho) << "line " << i;
    }
    const auto g = e.gradient_at({0.1, -0.2, 0.05});
    EXPECT_EQ(g[0], 0.0);
    EXPECT_EQ(g[1], 0.0);
    EXPECT_EQ(g[2], 0.0);
}

TEST(EllipsoidPhantom, SheppLoganKnownValues) {
    using d2vr::SheppLoganVariant;
    const auto mod = EllipsoidPhantom::shepp_logan(SheppLoganVariant::modified);
    const auto ks = EllipsoidPhantom::shepp_logan(SheppLoganVariant::kak_slaney);
    ASSERT_EQ(mod.ellipsoids().size(), 10u);
    ASSERT_EQ(ks.ellipsoids().size(), 10u);
    // Centre: skull + brain only (the ventricles and tumours miss the origin).
    EXPECT_NEAR(mod.value_at({0, 0, 0}), 1.0 - 0.8, 1e-15);
    EXPECT_NEAR(ks.value_at({0, 0, 0}), 2.0 - 0.98, 1e-15);
    // Inside the skull shell, outside the brain (y = 0.9 < 0.92, brain reaches 0.874 - 0.0184).
    EXPECT_NEAR(mod.value_at({0, 0.9, 0}), 1.0, 1e-15);
    EXPECT_NEAR(ks.value_at({0, 0.9, 0}), 2.0, 1e-15);
    // Outside.
    EXPECT_EQ(mod.value_at({0, 0, 0.9}), 0.0);
    EXPECT_EQ(mod.value_at({0.7, 0, 0}), 0.0);
    // Modified ellipsoid 5 (centre (0, .35, -.15)): 0.2 + 0.1.
    EXPECT_NEAR(mod.value_at({0, 0.35, -0.15}), 0.3, 1e-15);
    // Scale.
    const auto mod_mm = EllipsoidPhantom::shepp_logan(SheppLoganVariant::modified, 50.0);
    EXPECT_NEAR(mod_mm.value_at({0, 45, 0}), 1.0, 1e-15);
    const auto box = mod_mm.bounds();
    EXPECT_NEAR(box.lo[0], -0.69 * 50, 1e-12);
    EXPECT_NEAR(box.hi[1], 0.92 * 50, 1e-12);
    EXPECT_NEAR(box.hi[2], 0.81 * 50, 1e-12);
    EXPECT_THROW(EllipsoidPhantom::shepp_logan(SheppLoganVariant::modified, -1.0), d2vr::InvalidArgument);
}

TEST(EllipsoidPhantom, SheppLoganLineIntegralMatchesNumericalIntegration) {
    // Ten ellipsoids, each with two crossings at most: |error| <= 2 h sum |rho_i|.
    const auto sl = EllipsoidPhantom::shepp_logan(d2vr::SheppLoganVariant::kak_slaney);
    double abs_sum = 0.0;
    for (const auto& e : sl.ellipsoids()) abs_sum += std::abs(e.density);
    const double h = 2e-5;
    const Vec3 lines[][2] = {{{0, 0, -0.25}, {1, 0, 0}},
                             {{0.02, -0.3, 0.1}, {0.3, 1, 0.2}},
                             {{0.06, -0.105, 0.625}, {0, 0.2, 1}},
                             {{-0.1, -0.65, -0.25}, {1, 0.05, 0}}};
    for (const auto& l : lines) {
        const Vec3 d = normalized(l[1]);
        EXPECT_NEAR(sl.line_integral(l[0], d), midpoint_line(sl, l[0], d, 1.6, h), 2 * h * abs_sum);
    }
}

TEST(EllipsoidPhantom, RejectsBadEllipsoids) {
    EXPECT_THROW(EllipsoidPhantom({Ellipsoid{{0, 0, 0}, {1, 0, 1}, 0, 1}}), d2vr::InvalidArgument);
    EXPECT_THROW(EllipsoidPhantom({Ellipsoid{{0, NAN, 0}, {1, 1, 1}, 0, 1}}), d2vr::InvalidArgument);
}

// ---------------------------------------------------------------- GaussianPhantom

GaussianPhantom three_blobs() {
    return GaussianPhantom({Gaussian{{0.1, 0.2, -0.1}, 0.15, 1.0}, Gaussian{{-0.3, 0.0, 0.2}, 0.08, 2.5},
                            Gaussian{{0.0, -0.4, 0.0}, 0.3, -0.7}},
                           d2vr::Aabb{{-1, -1, -1}, {1, 1, 1}});
}

TEST(GaussianPhantom, ValuesAtCentres) {
    const GaussianPhantom g({Gaussian{{0.5, 0, 0}, 0.2, 3.0}}, d2vr::Aabb{{-1, -1, -1}, {1, 1, 1}});
    EXPECT_NEAR(g.value_at({0.5, 0, 0}), 3.0, 1e-15);
    // One sigma away: A exp(-1/2).
    EXPECT_NEAR(g.value_at({0.5, 0.2, 0}), 3.0 * std::exp(-0.5), 1e-15);
    EXPECT_EQ(g.bounds().hi[0], 1.0);
}

TEST(GaussianPhantom, LineIntegralMatchesQuadrature) {
    // Reference: integrate_adaptive of value_at over s in [-6, 6] (|o| < 0.7, blobs within 0.5 of
    // the origin, so the tails left out are beyond 15 sigma_max: < e^-112), requested to 1e-12 per
    // panel; compared at 1e-9 relative.
    const auto g = three_blobs();
    std::mt19937_64 rng(21);
    std::normal_distribution<double> n01;
    std::uniform_real_distribution<double> u(-0.4, 0.4);
    for (int i = 0; i < 10; ++i) {
        const Vec3 d = normalized({n01(rng), n01(rng), n01(rng)});
        const Vec3 o{u(rng), u(rng), u(rng)};
        // 120 panels of 0.1 (< 2 sigma_min), so no blob can hide between the first nodes.
        double ref = 0.0;
        for (int k = 0; k < 120; ++k) {
            ref += d2vr::integrate_adaptive(
                [&](double s) { return g.value_at({o[0] + s * d[0], o[1] + s * d[1], o[2] + s * d[2]}); },
                -6.0 + 0.1 * k, -6.0 + 0.1 * (k + 1), 1e-12);
        }
        EXPECT_NEAR(g.line_integral(o, {3 * d[0], 3 * d[1], 3 * d[2]}), ref, 1e-9 * std::abs(ref) + 1e-14)
            << "line " << i;
    }
}

TEST(GaussianPhantom, GradientMatchesCentralDifferences) {
    // |f'''| <= sum |A| * 3.5 / sigma^3 (max of the third derivative of a unit Gaussian, ~1.38,
    // times a safety factor for the 3-D cross terms): 2.5 * 3.5 / 0.08^3 ~ 1.7e4 dominates;
    // h = 1e-5 gives h^2/6 * 1.7e4 ~ 3e-7 plus rounding eps/h ~ 1e-11. Tolerance 1e-6.
    const auto g = three_blobs();
    std::mt19937_64 rng(2);
    std::uniform_real_distribution<double> u(-0.6, 0.6);
    const double h = 1e-5;
    for (int i = 0; i < 100; ++i) {
        const Vec3 p{u(rng), u(rng), u(rng)};
        const Vec3 gr = g.gradient_at(p);
        for (int k = 0; k < 3; ++k) {
            Vec3 lo = p, hi = p;
            lo[k] -= h;
            hi[k] += h;
            ASSERT_NEAR(gr[k], (g.value_at(hi) - g.value_at(lo)) / (2 * h), 1e-6) << "point " << i << " axis " << k;
        }
    }
    // Batched float gradients agree with the double ones.
    std::vector<float> pts{0.12f, 0.18f, -0.05f}, out(3);
    g.gradients(pts.data(), 1, out.data());
    const Vec3 ref = g.gradient_at({0.12f, 0.18f, -0.05f});
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(out[k], ref[k], 1e-6 * (1 + std::abs(ref[k])));
}

TEST(GaussianPhantom, RejectsBadBlobs) {
    EXPECT_THROW(GaussianPhantom({Gaussian{{0, 0, 0}, 0.0, 1.0}}, d2vr::Aabb{{-1, -1, -1}, {1, 1, 1}}),
                 d2vr::InvalidArgument);
    EXPECT_THROW(GaussianPhantom({}, d2vr::Aabb{{1, -1, -1}, {-1, 1, 1}}), d2vr::InvalidArgument);
}

}  // namespace
