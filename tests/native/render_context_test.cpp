// SPDX-License-Identifier: GPL-3.0-or-later
// RenderContext: one octree decision and build per field, reused by later renders, shared safely
// between threads; the images are those of a per-call context, bit for bit.
#include <d2vr/error.hpp>
#include <d2vr/phantom.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/render_context.hpp>
#include <d2vr/renderer.hpp>
#include <d2vr/scanner.hpp>

#include <gtest/gtest.h>

#include <algorithm>
#include <thread>
#include <vector>

using namespace d2vr;

namespace {

const ProjectionSet& blob_scan() {
    static const ProjectionSet set = [] {
        ScanOptions so;
        so.rows = 16;
        so.cols = 20;
        const GaussianPhantom gp({Gaussian{{0.2, 0.0, 0.1}, 0.3, 1.0}}, Aabb{{-1, -1, -1}, {1, 1, 1}});
        return scan(gp, uniform_geometry(20, 16, 20, 1.0, -1.0, 1.0), so);
    }();
    return set;
}

RenderSettings iso() {
    RenderSettings s;
    s.mode = RenderMode::isosurface;
    s.iso_value = 0.4;
    s.culling = CullingPolicy::on;
    return s;
}

}  // namespace

TEST(RenderContext, BuildsTheOctreeOnceAndLaterRendersReuseIt) {
    const ProjectionField f(blob_scan(), {});
    const Camera cam = Camera::frame_box(f.bounds(), 0.6, 0.4, 20, 16, CameraType::perspective);
    RenderContext ctx(f);
    RenderStats a, b, per_call;
    const RenderImage first = render(ctx, cam, iso(), &a);
    const RenderImage second = render(ctx, cam, iso(), &b);
    const RenderImage fresh = render(f, cam, iso(), &per_call);
    EXPECT_FALSE(a.stage("octree build")->skipped);
    EXPECT_EQ(a.stage("octree build")->note.rfind("built depth ", 0), 0u) << a.stage("octree build")->note;
    EXPECT_TRUE(b.stage("octree build")->skipped);
    EXPECT_EQ(b.stage("octree build")->seconds, 0.0);
    EXPECT_NE(b.stage("octree build")->note.find("cached"), std::string::npos);
    // A per-call context keeps nothing: that render built its own.
    EXPECT_FALSE(per_call.stage("octree build")->skipped);
    EXPECT_EQ(ctx.octree_depths(), std::vector<int>{a.octree_depth});
    EXPECT_EQ(a.octree_depth, ctx.octree_depth(cam, iso()));
    EXPECT_EQ(first.rgba, second.rgba);
    EXPECT_EQ(first.rgba, fresh.rgba);
    ctx.clear();
    EXPECT_TRUE(ctx.octree_depths().empty());
}

TEST(RenderContext, DepthRuleLimitsLeavesPerPixelAndHonoursTheSetting) {
    const ProjectionField f(blob_scan(), {});
    const RenderContext ctx(f);
    RenderSettings s = iso();
    Camera tiny = Camera::frame_box(f.bounds(), 0.6, 0.4, 2, 2, CameraType::perspective);
    // 4 rays: at most 32 * 4 = 128 leaves, so depth 2 (64 leaves), not 3 (512).
    EXPECT_EQ(ctx.octree_depth(tiny, s), std::min(2, MinMaxOctree::automatic_depth(f)));
    s.octree_depth = 4;
    EXPECT_EQ(ctx.octree_depth(tiny, s), 4);
    // A coarse image (stride 8, nothing refined) of 15 x 15 pixels casts a 3 x 3 lattice: 9 rays,
    // 288 leaves, depth 2; refining it may cast all 225 rays: 7200 leaves, depth 4.
    Camera small = Camera::frame_box(f.bounds(), 0.6, 0.4, 15, 15, CameraType::perspective);
    s.octree_depth = 0;
    s.pixel_stride = 8;
    s.refine_threshold = -1.0;
    EXPECT_EQ(ctx.octree_depth(small, s), std::min(2, MinMaxOctree::automatic_depth(f)));
    s.refine_threshold = 0.01;
    EXPECT_EQ(ctx.octree_depth(small, s), std::min(4, MinMaxOctree::automatic_depth(f)));
}

