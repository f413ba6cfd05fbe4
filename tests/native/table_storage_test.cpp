// SPDX-License-Identifier: GPL-3.0-or-later
// ProjectionFieldOptions::storage = float16: the half conversions (half.hpp) against their
// definition, the stored tables against the float32 ones (each value rounded once, to 2^-11
// relative), and the sampler's values and spectral gradients against the float32 field within
// the bound that rounding gives: 2^-11 times the sum over views and taps of |w_i k_a k_b Q_i|.
#include <d2vr/half.hpp>
#include <d2vr/phantom.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/projection_model.hpp>
#include <d2vr/scanner.hpp>

#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

using namespace d2vr;

namespace {

constexpr double kUnit = 0x1p-11;  // half's unit roundoff (11-bit significand, round to nearest)
// Both fields sum in float blocks of 32 views flushed into double: their own roundings differ by
// at most ~2 * 32 float eps of the sum of magnitudes.
constexpr double kSumSlack = 64.0 * 0x1p-24;

// A half's value from its bits by the definition (sign, 5-bit exponent bias 15, 10-bit fraction).
double half_value(std::uint16_t h) {
    const int e = (h >> 10) & 31, m = h & 1023;
    const double mag = e == 0 ? std::ldexp(double(m), -24) : std::ldexp(1024.0 + m, e - 25);
    return (h & 0x8000) ? -mag : mag;
}

GaussianPhantom blobs() {
    return GaussianPhantom({{{0.15, -0.1, 0.05}, 0.2, 1.0}, {{-0.25, 0.2, -0.1}, 0.15, 0.5}}, Aabb{{-1, -1, -1}, {1, 1, 1}});
}

ProjectionSet parallel_set() {
    ScanOptions o;
    o.rows = 24;
    o.cols = 40;
    return scan(blobs(), uniform_geometry(48, 24, 40, 1.0, -1.0, 1.0), o);
}

ProjectionSet cone_set() {
    CircularConeGeometry g;
    for (int i = 0; i < 48; ++i) g.angles_rad.push_back(2.0 * 3.14159265358979 * i / 48);
    g.source_origin_mm = 6.0;
    g.source_detector_mm = 9.0;
    g.du_mm = g.dv_mm = 0.08;
    ScanOptions o;
    o.rows = 32;
    o.cols = 40;
    return scan(blobs(), g, o);
}

std::vector<float> points(std::size_t n, double r, std::uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<float> d(float(-r), float(r));
    std::vector<float> p(3 * n);
    for (float& x : p) x = d(rng);
    return p;
}

ProjectionField field(const ProjectionSet& s, Interpolation i, TableStorage st, GradientMethod g) {
    ProjectionFieldOptions o;
    o.interpolation = i;
    o.storage = st;
    o.gradient = g;
    return ProjectionField(s, o);
}

template <Interpolation I>
void weights_of(float f, float* w, float* dw) {
    detail::kernel_weights<I>(f, w, dw);
}
void kernel(Interpolation i, float f, float* w, float* dw) {
    switch (i) {
        case Interpolation::nearest: weights_of<Interpolation::nearest>(f, w, dw); break;
        case Interpolation::linear: weights_of<Interpolation::linear>(f, w, dw); break;
        case Interpolation::catmull_rom: weights_of<Interpolation::catmull_rom>(f, w, dw); break;
        case Interpolation::bspline: weights_of<Interpolation::bspline>(f, w, dw); break;
    }
}

// The rounding bound at point p, from the float32 field's tables (the sampler's own index rule:
// s = u - 1/2 + apron, taps from floor(s) + first): B[0] for the value and, for spectral
// gradients, B[1..3] for each axis (dQ/du taps times |grad u|, Q taps with the kernel's
// derivative times |grad v|). Plus 2^-39 of |w_i| L max|Q_i| for half's subnormals.
// Each view's max|Q| once per field (a view's whole table: scanning it per point and view made
// these tests slow under the sanitizers).
std::vector<double> view_qmax(const ProjectionField& f32) {
    std::vector<double> m(f32.views(), 0.0);
    for (std::size_t i = 0; i < f32.views(); ++i) {
        const ViewTable t = f32.view_table(i);
        for (std::size_t k = 0; k < t.rows_padded * t.pitch; ++k) m[i] = std::max(m[i], double(std::abs(t.q[k])));
    }
    return m;
}

std::array<double, 4> rounding_bound(const ProjectionField& f32, const std::vector<double>& view_max, const float* p,
                                     bool gradient) {
    const Interpolation I = f32.options().interpolation;
    const int T = kernel_taps(I), first = kernel_first_offset(I);
    std::array<double, 4> b{0, 0, 0, 0};
    for (std::size_t i = 0; i < f32.views(); ++i) {
        const ViewTable t = f32.view_table(i);
        const ViewMatrix& m = f32.matrices()[i];
        double u, v, dist = 1.0;
        if (f32.projective()) {
            const ProjectiveView<double> a(m);
            const double w = a.w(p[0], p[1], p[2]);
            u = a.uw(p[0], p[1], p[2]) / w;
            v = a.vw(p[0], p[1], p[2]) / w;
            dist = 1.0 / (w * w);
        } else {
            const AffineView<double> a(m);
            u = a.u(p[0], p[1], p[2]);
            v = a.v(p[0], p[1], p[2]);
        }
        const double half = I == Interpolation::nearest ? 0.0 : 0.5;
        const double su = u - half + double(t.apron_u), sv = v - half + double(t.apron_v);
        const double fu0 = std::floor(su), fv0 = std::floor(sv);
        float wu[4], wv[4], dwv[4];
        kernel(I, float(su - fu0), wu, nullptr);
        kernel(I, float(sv - fv0), wv, dwv);
        const long bu = std::clamp(long(fu0) + first, 0L, long(t.pitch) - T);
        const long bv = std::clamp(long(fv0) + first, 0L, long(t.rows_padded) - T);
        const double qmax = view_max[i];
        double val = 0.0, dv = 0.0, du = 0.0;
        for (int a = 0; a < T; ++a)
            for (int c = 0; c < T; ++c) {
                const std::size_t at = std::size_t(bv + a) * t.pitch + std::size_t(bu + c);
                val += std::abs(wu[c] * wv[a]) * std::abs(t.q[at]);
                if (gradient) {
                    dv += std::abs(wu[c] * dwv[a]) * std::abs(t.q[at]);
                    du += std::abs(wu[c] * wv[a]) * std::abs(t.dq_du[at]);
                }
            }
        const double w = std::abs(double(f32.weights()[i])) * dist;
        b[0] += w * (kUnit * val + 0x1p-39 * double(T * T) * qmax);
        if (gradient) {
            const AffineView<double> a(m);
            const double gu[3] = {a.u_x, a.u_y, a.u_z}, gv[3] = {a.v_x, a.v_y, a.v_z};
            for (int k = 0; k < 3; ++k) b[1 + k] += w * (kUnit + kSumSlack) * (du * std::abs(gu[k]) + dv * std::abs(gv[k]));
        }
        b[0] += w * kSumSlack * val;
    }
    return b;
}

}  // namespace

