// SPDX-License-Identifier: GPL-3.0-or-later
// DeviceRenderer (the optional GPU backend): the pixel kernel of device_kernels.hpp held to the
// CPU renderer and sampler. The host target runs everywhere, so the kernel's arithmetic is tested
// on every build; the CUDA target's tests run where a GPU is present and are skipped elsewhere
// (never a pass that tested nothing: GTEST_SKIP says why).
//
// Tolerances. Both samplers sum w_i Q_i(u_i, v_i) in float over blocks of 32 views added into
// double, each bilinear look-up within a few ulps of max|Q_i|: each is within (32 + 4) eps of
// S = sum_i |w_i| max|Q_i| of the exact sum (the bound README gives the CPU sampler), so they differ
// by at most kValueTol = 2 (32 + 4) eps S. MIP pixels are maxima of such values (the same bound
// over the value window); DVR pixels composite n samples whose opacity and colour move by at most
// L kValueTol each (L the transfer function's largest slope times the step), so by at most
// n L kValueTol; an isosurface pixel moves continuously with the values except where a pair's sign
// flips or the hit leaves a step's bracket, which only pixels whose crossing sits within kValueTol of
// the iso value can see: a few pixels along silhouettes, counted and bounded.
#include <d2vr/device_renderer.hpp>
#include <d2vr/error.hpp>
#include <d2vr/phantom.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/renderer.hpp>
#include <d2vr/scanner.hpp>

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <vector>

using namespace d2vr;

