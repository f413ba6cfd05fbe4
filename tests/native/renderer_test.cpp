// SPDX-License-Identifier: GPL-3.0-or-later
// Renderer: isosurface hits at analytic distances, DVR against its discrete model (and stiff
// media), MIP peaks, DRR against exact line integrals and against the measured projections of a
// scan, demand-driven work (no gradients for MIP), cancellation, progress, errors.
#include <d2vr/error.hpp>
#include <d2vr/image_io.hpp>
#include <d2vr/metrics.hpp>
#include <d2vr/minmax_octree.hpp>
#include <d2vr/phantom.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/renderer.hpp>
#include <d2vr/scanner.hpp>

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <tuple>
#include <limits>
#include <mutex>

using namespace d2vr;

namespace {

// Counts what the renderer asks of a field; forwards to an inner field.
class CountingField final : public Field {
public:
    explicit CountingField(const Field& inner) : m_inner(inner) {}
    void values(const float* p, std::size_t n, float* out) const override {
        m_values += n;
        m_inner.values(p, n, out);
    }
    void gradients(const float* p, std::size_t n, float* out) const override {
        m_gradients += n;
        m_inner.gradients(p, n, out);
    }
    Aabb bounds() const override { return m_inner.bounds(); }
    bool clip_ray(const std::array<double, 3>& o, const std::array<double, 3>& d, double& t0,
                  double& t1) const override {
        return m_inner.clip_ray(o, d, t0, t1);
    }
    double lookups_per_value() const override { return m_inner.lookups_per_value(); }
    std::string name() const override { return "counting " + m_inner.name(); }
    mutable std::atomic<std::uint64_t> m_values{0}, m_gradients{0};

private:
    const Field& m_inner;
};

// f = c inside the box, NaN outside.
class ConstantField final : public Field {
public:
    ConstantField(float c, Aabb box) : m_c(c), m_box(box) {}
    void values(const float* p, std::size_t n, float* out) const override {
        for (std::size_t k = 0; k < n; ++k) out[k] = m_box.contains(p[3 * k], p[3 * k + 1], p[3 * k + 2]) ? m_c : kNaN;
    }
    void gradients(const float*, std::size_t n, float* out) const override {
        for (std::size_t k = 0; k < 3 * n; ++k) out[k] = 0.0f;
    }
    Aabb bounds() const override { return m_box; }
    std::string name() const override { return "constant"; }

private:
    float m_c;
    Aabb m_box;
};

class ThrowingField final : public Field {
public:
    void values(const float*, std::size_t, float*) const override {
        throw_error<InvalidArgument>("ThrowingField.values: refused");
    }
    void gradients(const float*, std::size_t, float*) const override {}
    Aabb bounds() const override { return Aabb{{-1, -1, -1}, {1, 1, 1}}; }
    std::string name() const override { return "throwing"; }
};

const Aabb kUnitBox{{-1, -1, -1}, {1, 1, 1}};

GaussianPhantom sphere_blob(double sigma = 0.3) { return GaussianPhantom({Gaussian{{0, 0, 0}, sigma, 1.0}}, kUnitBox); }

Camera ortho_down_z(std::size_t res, double scale) {
    Camera c = Camera::look_at({0, 0, 3}, {0, 0, 0}, {0, 1, 0}, CameraType::orthographic);
    c.resolution_x = c.resolution_y = res;
    c.ortho_scale = scale;
    c.clip_start_mm = 0.0;
    c.clip_end_mm = 100.0;
    return c;
}

bool has_note(const RenderStats& st, const std::string& s) {
    for (const auto& x : st.skipped)
        if (x.find(s) != std::string::npos) return true;
    return false;
}

}  // namespace