TEST(TableStorage, HalfToFloatIsExactForEveryFiniteHalf) {
    for (std::uint32_t h = 0; h < 0x10000; ++h) {
        if (((h >> 10) & 31) == 31) continue;  // inf and NaN: never stored (the tables are finite)
        const float f = half_to_float(std::uint16_t(h));
        ASSERT_EQ(double(f), half_value(std::uint16_t(h))) << std::hex << h;
        ASSERT_EQ(float_to_half(f), std::uint16_t(h)) << std::hex << h;  // and back, bit for bit
    }
}

TEST(TableStorage, FloatToHalfRoundsToNearestEven) {
    // Against the exhaustive nearest: every float in a spread of magnitudes (normal and subnormal
    // halves) goes to the half nearest it, ties to the even significand.
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> mant(1.0f, 2.0f);
    for (int e = -26; e <= 15; ++e)
        for (int k = 0; k < 400; ++k) {
            const float x = std::ldexp(mant(rng), e) * (k % 2 ? -1.0f : 1.0f);
            const std::uint16_t h = float_to_half(x);
            const double got = half_value(h), ulp_lo = half_value(std::uint16_t(h & 0x7fff) ? std::uint16_t(h - 1) : h);
            const double err = std::abs(got - double(x));
            // Nearest: no closer neighbour on either side.
            ASSERT_LE(err, std::abs(half_value(std::uint16_t(h + 1)) - double(x))) << x;
            if ((h & 0x7fff) != 0) {
                ASSERT_LE(err, std::abs(ulp_lo - double(x))) << x;
            }
            if (e >= -14) {  // normal: 2^-11 relative
                ASSERT_LE(err, kUnit * std::abs(double(x))) << x;
            }
        }
    // Ties: 1 + 2^-11 lies halfway between 1 and 1 + 2^-10 -> 1 (even); 1 + 3 2^-11 -> 1 + 2^-9.
    EXPECT_EQ(float_to_half(1.0f + 0x1p-11f), 0x3c00);
    EXPECT_EQ(float_to_half(1.0f + 3 * 0x1p-11f), 0x3c02);
    EXPECT_EQ(float_to_half(65504.0f), 0x7bff);
    EXPECT_EQ(float_to_half(65520.0f), 0x7c00);  // the tie above the largest half: inf
    EXPECT_EQ(float_to_half(0x1p-25f), 0x0000);  // half the smallest subnormal: tie to 0 (even)
    EXPECT_EQ(float_to_half(0x1.8p-24f), 0x0002);
}

