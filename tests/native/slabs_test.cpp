// SPDX-License-Identifier: GPL-3.0-or-later
// Z-slabs and sort-last rendering (issue 14): a slab's sub-set gives the whole field's values
// inside the slab (to float rounding of v), and the slabs' partial images, composited, give the
// unsplit render in every mode, orthographic and perspective.
#include <d2vr/error.hpp>
#include <d2vr/phantom.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/renderer.hpp>
#include <d2vr/scanner.hpp>
#include <d2vr/slabs.hpp>
#include <d2vr/view_domain.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>
#include <vector>

using namespace d2vr;

namespace {

const GaussianPhantom& blobs() {
    static const GaussianPhantom p({Gaussian{{0.2, 0.0, 0.1}, 0.3, 1.0}, Gaussian{{-0.3, 0.2, -0.4}, 0.25, 0.8}},
                                   Aabb{{-1, -1, -1}, {1, 1, 1}});
    return p;
}

const ProjectionSet& parallel_set() {
    static const ProjectionSet set = [] {
        ScanOptions so;
        so.rows = 48;
        so.cols = 24;
        return scan(blobs(), uniform_geometry(24, 48, 24, 1.0, -1.0, 1.0), so);
    }();
    return set;
}

const ProjectionSet& cone_set() {
    static const ProjectionSet set = [] {
        ScanOptions so;
        so.rows = 24;
        so.cols = 24;
        return scan(blobs(), uniform_cone_geometry(36, 24, 24, 1.0, 1.0, 0.15), so);
    }();
    return set;
}

// Largest |slab - whole| at random points of the slab's part of the covered box, relative to the
// whole field's largest |value| there.
double slab_value_error(const ProjectionSet& set, double z0, double z1, Interpolation interp) {
    ProjectionFieldOptions o;
    o.interpolation = interp;
    const ProjectionField whole(set, o);
    const std::size_t apron = interp == Interpolation::bspline ? kSlabApronRowsBspline : kSlabApronRows;
    const ProjectionSet sub = slab_subset(set, slab_rows(set, z0, z1, 0.0, apron));
    EXPECT_LT(sub.rows(), set.rows());
    const ProjectionField part(sub, o);
    std::mt19937 rng(7);
    const auto box = set.covered_box_mm();
    std::uniform_real_distribution<double> X(box[0][0], box[1][0]), Z(z0, z1);
    std::vector<float> p;
    for (int k = 0; k < 400; ++k) p.insert(p.end(), {float(0.7 * X(rng)), float(0.7 * X(rng)), float(Z(rng))});
    std::vector<float> a(400), b(400);
    whole.values(p.data(), 400, a.data());
    part.values(p.data(), 400, b.data());
    double err = 0, scale = 0;
    for (int k = 0; k < 400; ++k) {
        EXPECT_TRUE(std::isfinite(a[k]) && std::isfinite(b[k])) << k;
        err = std::max(err, double(std::abs(a[k] - b[k])));
        scale = std::max(scale, double(std::abs(a[k])));
    }
    return err / scale;
}

}  // namespace

TEST(Slabs, ParallelSubsetGivesTheWholeFieldsValuesInsideTheSlab) {
    // float v = z / dv + c_v rounds differently with c_v moved by the slab's first row: a few
    // ulps of v (|v| < 32: 4e-6 px) times the data's slope per pixel.
    for (Interpolation interp : {Interpolation::nearest, Interpolation::linear, Interpolation::catmull_rom,
                                 Interpolation::bspline})
        EXPECT_LT(slab_value_error(parallel_set(), -0.3, 0.25, interp), 1e-5) << to_string(interp);
    const SlabRows r = slab_rows(parallel_set(), -0.3, 0.25);
    // rows of pitch 1/24 mm: z in [-0.3, 0.25) is v in [16.8, 30) and 4 rows each side.
    EXPECT_EQ(r.first, 12u);
    EXPECT_EQ(r.end, 34u);
}

TEST(Slabs, ConeSubsetGivesTheWholeFieldsValuesInsideTheSlab) {
    for (Interpolation interp : {Interpolation::linear, Interpolation::catmull_rom})
        EXPECT_LT(slab_value_error(cone_set(), 0.1, 0.5, interp), 1e-5) << to_string(interp);
}

TEST(Slabs, RejectsEmptyOrOutsideRanges) {
    EXPECT_THROW(slab_rows(parallel_set(), 0.5, 0.5), InvalidArgument);
    EXPECT_THROW(slab_rows(parallel_set(), 5.0, 6.0), InvalidArgument);
    EXPECT_THROW(slab_subset(parallel_set(), SlabRows{3, 60}), InvalidArgument);
    EXPECT_THROW(slab_edges(parallel_set(), 0), InvalidArgument);
}