TEST(Renderer, IsoHitsGaussianSphereAtAnalyticDistance) {
    // Level set 0.5 of exp(-r^2 / (2 s^2)): the sphere r = s sqrt(2 ln 2). The refined hit must lie
    // within refine_tolerance * dt of the exact ray-sphere distance, plus the float rounding of the
    // sample points (a few ulps of |p| + t ~ 4: 4 * 2^-21 < 2e-6) divided by ... (|grad f| ~ 2 here,
    // and the field value rounding 6e-8 / 2 is far below).
    const GaussianPhantom f = sphere_blob(0.3);
    const double r = 0.3 * std::sqrt(2.0 * std::log(2.0));
    RenderSettings s;
    s.mode = RenderMode::isosurface;
    s.iso_value = 0.5;
    s.step_mm = 0.02;
    s.refine_tolerance = 1e-4;
    const double tol = s.refine_tolerance * s.step_mm + 2e-6;
    for (CameraType type : {CameraType::orthographic, CameraType::perspective}) {
        Camera cam = type == CameraType::orthographic
                         ? ortho_down_z(24, 1.0)
                         : Camera::frame_box(Aabb{{-0.4, -0.4, -0.4}, {0.4, 0.4, 0.4}}, 0.3, 0.5, 24, 24, type, 50.0);
        RenderStats st;
        const RenderImage img = render(f, cam, s, &st);
        std::size_t hits = 0;
        for (std::size_t j = 0; j < 24; ++j)
            for (std::size_t i = 0; i < 24; ++i) {
                const Ray ray = cam.ray(i, j);
                // |o + t d|^2 = r^2 -> t = -o.d - sqrt((o.d)^2 - |o|^2 + r^2)
                const double od = ray.o[0] * ray.d[0] + ray.o[1] * ray.d[1] + ray.o[2] * ray.d[2];
                const double oo = ray.o[0] * ray.o[0] + ray.o[1] * ray.o[1] + ray.o[2] * ray.o[2];
                const double disc = od * od - oo + r * r;
                const float depth = img.depth[j * 24 + i];
                const float alpha = img.rgba[4 * (j * 24 + i) + 3];
                if (disc > 0.02 * r * r) {  // clearly hits (grazing rays may fall between samples)
                    ++hits;
                    const double t = -od - std::sqrt(disc);
                    EXPECT_NEAR(depth, t, tol) << to_string(type) << " pixel " << i << "," << j;
                    EXPECT_EQ(alpha, 1.0f);
                } else if (disc < 0) {
                    EXPECT_TRUE(std::isinf(depth));
                    EXPECT_EQ(alpha, 0.0f);
                }
            }
        EXPECT_GT(hits, 50u);
        EXPECT_GE(st.iso_hits, hits);
        EXPECT_EQ(st.gradient_evaluations, st.iso_hits);  // one gradient per shaded hit
    }
}

TEST(Renderer, IsoIsTwoSidedAndShadedByTheHeadlight) {
    // Seen from outside, the blob's gradient points inwards (f decreases outward); two-sided shading
    // flips it to face the viewer, so the centre pixel gets full diffuse + specular:
    // colour = c (ambient + diffuse) + specular (n = l = h).
    const GaussianPhantom f = sphere_blob(0.3);
    RenderSettings s;
    s.step_mm = 0.01;
    const Camera cam = ortho_down_z(3, 0.3);
    const RenderImage img = render(f, cam, s);
    const float* px = &img.rgba[4 * (1 * 3 + 1)];
    const float expected = s.surface_color[0] * (s.shading.ambient + s.shading.diffuse) + s.shading.specular;
    EXPECT_NEAR(px[0], expected, 1e-4f);
    EXPECT_EQ(px[3], 1.0f);
}

TEST(Renderer, DvrShadingIsTwoSidedWithAnUntintedHighlight) {
    // Specular only (ambient = diffuse = 0, shininess 1), headlight, a dark red medium of constant
    // extinction: on the centre ray the blob's gradient lies along the ray, pointing away from the
    // viewer in the front half (a back face) and towards it in the back half. Two-sided shading
    // (docs/rendering_model.md) flips the normal before n.l AND n.h, so every sample has n = l = h
    // and shades to the white highlight k_s = 1, untinted: rgb = alpha in every channel. (Before:
    // the front half lost its highlight, n.h < 0, and the rest was tinted red: green stayed 0.)
    // Tolerance: each sample's shaded colour is 1 to a few ulp (the ray is along z to rounding);
    // C and 1 - T then differ by float rounding over ~160 steps, < 160 * 2 * 6e-8 ~ 2e-5.
    const GaussianPhantom f = sphere_blob(0.3);
    RenderSettings s;
    s.mode = RenderMode::dvr;
    s.dvr_shade = true;
    s.step_mm = 0.0123;  // no sample at z = 0 exactly, where the gradient vanishes
    s.early_termination = 1.0;
    s.shading.ambient = s.shading.diffuse = 0.0f;
    s.shading.specular = 1.0f;
    s.shading.shininess = 1.0f;
    s.transfer = TransferFunction({{{0.2f, 0.0f, 0.0f, 0.5f}}, {{0.2f, 0.0f, 0.0f, 0.5f}}}, 0.0, 2.0);
    const Camera cam = ortho_down_z(3, 0.3);
    const RenderImage img = render(f, cam, s);
    const float* px = &img.rgba[4 * (1 * 3 + 1)];
    ASSERT_GT(px[3], 0.5f);
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(px[c], px[3], 2e-5f) << "channel " << c;
}

