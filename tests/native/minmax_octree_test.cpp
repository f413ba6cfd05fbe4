// SPDX-License-Identifier: GPL-3.0-or-later
// Min-max octree: bounds hold at random points of random cells for every field and kernel, empty
// cells really are outside the domain, propagation, the ray walk partitions rays exactly, and
// rendering random scenes with and without culling gives the same images.
#include <d2vr/error.hpp>
#include <d2vr/grid_field.hpp>
#include <d2vr/minmax_octree.hpp>
#include <d2vr/phantom.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/renderer.hpp>
#include <d2vr/scanner.hpp>

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <memory>
#include <cstdio>
#include <random>

using namespace d2vr;

namespace {

const Interpolation kKernels[] = {Interpolation::nearest, Interpolation::linear, Interpolation::catmull_rom,
                                  Interpolation::bspline};

// Small scans of the three phantom families, made once.
const ProjectionSet& scan_of(int which) {
    static std::unique_ptr<ProjectionSet> sets[3];
    if (!sets[which]) {
        ScanOptions so;
        so.rows = 20;
        so.cols = 24;
        const ParallelGeometry g = uniform_geometry(24, 20, 24, 1.0, -1.0, 1.0);
        if (which == 0) {
            sets[0] = std::make_unique<ProjectionSet>(scan(MarschnerLobb(), g, so));
        } else if (which == 1) {
            sets[1] = std::make_unique<ProjectionSet>(scan(EllipsoidPhantom::shepp_logan(), g, so));
        } else {
            const GaussianPhantom gp({Gaussian{{0.3, 0.1, 0.2}, 0.2, 1.0}, Gaussian{{-0.2, -0.3, -0.1}, 0.25, 0.6},
                                      Gaussian{{0.0, 0.4, -0.4}, 0.15, 0.8}},
                                     Aabb{{-1, -1, -1}, {1, 1, 1}});
            sets[2] = std::make_unique<ProjectionSet>(scan(gp, g, so));
        }
    }
    return *sets[which];
}

ProjectionField d2vr_field(int phantom, Interpolation interp) {
    ProjectionFieldOptions o;
    o.interpolation = interp;
    return ProjectionField(scan_of(phantom), o);
}

// f = a . x + b on a box, NaN outside: exact leaf bounds come from the corners, so the octree is as
// tight as it can be and culled cells sit right next to the surface (the hardest case for the
// isosurface's crossing test across culled runs).
class RampField final : public Field {
public:
    RampField(std::array<double, 3> a, double b, Aabb box) : m_a(a), m_b(b), m_box(box) {}
    void values(const float* p, std::size_t n, float* out) const override {
        for (std::size_t k = 0; k < n; ++k)
            out[k] = m_box.contains(p[3 * k], p[3 * k + 1], p[3 * k + 2])
                         ? float(m_a[0] * p[3 * k] + m_a[1] * p[3 * k + 1] + m_a[2] * p[3 * k + 2] + m_b)
                         : kNaN;
    }
    void gradients(const float*, std::size_t n, float* out) const override {
        for (std::size_t k = 0; k < n; ++k)
            for (int a = 0; a < 3; ++a) out[3 * k + a] = float(m_a[a]);
    }
    Aabb bounds() const override { return m_box; }
    std::string name() const override { return "ramp"; }
    MinMaxOctree exact_octree(int depth) const {
        const std::size_t n = std::size_t(1) << depth;
        std::vector<float> lo(n * n * n), hi(n * n * n);
        MinMaxOctree probe(m_box, depth, lo, hi);
        for (std::size_t z = 0; z < n; ++z)
            for (std::size_t y = 0; y < n; ++y)
                for (std::size_t x = 0; x < n; ++x) {
                    const Aabb c = probe.cell_box(depth, x, y, z);
                    double l = m_b, h = m_b;
                    for (int a = 0; a < 3; ++a) {
                        l += std::min(m_a[a] * c.lo[a], m_a[a] * c.hi[a]);
                        h += std::max(m_a[a] * c.lo[a], m_a[a] * c.hi[a]);
                    }
                    // a float ulp of slack: samples are float points and float values
                    lo[(z * n + y) * n + x] = float(l) - 1e-6f;
                    hi[(z * n + y) * n + x] = float(h) + 1e-6f;
                }
        return MinMaxOctree(m_box, depth, lo, hi);
    }

private:
    std::array<double, 3> m_a;
    double m_b;
    Aabb m_box;
};

// Checks random points (and the corners) of random nodes against their bounds.
void check_bounds(const Field& field, const MinMaxOctree& tree, std::uint32_t seed, const std::string& what) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> U(0, 1);
    std::size_t finite = 0, empty_nodes = 0;
    for (int trial = 0; trial < 300; ++trial) {
        const int level = trial < 200 ? tree.depth() : int(rng() % std::uint32_t(tree.depth() + 1));
        const std::size_t n = tree.cells_per_axis(level);
        const std::size_t ix = rng() % n, iy = rng() % n, iz = rng() % n;
        const Aabb b = tree.cell_box(level, ix, iy, iz);
        const float lo = tree.lo(level, ix, iy, iz), hi = tree.hi(level, ix, iy, iz);
        std::vector<float> p;
        for (int k = 0; k < 40; ++k)
            for (int a = 0; a < 3; ++a) {
                const double f = k < 8 ? double((k >> a) & 1) : U(rng);
                p.push_back(float(b.lo[a] + f * (b.hi[a] - b.lo[a])));
            }
        std::vector<float> v(40);
        field.values(p.data(), 40, v.data());
        if (!(lo <= hi)) ++empty_nodes;
        for (int k = 0; k < 40; ++k) {
            if (std::isnan(v[k])) continue;
            ++finite;
            ASSERT_FALSE(!(lo <= hi)) << what << ": empty node has a finite value " << v[k];
            ASSERT_GE(v[k], lo) << what << " level " << level << " node " << ix << "," << iy << "," << iz;
            ASSERT_LE(v[k], hi) << what << " level " << level << " node " << ix << "," << iy << "," << iz;
        }
    }
    EXPECT_GT(finite, 3000u) << what;
    (void)empty_nodes;
}

}  // namespace