namespace {

constexpr double kEps = 0x1p-24;

const GaussianPhantom& blobs() {
    static const GaussianPhantom p({Gaussian{{0.2, 0.0, 0.1}, 0.3, 1.0}, Gaussian{{-0.3, 0.25, -0.2}, 0.2, 0.7}},
                                   Aabb{{-1, -1, -1}, {1, 1, 1}});
    return p;
}

const ProjectionSet& parallel_scan() {
    static const ProjectionSet set = [] {
        ScanOptions so;
        so.rows = 24;
        so.cols = 28;
        return scan(blobs(), uniform_geometry(40, 24, 28, 1.0, -1.0, 1.0), so);
    }();
    return set;
}

const ProjectionSet& cone_scan() {
    static const ProjectionSet set = [] {
        ScanOptions so;
        so.rows = 32;
        so.cols = 32;
        return scan(blobs(), uniform_cone_geometry(60, 32, 32, 1.0, 1.0, 8.0 * std::numbers::pi / 180.0), so);
    }();
    return set;
}

// S = sum_i |w_i| max|Q_i| (see the header comment), and the values' tolerance.
double value_tolerance(const ProjectionField& f) {
    double s = 0;
    for (std::size_t i = 0; i < f.views(); ++i) {
        const ViewTable t = f.view_table(i, false);
        float m = 0;
        for (std::size_t k = 0; k < t.rows_padded * t.pitch; ++k) m = std::max(m, std::abs(t.q[k]));
        s += std::abs(double(f.weights()[i])) * double(m);
    }
    return 2.0 * (32 + 4) * kEps * s;
}

std::vector<float> random_points(std::size_t n, std::uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> U(-1.05f, 1.05f);  // a little outside the box too
    std::vector<float> p(3 * n);
    for (float& x : p) x = U(rng);
    return p;
}

void expect_same_values(const ProjectionField& field, const DeviceRenderer& dev) {
    const std::size_t n = 20000;
    const std::vector<float> p = random_points(n, 7);
    std::vector<float> cpu(n), gpu(n);
    field.values(p.data(), n, cpu.data());
    dev.values(p.data(), n, gpu.data());
    const double tol = value_tolerance(field);
    std::size_t inside = 0;
    for (std::size_t k = 0; k < n; ++k) {
        ASSERT_EQ(std::isnan(cpu[k]), std::isnan(gpu[k])) << "point " << k << ": the domains differ";
        if (std::isnan(cpu[k])) continue;
        ++inside;
        ASSERT_LE(std::abs(double(cpu[k]) - double(gpu[k])), tol) << "point " << k;
    }
    EXPECT_GT(inside, n / 4);  // the test saw the inside, not only misses
}

Camera camera(CameraType type, double azimuth, std::size_t res = 48) {
    const Aabb box{{-1, -1, -1}, {1, 1, 1}};
    return Camera::frame_box(box, azimuth, 0.4, res, res - 8, type);
}

RenderSettings settings(RenderMode mode) {
    RenderSettings s;
    s.mode = mode;
    s.iso_value = 0.2;
    s.transfer = TransferFunction(0.0, 1.0, 4.0);
    s.background = {0.1f, 0.2f, 0.3f, 1.0f};
    return s;
}

struct Compare {
    double max_diff = 0;
    std::size_t over = 0;  // pixels differing by more than the tolerance
};

Compare compare(const RenderImage& a, const RenderImage& b, double tol) {
    Compare c;
    EXPECT_EQ(a.rgba.size(), b.rgba.size());
    for (std::size_t p = 0; p < a.rgba.size() / 4; ++p) {
        double d = 0;
        for (int k = 0; k < 4; ++k) d = std::max(d, std::abs(double(a.rgba[4 * p + k]) - double(b.rgba[4 * p + k])));
        c.max_diff = std::max(c.max_diff, d);
        c.over += d > tol;
    }
    return c;
}

// The host target against render() on one field, every supported mode, both camera types.
void expect_same_images(const ProjectionField& field, DeviceTarget target) {
    const DeviceRenderer dev(field, target);
    const double tol = value_tolerance(field);
    for (CameraType type : {CameraType::perspective, CameraType::orthographic}) {
        const Camera cam = camera(type, 0.7);
        {  // MIP: maxima of values within tol
            const RenderSettings s = settings(RenderMode::mip);
            const Compare c = compare(render(field, cam, s), dev.render(cam, s), tol);
            EXPECT_EQ(c.over, 0u) << "MIP, max diff " << c.max_diff;
        }
        for (bool pre : {false, true}) {  // DVR: n samples, slope 4 / mm of sigma per unit value
            RenderSettings s = settings(RenderMode::dvr);
            s.preintegrated = pre;
            const double n = 2.0 * std::sqrt(3.0) / default_step_mm(field) + 1.0;
            const double slope = 4.0 * default_step_mm(field) + 1.0;  // alpha and colour per unit value
            const Compare c = compare(render(field, cam, s), dev.render(cam, s), n * slope * tol + 64 * kEps);
            EXPECT_EQ(c.over, 0u) << "DVR, pre-integrated " << pre << ", max diff " << c.max_diff;
        }
        {  // DRR: a trapezoid sum over at most the box's diagonal (plus a step to the exit) of values within tol
            const RenderSettings s = settings(RenderMode::drr);
            const double length = 2.0 * std::sqrt(3.0) + default_step_mm(field);
            const Compare c = compare(render(field, cam, s), dev.render(cam, s), length * tol + 64 * kEps);
            EXPECT_EQ(c.over, 0u) << "DRR, max diff " << c.max_diff;
        }
        for (bool shade : {false, true}) {  // isosurface: hits and shading
            RenderSettings s = settings(RenderMode::isosurface);
            s.shade = shade;
            const RenderImage a = render(field, cam, s), b = dev.render(cam, s);
            const Compare c = compare(a, b, 1.0 / 1024);
            std::size_t hits = 0, depth_off = 0;
            for (std::size_t p = 0; p < a.depth.size(); ++p) {
                hits += std::isfinite(a.depth[p]);
                const bool same_hit = std::isfinite(a.depth[p]) == std::isfinite(b.depth[p]);
                if (!same_hit || (std::isfinite(a.depth[p]) && std::abs(a.depth[p] - b.depth[p]) > 1e-3)) ++depth_off;
            }
            EXPECT_GT(hits, a.depth.size() / 20);  // the surface is in view
            EXPECT_LE(depth_off, a.depth.size() / 200) << "iso, shade " << shade;
            EXPECT_LE(c.over, a.depth.size() / 200) << "iso, shade " << shade << ", max diff " << c.max_diff;
        }
    }
}

}  // namespace

TEST(DeviceRenderer, HostKernelValuesAreTheSamplersParallelBeam) {
    const ProjectionField f(parallel_scan(), {});
    expect_same_values(f, DeviceRenderer(f, DeviceTarget::host));
}

TEST(DeviceRenderer, HostKernelValuesAreTheSamplersConeBeam) {
    const ProjectionField f(cone_scan(), {});
    expect_same_values(f, DeviceRenderer(f, DeviceTarget::host));
}