TEST(Renderer, DvrOfUniformSlabMatchesDiscreteModel) {
    // A constant field over [-0.5, 0.5]^3 seen along z: the ray has n = floor(1 / dt) + 1 samples,
    // each of opacity a = 1 - exp(-sigma dt): alpha = 1 - (1 - a)^n and colour = c alpha.
    const ConstantField f(1.0f, Aabb{{-0.5, -0.5, -0.5}, {0.5, 0.5, 0.5}});
    RenderSettings s;
    s.mode = RenderMode::dvr;
    s.step_mm = 0.125;  // exact in binary: n = 9
    s.early_termination = 1.0;
    const float sigma = 3.0f;
    s.transfer = TransferFunction({{{1, 0.5f, 0.25f, sigma}}, {{1, 0.5f, 0.25f, sigma}}}, 0.0, 2.0);
    const Camera cam = ortho_down_z(4, 0.5);
    RenderStats st;
    const RenderImage img = render(f, cam, s, &st);
    const float a = 1.0f - std::exp(-sigma * 0.125f);
    float T = 1.0f;
    for (int k = 0; k < 9; ++k) T *= 1.0f - a;
    for (std::size_t p = 0; p < 16; ++p) {
        EXPECT_NEAR(img.rgba[4 * p + 3], 1.0f - T, 1e-6f);
        EXPECT_NEAR(img.rgba[4 * p + 0], 1.0f - T, 1e-6f);
        EXPECT_NEAR(img.rgba[4 * p + 1], 0.5f * (1.0f - T), 1e-6f);
    }
    EXPECT_EQ(st.samples, 16u * 9u);
    EXPECT_TRUE(has_note(st, "gradients: not needed"));
}

TEST(Renderer, DvrStiffMediumIsExactlyOpaque) {
    // Opacity 1 per step -> sigma = kMaxSigma: the first sample absorbs everything. alpha = 1 and
    // colour = the LUT colour exactly, no NaN, and the ray terminates early.
    const ConstantField f(1.0f, Aabb{{-0.5, -0.5, -0.5}, {0.5, 0.5, 0.5}});
    RenderSettings s;
    s.mode = RenderMode::dvr;
    s.step_mm = 0.05;
    s.transfer = TransferFunction({{{0.2f, 0.4f, 0.6f, 1}}, {{0.2f, 0.4f, 0.6f, 1}}}, 0.0, 2.0,
                                  OpacityUnit::opacity_per_step, 0.05);
    RenderStats st;
    const RenderImage img = render(f, ortho_down_z(4, 0.5), s, &st);
    for (std::size_t p = 0; p < 16; ++p) {
        EXPECT_EQ(img.rgba[4 * p + 3], 1.0f);
        EXPECT_EQ(img.rgba[4 * p + 0], 0.2f);
        EXPECT_EQ(img.rgba[4 * p + 2], 0.6f);
    }
    EXPECT_EQ(st.early_terminations, 16u);
    EXPECT_LT(st.samples, 16u * 21u);  // far fewer than the 21 samples per ray
}

TEST(Renderer, MipFindsThePeakAndNeverEvaluatesGradients) {
    // The sample nearest the centre is at most dt/2 away: mip >= exp(-(dt/2)^2 / (2 s^2)).
    const GaussianPhantom g = sphere_blob(0.3);
    const CountingField f(g);
    RenderSettings s;
    s.mode = RenderMode::mip;
    s.step_mm = 0.02;
    RenderStats st;
    const RenderImage img = render(f, ortho_down_z(3, 0.01), s, &st);
    const float centre = img.rgba[4 * 4];
    EXPECT_LE(centre, 1.0f);
    EXPECT_GE(centre, std::exp(-0.01 * 0.01 / (2 * 0.09)) - 1e-6);
    EXPECT_EQ(f.m_gradients.load(), 0u);
    EXPECT_EQ(st.gradient_evaluations, 0u);
    EXPECT_EQ(st.samples, f.m_values.load());
    EXPECT_TRUE(has_note(st, "gradients: not needed (mip)"));
    EXPECT_TRUE(has_note(st, "transfer function: not needed (mip)"));
    EXPECT_TRUE(has_note(st, "octree: not available for"));  // an analytic field: no bounds
}