TEST(MinMaxOctree, ProjectionFieldBoundsAreConservativeForEveryKernel) {
    for (int ph = 0; ph < 3; ++ph)
        for (Interpolation k : kKernels) {
            const ProjectionField f = d2vr_field(ph, k);
            const MinMaxOctree t = MinMaxOctree::build(f, 4);
            check_bounds(f, t, 100 + std::uint32_t(ph) * 7 + std::uint32_t(k), "d2vr " + to_string(k) + " phantom " + std::to_string(ph));
        }
}

TEST(MinMaxOctree, GridFieldBoundsAreConservativeForEveryKernel) {
    const ProjectionField src = d2vr_field(1, Interpolation::linear);  // Shepp-Logan: sharp edges
    const GridField base = GridField::reconstruct(src, {16, 16, 16}, src.bounds());
    for (Interpolation k : kKernels) {
        const GridField g = base.with_interpolation(k);
        const MinMaxOctree t = MinMaxOctree::build(g, 3);
        check_bounds(g, t, 300 + std::uint32_t(k), "grid " + to_string(k));
    }
}

TEST(MinMaxOctree, CatmullRomNeedsItsLobeWidening) {
    // The hull of the taps is not a bound for Catmull-Rom: next to a spike [0, 0, 1, 0, 0] the
    // cubic dips below 0 (by w_3 = -1/16 at f = 1/2), so a plain min/max octree would be wrong.
    // The widened bound of minmax_octree.cpp must still hold in every leaf.
    const GridField g(std::vector<float>{0, 0, 1, 0, 0}, {5, 1, 1}, Aabb{{0, 0, 0}, {5, 1, 1}},
                      Interpolation::catmull_rom);
    std::vector<float> p, v(1001);
    for (int k = 0; k <= 1000; ++k) p.insert(p.end(), {5.0f * float(k) / 1000.0f, 0.5f, 0.5f});
    g.values(p.data(), 1001, v.data());
    const MinMaxOctree t = MinMaxOctree::build(g, 2);
    float vmin = 1;
    for (int k = 0; k <= 1000; ++k) {
        vmin = std::min(vmin, v[k]);
        const std::size_t ix = std::min<std::size_t>(3, std::size_t(p[3 * k] / 1.25f));
        EXPECT_GE(v[k], t.lo(2, ix, 1, 1));
        EXPECT_LE(v[k], t.hi(2, ix, 1, 1));
    }
    EXPECT_LT(vmin, -0.05f);  // the overshoot exists
}

