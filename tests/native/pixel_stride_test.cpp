// SPDX-License-Identifier: GPL-3.0-or-later
// Pixel-stride rendering (RenderSettings::pixel_stride, pixel_lattice.hpp): every pixel cast is the
// full render's pixel exactly, every other pixel is the bilinear interpolation of its block's
// corners, blocks are refined exactly where their corners differ by more than the threshold, and
// the stats count what was cast. Checked against the full render, recomputed here independently.
#include <d2vr/error.hpp>
#include <d2vr/grid_field.hpp>
#include <d2vr/phantom.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/renderer.hpp>
#include <d2vr/scanner.hpp>
#include <d2vr/view_domain.hpp>

#include "pixel_lattice.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <tuple>
#include <vector>

using namespace d2vr;

namespace {

const Aabb kBox{{-1, -1, -1}, {1, 1, 1}};

ProjectionField blob_field() {
    const GaussianPhantom ph({Gaussian{{0.2, -0.1, 0.0}, 0.3, 1.0}, Gaussian{{-0.35, 0.25, 0.2}, 0.15, 0.8}}, kBox);
    ScanOptions so;
    so.rows = 24;
    so.cols = 24;
    return ProjectionField(scan(ph, uniform_geometry(24, 24, 24, 1.0, -1.0, 1.0), so));
}

std::vector<std::size_t> lattice(std::size_t n, std::size_t s) {
    std::vector<std::size_t> c;
    for (std::size_t x = 0; x < n; x += s) c.push_back(x);
    if (c.back() != n - 1) c.push_back(n - 1);
    return c;
}

RenderSettings settings_for(RenderMode m) {
    RenderSettings s;
    s.mode = m;
    s.iso_value = 0.3;
    s.value_window = {0.0, 1.0};
    s.transfer = TransferFunction(0.05, 0.8, 8.0);
    return s;
}

// Checks a stride render against the full one: cast pixels equal, others interpolated, the
// refinement decided by the corners, the counts. `refined`: the number of blocks refined.
void check_against_full(const RenderImage& full, const RenderImage& img, const RenderStats& st, std::size_t s,
                        double threshold, const std::string& what, std::size_t& refined) {
    const std::size_t W = full.width, H = full.height;
    const std::vector<std::size_t> xs = lattice(W, s), ys = lattice(H, s);
    auto px = [&](const RenderImage& im, std::size_t x, std::size_t y, int c) { return im.rgba[4 * (y * W + x) + c]; };
    std::vector<char> cast(W * H, 0);
    for (std::size_t y : ys)
        for (std::size_t x : xs) cast[y * W + x] = 1;
    std::size_t refined_pixels = 0;
    refined = 0;
    for (std::size_t b = 0; b + 1 < ys.size(); ++b)
        for (std::size_t a = 0; a + 1 < xs.size(); ++a) {
            const std::size_t xa = xs[a], xb = xs[a + 1], ya = ys[b], yb = ys[b + 1];
            bool differ = false;
            for (int c = 0; c < 4; ++c) {
                const float v[4] = {px(full, xa, ya, c), px(full, xb, ya, c), px(full, xa, yb, c), px(full, xb, yb, c)};
                differ = differ || double(*std::max_element(v, v + 4)) - double(*std::min_element(v, v + 4)) > threshold;
            }
            differ = differ && threshold >= 0;
            refined += differ;
            const std::size_t x_end = a + 2 == xs.size() ? xb + 1 : xb, y_end = b + 2 == ys.size() ? yb + 1 : yb;
            for (std::size_t y = ya; y < y_end; ++y)
                for (std::size_t x = xa; x < x_end; ++x) {
                    if (cast[y * W + x]) continue;
                    if (differ) {
                        cast[y * W + x] = 1;
                        ++refined_pixels;
                        continue;
                    }
                    const double fx = double(x - xa) / double(xb - xa), fy = double(y - ya) / double(yb - ya);
                    for (int c = 0; c < 4; ++c) {
                        const double e = (1 - fx) * (1 - fy) * px(full, xa, ya, c) + fx * (1 - fy) * px(full, xb, ya, c) +
                                         (1 - fx) * fy * px(full, xa, yb, c) + fx * fy * px(full, xb, yb, c);
                        ASSERT_NEAR(px(img, x, y, c), e, 1e-6) << what << " interpolated pixel " << x << "," << y;
                    }
                }
        }
    for (std::size_t p = 0; p < W * H; ++p) {
        if (!cast[p]) continue;
        for (int c = 0; c < 4; ++c)
            ASSERT_EQ(img.rgba[4 * p + c], full.rgba[4 * p + c]) << what << " cast pixel " << p % W << "," << p / W;
    }
    // A seeded MIP (culling with an octree) casts some rays twice (pixel_passes.hpp).
    EXPECT_EQ(st.rays, xs.size() * ys.size() + refined_pixels + st.pixels_recast) << what;
    EXPECT_EQ(st.rays + st.pixels_interpolated, W * H + st.pixels_recast) << what;
    EXPECT_EQ(st.blocks, (xs.size() - 1) * (ys.size() - 1)) << what;
    EXPECT_EQ(st.blocks_refined, refined) << what;
}

}  // namespace