TEST(Renderer, DrrOfGaussianMatchesExactLineIntegral) {
    // For a Gaussian (s = 0.15) well inside the box, the trapezoid rule with h = dt < s is
    // spectrally accurate (error ~ exp(-2 pi^2 s^2 / h^2) ~ 1e-48) and the tails beyond the box are
    // exp(-1 / (2 s^2)) ~ 2e-10: what remains is float rounding of the samples (6e-8 relative).
    const GaussianPhantom f({Gaussian{{0.1, -0.05, 0.0}, 0.15, 2.0}}, kUnitBox);
    RenderSettings s;
    s.mode = RenderMode::drr;
    s.step_mm = 0.02;
    const Camera cam = ortho_down_z(8, 0.6);
    RenderStats st;
    const RenderImage img = render(f, cam, s, &st);
    for (std::size_t j = 0; j < 8; ++j)
        for (std::size_t i = 0; i < 8; ++i) {
            const Ray ray = cam.ray(i, j);
            const double exact = f.line_integral(ray.o, ray.d);
            EXPECT_NEAR(img.rgba[4 * (j * 8 + i)], exact, 1e-6 * 2.0 * 0.15 * 2.5066 + 1e-7);
        }
    EXPECT_TRUE(has_note(st, "octree: not useful for drr"));
}

TEST(Renderer, DrrOfProjectionFieldReproducesMeasuredProjections) {
    // A ray along a detector ray of view i through pixel (r, c) integrates the FBP field along the
    // same line the scanner integrated the phantom: the difference is the integral of the FBP
    // error e = f_fbp - f along the chord inside the domain, |.| <= L max|e|. max|e| is measured
    // on random points (x 1.5, since sampled maxima underestimate the true one).
    const GaussianPhantom ph({Gaussian{{0.2, -0.1, 0.05}, 0.25, 1.0}, Gaussian{{-0.25, 0.2, -0.1}, 0.2, 0.7}}, kUnitBox);
    const std::size_t K = 48, V = 24, U = 48;
    ScanOptions so;
    so.rows = V;
    so.cols = U;
    const ProjectionSet set = scan(ph, uniform_geometry(K, V, U, 1.0, -1.0, 1.0), so);
    const ProjectionField field(set);
    SampleRegion region;
    region.radius_mm = 0.95;
    region.z_lo_mm = -0.95;
    region.z_hi_mm = 0.95;
    const ErrorStats err = field_error(field, ph, random_points(region, 4000, 5), false);
    const double L = 2.0;  // chord length bound inside the covered cylinder
    const double tol = 1.5 * L * err.max_abs;
    RenderSettings s;
    s.mode = RenderMode::drr;
    s.step_mm = 0.01;
    int checked = 0;
    double worst = 0;
    for (std::size_t i : {std::size_t(0), std::size_t(7), std::size_t(30)})
        for (std::size_t r : {std::size_t(8), std::size_t(12), std::size_t(15)})
            for (std::size_t c : {std::size_t(14), std::size_t(20), std::size_t(24), std::size_t(33)}) {
                const ViewMatrix& m = set.matrices()[i];
                // Preimage of (u, v) = (c + 0.5, r + 0.5): along grad u in xy, z from v; the ray
                // runs perpendicular to grad u in the xy plane.
                const double gx = m[0], gy = m[1], g2 = gx * gx + gy * gy;
                const double u = double(c) + 0.5, v = double(r) + 0.5;
                const double z = (v - m[7]) / m[6];
                const std::array<double, 3> p{gx * (u - m[3]) / g2, gy * (u - m[3]) / g2, z};
                const std::array<double, 3> d{-gy / std::sqrt(g2), gx / std::sqrt(g2), 0.0};
                Camera cam = Camera::look_at({p[0] - 3 * d[0], p[1] - 3 * d[1], p[2]}, p, {0, 0, 1},
                                             CameraType::orthographic);
                cam.resolution_x = cam.resolution_y = 1;
                cam.ortho_scale = 1e-3;
                cam.clip_start_mm = 0.0;
                const RenderImage img = render(field, cam, s);
                const double measured = set.view(i)[r * U + c];
                EXPECT_NEAR(img.rgba[0], measured, tol) << "view " << i << " row " << r << " col " << c;
                worst = std::max(worst, std::abs(img.rgba[0] - measured));
                ++checked;
            }
    EXPECT_EQ(checked, 36);
    // The check must have teeth: the tolerance is a small fraction of the signal.
    EXPECT_LT(tol, 0.2 * 0.25 * 2.5066);
    RecordProperty("worst_drr_error", std::to_string(worst));
}