TEST(MinMaxOctree, PropagatesChildBoundsUpwards) {
    const ProjectionField f = d2vr_field(2, Interpolation::linear);
    const MinMaxOctree t = MinMaxOctree::build(f, 3);
    for (int level = 0; level < t.depth(); ++level) {
        const std::size_t n = t.cells_per_axis(level);
        for (std::size_t z = 0; z < n; ++z)
            for (std::size_t y = 0; y < n; ++y)
                for (std::size_t x = 0; x < n; ++x) {
                    float lo = INFINITY, hi = -INFINITY;
                    for (int c = 0; c < 8; ++c) {
                        lo = std::min(lo, t.lo(level + 1, 2 * x + (c & 1), 2 * y + (c >> 1 & 1), 2 * z + (c >> 2)));
                        hi = std::max(hi, t.hi(level + 1, 2 * x + (c & 1), 2 * y + (c >> 1 & 1), 2 * z + (c >> 2)));
                    }
                    ASSERT_EQ(t.lo(level, x, y, z), lo);
                    ASSERT_EQ(t.hi(level, x, y, z), hi);
                }
    }
    // Corners of the box lie outside the reconstruction cylinder: those leaves are empty.
    EXPECT_FALSE(t.lo(3, 0, 0, 4) <= t.hi(3, 0, 0, 4));
    // The whole field's range is in the root, and it is finite.
    EXPECT_TRUE(std::isfinite(t.lo(0, 0, 0, 0)) && std::isfinite(t.hi(0, 0, 0, 0)));
}

TEST(MinMaxOctree, AnalyticFieldsHaveNoOctree) {
    EXPECT_FALSE(MinMaxOctree::supports(MarschnerLobb()));
    EXPECT_THROW(MinMaxOctree::build(MarschnerLobb()), InvalidArgument);
    EXPECT_THROW(MinMaxOctree(Aabb{{0, 0, 0}, {1, 1, 1}}, 1, std::vector<float>(7), std::vector<float>(8)),
                 ShapeError);
}

TEST(MinMaxOctree, RayWalkPartitionsTheRay) {
    std::vector<float> lo(512), hi(512);
    std::mt19937 rng(9);
    for (std::size_t k = 0; k < 512; ++k) lo[k] = float(rng() % 100), hi[k] = lo[k] + float(rng() % 50);
    const MinMaxOctree t(Aabb{{-1, -2, -1}, {1, 2, 3}}, 3, lo, hi);
    std::uniform_real_distribution<double> U(-1, 1);
    for (int trial = 0; trial < 200; ++trial) {
        std::array<double, 3> o{4 * U(rng), 6 * U(rng), 1 + 4 * U(rng)}, d{U(rng), U(rng), U(rng)};
        if (trial % 5 == 0) d[trial % 3] = 0.0;  // axis-parallel components
        if (trial % 7 == 0) o = {0.0, 0.0, 1.0}, d = {1.0, 0.0, 0.0};  // along the centre planes
        const double dn = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        if (dn == 0) continue;
        for (double& x : d) x /= dn;
        OctreeRayWalker w;
        if (!w.start(t, o, d, -100, 100)) continue;
        const float cut = float(rng() % 120);
        double t_prev = w.t_enter();
        std::uint64_t visited = 0;
        OctreeRayWalker::Node node;
        int count = 0;
        while (w.next([cut](float l, float h) { return h < cut || l > cut + 20; }, node, visited)) {
            ASSERT_EQ(node.t0, t_prev);
            ASSERT_GE(node.t1, node.t0);
            t_prev = node.t1;
            ++count;
            if (!node.culled) {
                EXPECT_EQ(node.level, t.depth());
            }
            // The interval's midpoint lies in the node's box.
            const double tm = 0.5 * (node.t0 + node.t1);
            const std::array<double, 3> p{o[0] + tm * d[0], o[1] + tm * d[1], o[2] + tm * d[2]};
            const Aabb box = t.box();
            const double s = double(std::size_t(1) << node.level);
            for (int a = 0; a < 3; ++a) {
                const double h = (box.hi[a] - box.lo[a]) / s;
                const double cell = std::floor((p[a] - box.lo[a]) / h);
                EXPECT_GE(cell, -1e-9);
                EXPECT_LT(cell, s);
            }
        }
        EXPECT_EQ(t_prev, w.t_exit());
        EXPECT_GT(count, 0);
    }
}