TEST(DeviceRenderer, HostKernelValuesAreTheSamplersFloat16Tables) {
    ProjectionFieldOptions o;
    o.storage = TableStorage::float16;
    const ProjectionField f(parallel_scan(), o);
    expect_same_values(f, DeviceRenderer(f, DeviceTarget::host));
}

TEST(DeviceRenderer, HostKernelImagesAreTheRenderersParallelBeam) {
    const ProjectionField f(parallel_scan(), {});
    expect_same_images(f, DeviceTarget::host);
}

TEST(DeviceRenderer, HostKernelImagesAreTheRenderersConeBeam) {
    const ProjectionField f(cone_scan(), {});
    expect_same_images(f, DeviceTarget::host);
}

TEST(DeviceRenderer, RefusesWhatTheKernelDoesNotDo) {
    ProjectionFieldOptions cubic;
    cubic.interpolation = Interpolation::catmull_rom;
    EXPECT_THROW(DeviceRenderer(ProjectionField(parallel_scan(), cubic), DeviceTarget::host), InvalidArgument);
    const ProjectionField f(parallel_scan(), {});
    const DeviceRenderer dev(f, DeviceTarget::host);
    const Camera cam = camera(CameraType::perspective, 0.3);
    RenderSettings stride = settings(RenderMode::isosurface);
    stride.pixel_stride = 2;
    EXPECT_THROW(dev.render(cam, stride), InvalidArgument);
    ProjectionFieldOptions spectral;
    spectral.gradient = GradientMethod::spectral;
    const ProjectionField fs(parallel_scan(), spectral);
    EXPECT_THROW(DeviceRenderer(fs, DeviceTarget::host).render(cam, settings(RenderMode::isosurface)), InvalidArgument);
    RenderSettings flat = settings(RenderMode::isosurface);
    flat.shade = false;  // no gradients needed: any gradient method will do
    EXPECT_NO_THROW(DeviceRenderer(fs, DeviceTarget::host).render(cam, flat));
}

TEST(DeviceRenderer, ReportsProgressPerBandAndCancels) {
    const ProjectionField f(parallel_scan(), {});
    const DeviceRenderer dev(f, DeviceTarget::host);
    const Camera cam = camera(CameraType::perspective, 0.3, 64);  // 64 x 56: 28 bands of 2 rows
    std::vector<double> seen;
    const RenderImage img = dev.render(cam, settings(RenderMode::mip), nullptr, [&](double x) {
        seen.push_back(x);
        return true;
    });
    ASSERT_EQ(seen.size(), (cam.resolution_y + 1) / 2);
    EXPECT_TRUE(std::is_sorted(seen.begin(), seen.end()));
    EXPECT_EQ(seen.back(), 1.0);
    int calls = 0;
    EXPECT_THROW(dev.render(cam, settings(RenderMode::mip), nullptr, [&](double) { return ++calls < 3; }), Cancelled);
    EXPECT_EQ(calls, 3);  // stopped at the band that said so
}

TEST(DeviceRenderer, CudaTargetSaysWhyItCannotRun) {
    const std::string why = DeviceRenderer::cuda_unavailable_reason();
    if (why.empty()) GTEST_SKIP() << "a CUDA device is present (the Cuda* tests use it)";
    const ProjectionField f(parallel_scan(), {});
    try {
        DeviceRenderer dev(f, DeviceTarget::cuda);
        FAIL() << "a CUDA target without CUDA must be refused";
    } catch (const ResourceError& e) {
        EXPECT_NE(std::string(e.what()).find(why), std::string::npos) << e.what();
    }
}

TEST(DeviceRenderer, CudaValuesAreTheSamplers) {
    if (!DeviceRenderer::cuda_available()) GTEST_SKIP() << DeviceRenderer::cuda_unavailable_reason();
    const ProjectionField f(parallel_scan(), {}), c(cone_scan(), {});
    expect_same_values(f, DeviceRenderer(f, DeviceTarget::cuda));
    expect_same_values(c, DeviceRenderer(c, DeviceTarget::cuda));
}

TEST(DeviceRenderer, CudaImagesAreTheRenderers) {
    if (!DeviceRenderer::cuda_available()) GTEST_SKIP() << DeviceRenderer::cuda_unavailable_reason();
    expect_same_images(ProjectionField(parallel_scan(), {}), DeviceTarget::cuda);
    expect_same_images(ProjectionField(cone_scan(), {}), DeviceTarget::cuda);
}