TEST(Renderer, DemandDrivenGradientsForProjectionField) {
    const GaussianPhantom ph({Gaussian{{0, 0, 0}, 0.3, 1.0}}, kUnitBox);
    ScanOptions so;
    so.rows = 16;
    so.cols = 16;
    const ProjectionSet set = scan(ph, uniform_geometry(16, 16, 16, 1.0, -1.0, 1.0), so);
    const ProjectionField field(set);
    RenderSettings s;
    s.mode = RenderMode::mip;
    RenderStats st;
    render(field, ortho_down_z(8, 1.5), s, &st);
    EXPECT_FALSE(field.has_gradients());  // an unshaded MIP never made derivative projections
    ASSERT_NE(st.stage("derivative projections"), nullptr);
    EXPECT_TRUE(st.stage("derivative projections")->skipped);
    s.mode = RenderMode::isosurface;
    s.shade = false;
    render(field, ortho_down_z(8, 1.5), s, &st);
    EXPECT_FALSE(field.has_gradients());
    EXPECT_EQ(st.gradient_evaluations, 0u);
    s.shade = true;
    render(field, ortho_down_z(8, 1.5), s, &st);
    // The default finite differences shade from f alone: still no derivative projections.
    EXPECT_FALSE(field.has_gradients());
    EXPECT_TRUE(st.stage("derivative projections")->skipped);
    EXPECT_EQ(st.gradient_evaluations, st.iso_hits);
    EXPECT_GT(st.iso_hits, 0u);
    EXPECT_DOUBLE_EQ(st.projection_lookups, double(st.samples) * field.lookups_per_value());
    // Spectral gradients make dQ/du once, for a shaded iso only.
    ProjectionFieldOptions spectral;
    spectral.gradient = GradientMethod::spectral;
    const ProjectionField sfield(set, spectral);
    s.shade = false;
    render(sfield, ortho_down_z(8, 1.5), s, &st);
    EXPECT_FALSE(sfield.has_gradients());
    s.shade = true;
    render(sfield, ortho_down_z(8, 1.5), s, &st);
    EXPECT_TRUE(sfield.has_gradients());
    EXPECT_FALSE(st.stage("derivative projections")->skipped);
    EXPECT_EQ(st.gradient_evaluations, st.iso_hits);
}

TEST(Renderer, CancelFlagRaisesCancelled) {
    const GaussianPhantom f = sphere_blob();
    std::atomic<bool> cancel{true};
    EXPECT_THROW(render(f, ortho_down_z(32, 1.0), RenderSettings{}, nullptr, {}, &cancel), Cancelled);
    // Set from the progress callback after the first tile.
    cancel = false;
    int calls = 0;
    RenderSettings s;
    s.tile_size = 8;
    EXPECT_THROW(render(f, ortho_down_z(32, 1.0), s, nullptr,
                        [&](double) {
                            ++calls;
                            cancel = true;
                            return true;
                        },
                        &cancel),
                 Cancelled);
    EXPECT_LT(calls, 16);
}

TEST(Renderer, ProgressIsCalledPerTileAndCanCancel) {
    const GaussianPhantom f = sphere_blob();
    RenderSettings s;
    s.tile_size = 8;
    std::vector<double> seen;
    std::mutex m;
    render(f, ortho_down_z(32, 1.0), s, nullptr, [&](double x) {
        std::lock_guard<std::mutex> lock(m);
        seen.push_back(x);
        return true;
    });
    ASSERT_EQ(seen.size(), 16u);
    for (std::size_t k = 1; k < seen.size(); ++k) EXPECT_GT(seen[k], seen[k - 1]);
    EXPECT_DOUBLE_EQ(seen.back(), 1.0);
    EXPECT_THROW(render(f, ortho_down_z(32, 1.0), s, nullptr, [](double) { return false; }), Cancelled);
}