namespace {
// The walk as the header comment states it, recursively: a node's centre planes
// c_a = lo_a + (i_a + 1/2) (extent_a 2^-level), crossings tm_a = (c_a - o_a) / d_a (times the
// reciprocal), the first child from the side of each plane at t0, the crossings inside (t0, t1)
// in order (ties in axis order) flipping one bit each. The walker must yield exactly these nodes,
// bit for bit: images with and without culling are compared sample for sample, so a walk that
// moved an interval end by one ulp could move a sample from one node into the next.
struct WalkNode {
    double t0, t1;
    float lo, hi;
    int level;
    bool culled;
    bool operator==(const WalkNode&) const = default;
};
template <class Cull>
void reference_walk(const MinMaxOctree& t, const std::array<double, 3>& o, const std::array<double, 3>& d,
                    int level, std::array<std::size_t, 3> i, double t0, double t1, const Cull& cull,
                    std::vector<WalkNode>& out) {
    const float lo = t.lo(level, i[0], i[1], i[2]), hi = t.hi(level, i[0], i[1], i[2]);
    const bool culled = cull(lo, hi);
    if (culled || level == t.depth()) {
        out.push_back({t0, t1, lo, hi, level, culled});
        return;
    }
    double tm[3];
    int bit[3];
    for (int a = 0; a < 3; ++a) {
        const double h = (t.box().hi[a] - t.box().lo[a]) * std::ldexp(1.0, -level);
        const double c = t.box().lo[a] + (double(i[a]) + 0.5) * h;
        if (d[a] == 0.0) {
            tm[a] = std::numeric_limits<double>::infinity();
            bit[a] = o[a] >= c;
        } else {
            tm[a] = (c - o[a]) * (1.0 / d[a]);
            bit[a] = d[a] > 0 ? t0 >= tm[a] : t0 < tm[a];
        }
    }
    std::vector<int> order;
    for (int a = 0; a < 3; ++a)
        if (tm[a] > t0 && tm[a] < t1) order.push_back(a);
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return tm[a] < tm[b]; });
    double ts = t0;
    for (std::size_t s = 0; s <= order.size(); ++s) {
        const double te = s < order.size() ? tm[order[s]] : t1;
        reference_walk(t, o, d, level + 1, {2 * i[0] + bit[0], 2 * i[1] + bit[1], 2 * i[2] + bit[2]}, ts, te, cull,
                       out);
        if (s < order.size()) bit[order[s]] ^= 1;
        ts = te;
    }
}
}  // namespace

TEST(MinMaxOctree, RayWalkYieldsTheReferenceNodesBitForBit) {
    const int depth = 5;
    const std::size_t n = std::size_t(1) << (3 * depth);
    std::vector<float> lo(n), hi(n);
    std::mt19937 rng(21);
    for (std::size_t k = 0; k < n; ++k) lo[k] = float(rng() % 100), hi[k] = lo[k] + float(rng() % 30);
    const MinMaxOctree t(Aabb{{-1.3, -0.7, -1}, {1.1, 2.1, 0.9}}, depth, lo, hi);
    std::uniform_real_distribution<double> U(-1, 1);
    std::size_t compared = 0;
    for (int trial = 0; trial < 400; ++trial) {
        std::array<double, 3> o{3 * U(rng), 3 * U(rng), 3 * U(rng)}, d{U(rng), U(rng), U(rng)};
        if (trial % 5 == 0) d[trial % 3] = 0.0;                            // axis-parallel components
        if (trial % 9 == 0) d[(trial + 1) % 3] = 0.0, d[trial % 3] = 0.0;  // along an axis
        if (trial % 11 == 0) o = {-0.1, 0.7, -0.05};                       // on the root's centre planes
        if (trial % 13 == 0) o = {0.2 * U(rng), 0.5, 0.1 * U(rng)};        // starting inside
        const double dn = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        if (dn == 0) continue;
        for (double& x : d) x /= dn;
        OctreeRayWalker w;
        if (!w.start(t, o, d, -100, 100)) continue;
        const float cut = float(rng() % 110);
        auto cull = [cut](float l, float h) { return h < cut || l > cut + 15; };
        std::vector<WalkNode> ref, got;
        reference_walk(t, o, d, 0, {0, 0, 0}, w.t_enter(), w.t_exit(), cull, ref);
        OctreeRayWalker::Node node;
        std::uint64_t visited = 0;
        while (w.next(cull, node, visited)) got.push_back({node.t0, node.t1, node.lo, node.hi, node.level, node.culled});
        ASSERT_EQ(got.size(), ref.size()) << "trial " << trial;
        for (std::size_t k = 0; k < ref.size(); ++k) ASSERT_TRUE(got[k] == ref[k]) << "trial " << trial << " node " << k;
        compared += ref.size();
    }
    EXPECT_GT(compared, 4000u);
}