namespace {

RenderSettings settings_for(RenderMode mode, bool pre) {
    RenderSettings s;
    s.mode = mode;
    s.iso_value = 0.5;
    s.early_termination = 1.0;  // a segment sees its own opacity only
    s.preintegrated = pre;
    s.transfer = TransferFunction(0.0, 1.2, 6.0);
    s.background = {0.1f, 0.2f, 0.3f, 1.0f};
    return s;
}

// The unsplit render against the composite of n slabs; the largest |delta| over rgba and depth.
double sort_last_error(const ProjectionSet& set, const Camera& cam, const RenderSettings& s, std::size_t n,
                       bool* any_hit, bool own_lattice = false) {
    const ProjectionField whole(set);
    const RenderImage ref = render(whole, cam, s);
    const ViewDomain lattice = ViewDomain::of(set);
    const std::vector<double> z = slab_edges(set, n);
    const double step = default_step_mm(whole);
    std::vector<PartialImage> parts;
    for (std::size_t k = 0; k < n; ++k) {
        const ProjectionField f(slab_subset(set, slab_rows(set, z[k], z[k + 1], 2 * step)));
        RenderSettings sk = s;
        sk.step_mm = step;
        RenderContext ctx(f);
        RaySegment seg{k == 0 ? -INFINITY : z[k], k + 1 == n ? INFINITY : z[k + 1], true};
        const FieldDomain own(f);
        parts.push_back(render_partial(ctx, cam, sk, own_lattice ? static_cast<const RayDomain&>(own) : lattice, seg));
    }
    // A tree reduction of neighbours.
    while (parts.size() > 1) {
        std::vector<PartialImage> next;
        for (std::size_t k = 0; k + 1 < parts.size(); k += 2) next.push_back(composite(parts[k], parts[k + 1]));
        if (parts.size() % 2) next.push_back(parts.back());
        parts = std::move(next);
    }
    const RenderImage img = finish_partial(parts[0], s);
    double err = 0;
    for (std::size_t q = 0; q < ref.rgba.size(); ++q) err = std::max(err, double(std::abs(ref.rgba[q] - img.rgba[q])));
    *any_hit = false;
    for (std::size_t q = 0; q < ref.depth.size(); ++q) {
        const bool hit = std::isfinite(ref.depth[q]);
        *any_hit = *any_hit || hit;
        EXPECT_EQ(hit, std::isfinite(img.depth[q])) << q;
        if (hit) err = std::max(err, double(std::abs(ref.depth[q] - img.depth[q])));
    }
    return err;
}

}  // namespace

TEST(SortLast, CompositedSlabsEqualTheUnsplitRenderInEveryMode) {
    struct Case {
        RenderMode mode;
        bool pre;
    };
    for (const ProjectionSet* set : {&parallel_set(), &cone_set()})
        for (CameraType type : {CameraType::orthographic, CameraType::perspective}) {
            const Camera cam = Camera::frame_box(ProjectionField(*set).bounds(), 0.7, 0.5, 24, 20, type);
            for (Case c : {Case{RenderMode::isosurface, false}, Case{RenderMode::dvr, false}, Case{RenderMode::dvr, true},
                           Case{RenderMode::mip, false}, Case{RenderMode::drr, false}})
                for (std::size_t n : {2u, 3u}) {
                    bool hit = false;
                    const double e = sort_last_error(*set, cam, settings_for(c.mode, c.pre), n, &hit);
                    EXPECT_LE(e, 1e-5) << to_string(c.mode) << (c.pre ? " pre" : "") << " n=" << n
                                       << (set->beam() == Beam::cone ? " cone" : " parallel")
                                       << (type == CameraType::perspective ? " persp" : " ortho");
                    if (c.mode == RenderMode::isosurface) {
                        EXPECT_TRUE(hit);
                    }
                }
        }
}

TEST(SortLast, EachSlabsOwnDomainWouldMoveTheSamples) {
    // The control: clipped to its own (smaller) domain, a slab starts its lattice elsewhere and the
    // composite is off by much more than the rounding allowed above.
    const Camera cam = Camera::frame_box(ProjectionField(cone_set()).bounds(), 0.7, 0.5, 24, 20, CameraType::perspective);
    bool hit = false;
    EXPECT_GT(sort_last_error(cone_set(), cam, settings_for(RenderMode::dvr, false), 3, &hit, true), 1e-4);
}

TEST(SortLast, OneSegmentOnTheFieldsOwnDomainIsTheRenderBitForBit) {
    const ProjectionField f(parallel_set());
    const Camera cam = Camera::frame_box(f.bounds(), 0.7, 0.5, 16, 16, CameraType::perspective);
    for (RenderMode m : {RenderMode::isosurface, RenderMode::dvr, RenderMode::mip, RenderMode::drr}) {
        RenderSettings s = settings_for(m, false);
        s.early_termination = 0.99;
        const RenderImage ref = render(f, cam, s);
        RenderContext ctx(f);
        const RenderImage img = finish_partial(render_partial(ctx, cam, s, FieldDomain(f), RaySegment{}), s);
        EXPECT_EQ(ref.rgba, img.rgba) << to_string(m);
    }
}

TEST(SortLast, CompositeRefusesMismatchedImages) {
    PartialImage a, b;
    a.mode = RenderMode::dvr;
    b.mode = RenderMode::mip;
    EXPECT_THROW(composite(a, b), InvalidArgument);
    b.mode = RenderMode::dvr;
    b.width = 2;
    EXPECT_THROW(composite(a, b), InvalidArgument);
}