TEST(RenderContext, ConcurrentRendersShareOneBuild) {
    const ProjectionField f(blob_scan(), {});
    const Camera cam = Camera::frame_box(f.bounds(), 0.6, 0.4, 16, 16, CameraType::orthographic);
    RenderContext ctx(f);
    std::vector<RenderStats> st(4);
    std::vector<RenderImage> img(4);
    std::vector<std::thread> threads;
    for (std::size_t k = 0; k < st.size(); ++k)
        threads.emplace_back([&, k] { img[k] = render(ctx, cam, iso(), &st[k]); });
    for (auto& t : threads) t.join();
    int builds = 0;
    for (std::size_t k = 0; k < st.size(); ++k) {
        builds += st[k].stage("octree build")->skipped ? 0 : 1;
        EXPECT_EQ(img[k].rgba, img[0].rgba);
    }
    EXPECT_EQ(builds, 1);
    EXPECT_EQ(ctx.octree_depths().size(), 1u);
}

TEST(RenderContext, SkippedScenesBuildNothingAndSayWhy) {
    const ProjectionField f(blob_scan(), {});
    const Camera cam = Camera::frame_box(f.bounds(), 0.6, 0.4, 8, 8, CameraType::orthographic);
    RenderContext ctx(f);
    RenderSettings s;
    s.mode = RenderMode::drr;  // every sample counts: no octree
    RenderStats st;
    render(ctx, cam, s, &st);
    EXPECT_TRUE(st.stage("octree build")->skipped);
    EXPECT_NE(st.stage("octree build")->note.find("not useful for drr"), std::string::npos);
    EXPECT_TRUE(ctx.octree_depths().empty());
}

TEST(RenderContext, TightensATreeManyRendersReuseWithoutChangingTheImage) {
    const ProjectionField f(blob_scan(), {});
    const Camera cam = Camera::frame_box(f.bounds(), 0.6, 0.4, 20, 16, CameraType::perspective);
    RenderContext ctx(f);
    RenderSettings s = iso();
    s.octree_depth = 4;  // fixed: the automatic depth deepens as renders reuse the field
    RenderStats st;
    const RenderImage first = render(ctx, cam, s, &st);
    EXPECT_NE(st.stage("octree build")->note.find("built"), std::string::npos);
    std::size_t tightened_at = 0;
    for (std::size_t k = 1; k <= RenderContext::kTightenAfter + 2; ++k) {
        const RenderImage img = render(ctx, cam, s, &st);
        ASSERT_EQ(img.rgba, first.rgba) << "render " << k;  // culling never changes an image
        if (st.stage("octree build")->note.rfind("tightened", 0) == 0) {
            EXPECT_EQ(tightened_at, 0u) << "tightened twice";
            tightened_at = k;
            EXPECT_FALSE(st.stage("octree build")->skipped);
        }
    }
    EXPECT_EQ(tightened_at, RenderContext::kTightenAfter);
    EXPECT_TRUE(ctx.octree(st.octree_depth)->tight());
}

TEST(RenderContext, SaysSoWhenAFieldHasNoTighterBounds) {
    // Catmull-Rom tables have no first-order model: the stage says the tree was kept.
    ProjectionFieldOptions po;
    po.interpolation = Interpolation::catmull_rom;
    const ProjectionField f(blob_scan(), po);
    const Camera cam = Camera::frame_box(f.bounds(), 0.6, 0.4, 20, 16, CameraType::perspective);
    RenderContext ctx(f);
    RenderSettings s = iso();
    s.octree_depth = 4;
    RenderStats st;
    std::string note;
    for (std::size_t k = 0; k <= RenderContext::kTightenAfter; ++k) {
        render(ctx, cam, s, &st);
        if (!st.stage("octree build")->skipped) note = st.stage("octree build")->note;
    }
    EXPECT_EQ(note.rfind("not tightened (the field has no tighter bounds)", 0), 0u) << note;
    EXPECT_FALSE(ctx.octree(4)->narrowed());
}