TEST(MinMaxOctree, CullingDoesNotChangeImages) {
    // Random scenes: phantom, field (D2VR with each kernel, or a grid), mode, iso value or transfer
    // function with transparent ranges, camera. Culling must not change a single pixel: samples sit
    // on the same t grid in both renders and are the same float points, so the images are equal
    // to float precision (in practice bit for bit).
    std::mt19937 rng(2024);
    std::uniform_real_distribution<double> U(0, 1);
    std::uint64_t culled_total = 0, skipped_total = 0;
    for (int scene = 0; scene < 18; ++scene) {
        const int ph = scene % 3;
        const Interpolation k = kKernels[(scene / 3) % 4];
        const ProjectionField pf = d2vr_field(ph, k);
        std::unique_ptr<GridField> grid;
        const bool use_grid = scene % 4 == 3;
        if (use_grid) grid = std::make_unique<GridField>(GridField::reconstruct(pf, {14, 14, 14}, pf.bounds(), k));
        const Field& field = use_grid ? static_cast<const Field&>(*grid) : static_cast<const Field&>(pf);
        const MinMaxOctree tree = MinMaxOctree::build(field, 2 + scene % 3);
        const float vlo = tree.lo(0, 0, 0, 0), vhi = tree.hi(0, 0, 0, 0);
        RenderSettings s;
        s.mode = scene % 3 == 0 ? RenderMode::isosurface : scene % 3 == 1 ? RenderMode::dvr : RenderMode::mip;
        if (scene % 5 == 4) s.mode = RenderMode::isosurface;
        s.iso_value = vlo + (0.3 + 0.4 * U(rng)) * (vhi - vlo);
        s.step_mm = 0.03 + 0.04 * U(rng);
        s.dvr_shade = scene % 2 == 0;
        s.preintegrated = scene % 4 < 2;  // its steps reach one sample into the culled runs
        s.samples_per_batch = 8 << (scene % 3);
        std::vector<std::array<float, 4>> lut(32);
        for (auto& e : lut) {
            const bool clear = U(rng) < 0.5;
            e = {float(U(rng)), float(U(rng)), float(U(rng)), clear ? 0.0f : float(20 * U(rng))};
        }
        s.transfer = TransferFunction(lut, vlo, vhi);
        s.early_termination = 0.9 + 0.099 * U(rng);
        const Camera cam = Camera::frame_box(field.bounds(), 6.28 * U(rng), 1.2 * (U(rng) - 0.5), 20, 18,
                                             scene % 2 ? CameraType::orthographic : CameraType::perspective);
        s.culling = CullingPolicy::off;
        RenderStats plain_st, cull_st;
        const RenderImage plain = render(field, cam, s, &plain_st);
        s.culling = CullingPolicy::on;
        const RenderImage culled = render(field, cam, s, &cull_st, {}, nullptr, &tree);
        ASSERT_EQ(plain.rgba.size(), culled.rgba.size());
        float worst = 0;
        for (std::size_t q = 0; q < plain.rgba.size(); ++q) worst = std::max(worst, std::abs(plain.rgba[q] - culled.rgba[q]));
        EXPECT_LE(worst, 1e-6f) << "scene " << scene << " " << field.name() << " " << to_string(s.mode);
        EXPECT_EQ(plain_st.octree_depth, 0);
        EXPECT_EQ(cull_st.octree_depth, tree.depth());
        EXPECT_LE(cull_st.samples, plain_st.samples + 2 * cull_st.cells_culled);
        culled_total += cull_st.cells_culled;
        skipped_total += cull_st.samples_skipped;
    }
    EXPECT_GT(culled_total, 100u);  // the scenes did exercise culling
    EXPECT_GT(skipped_total, 1000u);
}

