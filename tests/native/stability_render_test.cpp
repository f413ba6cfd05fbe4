// SPDX-License-Identifier: GPL-3.0-or-later
// Stability of the renderer (docs/stability.md lists every case with its expected behaviour):
// rays parallel to axes, grazing faces/edges/corners, cameras inside the volume or on a face,
// 1x1 and empty images, steps from 1e-6 of the box to beyond it; stiff media; near-discontinuous
// transfer functions (convergence order with the step, point sampling vs pre-integration);
// iso values on plateaus, outside the data, and at zero gradients.
#include <d2vr/error.hpp>
#include <d2vr/grid_field.hpp>
#include <d2vr/phantom.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/renderer.hpp>
#include <d2vr/scanner.hpp>
#include <d2vr/transfer_function.hpp>

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

using namespace d2vr;

namespace {

const Aabb kUnitBox{{-1, -1, -1}, {1, 1, 1}};
constexpr double kSqrt2Pi = 2.5066282746310002;

// A Gaussian well inside the box: the trapezoid rule is spectrally accurate for it (h < sigma)
// and its tails beyond the box are exp(-0.85^2 / (2 0.15^2)) ~ 1e-7 of the peak.
GaussianPhantom small_blob() { return GaussianPhantom({Gaussian{{0.1, -0.05, 0.0}, 0.15, 2.0}}, kUnitBox); }

// Camera -> world with the camera's local axes given as world vectors (columns of the rotation).
Camera camera_with_axes(const std::array<double, 3>& x, const std::array<double, 3>& y,
                        const std::array<double, 3>& z, const std::array<double, 3>& loc, CameraType type,
                        std::size_t res, double ortho_scale) {
    Camera c;
    c.type = type;
    c.matrix_world = {x[0], y[0], z[0], loc[0], x[1], y[1], z[1], loc[1], x[2], y[2], z[2], loc[2], 0, 0, 0, 1};
    c.resolution_x = c.resolution_y = res;
    c.ortho_scale = ortho_scale;
    c.clip_start_mm = 0.0;
    c.clip_end_mm = 100.0;
    return c;
}

// Orthographic camera looking along +x from x = -3 (local -Z = +x, +Y = +z, +X = -y): pixel
// (i, j) of a res^2 image with pixel size `scale / res` sees the line y = -(i + 0.5 - res/2) *
// px, z = -(j + 0.5 - res/2) * px exactly (every product is exact in binary here).
Camera ortho_along_x(std::size_t res, double scale) {
    return camera_with_axes({0, -1, 0}, {0, 0, 1}, {-1, 0, 0}, {-3, 0, 0}, CameraType::orthographic, res, scale);
}

// f = 1 for x >= 0 inside the box, 0 for x < 0; gradient 0 everywhere (a jump has no usable
// normal): exercises the isosurface's normal fallback.
class StepField final : public Field {
public:
    void values(const float* p, std::size_t n, float* out) const override {
        for (std::size_t k = 0; k < n; ++k)
            out[k] = kUnitBox.contains(p[3 * k], p[3 * k + 1], p[3 * k + 2]) ? (p[3 * k] >= 0.0f ? 1.0f : 0.0f) : kNaN;
    }
    void gradients(const float*, std::size_t n, float* out) const override {
        for (std::size_t k = 0; k < 3 * n; ++k) out[k] = 0.0f;
    }
    Aabb bounds() const override { return kUnitBox; }
    std::string name() const override { return "step"; }
};

// f = min(1, 2 (1 - r)) for r <= 1 (0 beyond): a plateau f = 1 on the ball r <= 1/2.
class PlateauField final : public Field {
public:
    void values(const float* p, std::size_t n, float* out) const override {
        for (std::size_t k = 0; k < n; ++k) {
            const double r = std::sqrt(double(p[3 * k]) * p[3 * k] + double(p[3 * k + 1]) * p[3 * k + 1] +
                                       double(p[3 * k + 2]) * p[3 * k + 2]);
            out[k] = kUnitBox.contains(p[3 * k], p[3 * k + 1], p[3 * k + 2]) ? float(std::clamp(2.0 * (1.0 - r), 0.0, 1.0))
                                                                              : kNaN;
        }
    }
    void gradients(const float* p, std::size_t n, float* out) const override {
        for (std::size_t k = 0; k < n; ++k) {
            const double x = p[3 * k], y = p[3 * k + 1], z = p[3 * k + 2], r = std::sqrt(x * x + y * y + z * z);
            const double s = r > 0.5 && r < 1.0 ? -2.0 / r : 0.0;
            out[3 * k] = float(s * x), out[3 * k + 1] = float(s * y), out[3 * k + 2] = float(s * z);
        }
    }
    Aabb bounds() const override { return kUnitBox; }
    std::string name() const override { return "plateau"; }
};

bool all_finite(const RenderImage& img) {
    for (float x : img.rgba)
        if (!std::isfinite(x)) return false;
    for (float x : img.depth)
        if (std::isnan(x)) return false;
    return true;
}

RenderSettings drr(double step) {
    RenderSettings s;
    s.mode = RenderMode::drr;
    s.step_mm = step;
    return s;
}

// Exact integral of the small blob along o + t d, t >= t0, restricted to the unit box.
double blob_integral_in_box(const std::array<double, 3>& o, const std::array<double, 3>& d, double t0) {
    double a = t0, b = 1e300;
    if (!clip_ray_to_box(kUnitBox, o, d, a, b)) return 0.0;
    // Gaussian along the ray: A exp(-(|q|^2 + (t - tc)^2 - tc^2 ...)): integrate in closed form.
    const std::array<double, 3> c{0.1, -0.05, 0.0};
    const double s = 0.15, A = 2.0;
    double tc = 0.0, q2 = 0.0;
    for (int k = 0; k < 3; ++k) tc += (c[k] - o[k]) * d[k];
    for (int k = 0; k < 3; ++k) {
        const double e = o[k] + tc * d[k] - c[k];
        q2 += e * e;
    }
    const double g = A * std::exp(-q2 / (2 * s * s));
    return g * s * kSqrt2Pi * 0.5 * (std::erf((b - tc) / (s * std::sqrt(2.0))) - std::erf((a - tc) / (s * std::sqrt(2.0))));
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Rays

TEST(StabilityRays, AxisParallelRaysMatchExactLineIntegrals) {
    // Rays along +-x, +-y, +-z have direction components that are exactly 0 (1 / 0 = inf in the
    // slab clipping). The DRR must still be the line integral: trapezoid error ~0 for this blob
    // (h = 0.02 < sigma) plus float rounding of 400 samples: 1e-6 relative to the integral.
    const GaussianPhantom f = small_blob();
    const std::array<std::array<double, 3>, 6> dirs{{{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}}};
    for (const auto& d : dirs) {
        const std::array<double, 3> eye{-3 * d[0], -3 * d[1], -3 * d[2]};
        const std::array<double, 3> up = d[2] != 0 ? std::array<double, 3>{0, 1, 0} : std::array<double, 3>{0, 0, 1};
        Camera cam = Camera::look_at(eye, {0, 0, 0}, up, CameraType::orthographic);
        cam.resolution_x = cam.resolution_y = 7;
        cam.ortho_scale = 0.7;
        cam.clip_start_mm = 0.0;
        const RenderImage img = render(f, cam, drr(0.02));
        ASSERT_TRUE(all_finite(img));
        for (std::size_t j = 0; j < 7; ++j)
            for (std::size_t i = 0; i < 7; ++i) {
                const Ray r = cam.ray(i, j);
                const double exact = blob_integral_in_box(r.o, r.d, 0.0);
                EXPECT_NEAR(img.rgba[4 * (j * 7 + i)], exact, 1e-6 * 0.75 + 1e-7) << d[0] << d[1] << d[2];
            }
    }
}

TEST(StabilityRays, GrazingFacesEdgesAndCornersStayFinite) {
    // 5 x 5 rays along +x at y, z in {-1, -0.5, 0, 0.5, 1}: the outer ones run exactly in the
    // faces y = +-1 or z = +-1 of the box, the four corner rays exactly along its edges. The box is
    // closed, so these rays meet it (an interval of full length) or, after rounding, graze it in a
    // point: either way finite images, and the DRR of an interior ray is its line integral. A D2VR
    // field's domain is a cylinder; rays at |y| = covered radius are tangent to it: same rule.
    const GaussianPhantom blob = small_blob();
    const Camera cam = ortho_along_x(5, 2.5);
    for (RenderMode mode : {RenderMode::drr, RenderMode::mip, RenderMode::dvr, RenderMode::isosurface}) {
        RenderSettings s = drr(0.02);
        s.mode = mode;
        s.iso_value = 0.5;
        s.transfer = TransferFunction(0.0, 2.0, 5.0);
        const RenderImage img = render(blob, cam, s);
        ASSERT_TRUE(all_finite(img)) << to_string(mode);
        if (mode == RenderMode::drr) {
            for (std::size_t j = 1; j < 4; ++j)
                for (std::size_t i = 1; i < 4; ++i) {
                    const Ray r = cam.ray(i, j);
                    EXPECT_NEAR(img.rgba[4 * (j * 5 + i)], blob_integral_in_box(r.o, r.d, 0.0), 1e-6);
                }
            for (std::size_t p = 0; p < 25; ++p) EXPECT_GE(img.rgba[4 * p], 0.0f);
        }
    }
    // D2VR: covered radius 1 (64 px over [-1, 1]); rays at y = +-1 are tangent to the cylinder.
    ScanOptions so;
    so.rows = so.cols = 32;
    const ProjectionSet set = scan(blob, uniform_geometry(16, 32, 32, 1.0, -1.0, 1.0), so);
    const ProjectionField pf(set);
    const GridField grid = GridField::reconstruct(pf, {8, 8, 8}, pf.bounds());
    for (const Field* f : {static_cast<const Field*>(&pf), static_cast<const Field*>(&grid)})
        for (RenderMode mode : {RenderMode::drr, RenderMode::mip, RenderMode::dvr, RenderMode::isosurface}) {
            RenderSettings s = drr(0.02);
            s.mode = mode;
            s.iso_value = 0.5;
            s.transfer = TransferFunction(0.0, 2.0, 5.0);
            EXPECT_TRUE(all_finite(render(*f, cam, s))) << f->name() << " " << to_string(mode);
        }
}

TEST(StabilityRays, CameraInsideTheVolume) {
    // A perspective camera at the blob's centre, looking along +x: rays start at the camera
    // (clip_start 0) inside the domain, so the centre pixel's DRR is the one-sided integral from
    // the centre to the box face: half the blob's line integral to 1e-6 relative; MIP there is the
    // peak A = 2 (the first sample is the centre); DVR and iso stay finite (no surface in front:
    // the field only falls from the camera outwards, so iso 0.5 sees the level set from inside).
    const GaussianPhantom f = small_blob();
    Camera cam = camera_with_axes({0, -1, 0}, {0, 0, 1}, {-1, 0, 0}, {0.1, -0.05, 0.0}, CameraType::perspective, 9, 1.0);
    RenderImage img = render(f, cam, drr(0.005));
    const Ray centre = cam.ray(4, 4);
    const double half = blob_integral_in_box(centre.o, centre.d, 0.0);
    EXPECT_NEAR(half, 0.5 * 2.0 * 0.15 * kSqrt2Pi, 1e-6);
    EXPECT_NEAR(img.rgba[4 * (4 * 9 + 4)], half, 1e-6 * half + 1e-7);
    RenderSettings s = drr(0.005);
    s.mode = RenderMode::mip;
    img = render(f, cam, s);
    EXPECT_NEAR(img.rgba[4 * (4 * 9 + 4)], 2.0f, 1e-5f);
    for (RenderMode mode : {RenderMode::dvr, RenderMode::isosurface}) {
        s.mode = mode;
        s.iso_value = 0.5;
        s.transfer = TransferFunction(0.0, 2.0, 5.0);
        img = render(f, cam, s);
        EXPECT_TRUE(all_finite(img));
        for (std::size_t p = 0; p < 81; ++p) EXPECT_LE(img.rgba[4 * p + 3], 1.0f);
    }
    // Inside a D2VR field's cylinder.
    ScanOptions so;
    so.rows = so.cols = 24;
    const ProjectionField pf(scan(f, uniform_geometry(12, 24, 24, 1.0, -1.0, 1.0), so));
    for (RenderMode mode : {RenderMode::drr, RenderMode::mip, RenderMode::dvr, RenderMode::isosurface}) {
        s.mode = mode;
        EXPECT_TRUE(all_finite(render(pf, cam, s))) << to_string(mode);
    }
}

TEST(StabilityRays, CameraOnAFace) {
    // The eye exactly on the face z = 1: looking in (-z), the centre pixel sees the whole blob
    // (the integral over z in [-1, 1], 1e-6 relative); looking out (+z), rays leave the box at
    // t = 0: at most one sample at the face (f ~ 1e-7 there), so the DRR is ~0 and finite.
    const GaussianPhantom f = small_blob();
    for (CameraType type : {CameraType::orthographic, CameraType::perspective}) {
        const Camera in = camera_with_axes({1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {0.1, -0.05, 1.0}, type, 5, 0.5);
        RenderImage img = render(f, in, drr(0.01));
        ASSERT_TRUE(all_finite(img));
        const Ray c = in.ray(2, 2);
        EXPECT_NEAR(img.rgba[4 * 12], blob_integral_in_box(c.o, c.d, 0.0), 1e-6);
        const Camera out = camera_with_axes({1, 0, 0}, {0, -1, 0}, {0, 0, -1}, {0.1, -0.05, 1.0}, type, 5, 0.5);
        img = render(f, out, drr(0.01));
        ASSERT_TRUE(all_finite(img));
        for (std::size_t p = 0; p < 25; ++p) EXPECT_LT(std::abs(img.rgba[4 * p]), 1e-6f);
    }
}

TEST(StabilityRays, OnePixelAndEmptyImages) {
    // A 1 x 1 orthographic image is the centre ray of the view: it equals the centre pixel of a
    // 3 x 3 image with the same ortho_scale bit for bit (the same ray, the same samples). A
    // resolution of 0 is refused by Camera.validate with the resolution in the message.
    const GaussianPhantom f = small_blob();
    Camera one = Camera::look_at({0.3, -2.0, 1.0}, {0.1, -0.05, 0.0}, {0, 0, 1}, CameraType::orthographic);
    one.resolution_x = one.resolution_y = 1;
    one.ortho_scale = 0.6;
    Camera three = one;
    three.resolution_x = three.resolution_y = 3;
    for (RenderMode mode : {RenderMode::drr, RenderMode::mip, RenderMode::dvr, RenderMode::isosurface}) {
        RenderSettings s = drr(0.01);
        s.mode = mode;
        s.iso_value = 0.5;
        s.transfer = TransferFunction(0.0, 2.0, 5.0);
        const RenderImage a = render(f, one, s), b = render(f, three, s);
        ASSERT_EQ(a.rgba.size(), 4u);
        for (int c = 0; c < 4; ++c) EXPECT_EQ(a.rgba[c], b.rgba[4 * 4 + c]) << to_string(mode);
    }
    for (auto [w, h] : {std::pair<std::size_t, std::size_t>{0, 4}, {4, 0}, {0, 0}}) {
        Camera z = one;
        z.resolution_x = w;
        z.resolution_y = h;
        try {
            render(f, z, drr(0.01));
            ADD_FAILURE() << w << " x " << h << " accepted";
        } catch (const InvalidArgument& e) {
            EXPECT_NE(std::string(e.what()).find("resolution"), std::string::npos) << e.what();
        }
    }
}

TEST(StabilityRays, StepsFromAMillionthOfTheBoxToBeyondIt) {
    // Steps from 1e-6 of the box (2e-6 mm: 1e6 samples on the ray) to 500 x the box. Below the
    // blob's sigma (0.15) the trapezoid DRR is exact to float rounding of the samples: the sum is
    // kept in double, so even 1e6 samples stay within 1e-6 relative. Beyond, the DRR aliases (a
    // documented consequence of sampling: with one or two samples on the ray it integrates the
    // faces), but stays finite and non-negative; DVR's alpha stays in [0, 1]. A step that would put
    // more than 1e9 samples on a ray through the field's box is refused (not silently truncated).
    const GaussianPhantom f = small_blob();
    Camera cam = camera_with_axes({1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {0.1, -0.05, 3.0}, CameraType::orthographic, 1, 0.1);
    const Ray c = cam.ray(0, 0);
    const double exact = blob_integral_in_box(c.o, c.d, 0.0);
    for (double step : {2e-6, 1e-4, 1e-2, 0.1, 1.0, 2.0, 10.0, 1000.0}) {
        RenderStats st;
        const RenderImage img = render(f, cam, drr(step), &st);
        ASSERT_TRUE(all_finite(img)) << step;
        if (step <= 0.1) {
            EXPECT_NEAR(img.rgba[0], exact, 1e-6 * exact) << "step " << step << " samples " << st.samples;
        }
        EXPECT_GE(img.rgba[0], 0.0f);
        RenderSettings s = drr(step);
        s.mode = RenderMode::dvr;
        s.transfer = TransferFunction(0.0, 2.0, 5.0);
        const RenderImage d = render(f, cam, s);
        ASSERT_TRUE(all_finite(d));
        EXPECT_GE(d.rgba[3], 0.0f);
        EXPECT_LE(d.rgba[3], 1.0f);
    }
    try {
        render(f, cam, drr(1e-9));
        ADD_FAILURE() << "a step of 1e-9 mm (3.5e9 samples per ray) was accepted";
    } catch (const InvalidArgument& e) {
        EXPECT_NE(std::string(e.what()).find("step_mm"), std::string::npos) << e.what();
    }
}

// ---------------------------------------------------------------------------------------------
// Stiff media and steep transfer functions

TEST(StabilityStiff, OpaqueWithinOneStepIsExactAtAnyStep) {
    // sigma = kMaxSigma (1e30 / mm, what opacity 1 or sigma = inf become): alpha = 1 - exp(-sigma
    // dt) = 1 exactly for any dt >= 1e-20 mm, sigma dt never overflows (1e30 * 1000 = 1e33 <
    // 3.4e38; beyond, exp(-inf) = 0 is still exact), T becomes exactly 0 at the first visible
    // sample, so the pixel is exactly that sample's colour with alpha exactly 1 and the ray stops
    // there (early termination, a handful of samples). Same with pre-integration.
    const GaussianPhantom f = small_blob();
    Camera cam = camera_with_axes({1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {0.1, -0.05, 3.0}, CameraType::orthographic, 4, 0.1);
    for (bool pre : {false, true})
        for (double step : {1e-5, 0.01, 0.5, 1000.0}) {
            RenderSettings s;
            s.mode = RenderMode::dvr;
            s.step_mm = step;
            s.preintegrated = pre;
            s.culling = CullingPolicy::off;
            s.transfer = TransferFunction({{0.2f, 0.4f, 0.6f, std::numeric_limits<float>::infinity()},
                                           {0.2f, 0.4f, 0.6f, std::numeric_limits<float>::infinity()}},
                                          0.0, 2.0);
            RenderStats st;
            const RenderImage img = render(f, cam, s, &st);
            for (std::size_t p = 0; p < 16; ++p) {
                EXPECT_EQ(img.rgba[4 * p + 3], 1.0f) << step << " pre " << pre;
                EXPECT_NEAR(img.rgba[4 * p + 0], 0.2f, 1e-7f);
                EXPECT_NEAR(img.rgba[4 * p + 2], 0.6f, 1e-7f);
            }
            if (step < 0.5) {
                EXPECT_EQ(st.early_terminations, 16u) << step;
            }
            EXPECT_LE(st.samples, 16u * 300u) << step;  // vs 2 / 1e-5 = 2e5 samples per ray
        }
}

TEST(StabilityStiff, InfiniteExtinctionControlPointsAreClamped) {
    // sigma = inf at a control point means "opaque at once" (kMaxSigma): interpolating towards it
    // must give huge finite extinctions, not inf - inf = NaN (which the LUT check then refused with
    // "extinction must be >= 0; got -nan"). Found by the property sweep.
    const float inf = std::numeric_limits<float>::infinity();
    const TransferFunction tf = TransferFunction::from_points(
        {{0.0, {0, 0, 0, 0}}, {0.5, {1, 1, 1, inf}}, {1.0, {1, 1, 1, 2}}}, 65);
    for (std::size_t k = 0; k < tf.size(); ++k) {
        const float sigma = tf.table()[4 * k + 3];
        EXPECT_TRUE(sigma >= 0.0f && sigma <= TransferFunction::kMaxSigma) << k << " " << sigma;
    }
    EXPECT_EQ(tf.table()[4 * 32 + 3], TransferFunction::kMaxSigma);
    EXPECT_EQ(tf.alpha(0.5f, 1e-6f), 1.0f);
}

namespace {

// The Gaussian sphere exp(-r^2 / (2 0.3^2)) seen by a perspective camera from an oblique
// direction (so every ray meets the sample grid with its own phase: with parallel rays the entry
// and exit errors of point sampling are the same for all pixels and can cancel by accident), and
// a LUT of N entries over [0, 1] (entry k at k / (N - 1)). Reference opacity of a ray: 1 - exp(-tau),
// tau = int sigma(f(t)) dt, computed once: f along the ray is exp(-(b^2 + s^2) / (2 0.09)) with b
// the ray's distance from the centre, and sigma(f) is integrated by adaptive Gauss-Kronrod between
// its kinks (in double: the LUT interpolated exactly, not through float lookups).
struct TfScene {
    GaussianPhantom field{{Gaussian{{0, 0, 0}, 0.3, 1.0}}, kUnitBox};
    std::vector<std::array<float, 4>> lut;
    TransferFunction tf;
    Camera cam;
    std::size_t res = 24;
    std::vector<double> ref;  // reference alpha per pixel

    explicit TfScene(std::vector<std::array<float, 4>> l) : lut(l), tf(l, 0.0, 1.0) {
        cam = Camera::frame_box(Aabb{{-0.4, -0.4, -0.4}, {0.4, 0.4, 0.4}}, 0.37, 0.29, res, res,
                                CameraType::perspective, 50.0, 1.0);
        std::vector<double> kinks;  // values where sigma's slope changes
        for (std::size_t k = 1; k + 1 < lut.size(); ++k)
            if (lut[k - 1][3] - 2 * lut[k][3] + lut[k + 1][3] != 0.0f) kinks.push_back(double(k) / double(lut.size() - 1));
        for (std::size_t j = 0; j < res; ++j)
            for (std::size_t i = 0; i < res; ++i) ref.push_back(1.0 - std::exp(-tau(cam.ray(i, j), kinks)));
    }
    double sigma(double v) const {
        const double last = double(lut.size() - 1);
        const double s = std::clamp(v * last, 0.0, last);
        const std::size_t k = std::min<std::size_t>(std::size_t(s), lut.size() - 2);
        return lut[k][3] + (s - double(k)) * (double(lut[k + 1][3]) - lut[k][3]);
    }
    double tau(const Ray& r, const std::vector<double>& kinks) const {
        double od = 0.0, oo = 0.0;  // the centre is the origin
        for (int a = 0; a < 3; ++a) od += r.o[a] * r.d[a], oo += r.o[a] * r.o[a];
        const double b2 = std::max(0.0, oo - od * od);
        auto sigma_at = [&](double s) { return sigma(std::exp(-(b2 + s * s) / (2 * 0.09))); };
        std::vector<double> cuts{0.0, 0.9};  // sigma = 0 beyond 0.9 (f < 1e-2 there)
        for (double v : kinks) {
            const double s2 = -2 * 0.09 * std::log(v) - b2;
            if (s2 > 0 && s2 < 0.81) cuts.push_back(std::sqrt(s2));
        }
        std::sort(cuts.begin(), cuts.end());
        double t = 0.0;
        for (std::size_t k = 1; k < cuts.size(); ++k)
            if (cuts[k] > cuts[k - 1]) t += integrate_adaptive(sigma_at, cuts[k - 1], cuts[k], 1e-10);
        return 2.0 * t;  // symmetric about the closest approach
    }
    // RMS over pixels of the rendered alpha against the reference.
    double rms_error(double step, bool pre) const {
        RenderSettings s;
        s.mode = RenderMode::dvr;
        s.step_mm = step;
        s.preintegrated = pre;
        s.early_termination = 1.0;
        s.transfer = tf;
        const RenderImage img = render(field, cam, s);
        double e2 = 0.0;
        for (std::size_t p = 0; p < res * res; ++p) {
            const double d = img.rgba[4 * p + 3] - ref[p];
            e2 += d * d;
        }
        return std::sqrt(e2 / double(res * res));
    }
};

std::vector<std::array<float, 4>> step_lut(float sigma) {
    // sigma = 0 up to f = 0.500, sigma = S from f = 0.501: a step one LUT entry (0.001) wide,
    // 0.0005 mm along a ray (|grad f| = 2 / mm there): far below every step tested.
    std::vector<std::array<float, 4>> lut(1001, {1, 1, 1, 0});
    for (int k = 501; k <= 1000; ++k) lut[k][3] = sigma;
    return lut;
}

std::vector<std::array<float, 4>> shell_lut(float sigma) {
    // sigma > 0 only for f in (0.50, 0.52), peaking at 0.51: a thin shell of the sphere.
    std::vector<std::array<float, 4>> lut(101, {1, 1, 1, 0});
    lut[51][3] = sigma;
    return lut;
}

}  // namespace

TEST(StabilityStiff, SteepTransferFunctionConvergesAsTheStepShrinks) {
    // A near-discontinuous TF (sigma jumps 0 -> 1 / mm over 0.1 % of the value range) on a smooth
    // sphere. Point sampling is the rectangle rule on a (nearly) discontinuous integrand: first
    // order, the error is a fraction of a step of S at each of the two crossings. Pre-integration
    // integrates the TF exactly over each step along the linear interpolant of f, so its error is
    // that of the interpolant, O(dt^2). Measured orders over dt = 0.04 ... 0.005 (log2 of the
    // error ratio per halving, fitted): point in [0.6, 1.5], pre-integrated >= 1.6; and
    // pre-integration is more accurate at every step. (Measured: point 3.5e-3, 2.3e-3, 8.4e-4,
    // 4.2e-4, order 1.0; pre-integrated 5.6e-4, 1.3e-4, 3.2e-5, 8.1e-6, order 2.0.)
    const TfScene sc(step_lut(1.0f));
    const double steps[] = {0.04, 0.02, 0.01, 0.005};
    double lp[4], lq[4];
    for (int k = 0; k < 4; ++k) {
        const double ep = sc.rms_error(steps[k], false), eq = sc.rms_error(steps[k], true);
        lp[k] = std::log2(ep);
        lq[k] = std::log2(eq);
        EXPECT_LT(eq, ep) << "step " << steps[k];
    }
    auto slope = [](const double* y) {  // least squares against x = 0, 1, 2, 3 halvings
        double sy = 0, sxy = 0;
        for (int k = 0; k < 4; ++k) sy += y[k], sxy += k * y[k];
        return -(sxy - 1.5 * sy) / 5.0;
    };
    const double order_point = slope(lp), order_pre = slope(lq);
    EXPECT_GT(order_point, 0.6);
    EXPECT_LT(order_point, 1.5);
    EXPECT_GT(order_pre, 1.6);
}

TEST(StabilityStiff, PreintegrationRemovesSlabArtefactsOfAThinShell) {
    // A TF that is opaque only in a thin shell (f in (0.50, 0.52): ~0.01 mm thick at |grad f| =
    // 2 / mm) rendered at a practical step (0.02 mm, about half a detector pixel of a 64 px scan of
    // the unit cube): point samples fall into the shell or jump over it depending on the ray,
    // which draws concentric "slab" rings. Pre-integration sees the shell on every step that
    // crosses it: its error must be below a fifth of point sampling's (measured: 0.095 vs 5.0e-4,
    // 190x lower), and at a fine step (0.0025) it is within 1e-2 of the reference (3e-6 measured;
    // point sampling there: 1e-3).
    const TfScene sc(shell_lut(60.0f));
    const double before = sc.rms_error(0.02, false), after = sc.rms_error(0.02, true);
    EXPECT_LT(after, 0.2 * before) << "point " << before << " pre-integrated " << after;
    EXPECT_LT(sc.rms_error(0.0025, true), 0.01);
}

TEST(TransferFunctionSegment, IsTheExactMeanOverTheValueRange) {
    // segment(a, b) = (int_a^b sigma, int_a^b c sigma / int sigma) / (b - a) over the
    // piecewise-linear LUT, clamped outside the window; compared with a 20000-point midpoint
    // rule on lookup() (error ~ (b - a)^2 / n^2 * |sigma''| on each piece; the kinks cost at most
    // one cell: 1 / n of the largest jump). Symmetric in (a, b); a == b is lookup(a).
    const TransferFunction tf({{0, 0, 0, 0}, {1, 0, 0, 2}, {0, 1, 0, 0}, {0, 0, 1, 8}, {1, 1, 1, 8}}, 0.0, 1.0);
    std::mt19937_64 rng(21);
    std::uniform_real_distribution<float> v(-0.3f, 1.3f);
    for (int trial = 0; trial < 200; ++trial) {
        const float a = v(rng), b = trial % 10 == 0 ? a : v(rng);
        float seg[4], rev[4];
        tf.segment(a, b, seg);
        tf.segment(b, a, rev);
        for (int c = 0; c < 4; ++c) EXPECT_EQ(seg[c], rev[c]);
        if (a == b) {
            float e[4];
            tf.lookup(a, e);
            for (int c = 0; c < 4; ++c) EXPECT_EQ(seg[c], e[c]);
            continue;
        }
        const int n = 20000;
        double is = 0, ic[3] = {0, 0, 0};
        for (int k = 0; k < n; ++k) {
            float e[4];
            tf.lookup(float(a + (b - a) * (k + 0.5) / n), e);
            is += e[3] / n;
            for (int c = 0; c < 3; ++c) ic[c] += double(e[c]) * e[3] / n;
        }
        EXPECT_NEAR(seg[3], is, 2e-3 * 8.0) << a << " " << b;
        if (is > 0.05) {
            for (int c = 0; c < 3; ++c) EXPECT_NEAR(seg[c], ic[c] / is, 5e-3) << a << " " << b;
        }
    }
}

TEST(TransferFunctionSegment, InvisibleRangesAreExactlyZeroAndExtremesStayFinite) {
    // Wherever max_sigma(lo, hi) == 0 (the octree's culling test), segment() over any [a, b]
    // inside [lo, hi] is exactly 0: pre-integrated DVR may skip culled runs. NaN gives zeros; inf
    // and +-1e30 values are "far beyond the window" (the end entries' sigma and colour); sigma =
    // inf entries stay at kMaxSigma, never NaN.
    const TransferFunction tf = TransferFunction::from_points(
        {{0.0, {0, 0, 0, 0}}, {0.4, {0, 0, 0, 0}}, {0.45, {1, 0, 0, 5}}, {0.55, {1, 0, 0, 5}}, {0.6, {0, 0, 0, 0}},
         {1.0, {0, 0, 0, 0}}},
        64);
    std::mt19937_64 rng(22);
    std::uniform_real_distribution<float> v(-0.5f, 1.5f);
    int zero_ranges = 0;
    for (int trial = 0; trial < 2000; ++trial) {
        const float a = v(rng), b = v(rng), lo = std::min(a, b), hi = std::max(a, b);
        if (tf.max_sigma(lo, hi) != 0.0f) continue;
        ++zero_ranges;
        float out[4];
        tf.segment(a, b, out);
        EXPECT_EQ(out[3], 0.0f) << a << " " << b;
    }
    EXPECT_GT(zero_ranges, 100);
    const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
    float out[4];
    tf.segment(nan, 0.5f, out);
    for (float x : out) EXPECT_EQ(x, 0.0f);
    for (auto [a, b] : {std::pair<float, float>{-inf, inf}, {0.5f, inf}, {-1e30f, 1e30f}, {-inf, -inf}}) {
        tf.segment(a, b, out);
        for (float x : out) EXPECT_TRUE(std::isfinite(x)) << a << " " << b;
    }
    const TransferFunction stiff({{1, 1, 1, inf}, {1, 1, 1, inf}}, 0.0, 1.0);
    stiff.segment(0.2f, 0.7f, out);
    EXPECT_EQ(out[3], TransferFunction::kMaxSigma);
    EXPECT_EQ(out[0], 1.0f);
}

TEST(StabilityPreintegration, CullingDoesNotChangePreintegratedImages) {
    // Pre-integration reads the samples on both sides of each step, so the renderer widens every
    // visible run by one sample each side; steps between two culled samples stay invisible
    // because consecutive culled nodes share a boundary point whose value lies in both nodes'
    // bounds: their transparent ranges overlap and cover the step's value range (for any kernel,
    // nearest included). Images with and without the octree must be equal bit for bit, for a
    // D2VR field and its grid, with a thin-shell TF (the hardest: transparent almost everywhere).
    ScanOptions so;
    so.rows = 20;
    so.cols = 24;
    const GaussianPhantom g({Gaussian{{0.2, 0.1, 0.1}, 0.25, 1.0}, Gaussian{{-0.3, -0.2, -0.2}, 0.2, 0.7}}, kUnitBox);
    const ProjectionSet set = scan(g, uniform_geometry(24, 20, 24, 1.0, -1.0, 1.0), so);
    const ProjectionField pf(set);
    const GridField grid = GridField::reconstruct(pf, {16, 16, 16}, pf.bounds());
    const TransferFunction shell = TransferFunction::from_points(
        {{0.0, {0, 0, 0, 0}}, {0.45, {0, 0, 0, 0}}, {0.5, {1, 0.5f, 0.2f, 40}}, {0.55, {0, 0, 0, 0}}, {1.0, {0, 0, 0, 0}}},
        128, OpacityUnit::extinction, 1.0, 0.0, 1.0);
    for (const Field* f : {static_cast<const Field*>(&pf), static_cast<const Field*>(&grid)})
        for (double az : {0.3, 1.9})
            for (double step : {0.0, 0.05}) {
                const Camera cam = Camera::frame_box(f->bounds(), az, 0.4, 20, 20, CameraType::perspective);
                RenderSettings s;
                s.mode = RenderMode::dvr;
                s.preintegrated = true;
                s.step_mm = step;
                s.transfer = shell;
                s.culling = CullingPolicy::off;
                const RenderImage off = render(*f, cam, s);
                s.culling = CullingPolicy::on;
                RenderStats st;
                const RenderImage on = render(*f, cam, s, &st);
                EXPECT_GT(st.cells_culled, 0u);
                ASSERT_EQ(off.rgba.size(), on.rgba.size());
                std::size_t differ = 0;
                for (std::size_t k = 0; k < on.rgba.size(); ++k) differ += on.rgba[k] != off.rgba[k];
                EXPECT_EQ(differ, 0u) << f->name() << " az " << az << " step " << step;
            }
}

// ---------------------------------------------------------------------------------------------
// Isosurfaces

TEST(StabilityIso, IsoValueOnAPlateauHitsThePlateauEdge) {
    // f = 1 exactly on the ball r <= 1/2 and iso = 1: values equal to the iso value count as
    // "above", so a ray from outside crosses where f first reaches 1, the plateau's edge. The
    // refined hit lies within refine_tolerance * dt (+ float rounding of r, 1e-6) of the sphere
    // r = 1/2, and shading there is finite (the gradient jumps from -2 r^ to 0 across the edge).
    const PlateauField f;
    RenderSettings s;
    s.iso_value = 1.0;
    s.step_mm = 0.03;
    Camera cam = camera_with_axes({1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {0, 0, 3}, CameraType::orthographic, 9, 0.8);
    RenderStats st;
    const RenderImage img = render(f, cam, s, &st);
    ASSERT_TRUE(all_finite(img));
    std::size_t hits = 0;
    for (std::size_t j = 0; j < 9; ++j)
        for (std::size_t i = 0; i < 9; ++i) {
            const Ray r = cam.ray(i, j);
            const double b2 = r.o[0] * r.o[0] + r.o[1] * r.o[1];
            if (b2 >= 0.25) continue;
            ++hits;
            const double t_exact = r.o[2] - std::sqrt(0.25 - b2);
            EXPECT_NEAR(img.depth[j * 9 + i], t_exact, s.refine_tolerance * s.step_mm + 1e-5) << i << " " << j;
        }
    EXPECT_EQ(st.iso_hits, hits);
}

TEST(StabilityIso, IsoValuesOutsideTheDataFindNothing) {
    // Iso values above the field's maximum or below its minimum (down to +-1e30): no crossing, so
    // the background everywhere, depth = +inf, no NaN; with a D2VR field the octree culls the whole
    // volume (the iso value is outside every node's bounds), so almost no samples are taken.
    ScanOptions so;
    so.rows = so.cols = 24;
    const GaussianPhantom g = small_blob();
    const ProjectionField pf(scan(g, uniform_geometry(16, 24, 24, 1.0, -1.0, 1.0), so));
    const Camera cam = Camera::frame_box(pf.bounds(), 0.5, 0.3, 12, 12, CameraType::perspective);
    for (double iso : {5.0, -3.0, 1e30, -1e30}) {
        for (const Field* f : {static_cast<const Field*>(&g), static_cast<const Field*>(&pf)}) {
            RenderSettings s;
            s.iso_value = iso;
            RenderStats st;
            const RenderImage img = render(*f, cam, s, &st);
            EXPECT_EQ(st.iso_hits, 0u) << iso;
            for (float x : img.rgba) EXPECT_EQ(x, 0.0f);
            for (float x : img.depth) EXPECT_EQ(x, std::numeric_limits<float>::infinity());
            if (f == &pf) {
                EXPECT_GT(st.cells_culled, 0u);
                EXPECT_LE(st.samples, 2u * st.rays);  // a culled run costs its first and last sample
            }
        }
    }
}

TEST(StabilityIso, ZeroGradientFallsBackToTheViewFacingNormal) {
    // A jump (f = 0 | 1 at x = 0) has gradient 0: no normal. Documented fallback: the normal faces
    // the viewer (n = -d), so with the default headlight n.l = n.h = 1 and the pixel is
    // colour (ambient + diffuse) + specular exactly; the hit is at x = 0 (depth 3 from x = -3).
    const StepField f;
    RenderSettings s;
    s.iso_value = 0.5;
    s.step_mm = 0.01;
    const Camera cam = ortho_along_x(3, 0.6);
    const RenderImage img = render(f, cam, s);
    const float expected = s.surface_color[0] * (s.shading.ambient + s.shading.diffuse) + s.shading.specular;
    for (std::size_t p = 0; p < 9; ++p) {
        EXPECT_NEAR(img.rgba[4 * p], expected, 1e-6f);
        EXPECT_EQ(img.rgba[4 * p + 3], 1.0f);
        EXPECT_NEAR(img.depth[p], 3.0, s.refine_tolerance * s.step_mm + 1e-6);
    }
    // DVR shading with a zero gradient leaves the colour unlit (factor 1), not NaN.
    s.mode = RenderMode::dvr;
    s.dvr_shade = true;
    s.transfer = TransferFunction({{0.5f, 0.5f, 0.5f, 0.0f}, {0.5f, 0.5f, 0.5f, 1000.0f}}, 0.0, 1.0);
    const RenderImage d = render(f, cam, s);
    const float a = 1.0f - std::exp(-1000.0f * 0.01f);  // the first sample at x >= 0, then early stop
    for (std::size_t p = 0; p < 9; ++p) {
        EXPECT_NEAR(d.rgba[4 * p], 0.5f * a, 1e-6f);
        EXPECT_NEAR(d.rgba[4 * p + 3], a, 1e-6f);
    }
}