TEST(Renderer, FieldExceptionsPropagate) {
    const ThrowingField f;
    EXPECT_THROW(render(f, ortho_down_z(16, 1.0), RenderSettings{}), InvalidArgument);
}

TEST(Renderer, SettingsAreValidated) {
    const GaussianPhantom f = sphere_blob();
    RenderSettings s;
    s.refine_tolerance = 0;
    EXPECT_THROW(render(f, ortho_down_z(4, 1.0), s), InvalidArgument);
    s = RenderSettings{};
    s.culling = CullingPolicy::on;  // an analytic field has no octree
    EXPECT_THROW(render(f, ortho_down_z(4, 1.0), s), InvalidArgument);
    EXPECT_THROW(parse_enum<RenderMode>("xray"), InvalidArgument);
    EXPECT_EQ(parse_enum<RenderMode>("DVR"), RenderMode::dvr);
}

TEST(Renderer, BackgroundIsCompositedUnderTheVolume) {
    const ConstantField f(1.0f, Aabb{{-0.5, -0.5, -0.5}, {0.5, 0.5, 0.5}});
    RenderSettings s;
    s.mode = RenderMode::dvr;
    s.step_mm = 0.125;
    s.early_termination = 1.0;
    s.background = {0.0f, 0.0f, 1.0f, 1.0f};
    s.transfer = TransferFunction({{{1, 0, 0, 1}}, {{1, 0, 0, 1}}}, 0.0, 2.0);
    Camera cam = ortho_down_z(2, 1.0);  // pixel centres at +-0.25: inside the slab
    const RenderImage img = render(f, cam, s);
    for (std::size_t p = 0; p < 4; ++p) {
        EXPECT_NEAR(img.rgba[4 * p + 3], 1.0f, 1e-6f);
        EXPECT_NEAR(img.rgba[4 * p + 0] + img.rgba[4 * p + 2], 1.0f, 1e-6f);  // red over blue
    }
}

TEST(ImageIo, WritesAtomicallyAndReadsBack) {
    // 16-bit PNG quantises to 1/65535 (half a step of rounding); float EXR is exact.
    const std::string dir = ::testing::TempDir();
    std::vector<float> px(3 * 2 * 4);
    for (std::size_t k = 0; k < px.size(); ++k) px[k] = float(k % 4 == 3 ? 1.0 : double(k) / 24.0);
    for (const auto& [name, bits, tol] : {std::tuple{"d2vr_io_test.png", 16, 0.5 / 65535 + 1e-7},
                                          std::tuple{"d2vr_io_test.exr", 32, 0.0}}) {
        const std::string path = dir + "/" + name;
        write_image(path, px.data(), 2, 3, 4, bits);
        const FloatImage back = read_image(path, /*normalize=*/true);  // PNG integers back to [0, 1]
        ASSERT_EQ(back.width, 2u);
        ASSERT_EQ(back.height, 3u);
        ASSERT_EQ(back.channels, 4u);
        for (std::size_t k = 0; k < px.size(); ++k) EXPECT_NEAR(back.pixels[k], px[k], tol) << name << " " << k;
        std::remove(path.c_str());
    }
    try {
        write_image(dir + "/no/such/dir/x.png", px.data(), 2, 3);
        FAIL() << "no throw";
    } catch (const IoError& e) {
        EXPECT_NE(std::string(e.what()).find("no/such/dir/x.png"), std::string::npos);  // names the path
    }
    EXPECT_THROW(write_image(dir + "/x.png", px.data(), 2, 3, 4, 32), InvalidArgument);
    EXPECT_THROW(read_image(dir + "/missing.png"), IoError);
}