TEST(MinMaxOctree, CullingWithTightBoundsDoesNotChangeImages) {
    // With exact bounds, the cells on both sides of the iso surface's cell are culled, so the
    // first crossing often lies between a visible sample and the first sample of a culled run:
    // only the run-boundary samples make the culled render find it.
    std::mt19937 rng(77);
    std::uniform_real_distribution<double> U(0, 1);
    std::uint64_t culled = 0;
    for (int scene = 0; scene < 12; ++scene) {
        const RampField f({U(rng) - 0.5, U(rng) - 0.5, 2 * U(rng) - 1}, 0.1 * U(rng), Aabb{{-1, -1, -1}, {1, 1, 1}});
        const MinMaxOctree tree = f.exact_octree(4);
        RenderSettings s;
        s.mode = scene % 3 == 2 ? RenderMode::mip : RenderMode::isosurface;
        if (scene % 4 == 1) {
            s.mode = RenderMode::dvr;
            s.transfer = TransferFunction({{{1, 0, 0, 0}}, {{1, 1, 0, 5}}, {{0, 0, 1, 0}}, {{0, 0, 0, 0}}}, -0.5, 0.5);
            s.preintegrated = scene % 8 == 1;
        }
        s.iso_value = tree.lo(0, 0, 0, 0) + (0.2 + 0.6 * U(rng)) * (tree.hi(0, 0, 0, 0) - tree.lo(0, 0, 0, 0));
        s.step_mm = 0.05 + 0.1 * U(rng);  // up to the leaf size (0.125)
        const Camera cam = Camera::frame_box(f.bounds(), 6.28 * U(rng), U(rng) - 0.5, 24, 24,
                                             scene % 2 ? CameraType::orthographic : CameraType::perspective);
        s.culling = CullingPolicy::off;
        RenderStats a, b;
        const RenderImage plain = render(f, cam, s, &a);
        s.culling = CullingPolicy::on;
        const RenderImage cut = render(f, cam, s, &b, {}, nullptr, &tree);
        float worst = 0;
        for (std::size_t q = 0; q < plain.rgba.size(); ++q) worst = std::max(worst, std::abs(plain.rgba[q] - cut.rgba[q]));
        EXPECT_EQ(worst, 0.0f) << "scene " << scene << " " << to_string(s.mode);
        if (s.mode == RenderMode::isosurface) {
            EXPECT_EQ(a.iso_hits, b.iso_hits) << "scene " << scene;
        }
        culled += b.cells_culled;
    }
    EXPECT_GT(culled, 1000u);
}

namespace {
// f = |p - c|^2 on a box, NaN outside, with its exact range over any box (the nearest and the
// farthest point of the box from c): a Field subclass the library has never seen, bounding itself
// through the Field virtuals alone.
class SquaredDistanceField final : public Field {
public:
    SquaredDistanceField(std::array<double, 3> c, Aabb box) : m_c(c), m_box(box) {}
    void values(const float* p, std::size_t n, float* out) const override {
        for (std::size_t k = 0; k < n; ++k) {
            double s = 0.0;
            for (int a = 0; a < 3; ++a) s += (double(p[3 * k + a]) - m_c[a]) * (double(p[3 * k + a]) - m_c[a]);
            out[k] = m_box.contains(p[3 * k], p[3 * k + 1], p[3 * k + 2]) ? float(s) : kNaN;
        }
    }
    void gradients(const float* p, std::size_t n, float* out) const override {
        for (std::size_t k = 0; k < 3 * n; ++k) out[k] = float(2.0 * (double(p[k]) - m_c[k % 3]));
    }
    Aabb bounds() const override { return m_box; }
    std::string name() const override { return "squared distance"; }
    bool has_range_bounds() const override { return true; }
    std::array<float, 2> range_over(const Aabb& b) const override {
        ++calls;
        double near = 0.0, far = 0.0;
        for (int a = 0; a < 3; ++a) {
            const double lo = std::max(b.lo[a], m_box.lo[a]), hi = std::min(b.hi[a], m_box.hi[a]);
            if (lo > hi) return {std::numeric_limits<float>::infinity(), -std::numeric_limits<float>::infinity()};
            const double dn = std::max({lo - m_c[a], 0.0, m_c[a] - hi});
            const double df = std::max(std::abs(lo - m_c[a]), std::abs(hi - m_c[a]));
            near += dn * dn;
            far += df * df;
        }
        // Rounding to float is monotonic, so float(f) of a point in the box lies in
        // [float(near), float(far)]; the relative 2e-7 (about one float ulp) is slack for that.
        return {float(near * (1.0 - 2e-7)), float(far * (1.0 + 2e-7))};
    }
    mutable std::atomic<std::size_t> calls{0};

private:
    std::array<double, 3> m_c;
    Aabb m_box;
};
}  // namespace