TEST(TableStorage, StoredTablesAreTheFloatTablesRoundedOnce) {
    const ProjectionSet s = parallel_set();
    for (Interpolation I : {Interpolation::linear, Interpolation::bspline}) {
        const ProjectionField a = field(s, I, TableStorage::float32, GradientMethod::finite_difference);
        const ProjectionField h = field(s, I, TableStorage::float16, GradientMethod::finite_difference);
        EXPECT_EQ(a.options().storage, TableStorage::float32);
        std::size_t differ = 0, total = 0;
        for (std::size_t i = 0; i < s.views(); ++i) {
            const ViewTable ta = a.view_table(i), th = h.view_table(i);
            ASSERT_NE(th.decoded, nullptr);
            ASSERT_EQ(ta.decoded, nullptr);
            const std::size_t n = ta.rows_padded * ta.pitch;
            float qmax = 0.0f;
            for (std::size_t k = 0; k < n; ++k) qmax = std::max(qmax, std::abs(ta.q[k]));
            for (std::size_t k = 0; k < n; ++k) {
                const double want = ta.q[k], got = th.q[k];
                ASSERT_LE(std::abs(got - want), kUnit * std::abs(want) + 0x1p-39 * qmax) << i << " " << k;
                differ += got != want;
            }
            total += n;
        }
        // A float32 table would match everywhere; half rounds most values (10 of 23 bits kept).
        EXPECT_GT(differ, total * 9 / 10) << to_string(I);
        // Half the tables' bytes (the clip coefficients, 8 doubles a view, are the same; float16 has
        // 2 halves of padding for the sampler's 32-bit loads).
        const double clip = 8.0 * 8.0 * double((s.views() + 3) / 4 * 4);
        EXPECT_DOUBLE_EQ((double(h.memory_bytes()) - clip - 4.0) * 2.0, double(a.memory_bytes()) - clip);
    }
}