// Sign tests on partial sums (view_stages.hpp): a scan with two view stages (96 views).
namespace {
ProjectionField two_gaussians_96_views() {
    const GaussianPhantom ph({Gaussian{{0.1, 0, 0}, 0.35, 1.0}, Gaussian{{-0.3, 0.2, 0.1}, 0.2, 0.8}}, kUnitBox);
    ScanOptions so;
    so.rows = 16;
    so.cols = 16;
    return ProjectionField(scan(ph, uniform_geometry(96, 16, 16, 1.0, -1.0, 1.0), so));
}

// s rendered (camera `type`) over a tree with view-stage codes and over the same tree without them:
// the images equal bit for bit, and no sign tests without codes; the two renders' images and stats.
std::pair<RenderImage, RenderImage> with_and_without_stages(const ProjectionField& field, const MinMaxOctree& with,
                                                            const MinMaxOctree& without, CameraType type,
                                                            const RenderSettings& s, RenderStats& a, RenderStats& b) {
    const Camera cam = Camera::frame_box(kUnitBox, 0.6, 0.4, 24, 20, type);
    RenderImage ia = render(field, cam, s, &a, {}, nullptr, &with);
    RenderImage ib = render(field, cam, s, &b, {}, nullptr, &without);
    EXPECT_EQ(ia.rgba, ib.rgba);
    EXPECT_EQ(b.sign_test_samples, 0u);
    return {std::move(ia), std::move(ib)};
}
}  // namespace

// An isosurface over a tree with view-stage codes looks fewer views up and gives the image and
// depths of the same tree without them, bit for bit.
TEST(Renderer, IsoSignTestsLeaveTheImageAsItWas) {
    const ProjectionField field = two_gaussians_96_views();
    if (!view_stages_supported()) GTEST_SKIP() << "built without AVX2 and FMA: no view stages";
    ASSERT_EQ(field.view_stages(), (std::vector<std::size_t>{32, 64}));
    const MinMaxOctree with = MinMaxOctree::build(field, 0), without = MinMaxOctree::build(field, 0, {}, false);
    ASSERT_TRUE(without.stage_ends().empty());
    for (CameraType type : {CameraType::perspective, CameraType::orthographic})
        for (bool shade : {true, false})
            for (double iso : {0.3, 0.5}) {
                RenderSettings s;
                s.mode = RenderMode::isosurface;
                s.iso_value = iso;
                s.shade = shade;
                RenderStats a, b;
                const auto [ia, ib] = with_and_without_stages(field, with, without, type, s, a, b);
                EXPECT_EQ(ia.depth, ib.depth);
                EXPECT_GT(a.iso_hits, 0u);
                EXPECT_GT(a.sign_test_samples, 0u);
                EXPECT_EQ(a.samples, b.samples + a.bracket_resolves);
                EXPECT_LT(a.projection_lookups, b.projection_lookups);
            }
}

// Point-classified DVR over a tree with view-stage codes: samples in the transfer function's
// transparent or constant ranges stop early (TransferFunction::point_classes), fewer views are
// looked up, and the image is that of the same tree without codes, bit for bit, shaded or not.
// Pre-integrated DVR needs both values of a step: no sign tests.
TEST(Renderer, DvrSignTestsLeaveTheImageAsItWas) {
    const ProjectionField field = two_gaussians_96_views();
    if (!view_stages_supported()) GTEST_SKIP() << "built without AVX2 and FMA: no view stages";
    const MinMaxOctree with = MinMaxOctree::build(field, 0), without = MinMaxOctree::build(field, 0, {}, false);
    const TransferFunction tf = TransferFunction::from_points(
        {{0.0, {0, 0, 0, 0}}, {0.3, {0.5f, 0.2f, 0.1f, 0}}, {0.5, {1.0f, 0.6f, 0.3f, 6}}, {0.7, {1, 1, 1, 12}}, {1.2, {1, 1, 1, 12}}});
    ASSERT_EQ(tf.point_classes().n, 2u);
    for (CameraType type : {CameraType::perspective, CameraType::orthographic})
        for (bool shade : {true, false})
            for (bool pre : {false, true}) {
                RenderSettings s;
                s.mode = RenderMode::dvr;
                s.transfer = tf;
                s.dvr_shade = shade;
                s.preintegrated = pre;
                RenderStats a, b;
                with_and_without_stages(field, with, without, type, s, a, b);
                EXPECT_EQ(a.samples, b.samples);
                if (pre) {
                    EXPECT_EQ(a.sign_test_samples, 0u);
                    EXPECT_EQ(a.projection_lookups, b.projection_lookups);
                } else {
                    EXPECT_EQ(a.sign_test_samples, a.samples);
                    EXPECT_LT(a.projection_lookups, 0.9 * b.projection_lookups);
                }
            }
}