TEST(RenderContext, GoesOneLevelPastTheAutomaticDepthOnlyForRendersThatReuseIt) {
    const ProjectionField f(blob_scan(), {});
    const int automatic = MinMaxOctree::automatic_depth(f);
    ASSERT_LT(automatic, MinMaxOctree::kMaxDepth);
    RenderContext ctx(f);
    // A first render stays at the automatic depth, however many rays could pay for a finer tree.
    const Camera huge = Camera::frame_box(f.bounds(), 0.6, 0.4, 4096, 4096, CameraType::perspective);
    EXPECT_EQ(ctx.octree_depth(huge, iso()), automatic);
    EXPECT_EQ(ctx.finest_depth(0), automatic);
    EXPECT_EQ(ctx.finest_depth(1), automatic + 1);
    // Renders that reuse the context deepen it (the budget rule) to one level past, no further,
    // and the images stay those of the first render (culling is exact at any depth).
    const Camera cam = Camera::frame_box(f.bounds(), 0.6, 0.4, 20, 16, CameraType::perspective);
    RenderStats st;
    const RenderImage first = render(ctx, cam, iso(), &st);
    int deepest = st.octree_depth;
    std::size_t renders = 1, deepened_at = 0;
    for (; renders < 200 && !(deepened_at && renders > deepened_at + RenderContext::kTightenAfter + 2); ++renders) {
        const RenderImage img = render(ctx, cam, iso(), &st);
        ASSERT_EQ(img.rgba, first.rgba) << "render " << renders;
        if (st.octree_depth > deepest && st.octree_depth == automatic + 1) deepened_at = renders;
        deepest = std::max(deepest, st.octree_depth);
    }
    EXPECT_EQ(deepest, automatic + 1);
    ASSERT_GT(deepened_at, 0u);
    // Reused more than kTightenAfter times, the finer tree is still the built one (tightening it
    // would cost ~4 of its 8x dearer builds).
    EXPECT_FALSE(ctx.octree(automatic + 1)->tight());
    // A memory budget under four times the finer build's peak keeps the ceiling at the automatic depth.
    const double peak = MinMaxOctree::estimate_bytes(automatic + 1).build_peak();
    set_memory_limit(2.0 * peak);
    const int capped = ctx.finest_depth(renders);
    set_memory_limit(0.0);
    EXPECT_EQ(capped, automatic);
    EXPECT_EQ(ctx.finest_depth(renders), automatic + 1);
}

// The automatic depth's tree carries the field's view stages (iso sign tests); a deeper one,
// built for renders that reuse the field, does not (its codes would cost 8x for little).
TEST(RenderContext, OnlyTheAutomaticDepthCarriesViewStages) {
    ScanOptions so;
    so.rows = 12;
    so.cols = 12;
    const GaussianPhantom gp({Gaussian{{0.2, 0.0, 0.1}, 0.3, 1.0}}, Aabb{{-1, -1, -1}, {1, 1, 1}});
    const ProjectionField f(scan(gp, uniform_geometry(128, 12, 12, 1.0, -1.0, 1.0), so), {});
    if (!view_stages_supported()) GTEST_SKIP() << "built without AVX2 and FMA: no view stages";
    ASSERT_EQ(f.view_stages(), (std::vector<std::size_t>{32, 64, 96}));
    RenderContext ctx(f);
    const int automatic = MinMaxOctree::automatic_depth(f);
    EXPECT_EQ(ctx.octree(automatic)->stage_ends(), f.view_stages());
    EXPECT_TRUE(ctx.octree(automatic + 1)->stage_ends().empty());
    EXPECT_EQ(ctx.octree(automatic + 1)->memory_bytes(), MinMaxOctree::estimate_bytes(automatic + 1).held);
}