TEST(MinMaxOctree, BuildsForAnyFieldThatBoundsItsRange) {
    const SquaredDistanceField f({0.1, -0.2, 0.05}, Aabb{{-1, -1, -1}, {1, 1, 1}});
    ASSERT_TRUE(MinMaxOctree::supports(f));
    const MinMaxOctree tree = MinMaxOctree::build(f, 3);
    EXPECT_EQ(f.calls.load(), 512u);  // the default range_over_cells: one call per leaf
    EXPECT_EQ(tree.field_name(), "squared distance");
    check_bounds(f, tree, 5, "squared distance");
    // The root holds the whole range: 0 at c, the farthest corner (-1, 1, -1) at 1.1^2 + 1.2^2 + 1.05^2.
    EXPECT_LE(tree.lo(0, 0, 0, 0), 0.0f);
    EXPECT_NEAR(tree.hi(0, 0, 0, 0), 1.21 + 1.44 + 1.1025, 1e-5);

    // Renders with culling (the renderer builds the octree itself through the same virtuals) and
    // the image is that of the unculled render, bit for bit.
    RenderSettings s;
    s.mode = RenderMode::isosurface;
    s.iso_value = 0.5f;
    s.step_mm = 0.02;
    const Camera cam = Camera::frame_box(f.bounds(), 0.7, 0.3, 24, 20, CameraType::perspective);
    s.culling = CullingPolicy::off;
    RenderStats plain_st, cull_st;
    const RenderImage plain = render(f, cam, s, &plain_st);
    s.culling = CullingPolicy::on;
    const RenderImage culled = render(f, cam, s, &cull_st);
    EXPECT_GT(cull_st.octree_depth, 0);
    EXPECT_GT(cull_st.cells_culled, 0u);
    EXPECT_LT(cull_st.samples, plain_st.samples);
    ASSERT_EQ(plain.rgba, culled.rgba);
}

TEST(MinMaxOctree, FieldsWithoutBoundsSayWhich) {
    try {
        (void)MarschnerLobb().range_over(Aabb{{0, 0, 0}, {1, 1, 1}});
        FAIL() << "range_over of an analytic field must throw";
    } catch (const InvalidArgument& e) {
        EXPECT_NE(std::string(e.what()).find("has no min-max bounds"), std::string::npos) << e.what();
    }
}

TEST(MinMaxOctree, RangeOverOneBoxIsConservative) {
    // ProjectionField and GridField answer range_over for an arbitrary box too (not only leaves).
    const ProjectionField pf = d2vr_field(1, Interpolation::catmull_rom);
    const GridField grid = GridField::reconstruct(pf, {12, 12, 12}, pf.bounds(), Interpolation::linear);
    std::mt19937 rng(3);
    std::uniform_real_distribution<double> U(-0.7, 0.7);
    for (const Field* f : {static_cast<const Field*>(&pf), static_cast<const Field*>(&grid)}) {
        for (int trial = 0; trial < 20; ++trial) {
            Aabb b;
            for (int a = 0; a < 3; ++a) {
                const double x = U(rng), y = U(rng);
                b.lo[a] = std::min(x, y);
                b.hi[a] = std::max(x, y) + 0.01;
            }
            const auto r = f->range_over(b);
            std::vector<float> p;
            for (int k = 0; k < 64; ++k)
                for (int a = 0; a < 3; ++a)
                    p.push_back(float(b.lo[a] + (0.5 + 0.5 * U(rng) / 0.7) * (b.hi[a] - b.lo[a])));
            std::vector<float> v(64);
            f->values(p.data(), 64, v.data());
            for (float x : v)
                if (!std::isnan(x)) {
                    EXPECT_GE(x, r[0]) << f->name();
                    EXPECT_LE(x, r[1]) << f->name();
                }
        }
    }
    // A box outside the grid is empty.
    const auto e = grid.range_over(Aabb{{5, 5, 5}, {6, 6, 6}});
    EXPECT_FALSE(e[0] <= e[1]);
}

