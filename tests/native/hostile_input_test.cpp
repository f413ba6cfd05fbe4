// SPDX-License-Identifier: GPL-3.0-or-later
// Meaningless input at the C++ boundary (issue 13): another field's octree, NaN settings and
// voxels, tiny and degenerate framing boxes, and the octree depth of a one-row set.
#include "test_util.hpp"
#include <d2vr/camera.hpp>
#include <d2vr/error.hpp>
#include <d2vr/grid_field.hpp>
#include <d2vr/metrics.hpp>
#include <d2vr/minmax_octree.hpp>
#include <d2vr/phantom.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/renderer.hpp>
#include <d2vr/scanner.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <string>

using namespace d2vr;

namespace {

ProjectionSet blob_scan(std::size_t views, std::size_t rows, std::size_t cols, double z_lo, double z_hi) {
    GaussianPhantom blob({{{0.1, 0.0, 0.0}, 0.3, 1.0}}, Aabb{{-1, -1, -1}, {1, 1, 1}});
    ScanOptions o;
    o.rows = rows;
    o.cols = cols;
    return scan(blob, uniform_geometry(views, rows, cols, 1.0, z_lo, z_hi), o);
}

}  // namespace

using d2vr_test::message_of;

TEST(HostileInput, RenderRefusesTheOctreeOfAnotherField) {
    const ProjectionSet set = blob_scan(24, 16, 24, -1.0, 1.0);
    const ProjectionField field(set);
    ProjectionFieldOptions hann;
    hann.filter.window = FilterWindow::hann;
    const ProjectionField other(set, hann);
    const MinMaxOctree tree = MinMaxOctree::build(other, 3);
    const Camera cam = Camera::frame_box(field.bounds(), 0.5, 0.4, 8, 8, CameraType::perspective, 50.0, 1.05);
    RenderSettings s;
    s.iso_value = 0.3;
    const std::string msg = message_of([&] { render(field, cam, s, nullptr, {}, nullptr, &tree); });
    EXPECT_NE(msg.find("render: octree was built for field 'd2vr linear K=24 16x24 hann'"), std::string::npos) << msg;
    // An equal field (same set, same options) may share it; leaves given by hand make no claim.
    const MinMaxOctree same = MinMaxOctree::build(ProjectionField(set), 3);
    EXPECT_NO_THROW(render(field, cam, s, nullptr, {}, nullptr, &same));
    EXPECT_TRUE(MinMaxOctree(field.bounds(), 0, {0.0f}, {1.0f}).built_for(other));
}

TEST(HostileInput, NanBackgroundIsRefused) {
    RenderSettings s;
    s.background = {0.0f, std::numeric_limits<float>::quiet_NaN(), 0.0f, 1.0f};
    EXPECT_THROW(s.validate(), InvalidArgument);
    s.background = {0.0f, 0.0f, 0.0f, 1.5f};
    EXPECT_THROW(s.validate(), InvalidArgument);
    s.background = {2.0f, 2.0f, 2.0f, 1.0f};  // HDR colour is allowed
    EXPECT_NO_THROW(s.validate());
}

TEST(HostileInput, NonFiniteVoxelsAreRefusedWithCountAndPlace) {
    std::vector<float> v(2 * 3 * 4, 0.0f);
    v[1 * 12 + 2 * 4 + 3] = std::numeric_limits<float>::infinity();
    const std::string msg = message_of([&] { GridField g(v, {4, 3, 2}, Aabb{{0, 0, 0}, {1, 1, 1}}); });
    EXPECT_NE(msg.find("1 non-finite voxels (first inf at [z][y][x] = [1][2][3])"), std::string::npos) << msg;
}

TEST(HostileInput, RandomPointsRefusesNanRadius) {
    SampleRegion r;
    r.radius_mm = std::numeric_limits<double>::quiet_NaN();
    EXPECT_THROW(random_points(r, 4, 1), InvalidArgument);
}

TEST(HostileInput, FrameBoxAtAnyScaleAndDegenerateBoxesRefused) {
    for (double size : {1e-12, 1e-6, 1e-3, 1.0, 1e6}) {
        const Aabb box{{-size, -size, -size}, {size, size, size}};
        const Camera c = Camera::frame_box(box, 0.6, 0.45, 16, 16, CameraType::perspective, 50.0, 1.05);
        // The box centre projects to the image centre, in front of the near plane.
        const ImagePoint p = c.project({0.0, 0.0, 0.0});
        EXPECT_NEAR(p.x, 8.0, 1e-6) << size;
        EXPECT_NEAR(p.y, 8.0, 1e-6) << size;
        EXPECT_GT(p.depth_mm - std::sqrt(3.0) * size, c.clip_start_mm) << size;
    }
    EXPECT_THROW(Camera::frame_box(Aabb{{1, 1, 1}, {1, 1, 1}}, 0.6, 0.45, 16, 16, CameraType::perspective, 50, 1.05),
                 InvalidArgument);
    EXPECT_THROW(Camera::frame_box(Aabb{{0, 0, 0}, {1, std::nan(""), 1}}, 0.6, 0.45, 16, 16, CameraType::perspective,
                                   50, 1.05),
                 InvalidArgument);
}

TEST(HostileInput, OneRowSetGetsAShallowOctree) {
    // 1 row x 128 columns: a slab 128 x 128 x ~1 texel cells. Depth 5 (32^3 leaves, at most 8 per
    // cell); the longest axis alone gave depth 7 (2.4 M nodes).
    const ProjectionField f(blob_scan(90, 1, 128, -1.0 / 128, 1.0 / 128));
    EXPECT_EQ(MinMaxOctree::automatic_depth(f), 5);
    EXPECT_EQ(MinMaxOctree::build(f).node_count(), 37449u);
    // A near-cubic box keeps the depth its longest axis asks for.
    const ProjectionField cube(blob_scan(24, 64, 64, -1.0, 1.0));
    EXPECT_EQ(MinMaxOctree::automatic_depth(cube), 6);
}