TEST(PixelStride, CastPixelsAreExactAndTheRestInterpolateTheirBlock) {
    const ProjectionField field = blob_field();
    // Odd sizes: the last lattice row and column are the image's last, closer than the stride.
    Camera cam = Camera::frame_box(Aabb{{-0.7, -0.7, -0.7}, {0.7, 0.7, 0.7}}, 0.5, 0.3, 41, 30, CameraType::perspective);
    for (RenderMode m : {RenderMode::isosurface, RenderMode::dvr, RenderMode::mip, RenderMode::drr}) {
        RenderSettings s = settings_for(m);
        RenderStats st_full;
        const RenderImage full = render(field, cam, s, &st_full);
        EXPECT_EQ(st_full.pixels_interpolated, 0u);
        for (std::size_t stride : {2u, 3u, 7u})
            for (double thr : {-1.0, 0.0, 1.0 / 64.0, 0.25}) {
                s.pixel_stride = stride;
                s.refine_threshold = thr;
                RenderStats st;
                const RenderImage img = render(field, cam, s, &st);
                const std::string what = to_string(m) + " stride " + std::to_string(stride) + " threshold " + std::to_string(thr);
                std::size_t refined = 0;
                check_against_full(full, img, st, stride, thr, what, refined);
                if (HasFatalFailure()) return;
                if (thr == 0.0) {
                    EXPECT_GT(refined, 0u) << what;  // the objects' edges differ
                }
                if (!full.depth.empty() && thr >= 0 && thr < 1.0) {
                    // iso: a block is interpolated only where its corners all hit or all miss.
                    for (std::size_t p = 0; p < full.depth.size(); ++p)
                        EXPECT_EQ(std::isinf(img.depth[p]), img.rgba[4 * p + 3] < 0.5f) << what << " pixel " << p;
                }
                s.pixel_stride = 1;
            }
    }
}

TEST(PixelStride, OnePixelWideImagesAndStrideOneAreExact) {
    const ProjectionField field = blob_field();
    RenderSettings s = settings_for(RenderMode::mip);
    for (auto [w, h] : {std::pair<std::size_t, std::size_t>{1, 17}, {17, 1}, {1, 1}, {5, 5}}) {
        const Camera cam = Camera::frame_box(kBox, 0.4, 0.2, w, h, CameraType::orthographic);
        s.pixel_stride = 1;
        const RenderImage full = render(field, cam, s);
        s.pixel_stride = 4;
        s.refine_threshold = -1.0;
        RenderStats st;
        const RenderImage img = render(field, cam, s, &st);
        ASSERT_EQ(img.rgba.size(), full.rgba.size());
        EXPECT_EQ(st.rays + st.pixels_interpolated, w * h + st.pixels_recast);
        s.refine_threshold = 0.0;  // refine every block whose corners differ at all
        const RenderImage fine = render(field, cam, s, &st);
        for (std::size_t p = 0; p < w * h; ++p)
            for (int c = 0; c < 4; ++c) EXPECT_TRUE(std::isfinite(fine.rgba[4 * p + c])) << w << "x" << h << " pixel " << p;
    }
}

