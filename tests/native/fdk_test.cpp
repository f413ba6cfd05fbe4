// SPDX-License-Identifier: GPL-3.0-or-later
// Cone-beam CT end to end (issue 12): FDK weights, the D2VR field of FDK-filtered projections
// against analytic phantoms at cone half-angles 2-15 deg (and against grid FDK on the same
// projections), second-order convergence on a smooth field, Parker short scans, the true field of
// view (coverage, clip_ray), the octree's footprints under perspective, the scanner's rays, and
// every new refusal.
#include <d2vr/error.hpp>
#include <d2vr/fdk_weights.hpp>
#include <d2vr/grid_field.hpp>
#include <d2vr/minmax_octree.hpp>
#include <d2vr/phantom.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/projection_model.hpp>
#include <d2vr/render_context.hpp>
#include <d2vr/renderer.hpp>
#include <d2vr/scanner.hpp>

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <memory>
#include <numbers>
#include <random>

namespace d2vr {
namespace {

constexpr double kPi = std::numbers::pi;
double rad(double deg) { return deg * kPi / 180.0; }

// Two blobs near the middle, within the cylinder r <= 10, |z| <= 10 every geometry below covers.
const GaussianPhantom& blobs() {
    static const GaussianPhantom p({{{1.0, -2.0, 0.5}, 2.0, 0.1}, {{-3.0, 2.0, -3.0}, 1.5, 0.05}},
                                   Aabb{{-10, -10, -10}, {10, 10, 10}});
    return p;
}
// sum_j A_j / sigma_j^2: bounds |d^2 f / ds^2| along any line (a Gaussian's second directional
// derivative is at most A / sigma^2).
constexpr double kBlobCurvature = 0.1 / 4.0 + 0.05 / 2.25;

struct Scan {
    CircularConeGeometry geometry;
    std::shared_ptr<const ProjectionSet> set;
};

// A full-turn circular scan covering the cylinder r <= 10, |z| <= 10 at the cone half-angle.
Scan cone_scan(const AnalyticField& f, double cone_deg, std::size_t views = 180, std::size_t n = 64,
               double span = 2.0 * kPi) {
    Scan s;
    s.geometry = uniform_cone_geometry(views, n, n, 10.0, 10.0, rad(cone_deg), span);
    ScanOptions o;
    o.rows = n;
    o.cols = n;
    s.set = std::make_shared<const ProjectionSet>(scan(f, s.geometry, o));
    return s;
}

// Random points of the covered cylinder r <= 9, |z| <= z_max (uniform in the box, rejected).
std::vector<float> points(std::size_t n, double z_max, std::uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> U(-1, 1);
    std::vector<float> p;
    while (p.size() < 3 * n) {
        const double x = 9 * U(rng), y = 9 * U(rng), z = z_max * U(rng);
        if (x * x + y * y > 81) continue;
        p.insert(p.end(), {float(x), float(y), float(z)});
    }
    return p;
}

struct Errors {
    double rms = 0, max = 0;
};
Errors errors(const Field& f, const AnalyticField& truth, const std::vector<float>& p) {
    const std::size_t n = p.size() / 3;
    std::vector<float> v(n);
    f.values(p.data(), n, v.data());
    Errors e;
    for (std::size_t k = 0; k < n; ++k) {
        const double d = double(v[k]) - truth.value_at({p[3 * k], p[3 * k + 1], p[3 * k + 2]});
        EXPECT_FALSE(std::isnan(d)) << "point " << k << " inside the field of view gave NaN";
        e.rms += d * d;
        e.max = std::max(e.max, std::abs(d));
    }
    e.rms = std::sqrt(e.rms / double(n));
    return e;
}

// Linear interpolation of Q at pitch h errs by h^2/8 |Q''|; FBP of the interpolated rows is, to
// leading order, f blurred per view along u (and v) by the triangle kernel, whose variance is
// h^2 / 6: the error is h^2 / 12 |d^2 f / du^2| per axis, at most h^2/12 * sum A/sigma^2. Both
// axes: (h_u^2 + h_v^2) / 12 * curvature; the ramp's cut-off at Nyquist costs exp(-(pi sigma /
// h)^2 / 2) < 1e-40 of the amplitude for sigma >= 4.8 h, and 180 views of blobs of sigma 1.5 mm
// inside r < 10 sample the angle well beyond Nyquist (K > pi r / sigma * 2 = 42).
double interpolation_bound(const ProjectionField& f) {
    const auto h = f.finite_difference_steps_mm();
    return (h[0] * h[0] + h[2] * h[2]) / 12.0 * kBlobCurvature;
}

TEST(FdkWeights, ParkerWeightsOfTheTwoMeasurementsOfALineSumToOne) {
    std::mt19937 rng(5);
    std::uniform_real_distribution<double> U(0, 1);
    for (int trial = 0; trial < 2000; ++trial) {
        const double gp = rad(3 + 20 * U(rng));
        const double gamma = (2 * U(rng) - 1) * gp * 0.999;
        const double beta = U(rng) * (kPi + 2 * gp);
        // (beta, gamma) is measured again at (beta + pi + 2 gamma, -gamma) or (beta - pi + 2 gamma, -gamma).
        const double fwd = beta + kPi + 2 * gamma, back = beta - kPi + 2 * gamma;
        const double w = parker_weight(beta, gamma, gp);
        ASSERT_GE(w, 0.0);
        ASSERT_LE(w, 1.0);
        if (fwd <= kPi + 2 * gp)
            ASSERT_NEAR(w + parker_weight(fwd, -gamma, gp), 1.0, 1e-12) << beta << " " << gamma;
        else if (back >= 0)
            ASSERT_NEAR(w + parker_weight(back, -gamma, gp), 1.0, 1e-12) << beta << " " << gamma;
        else
            ASSERT_NEAR(w, 1.0, 1e-12) << "measured once";
    }
}

TEST(FdkWeights, CosineWeightIsTheDistanceOverTheHypotenuse) {
    CircularConeGeometry g;
    g.angles_rad = {0.3};
    g.source_origin_mm = 100;
    g.source_detector_mm = 160;
    g.du_mm = 0.8;
    g.dv_mm = 0.6;
    g.center_u_px = 17.25;
    g.center_v_px = 11.5;
    g.short_scan = ShortScanWeighting::none;
    const ProjectionSet set(std::vector<float>(24 * 32, 1.0f), 1, 24, 32, g);
    const FdkWeights w(set);
    EXPECT_NEAR(w.pitch_mm(), 0.8 * 100 / 160, 1e-12);
    std::vector<float> one(32, 1.0f), out(32);
    for (std::size_t r : {0u, 7u, 23u}) {
        w.weight_row(0, r, one.data(), out.data());
        for (std::size_t c = 0; c < 32; ++c) {
            const double a = (c + 0.5 - 17.25) * 0.8, b = (r + 0.5 - 11.5) * 0.6;
            EXPECT_NEAR(out[c], 160 / std::sqrt(160 * 160 + a * a + b * b), 1e-6) << r << " " << c;
        }
    }
    ProjectionSet parallel(std::vector<float>(4, 0.0f), 1, 2, 2, ParallelGeometry{{0.0}});
    EXPECT_THROW(FdkWeights{parallel}, GeometryError);
}

TEST(ConeBeam, ScannerRaysGiveExactEllipsoidChords) {
    // A ball of radius 4 at the origin: the ray from the source through pixel (c, r) meets it in a
    // chord 2 sqrt(4^2 - d^2), d the ray's distance from the origin.
    const EllipsoidPhantom ball({Ellipsoid{{0, 0, 0}, {4, 4, 4}, 0.0, 1.0}});
    const auto g = uniform_cone_geometry(3, 16, 20, 6.0, 6.0, rad(12));
    ScanOptions o;
    o.rows = 16;
    o.cols = 20;
    const ProjectionSet set = scan(ball, g, o);
    for (std::size_t i = 0; i < 3; ++i) {
        const ConeView& v = set.cone_views()[i];
        for (std::size_t r = 0; r < 16; ++r)
            for (std::size_t c = 0; c < 20; ++c) {
                double p[3], dir[3], len = 0, dot = 0, s2 = 0;
                for (int k = 0; k < 3; ++k) {
                    p[k] = v.detector[k] + (c + 0.5 - 10.0) * v.u[k] + (r + 0.5 - 8.0) * v.v[k];
                    dir[k] = p[k] - v.source[k];
                    len += dir[k] * dir[k];
                }
                for (int k = 0; k < 3; ++k) dot += -v.source[k] * dir[k] / std::sqrt(len), s2 += v.source[k] * v.source[k];
                const double d2 = s2 - dot * dot;
                const double chord = d2 < 16 ? 2 * std::sqrt(16 - d2) : 0.0;
                ASSERT_NEAR(set.view(i)[r * 20 + c], chord, 2e-5 * 8) << i << " " << r << " " << c;
            }
    }
}

TEST(ConeBeam, FdkOfGaussiansMatchesTheTruthAndBeatsGridFdkAtEveryConeAngle) {
    double prev_off = 0;
    for (double deg : {2.0, 5.0, 10.0, 15.0}) {
        const Scan s = cone_scan(blobs(), deg);
        const ProjectionField f(s.set);
        ASSERT_TRUE(f.projective());
        // The midplane: FDK is exact there for a full turn (it is fan-beam FBP), so only the
        // discretization is left.
        const double bound = interpolation_bound(f);
        const Errors mid = errors(f, blobs(), points(400, 0.01, 1));
        EXPECT_LT(mid.max, bound) << deg << " deg";
        EXPECT_LT(mid.rms, 0.5 * bound) << deg << " deg";
        // Off the midplane Feldkamp's own error adds; the grid baseline samples the same field on
        // voxels of the detector's pitch and interpolates again (trilinear), so it can only add.
        const auto pts = points(1500, 9.0, 2);
        const Errors off = errors(f, blobs(), pts);
        const double h = f.sampling_pitch_mm();
        const Aabb b = f.bounds();
        std::array<std::size_t, 3> n;
        for (int a = 0; a < 3; ++a) n[a] = std::size_t(std::ceil((b.hi[a] - b.lo[a]) / h));
        const GridField grid = GridField::reconstruct(f, n, b);
        const Errors gerr = errors(grid, blobs(), pts);
        EXPECT_LT(off.rms, gerr.rms) << deg << " deg";
        // 2 % of the blobs' peak: what FDK's cone error may reach at 15 deg for blobs of sigma
        // 1.5-2 mm (measured 0.7 %); the discretization alone is the midplane's.
        EXPECT_LT(off.rms, 0.02 * 0.1) << deg << " deg";
        // Feldkamp's cone artefact grows with the angle.
        EXPECT_GT(off.rms, prev_off * 0.98) << deg << " deg";
        prev_off = off.rms;
        std::printf("[cone %4.1f deg] D2VR rms %.3g (midplane max %.3g, bound %.3g), grid FDK rms %.3g\n", deg, off.rms,
                    mid.max, bound, gerr.rms);
    }
}

TEST(ConeBeam, ErrorFallsAtSecondOrderInThePitch) {
    // Detector U x U with U views (angular sampling far beyond Nyquist throughout): the midplane
    // error is the interpolation's, O(h^2), so halving the pitch divides it by ~4 (>= 3 allows
    // the next order's h^4 terms).
    std::vector<double> e;
    for (std::size_t n : {24u, 48u, 96u}) {
        const Scan s = cone_scan(blobs(), 5.0, 2 * n, n);
        const ProjectionField f(s.set);
        e.push_back(errors(f, blobs(), points(600, 0.01, 3)).rms);
    }
    std::printf("[convergence] midplane rms at U = 24, 48, 96: %.3g %.3g %.3g\n", e[0], e[1], e[2]);
    EXPECT_GT(e[0] / e[1], 3.0) << e[0] << " " << e[1];
    EXPECT_GT(e[1] / e[2], 3.0) << e[1] << " " << e[2];
}

TEST(ConeBeam, ParkerShortScanMatchesTheTruthInTheMidplane) {
    // 180 deg + the fan angle (2 x asin(10 / SOD)) and a little more, 130 views.
    const double sod = 10.0 / std::tan(rad(10)) + 10.0;
    const double span = kPi + 2 * std::asin(10.0 / sod) + rad(4);
    const Scan s = cone_scan(blobs(), 10.0, 130, 64, span);
    const FdkPlan plan = FdkWeights(*s.set).plan();
    EXPECT_TRUE(plan.parker);
    EXPECT_NEAR(plan.fan_half_angle_rad, std::asin(10.0 / sod), 1e-3);
    const ProjectionField f(s.set);
    // Parker's weights vary along the arc over 2 (Gp - gamma) >= 4 deg, about 3 view gaps: the
    // angular sum of the weighted views stays exact to second order in the gap (a smooth
    // integrand, the midpoint rule), so the discretization bound holds with the angular term
    // small beside it; a factor 2 for it.
    const Errors mid = errors(f, blobs(), points(400, 0.01, 4));
    EXPECT_LT(mid.max, 2 * interpolation_bound(f));
    // A set whose span falls short of 180 deg + the fan is refused, naming both.
    CircularConeGeometry g = s.geometry;
    for (double& a : g.angles_rad) a *= 0.9;
    try {
        ProjectionSet bad(std::vector<float>(s.set->data()), s.set->views(), 64, 64, g);
        FAIL() << "a too-short scan must be refused";
    } catch (const GeometryError& e) {
        EXPECT_NE(std::string(e.what()).find("180 deg + the fan angle"), std::string::npos) << e.what();
    }
    g.short_scan = ShortScanWeighting::none;  // the incomplete data, reconstructed anyway
    EXPECT_NO_THROW(ProjectionSet(std::vector<float>(s.set->data()), s.set->views(), 64, 64, g));
}

TEST(ConeBeam, VectorGeometryGivesTheCircularField) {
    const Scan s = cone_scan(blobs(), 8.0, 60, 32);
    ConeVectorGeometry vg;
    vg.views = s.set->cone_views();
    const auto vset = std::make_shared<const ProjectionSet>(std::vector<float>(s.set->data()), s.set->views(), 32, 32, vg);
    const ProjectionField fc(s.set), fv(vset);
    const auto p = points(300, 6.0, 5);
    std::vector<float> a(300), b(300);
    fc.values(p.data(), 300, a.data());
    fv.values(p.data(), 300, b.data());
    // Same matrices, same weights (both full turns, halved gaps): the same sums to float
    // rounding of the angles recovered from the vectors.
    for (std::size_t k = 0; k < 300; ++k) ASSERT_NEAR(a[k], b[k], 1e-6) << k;
    // The numeric field of view (lattice) holds the exact cylinder's box.
    for (int ax = 0; ax < 3; ++ax) {
        EXPECT_LE(fv.bounds().lo[ax], fc.bounds().lo[ax] + 1e-9);
        EXPECT_GE(fv.bounds().hi[ax], fc.bounds().hi[ax] - 1e-9);
    }
}

TEST(ConeBeam, CoverageIsTheCylinderWithTheConeTipsCut) {
    const Scan s = cone_scan(blobs(), 12.0, 90, 32);
    const ProjectionField f(s.set);
    const double sod = s.geometry.source_origin_mm;
    const double R = f.bounds().hi[0], b = f.bounds().hi[2];
    EXPECT_NEAR(R, 10.0, 1e-6);
    // Every view sees r <= R, |z| <= b (1 - r / SOD); beyond it (by 0.2 %) some view does not.
    std::mt19937 rng(9);
    std::uniform_real_distribution<double> U(0, 1);
    for (int k = 0; k < 400; ++k) {
        const double phi = 2 * kPi * U(rng), r = R * std::sqrt(U(rng)), zmax = b * (1 - r / sod);
        const double sgn = k % 2 ? 1 : -1;
        const float in[3] = {float(r * std::cos(phi)), float(r * std::sin(phi)), float(sgn * zmax * 0.998)};
        const float out_z[3] = {in[0], in[1], float(sgn * zmax * 1.002 + sgn * 1e-3)};
        const float out_r[3] = {float(1.003 * R * std::cos(phi)), float(1.003 * R * std::sin(phi)), 0.0f};
        float c;
        f.coverage(in, 1, &c);
        ASSERT_EQ(c, 1.0f) << r << " " << zmax;
        f.coverage(out_z, 1, &c);
        ASSERT_LT(c, 1.0f) << r << " " << zmax;
        f.coverage(out_r, 1, &c);
        ASSERT_LT(c, 1.0f);
        float v;
        f.values(out_z, 1, &v);
        ASSERT_TRUE(std::isnan(v));
    }
}

TEST(ConeBeam, ClipRayIsTheViewByViewProjectiveSlab) {
    const Scan s = cone_scan(blobs(), 15.0, 45, 32);
    const ProjectionField f(s.set);
    std::mt19937 rng(11);
    std::uniform_real_distribution<double> U(-1, 1);
    const double eps = D2VR_CLIP_MARGIN;
    int hits = 0;
    for (int trial = 0; trial < 300; ++trial) {
        std::array<double, 3> o{30 * U(rng), 30 * U(rng), 30 * U(rng)}, d{U(rng), U(rng), U(rng)};
        std::array<double, 3> target{8 * U(rng), 8 * U(rng), 8 * U(rng)};
        for (int a = 0; a < 3; ++a) d[a] = target[a] - o[a];
        double t0 = 0, t1 = 10;
        const bool hit = f.clip_ray(o, d, t0, t1);
        // Reference: the box, then per view the exact projective constraint in double, scalar.
        double r0 = 0, r1 = 10;
        bool ref = clip_ray_to_box(f.bounds(), o, d, r0, r1);
        for (std::size_t i = 0; ref && i < f.views(); ++i) {
            const DetectorLine l = project_line(ProjectiveView<double>(f.matrices()[i]), o, d);
            const double lims[2][2] = {{eps * 32, 32 * (1 - eps)}, {eps * 32, 32 * (1 - eps)}};
            const double a0[2] = {l.u0, l.v0}, a1[2] = {l.du, l.dv};
            for (int k = 0; k < 2; ++k)
                for (int side = 0; side < 2; ++side) {
                    const double sg = side ? -1 : 1, lim = lims[k][side];
                    const double g0 = sg * (a0[k] - lim * l.w0), g1 = sg * (a1[k] - lim * l.dw);
                    if (g1 > 0) r0 = std::max(r0, -g0 / g1);
                    else if (g1 < 0) r1 = std::min(r1, -g0 / g1);
                    else if (g0 < 0) ref = false;
                }
        }
        ref = ref && r0 <= r1;
        ASSERT_EQ(hit, ref) << trial;
        if (!hit) continue;
        ++hits;
        EXPECT_NEAR(t0, r0, 1e-12 * (1 + std::abs(r0)));
        EXPECT_NEAR(t1, r1, 1e-12 * (1 + std::abs(r1)));
        // Inside the clipped interval every sample is in the domain; just outside it is not.
        for (double fr : {0.01, 0.5, 0.99}) {
            const double t = t0 + fr * (t1 - t0);
            const float p[3] = {float(o[0] + t * d[0]), float(o[1] + t * d[1]), float(o[2] + t * d[2])};
            float v;
            f.values(p, 1, &v);
            EXPECT_FALSE(std::isnan(v)) << trial << " t " << t;
        }
    }
    EXPECT_GT(hits, 100);
}

// Random points (corners included) of random octree nodes lie within the node's bounds.
void check_octree(const ProjectionField& f, const MinMaxOctree& tree, std::uint32_t seed, const std::string& what) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> U(0, 1);
    std::size_t finite = 0;
    for (int trial = 0; trial < 200; ++trial) {
        const int level = trial < 150 ? tree.depth() : int(rng() % std::uint32_t(tree.depth() + 1));
        const std::size_t n = tree.cells_per_axis(level);
        const std::size_t ix = rng() % n, iy = rng() % n, iz = rng() % n;
        const Aabb b = tree.cell_box(level, ix, iy, iz);
        const float lo = tree.lo(level, ix, iy, iz), hi = tree.hi(level, ix, iy, iz);
        std::vector<float> p;
        for (int k = 0; k < 30; ++k)
            for (int a = 0; a < 3; ++a) p.push_back(float(b.lo[a] + (k < 8 ? double((k >> a) & 1) : U(rng)) * (b.hi[a] - b.lo[a])));
        std::vector<float> v(30);
        f.values(p.data(), 30, v.data());
        for (int k = 0; k < 30; ++k) {
            if (std::isnan(v[k])) continue;
            ++finite;
            ASSERT_LE(lo, v[k]) << what << " level " << level;
            ASSERT_GE(hi, v[k]) << what << " level " << level;
        }
    }
    EXPECT_GT(finite, 1000u) << what;
}

TEST(ConeBeam, OctreeIsConservativeAndCullingBitIdenticalAtEveryConeAngle) {
    const EllipsoidPhantom sl = EllipsoidPhantom::shepp_logan(SheppLoganVariant::modified, 9.0);
    for (double deg : {2.0, 5.0, 10.0, 15.0}) {
        const Scan s = cone_scan(sl, deg, 48, 32);
        for (Interpolation interp : {Interpolation::linear, Interpolation::catmull_rom, Interpolation::nearest}) {
            ProjectionFieldOptions o;
            o.interpolation = interp;
            const ProjectionField f(s.set, o);
            const MinMaxOctree tree = MinMaxOctree::build(f, 4);
            check_octree(f, tree, 7, std::to_string(deg) + " deg " + to_string(interp));
            if (interp != Interpolation::linear) continue;
            for (RenderMode mode : {RenderMode::isosurface, RenderMode::dvr}) {
                RenderSettings rs;
                rs.mode = mode;
                rs.iso_value = 0.25f;
                rs.transfer = TransferFunction({{{1, 0, 0, 0}}, {{1, 1, 0, 0}}, {{1, 1, 1, 3}}}, 0.15, 0.4);
                const Camera cam = Camera::frame_box(f.bounds(), 0.7, 0.4, 20, 16, CameraType::perspective);
                rs.culling = CullingPolicy::off;
                RenderStats a, b;
                const RenderImage plain = render(f, cam, rs, &a);
                rs.culling = CullingPolicy::on;
                const RenderImage culled = render(f, cam, rs, &b, {}, nullptr, &tree);
                EXPECT_GT(b.cells_culled, 0u) << deg;
                ASSERT_EQ(plain.rgba, culled.rgba) << deg << " deg " << to_string(mode);
            }
        }
    }
}

// The footprint of a circular scan's leaf comes from its (x, y) column and z / w (no corner
// divides); a tilted detector (rows not parallel to the axis) takes the 8 projected corners.
// Both must stay conservative.
TEST(ConeBeam, OctreeOfATiltedDetectorIsConservative) {
    const EllipsoidPhantom sl = EllipsoidPhantom::shepp_logan(SheppLoganVariant::modified, 9.0);
    Scan s = cone_scan(sl, 10.0, 48, 32);
    s.geometry.detector_roll_rad = 0.02;
    s.geometry.detector_pitch_rad = -0.03;
    ScanOptions so;
    so.rows = so.cols = 32;
    s.set = std::make_shared<const ProjectionSet>(scan(sl, s.geometry, so));
    const ProjectionField f(s.set);
    check_octree(f, MinMaxOctree::build(f, 4), 7, "tilted");
}

// Bounding a cone-beam leaf costs ~20x a parallel one (a footprint rectangle per view, not a
// slab table): the automatic depth takes that into account (Cranium's first cone frame took 107 s
// at the parallel rule's depth 7, 12.7 s at depth 5).
TEST(ConeBeam, AutomaticOctreeDepthAccountsForTheLeafCost) {
    const Scan s = cone_scan(blobs(), 10.0, 48, 32);
    const ProjectionField cone(s.set);
    const ProjectionField parallel(std::make_shared<const ProjectionSet>(
        std::vector<float>(s.set->data()), s.set->views(), 32, 32, uniform_geometry(48, 32, 32, 10.0, -10.0, 10.0)));
    const Camera cam = Camera::frame_box(cone.bounds(), 0.7, 0.4, 64, 64, CameraType::perspective);
    RenderSettings rs;
    const int dc = RenderContext(cone).octree_depth(cam, rs), dp = RenderContext(parallel).octree_depth(cam, rs);
    EXPECT_LT(dc, dp);
    // 8^d x cost <= 32 rays, and one level finer would break it (unless the field's own cap binds).
    EXPECT_LE(std::ldexp(1.0, 3 * dc) * cone.octree_leaf_cost(), 32.0 * 64 * 64);
    if (dc < MinMaxOctree::automatic_depth(cone)) {
        EXPECT_GT(std::ldexp(1.0, 3 * (dc + 1)) * cone.octree_leaf_cost(), 32.0 * 64 * 64);
    }
}

// The budget grows with the renders made: the cone field's octree deepens as the view is rendered
// again (each deeper tree about as dear as the frames before it), and the image never changes.
TEST(ConeBeam, OctreeDeepensAsTheViewIsRenderedAgainWithTheSameImage) {
    const Scan s = cone_scan(blobs(), 10.0, 48, 32);
    const ProjectionField f(s.set);
    RenderContext ctx(f);
    const Camera cam = Camera::frame_box(f.bounds(), 0.7, 0.4, 24, 24, CameraType::perspective);
    RenderSettings rs;
    rs.mode = RenderMode::isosurface;
    rs.iso_value = 0.25f;
    const int first = ctx.octree_depth(cam, rs);
    RenderStats st;
    const RenderImage a = render(ctx, cam, rs, &st);
    int last = first;
    for (int k = 0; k < 64 && last == first; ++k) {
        const RenderImage b = render(ctx, cam, rs, &st);
        ASSERT_EQ(a.rgba, b.rgba) << "render " << k + 2;
        last = ctx.octree_depth(cam, rs);
    }
    EXPECT_GT(last, first);
    EXPECT_LE(last, MinMaxOctree::automatic_depth(f));
    ctx.clear();
    EXPECT_EQ(ctx.octree_depth(cam, rs), first);
}

TEST(ConeBeam, RefusesWhatCannotBeReconstructed) {
    auto message = [](auto&& fn) -> std::string {
        try {
            fn();
        } catch (const Error& e) {
            return e.what();
        }
        return "";
    };
    const Scan s = cone_scan(blobs(), 5.0, 12, 16);
    ProjectionFieldOptions spectral;
    spectral.gradient = GradientMethod::spectral;
    EXPECT_NE(message([&] { ProjectionField f(s.set, spectral); }).find("spectral"), std::string::npos);
    // A source inside the field's bounding box: a fan so wide that the box's corners lie behind it.
    CircularConeGeometry wide = s.geometry;
    wide.du_mm *= 40;
    EXPECT_NE(message([&] { ProjectionSet(std::vector<float>(12 * 16 * 16, 0.0f), 12, 16, 16, wide); })
                  .find("source lies inside the field's bounding box"),
              std::string::npos);
    // The axis off the detector: no point is seen by every view.
    CircularConeGeometry off = s.geometry;
    off.center_u_px = -2;
    EXPECT_NE(message([&] { ProjectionSet(std::vector<float>(12 * 16 * 16, 0.0f), 12, 16, 16, off); }).find("center_u_px"),
              std::string::npos);
    // Parker asked for on a span under 180 deg + fan.
    CircularConeGeometry half = s.geometry;
    half.short_scan = ShortScanWeighting::parker;
    for (double& a : half.angles_rad) a *= 0.5;
    EXPECT_NE(message([&] { ProjectionSet(std::vector<float>(12 * 16 * 16, 0.0f), 12, 16, 16, half); }).find("Parker"),
              std::string::npos);
    // A Parker scan whose angles go back and forth.
    CircularConeGeometry zigzag = uniform_cone_geometry(12, 16, 16, 10.0, 10.0, rad(5), 1.3 * kPi);
    std::swap(zigzag.angles_rad[4], zigzag.angles_rad[5]);
    EXPECT_NE(message([&] { ProjectionSet(std::vector<float>(12 * 16 * 16, 0.0f), 12, 16, 16, zigzag); })
                  .find("strictly monotonic"),
              std::string::npos);
    // The central plane off the detector.
    CircularConeGeometry high = s.geometry;
    high.center_v_px = 17;
    EXPECT_NE(message([&] { ProjectionSet(std::vector<float>(12 * 16 * 16, 0.0f), 12, 16, 16, high); }).find("center_v_px"),
              std::string::npos);
    EXPECT_THROW(uniform_cone_geometry(10, 8, 8, 1.0, 1.0, 0.0), InvalidArgument);
    EXPECT_THROW(uniform_cone_geometry(10, 8, 8, 1.0, 1.0, rad(5), 2 * kPi, 1.0), InvalidArgument);
    EXPECT_THROW(uniform_cone_geometry(10, 8, 8, -1.0, 1.0, rad(5)), InvalidArgument);
    ConeVectorGeometry bad;
    bad.views = {ConeView{{0, -50, 0}, {0, 50, 0}, {0, 1, 0}, {0, 0, 1}}};  // detector edge-on
    ScanOptions so;
    so.rows = so.cols = 8;
    EXPECT_THROW(scan(blobs(), bad, so), GeometryError);
}

}  // namespace
}  // namespace d2vr