// First-order leaf bounds (ProjectionField::tighten_cells, MinMaxOctree::tightened): still
// conservative at random points of random nodes, never wider than the footprint bounds, narrower
// on average on the smooth phantoms, and the same leaves where the field has no such model.
TEST(MinMaxOctree, TightenedBoundsAreConservativeAndNarrower) {
    for (int ph = 0; ph < 3; ++ph) {
        const ProjectionField f = d2vr_field(ph, Interpolation::linear);
        const MinMaxOctree t = MinMaxOctree::build(f, 5);  // leaves of ~0.75 detector pixels
        const MinMaxOctree tt = t.tightened(f);
        EXPECT_FALSE(t.tight());
        EXPECT_TRUE(tt.tight());
        EXPECT_FALSE(t.narrowed());
        EXPECT_TRUE(tt.narrowed());
        check_bounds(f, tt, 500 + std::uint32_t(ph), "tightened phantom " + std::to_string(ph));
        std::vector<float> lo, hi, tlo, thi;
        t.level_bounds(5, lo, hi);
        tt.level_bounds(5, tlo, thi);
        double w = 0, tw = 0;
        std::size_t finite = 0, narrower = 0;
        for (std::size_t q = 0; q < lo.size(); ++q) {
            ASSERT_GE(tlo[q], lo[q]);
            ASSERT_LE(thi[q], hi[q]);
            if (!(lo[q] <= hi[q])) {
                EXPECT_FALSE(tlo[q] <= thi[q]);  // empty stays empty
                continue;
            }
            ++finite;
            w += double(hi[q]) - double(lo[q]);
            tw += double(thi[q]) - double(tlo[q]);
            narrower += thi[q] - tlo[q] < hi[q] - lo[q];
        }
        ASSERT_GT(finite, 1000u);
        // Measured (24 views of 20 x 24): ML 32 % of the leaves narrower, the widths' sum -1.2 %;
        // Shepp-Logan none (its edges' slopes vary too much across a footprint); Gaussians 48 %,
        // -10.5 %. The smooth phantoms must gain; none may lose.
        EXPECT_LE(tw, w) << "phantom " << ph;
        if (ph == 0) {
            EXPECT_GT(narrower, finite / 5);
        }
        if (ph == 2) {
            EXPECT_GT(narrower, finite / 3);
            EXPECT_LT(tw, 0.95 * w);
        }
    }
    // Catmull-Rom has no first-order model here: the same leaves, marked tight.
    const ProjectionField cr = d2vr_field(0, Interpolation::catmull_rom);
    const MinMaxOctree t = MinMaxOctree::build(cr, 5), tt = t.tightened(cr);
    std::vector<float> lo, hi, tlo, thi;
    t.level_bounds(5, lo, hi);
    tt.level_bounds(5, tlo, thi);
    EXPECT_EQ(lo, tlo);
    EXPECT_EQ(hi, thi);
    EXPECT_TRUE(tt.tight());
    EXPECT_FALSE(tt.narrowed());  // what RenderContext's stage note reports ("not tightened ...")
    EXPECT_THROW(t.tightened(d2vr_field(1, Interpolation::catmull_rom)), InvalidArgument);  // another field
}

// The leaves' 16-bit view-stage codes (view_stages.hpp) round outwards and decode exactly: a lower
// code's value is <= the bound it encodes, an upper one's >=, within one scale step; bounds past
// the codes' range become infinite, never clipped inwards.
TEST(StageRestCode, RoundsOutwardsAndDecodesExactly) {
    constexpr float kInf = std::numeric_limits<float>::infinity();
    std::mt19937 rng(3);
    for (double magnitude : {1e-20, 3e-3, 1.0, 7.5, 4e4, 1e30}) {
        const float s = StageRestCode::scale_for(magnitude);
        EXPECT_LE(magnitude / double(s), StageRestCode::kMaxCode);
        EXPECT_GT(magnitude / double(s), StageRestCode::kMaxCode / 2 - 1) << magnitude;  // the smallest such power
        EXPECT_EQ(std::ldexp(1.0f, std::ilogb(s)), s);                                  // a power of two
        std::uniform_real_distribution<double> U(-magnitude, magnitude);
        for (int k = 0; k < 1000; ++k) {
            const double x = U(rng);
            const float lo = StageRestCode::decode(StageRestCode::lo(x, s), s);
            const float hi = StageRestCode::decode(StageRestCode::hi(x, s), s);
            EXPECT_LE(double(lo), x);
            EXPECT_GE(double(hi), x);
            EXPECT_LE(x - double(lo), double(s));
            EXPECT_LE(double(hi) - x, double(s));
            EXPECT_EQ(double(lo), double(StageRestCode::lo(x, s)) * double(s));  // exact
        }
        EXPECT_EQ(StageRestCode::decode(StageRestCode::lo(-4.0 * magnitude, s), s), -kInf);
        EXPECT_EQ(StageRestCode::decode(StageRestCode::hi(4.0 * magnitude, s), s), kInf);
        EXPECT_LE(StageRestCode::decode(StageRestCode::lo(4.0 * magnitude, s), s), 4.0 * magnitude);
        EXPECT_GE(StageRestCode::decode(StageRestCode::hi(-4.0 * magnitude, s), s), -4.0 * magnitude);
    }
    EXPECT_EQ(StageRestCode::decode(StageRestCode::lo(-std::numeric_limits<double>::infinity(), 1.0f), 1.0f), -kInf);
    EXPECT_EQ(StageRestCode::decode(StageRestCode::hi(std::numeric_limits<double>::infinity(), 1.0f), 1.0f), kInf);
}