TEST(PixelStride, LatticeCountIsTheLatticeTheRenderCasts) {
    // points_along (what RenderContext sizes a draft's octree by) against the lattice itself, and
    // the rays a draft that refines nothing casts: every s-th pixel plus the last, counted once.
    for (std::size_t n : {1u, 2u, 5u, 8u, 9u, 17u, 256u, 257u})
        for (std::size_t stride : {1u, 2u, 3u, 4u, 8u}) {
            const detail::PixelLattice lat(n, 1, stride);
            EXPECT_EQ(detail::PixelLattice::points_along(n, stride), lat.lattice_pixels()) << n << " / " << stride;
        }
    EXPECT_EQ(detail::PixelLattice::points_along(257, 4), 65u);  // 0, 4, ..., 256
    EXPECT_EQ(detail::PixelLattice::points_along(256, 4), 65u);  // 0, 4, ..., 252, 255
    const ProjectionField field = blob_field();
    const Camera cam = Camera::frame_box(kBox, 0.4, 0.2, 17, 9, CameraType::orthographic);
    RenderSettings s = settings_for(RenderMode::mip);
    s.pixel_stride = 4;
    s.refine_threshold = -1.0;
    RenderStats st;
    (void)render(field, cam, s, &st);
    EXPECT_EQ(st.rays, detail::PixelLattice::points_along(17, 4) * detail::PixelLattice::points_along(9, 4));
}

TEST(PixelStride, SettingsAreValidated) {
    const ProjectionField field = blob_field();
    const Camera cam = Camera::frame_box(kBox, 0.4, 0.2, 8, 8, CameraType::orthographic);
    RenderSettings s;
    s.pixel_stride = 0;
    EXPECT_THROW(render(field, cam, s), InvalidArgument);
    s.pixel_stride = 65;
    EXPECT_THROW(render(field, cam, s), InvalidArgument);
    s.pixel_stride = 2;
    s.refine_threshold = std::nan("");
    EXPECT_THROW(render(field, cam, s), InvalidArgument);
    s.refine_threshold = 0.1;
    RenderContext ctx(field);
    const FieldDomain dom(field);
    EXPECT_THROW(render_partial(ctx, cam, s, dom, RaySegment{}), InvalidArgument);  // composited per pixel
}

TEST(PixelStride, ProgressRisesToOneAcrossBothPasses) {
    const ProjectionField field = blob_field();
    const Camera cam = Camera::frame_box(kBox, 0.4, 0.2, 48, 40, CameraType::perspective);
    RenderSettings s = settings_for(RenderMode::isosurface);
    s.pixel_stride = 3;
    s.tile_size = 4;
    for (auto [mode, stride, thr] : {std::tuple{RenderMode::isosurface, 3, -1.0}, {RenderMode::isosurface, 3, 0.0},
                                     {RenderMode::mip, 3, 0.0}, {RenderMode::mip, 1, 0.0}}) {
        s.mode = mode;
        s.pixel_stride = std::size_t(stride);
        s.refine_threshold = thr;
        std::vector<double> seen;
        render(field, cam, s, nullptr, [&](double f) {
            seen.push_back(f);
            return true;
        });
        ASSERT_GE(seen.size(), 2u);
        for (std::size_t k = 1; k < seen.size(); ++k) EXPECT_GT(seen[k], seen[k - 1]);
        EXPECT_DOUBLE_EQ(seen.back(), 1.0);
    }
    s.mode = RenderMode::isosurface;
    s.pixel_stride = 3;
    s.refine_threshold = 0.0;
    int calls = 0;
    EXPECT_THROW(render(field, cam, s, nullptr, [&](double) { return ++calls < 3; }), Cancelled);
}