TEST(TableStorage, ValuesWithinTheHalfRoundingBound) {
    // Every sampler path: parallel beam's shared-rows loop, values_on_slice, cone beam's projective
    // loop; each kernel. The worst of 300 points reaches 0.12-0.29 of the bound (measured), so a
    // wrong scale or decode (errors ~ |f|) fails it; a silent float32 fails `differ`, and storage
    // much finer than half (worst < 0.02 of half's bound) fails `worst`.
    for (const bool cone : {false, true}) {
        const ProjectionSet s = cone ? cone_set() : parallel_set();
        const std::vector<float> p = points(300, cone ? 0.45 : 0.6, 3);
        for (Interpolation I : {Interpolation::nearest, Interpolation::linear, Interpolation::catmull_rom,
                                Interpolation::bspline}) {
            const ProjectionField a = field(s, I, TableStorage::float32, GradientMethod::finite_difference);
            const ProjectionField h = field(s, I, TableStorage::float16, GradientMethod::finite_difference);
            std::vector<float> va(300), vh(300);
            a.values(p.data(), 300, va.data());
            h.values(p.data(), 300, vh.data());
            const std::vector<double> qmax = view_qmax(a);
            std::size_t differ = 0, inside = 0;
            double worst = 0.0;
            for (std::size_t k = 0; k < 300; ++k) {
                if (std::isnan(va[k])) {
                    EXPECT_TRUE(std::isnan(vh[k]));
                    continue;
                }
                const double bound = rounding_bound(a, qmax, &p[3 * k], false)[0];
                ASSERT_LE(std::abs(double(vh[k]) - va[k]), bound) << (cone ? "cone " : "parallel ") << to_string(I) << " " << k;
                worst = std::max(worst, std::abs(double(vh[k]) - va[k]) / bound);
                differ += vh[k] != va[k];
                ++inside;
            }
            ASSERT_GT(inside, 150u);
            EXPECT_GT(differ, inside * 9 / 10) << to_string(I);
            EXPECT_GT(worst, 0.02) << "errors far below half's rounding: not float16";
            if (!cone) {  // the slice loop reads the halves in place
                std::vector<float> sa(16 * 16), sh(16 * 16);
                a.values_on_slice(0.1, 16, 16, -0.5, 1.0 / 15, -0.5, 1.0 / 15, sa.data());
                h.values_on_slice(0.1, 16, 16, -0.5, 1.0 / 15, -0.5, 1.0 / 15, sh.data());
                for (std::size_t j = 0; j < 16; ++j)
                    for (std::size_t i = 0; i < 16; ++i) {
                        const float q[3] = {float(-0.5 + i / 15.0), float(-0.5 + j / 15.0), 0.1f};
                        const double d = std::abs(double(sh[j * 16 + i]) - sa[j * 16 + i]);
                        if (!std::isnan(sa[j * 16 + i])) {
                            ASSERT_LE(d, rounding_bound(a, qmax, q, false)[0]) << i << " " << j;
                        }
                    }
            }
        }
    }
}

TEST(TableStorage, SpectralGradientsWithinTheHalfRoundingBound) {
    const ProjectionSet s = parallel_set();
    const std::vector<float> p = points(200, 0.6, 5);
    for (Interpolation I : {Interpolation::linear, Interpolation::catmull_rom}) {
        const ProjectionField a = field(s, I, TableStorage::float32, GradientMethod::spectral);
        const ProjectionField h = field(s, I, TableStorage::float16, GradientMethod::spectral);
        std::vector<float> ga(600), gh(600);
        a.gradients(p.data(), 200, ga.data());
        h.gradients(p.data(), 200, gh.data());
        EXPECT_TRUE(h.has_gradients());
        const std::vector<double> qmax = view_qmax(a);
        std::size_t differ = 0;
        for (std::size_t k = 0; k < 200; ++k) {
            if (std::isnan(ga[3 * k])) continue;
            const auto b = rounding_bound(a, qmax, &p[3 * k], true);
            for (int c = 0; c < 3; ++c) {
                ASSERT_LE(std::abs(double(gh[3 * k + c]) - ga[3 * k + c]), b[1 + c]) << to_string(I) << " " << k;
                differ += gh[3 * k + c] != ga[3 * k + c];
            }
        }
        EXPECT_GT(differ, 300u);
    }
}

TEST(TableStorage, NamesRoundTrip) {
    EXPECT_EQ(parse_enum<TableStorage>("float16"), TableStorage::float16);
    EXPECT_EQ(parse_enum<TableStorage>("HALF"), TableStorage::float16);
    EXPECT_EQ(to_string(TableStorage::float32), "float32");
}
