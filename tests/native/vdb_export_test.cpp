// SPDX-License-Identifier: GPL-3.0-or-later
// OpenVDB export: values and the world transform read back exactly, sparseness by tolerance,
// NaN left inactive, the gradient grid, metadata, and the write-then-rename guarantee.
#include "io_test_util.hpp"

#include <d2vr/error.hpp>
#include <d2vr/grid_field.hpp>
#include <d2vr/phantom.hpp>
#include <d2vr/vdb_export.hpp>

#include <gtest/gtest.h>

#include <random>

namespace {

using namespace d2vr;
using namespace d2vr_io_test;

std::string meta(const VdbGrid& g, const std::string& key) {
    for (const auto& [k, v] : g.metadata)
        if (k == key) return v;
    return "<missing>";
}

std::size_t temporaries(const fs::path& dir) {
    std::size_t n = 0;
    for (const auto& e : fs::directory_iterator(dir)) {
        const std::string name = e.path().filename().string();
        n += name.find(".tmp-") != std::string::npos || name.find("d2vr-tmp") != std::string::npos;
    }
    return n;
}

TEST(VdbExport, ValuesAndTransformReadBackExactly) {
    TempDir tmp;
    const std::array<std::size_t, 3> n{7, 5, 4};
    const Aabb box{{-1.0, -0.5, 2.0}, {0.4, 1.5, 2.8}};  // voxels 0.2 x 0.4 x 0.2 mm: not cubic
    std::vector<float> v(7 * 5 * 4);
    std::mt19937 rng(3);
    std::uniform_real_distribution<float> u(0.5f, 2.0f);
    for (auto& x : v) x = u(rng);
    const VdbExportReport r = export_vdb(v.data(), n, box, tmp / "g.vdb");
    EXPECT_EQ(r.active_voxels, v.size());
    const VdbGrid g = read_vdb_grid(tmp / "g.vdb");
    ASSERT_EQ(g.size_xyz, n);
    EXPECT_EQ(g.index_min, (std::array<std::int64_t, 3>{0, 0, 0}));
    for (std::size_t k = 0; k < v.size(); ++k) EXPECT_EQ(g.data_zyx[k], v[k]);  // float stays float (no half)
    // Voxel (0, 0, 0)'s centre is lo + h/2 in world mm, and the voxel size is h per axis.
    EXPECT_NEAR(g.voxel_size[0], 0.2, 1e-12);
    EXPECT_NEAR(g.voxel_size[1], 0.4, 1e-12);
    EXPECT_NEAR(g.voxel_size[2], 0.2, 1e-12);
    EXPECT_NEAR(g.translation[0], -0.9, 1e-12);
    EXPECT_NEAR(g.translation[1], -0.3, 1e-12);
    EXPECT_NEAR(g.translation[2], 2.1, 1e-12);
    EXPECT_EQ(meta(g, "class"), "fog volume");
    EXPECT_EQ(meta(g, "d2vr_resolution"), "[7, 5, 4]");
    EXPECT_EQ(temporaries(tmp.path()), 0u);
}

TEST(VdbExport, ToleranceAndNaNLeaveVoxelsInactive) {
    TempDir tmp;
    const std::array<std::size_t, 3> n{4, 4, 4};
    std::vector<float> v(64, 0.0f);
    v[5] = 1.0f;
    v[6] = 0.004f;   // within the tolerance: inactive
    v[7] = -0.5f;    // negative: kept unless clamped
    v[8] = NAN;      // outside the domain: inactive, counted
    v[63] = 0.02f;
    VdbExportOptions o;
    o.tolerance = 0.01;
    VdbExportReport r = export_vdb(v.data(), n, Aabb{{0, 0, 0}, {1, 1, 1}}, tmp / "s.vdb", o);
    EXPECT_EQ(r.active_voxels, 3u);
    EXPECT_EQ(r.nan_voxels, 1u);
    VdbGrid g = read_vdb_grid(tmp / "s.vdb");
    EXPECT_EQ(g.active_voxels, 3u);
    o.clamp_negative = true;
    r = export_vdb(v.data(), n, Aabb{{0, 0, 0}, {1, 1, 1}}, tmp / "s.vdb", o);  // replaces the file
    EXPECT_EQ(r.active_voxels, 2u);
    EXPECT_EQ(r.clamped_negative, 1u);
}

TEST(VdbExport, GradientGridOfALinearRampIsExact) {
    // f = 2x - 3y + 0.5z + 10 (per mm): central and one-sided differences are exact for a linear f.
    TempDir tmp;
    const std::array<std::size_t, 3> n{6, 5, 4};
    const Aabb box{{0, 0, 0}, {1.2, 1.0, 0.8}};  // h = 0.2 mm
    std::vector<float> v(6 * 5 * 4);
    for (std::size_t k = 0; k < 4; ++k)
        for (std::size_t j = 0; j < 5; ++j)
            for (std::size_t i = 0; i < 6; ++i) {
                const double x = 0.1 + 0.2 * i, y = 0.1 + 0.2 * j, z = 0.1 + 0.2 * k;
                v[(k * 5 + j) * 6 + i] = static_cast<float>(2 * x - 3 * y + 0.5 * z + 10);
            }
    VdbExportOptions o;
    o.with_gradient = true;
    export_vdb(v.data(), n, box, tmp / "g.vdb", o);
    const VdbGrid g = read_vdb_grid(tmp / "g.vdb", "gradient");
    ASSERT_EQ(g.components, 3u);
    ASSERT_EQ(g.data_zyx.size(), 3u * v.size());
    // float values ~10 with spacing 0.2: difference error ~ 2 * 1e-6 / 0.4 = 5e-6 per component.
    for (std::size_t q = 0; q < v.size(); ++q) {
        EXPECT_NEAR(g.data_zyx[3 * q + 0], 2.0, 1e-4);
        EXPECT_NEAR(g.data_zyx[3 * q + 1], -3.0, 1e-4);
        EXPECT_NEAR(g.data_zyx[3 * q + 2], 0.5, 1e-4);
    }
}

TEST(VdbExport, GridFieldAndSampledFieldShareTheVoxelCentres) {
    TempDir tmp;
    const GaussianPhantom ph({{{0.1, -0.2, 0.05}, 0.3, 1.0}}, Aabb{{-1, -1, -1}, {1, 1, 1}});
    const std::array<std::size_t, 3> n{8, 8, 8};
    const Aabb box{{-0.8, -0.8, -0.8}, {0.8, 0.8, 0.8}};
    VdbExportOptions o;
    o.metadata = {{"d2vr_source", "gaussian phantom"}, {"d2vr_filter", "none"}};
    o.metadata_numbers = {{"d2vr_views", 0.0}};
    export_field_vdb(ph, n, box, tmp / "f.vdb", o);
    const VdbGrid g = read_vdb_grid(tmp / "f.vdb");
    EXPECT_EQ(meta(g, "d2vr_source"), "gaussian phantom");
    EXPECT_EQ(meta(g, "d2vr_views"), "0");
    EXPECT_EQ(meta(g, "d2vr_field"), "gaussians");
    // Voxel (i,j,k) holds f at lo + (i + 0.5) h, and the .vdb maps that index to the same point.
    for (std::size_t k = 0; k < 8; k += 3)
        for (std::size_t j = 0; j < 8; j += 3)
            for (std::size_t i = 0; i < 8; i += 3) {
                const std::array<double, 3> p{g.translation[0] + g.voxel_size[0] * i, g.translation[1] + g.voxel_size[1] * j,
                                              g.translation[2] + g.voxel_size[2] * k};
                EXPECT_NEAR(g.data_zyx[(k * 8 + j) * 8 + i], ph.value_at(p), 1e-6);
            }
    // The same voxels through a GridField export.
    const GridField grid(std::vector<float>(g.data_zyx), n, box);
    export_vdb(grid, tmp / "grid.vdb");
    const VdbGrid g2 = read_vdb_grid(tmp / "grid.vdb");
    EXPECT_EQ(g2.data_zyx, g.data_zyx);
    EXPECT_EQ(g2.translation, g.translation);
}

TEST(VdbExport, FailuresLeaveNoFile) {
    TempDir tmp;
    std::vector<float> v(8, 1.0f);
    expect_error<IoError>([&] { export_vdb(v.data(), {2, 2, 2}, Aabb{{0, 0, 0}, {1, 1, 1}}, tmp / "no" / "g.vdb"); },
                          {"export_vdb", "does not exist"});
    expect_error<GeometryError>([&] { export_vdb(v.data(), {2, 2, 2}, Aabb{{0, 0, 0}, {1, 0, 1}}, tmp / "g.vdb"); },
                                {"axis y", "expected hi > lo"});
    const GaussianPhantom ph({{{0, 0, 0}, 0.3, 1.0}}, Aabb{{-1, -1, -1}, {1, 1, 1}});
    int calls = 0;
    EXPECT_THROW(export_field_vdb(ph, {4, 4, 4}, ph.bounds(), tmp / "c.vdb", {}, [&](double) { return ++calls < 2; }),
                 Cancelled);
    EXPECT_FALSE(fs::exists(tmp / "c.vdb"));
    EXPECT_FALSE(fs::exists(tmp / "g.vdb"));
    EXPECT_EQ(temporaries(tmp.path()), 0u);
    expect_error<IoError>([&] { read_vdb_grid(tmp / "missing.vdb"); }, {"missing.vdb", "does not exist"});
}

}  // namespace