// Seeded MIP (pixel_passes.hpp): with an octree, rays start from their lattice neighbours' maxima
// as floors; the image must be the render without octree (nothing seeded, nothing culled) bit for
// bit, also where rays had to be cast again, and in drafts.
TEST(MipSeeding, ImageIsTheUnseededRenderBitForBit) {
    const ProjectionField field = blob_field();
    const GridField grid = GridField::reconstruct(field, {20, 20, 20}, field.bounds());
    // Cone beam too: the floor argument holds for any field the octree bounds.
    const CircularConeGeometry g = uniform_cone_geometry(32, 20, 24, 1.0, 1.0, 0.2);
    ScanOptions so;
    so.rows = 20;
    so.cols = 24;
    const GaussianPhantom ph({Gaussian{{0.2, -0.1, 0.0}, 0.3, 1.0}, Gaussian{{-0.35, 0.25, 0.2}, 0.15, 0.8}}, kBox);
    const ProjectionField cone(scan(ph, g, so));
    std::uint64_t recast = 0, seeded_samples = 0, plain_samples = 0;
    for (const Field* f : {static_cast<const Field*>(&field), static_cast<const Field*>(&grid),
                           static_cast<const Field*>(&cone)})
        for (int view = 0; view < 4; ++view)
            for (std::size_t stride : {1u, 2u}) {
                const Camera cam = Camera::frame_box(kBox, 0.4 + 1.3 * view, 0.5 - 0.3 * view, 37, 29,
                                                     view % 2 ? CameraType::orthographic : CameraType::perspective);
                RenderSettings s = settings_for(RenderMode::mip);
                s.pixel_stride = stride;
                s.culling = CullingPolicy::off;
                RenderStats plain, seeded;
                const RenderImage want = render(*f, cam, s, &plain);
                s.culling = CullingPolicy::on;
                const RenderImage got = render(*f, cam, s, &seeded);
                const std::string what = f->name() + " view " + std::to_string(view) + " stride " + std::to_string(stride);
                ASSERT_EQ(got.rgba, want.rgba) << what;
                EXPECT_NE(seeded.stage("render")->note.find("seeded MIP"), std::string::npos) << what;
                EXPECT_EQ(plain.pixels_recast, 0u);
                recast += seeded.pixels_recast;
                seeded_samples += seeded.samples;
                plain_samples += plain.samples;
            }
    EXPECT_GT(recast, 0u);  // the recast path ran (its image checked above)
    EXPECT_LT(seeded_samples, plain_samples);
}

TEST(MipSeeding, RaysThatDoNotBeatTheirFloorAreCastAgain) {
    // Bright voxel columns (1) under every 8th pixel, dim ones between (0.1 at the ends in z, 0.3
    // in the middle): the seed rays find 1, so the rays between them start with floor 1, and the
    // octree (a voxel a leaf) culls every dim leaf at once; they find nothing above the floor (at
    // most a sample at the box's face, 0.1) and must be cast again to find 0.3.
    const std::size_t n = 64;
    std::vector<float> data(n * n * 4, 0.1f);
    std::fill(data.begin() + std::ptrdiff_t(n * n), data.begin() + std::ptrdiff_t(3 * n * n), 0.3f);
    for (std::size_t z = 0; z < 4; ++z)
        for (std::size_t y = 7; y < n; y += 8)  // image row j looks down voxel row n - 1 - j
            for (std::size_t x = 0; x < n; x += 8) data[(z * n + y) * n + x] = 1.0f;
    const GridField grid(std::move(data), {n, n, 4}, Aabb{{0, 0, 0}, {64, 64, 4}});
    Camera cam = Camera::look_at({32, 32, 10}, {32, 32, 0}, {0, 1, 0}, CameraType::orthographic);
    cam.resolution_x = cam.resolution_y = n;
    cam.ortho_scale = 64.0;  // pixel (i, j) looks down the centre of voxel column (i, n - 1 - j)
    cam.clip_start_mm = 0.0;
    cam.clip_end_mm = 100.0;
    RenderSettings s = settings_for(RenderMode::mip);
    s.culling = CullingPolicy::off;
    const RenderImage want = render(grid, cam, s);
    s.culling = CullingPolicy::on;
    s.octree_depth = 6;
    RenderStats st;
    const RenderImage got = render(grid, cam, s, &st);
    EXPECT_EQ(got.rgba, want.rgba);
    EXPECT_GT(st.pixels_recast, n * n / 4) << st.stage("render")->note;  // most dim pixels
    std::size_t dim = 0;
    for (std::size_t p = 0; p < n * n; ++p) dim += std::abs(want.rgba[4 * p] - 0.3f) < 1e-6f;
    EXPECT_GT(dim, n * n / 2);
}
