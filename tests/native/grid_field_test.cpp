// SPDX-License-Identifier: GPL-3.0-or-later
#include <d2vr/error.hpp>
#include <d2vr/grid_field.hpp>
#include <d2vr/phantom.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace {
// Fills an n^3 grid over [-1, 1]^3 with f at the voxel centres.
template <class F>
d2vr::GridField grid_of(F f, std::size_t n, d2vr::Interpolation i) {
    std::vector<float> v(n * n * n);
    const double h = 2.0 / double(n);
    for (std::size_t z = 0; z < n; ++z)
        for (std::size_t y = 0; y < n; ++y)
            for (std::size_t x = 0; x < n; ++x)
                v[(z * n + y) * n + x] = float(f(-1 + (x + 0.5) * h, -1 + (y + 0.5) * h, -1 + (z + 0.5) * h));
    return d2vr::GridField(std::move(v), {n, n, n}, d2vr::Aabb{{-1, -1, -1}, {1, 1, 1}}, i);
}

std::vector<float> interior_points(std::size_t n, double margin, std::uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> u(-1 + margin, 1 - margin);
    std::vector<float> p(3 * n);
    for (float& x : p) x = float(u(rng));
    return p;
}
}  // namespace

TEST(GridField, TrilinearReproducesLinearFunctions) {
    // Trilinear interpolation is exact on affine functions (inside the outer half voxel, where
    // the edge clamp starts): float rounding of |f| <= 4 only.
    auto f = [](double x, double y, double z) { return 1.0 + 0.5 * x - 0.25 * y + 0.75 * z; };
    const auto g = grid_of(f, 16, d2vr::Interpolation::linear);
    const auto p = interior_points(500, 1.0 / 16.0, 1);
    std::vector<float> v(500), grad(1500);
    g.values(p.data(), 500, v.data());
    g.gradients(p.data(), 500, grad.data());
    for (std::size_t k = 0; k < 500; ++k) {
        EXPECT_NEAR(v[k], f(p[3 * k], p[3 * k + 1], p[3 * k + 2]), 2e-6);
        // ... and so are central differences where the +-1 voxel stencil stays out of the clamped
        // outer half voxel (|c| + h <= 1 - h / 2).
        const double lim = 1 - 1.5 * 2.0 / 16;
        if (std::abs(p[3 * k]) < lim && std::abs(p[3 * k + 1]) < lim && std::abs(p[3 * k + 2]) < lim) {
            EXPECT_NEAR(grad[3 * k], 0.5, 1e-4);
            EXPECT_NEAR(grad[3 * k + 1], -0.25, 1e-4);
            EXPECT_NEAR(grad[3 * k + 2], 0.75, 1e-4);
        }
    }
}

TEST(GridField, CatmullRomReproducesQuadratics) {
    // Catmull-Rom has approximation order 3: polynomials of degree <= 2 are reproduced exactly
    // where the 4-tap stencil does not touch the clamped edge (1.5 voxels from the box).
    auto f = [](double x, double y, double z) { return x * x - 0.5 * y * z + 0.25 * z * z + y; };
    const auto g = grid_of(f, 16, d2vr::Interpolation::catmull_rom);
    const auto p = interior_points(500, 2.0 / 16.0 * 1.5, 2);
    std::vector<float> v(500);
    g.values(p.data(), 500, v.data());
    for (std::size_t k = 0; k < 500; ++k) EXPECT_NEAR(v[k], f(p[3 * k], p[3 * k + 1], p[3 * k + 2]), 1e-5);
}

TEST(GridField, BsplinePassesThroughVoxelCentres) {
    // After prefiltering, the cubic B-spline interpolates: at voxel centres it returns the data
    // (recursive-filter boundary truncation |z|^28 ~ 1e-16, float rounding ~1e-6).
    std::mt19937_64 rng(3);
    std::uniform_real_distribution<double> u(0, 1);
    auto f = [&](double, double, double) { return u(rng); };
    const auto g = grid_of(f, 12, d2vr::Interpolation::bspline);
    const double h = 2.0 / 12.0;
    for (std::size_t k = 0; k < 50; ++k) {
        const std::size_t x = k % 12, y = (k * 5) % 12, z = (k * 7) % 12;
        const float p[3] = {float(-1 + (x + 0.5) * h), float(-1 + (y + 0.5) * h), float(-1 + (z + 0.5) * h)};
        float v;
        g.values(p, 1, &v);
        EXPECT_NEAR(v, g.data()[(z * 12 + y) * 12 + x], 2e-5);
    }
}

TEST(GridField, ReconstructSamplesFieldAtVoxelCentres) {
    const d2vr::GaussianPhantom blob({{{0.1, 0.0, -0.1}, 0.3, 1.0}}, d2vr::Aabb{{-1, -1, -1}, {1, 1, 1}});
    int calls = 0;
    const auto g = d2vr::GridField::reconstruct(blob, {8, 6, 4}, d2vr::Aabb{{-1, -1, -1}, {1, 1, 1}},
                                                d2vr::Interpolation::linear, [&](double) { return ++calls > 0; });
    EXPECT_GT(calls, 0);
    const auto n = g.size_xyz();
    EXPECT_EQ(n[0], 8u);
    for (std::size_t z = 0; z < 4; ++z)
        for (std::size_t y = 0; y < 6; ++y)
            for (std::size_t x = 0; x < 8; ++x) {
                const double px = -1 + (x + 0.5) * 0.25, py = -1 + (y + 0.5) * (2.0 / 6), pz = -1 + (z + 0.5) * 0.5;
                EXPECT_NEAR(g.data()[(z * 6 + y) * 8 + x], blob.value_at({px, py, pz}), 1e-6);
            }
    EXPECT_GE(g.reconstruction_seconds(), 0.0);
}

TEST(GridField, ReconstructCanBeCancelled) {
    const d2vr::GaussianPhantom blob({{{0, 0, 0}, 0.3, 1.0}}, d2vr::Aabb{{-1, -1, -1}, {1, 1, 1}});
    EXPECT_THROW(d2vr::GridField::reconstruct(blob, {8, 8, 64}, blob.bounds(), d2vr::Interpolation::linear,
                                              [](double) { return false; }),
                 d2vr::Cancelled);
}

TEST(GridField, OutsideTheBoxIsNaN) {
    const auto g = grid_of([](double, double, double) { return 1.0; }, 4, d2vr::Interpolation::linear);
    const float p[6] = {0, 0, 0, 1.5f, 0, 0};
    float v[2];
    g.values(p, 2, v);
    EXPECT_FLOAT_EQ(v[0], 1.0f);
    EXPECT_TRUE(std::isnan(v[1]));
}

TEST(GridField, RejectsBadShapesAndBoxes) {
    EXPECT_THROW(d2vr::GridField(std::vector<float>(7), {2, 2, 2}, d2vr::Aabb{{0, 0, 0}, {1, 1, 1}}), d2vr::ShapeError);
    EXPECT_THROW(d2vr::GridField(std::vector<float>(8), {2, 2, 2}, d2vr::Aabb{{0, 0, 0}, {1, 0, 1}}), d2vr::GeometryError);
    EXPECT_THROW(d2vr::GridField(std::vector<float>(0), {0, 2, 2}, d2vr::Aabb{{0, 0, 0}, {1, 1, 1}}), d2vr::ShapeError);
}
