// SPDX-License-Identifier: GPL-3.0-or-later
// Min-max octree: a container of per-node bounds, their propagation, the generic build and the
// front-to-back ray walk. It knows no field type: the leaves are whatever the field says its range
// over each cell is (Field::range_over_cells; the D2VR footprint bounds live in
// projection_field_bounds.cpp, the grid's in grid_field_bounds.cpp), as pbrt-v4's majorant grid
// asks its medium. Inner nodes are the hull of their children.
#include <d2vr/error.hpp>
#include <d2vr/minmax_octree.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>

namespace d2vr {

namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();

void check_depth(const char* where, int depth) {
    if (depth < 0 || depth > MinMaxOctree::kMaxDepth)
        throw_error<InvalidArgument>(where, ": depth out of range; expected 0..", MinMaxOctree::kMaxDepth,
                                     " (0 = automatic), got ", depth);
}

}  // namespace

// ---------------------------------------------------------------------------------------------

MinMaxOctree::MinMaxOctree(const Aabb& box, int depth, std::vector<float> leaf_lo, std::vector<float> leaf_hi) {
    check_depth("MinMaxOctree", depth);
    const std::size_t n = std::size_t(1) << depth, cells = n * n * n;
    if (leaf_lo.size() != cells || leaf_hi.size() != cells)
        throw_error<ShapeError>("MinMaxOctree: leaf bounds have ", leaf_lo.size(), " and ", leaf_hi.size(),
                                " values; expected (2^depth)^3 = ", cells, " each");
    for (int a = 0; a < 3; ++a)
        if (!(box.hi[a] > box.lo[a]))
            throw_error<GeometryError>("MinMaxOctree: box axis ", a, " is [", box.lo[a], ", ", box.hi[a],
                                       "]; expected lo < hi");
    m_box = box;
    m_depth = depth;
    for (int l = 0; l <= kMaxDepth; ++l)
        for (int a = 0; a < 3; ++a) m_cell[l][a] = (box.hi[a] - box.lo[a]) * std::ldexp(1.0, -l);
    m_nodes.resize(depth + 1);
    auto& leaves = m_nodes[depth];
    leaves.resize(cells);
    for (std::size_t z = 0; z < n; ++z)
        for (std::size_t y = 0; y < n; ++y)
            for (std::size_t x = 0; x < n; ++x) {
                const std::size_t q = (z * n + y) * n + x;
                leaves[morton(x, y, z)] = Node{leaf_lo[q], leaf_hi[q]};
            }
    propagate();
}

void MinMaxOctree::propagate() {
    for (int level = m_depth - 1; level >= 0; --level) {
        const std::size_t count = std::size_t(1) << (3 * level);
        const auto& child = m_nodes[level + 1];
        auto& parent = m_nodes[level];
        parent.resize(count);
        for (std::size_t p = 0; p < count; ++p) {
            Node nd{kInf, -kInf};
            for (std::size_t c = 0; c < 8; ++c) {
                nd.lo = std::min(nd.lo, child[8 * p + c].lo);
                nd.hi = std::max(nd.hi, child[8 * p + c].hi);
            }
            parent[p] = nd;
        }
    }
    for (int l = 0; l <= m_depth; ++l) m_level_ptr[l] = m_nodes[l].data();
}

MinMaxOctree::Bytes MinMaxOctree::estimate_bytes(int depth, std::size_t stages) {
    check_depth("MinMaxOctree.estimate_bytes", depth);
    const double n3 = std::ldexp(1.0, 3 * depth);
    const double codes = 2.0 * double(stages) * double(stage_plane_size(std::size_t(1) << depth));
    return {double(sizeof(Node)) * (8.0 * n3 - 1.0) / 7.0 + codes * sizeof(std::int16_t), 2.0 * n3 * sizeof(float)};
}

std::size_t MinMaxOctree::node_count() const {
    std::size_t s = 0;
    for (const auto& l : m_nodes) s += l.size();
    return s;
}

void MinMaxOctree::level_bounds(int level, std::vector<float>& lo, std::vector<float>& hi) const {
    if (level < 0 || level > m_depth)
        throw_error<InvalidArgument>("MinMaxOctree.level_bounds: level out of range; expected 0..", m_depth,
                                     ", got ", level);
    const std::size_t n = std::size_t(1) << level;
    lo.resize(n * n * n);
    hi.resize(n * n * n);
    for (std::size_t z = 0; z < n; ++z)
        for (std::size_t y = 0; y < n; ++y)
            for (std::size_t x = 0; x < n; ++x) {
                const Node& nd = m_nodes[level][morton(x, y, z)];
                lo[(z * n + y) * n + x] = nd.lo;
                hi[(z * n + y) * n + x] = nd.hi;
            }
}

Aabb MinMaxOctree::cell_box(int level, std::size_t ix, std::size_t iy, std::size_t iz) const {
    const double n = double(std::size_t(1) << level);
    const std::size_t idx[3] = {ix, iy, iz};
    Aabb b;
    for (int a = 0; a < 3; ++a) {
        const double h = (m_box.hi[a] - m_box.lo[a]) / n;
        b.lo[a] = m_box.lo[a] + double(idx[a]) * h;
        b.hi[a] = idx[a] + 1 == std::size_t(n) ? m_box.hi[a] : m_box.lo[a] + double(idx[a] + 1) * h;
    }
    return b;
}

bool MinMaxOctree::supports(const Field& field) { return field.has_range_bounds(); }

int MinMaxOctree::automatic_depth(const Field& field, double leaf_texels) {
    const double texel = field.sampling_pitch_mm();
    if (!(texel > 0) || !std::isfinite(texel)) return 5;
    if (!(leaf_texels > 0)) leaf_texels = field.octree_leaf_texels();
    // Leaves about leaf_texels wide along the longest axis; but the octree is complete (2^d leaves
    // along every axis), so along a thin axis (a one-row set is a slab one detector row thick) the
    // leaves would be far thinner than the data's texels, and their number has no relation to the
    // detail the field holds. So the depth is also limited by the box's extent in texel-sized cells:
    // at most 8 leaves per cell (one level finer than a cube of such cells), which leaves near-cubic
    // boxes as they were and a one-row set of 128 columns at depth 5 (37 k nodes, not 2.4 M).
    const auto s = field.bounds().size();
    const double extent = std::max({s[0], s[1], s[2]});
    const double cells = extent / (leaf_texels * texel);
    const int d_extent = int(std::ceil(std::log2(std::max(cells, 2.0)) - 1e-9));
    double log2_cells = 0.0;
    for (int a = 0; a < 3; ++a) log2_cells += std::log2(std::max(1.0, s[a] / (leaf_texels * texel)));
    const int d_cells = 1 + int(std::floor(log2_cells / 3.0 + 1e-9));
    return std::clamp(std::min(d_extent, d_cells), 1, 7);
}

MinMaxOctree::FieldSignature MinMaxOctree::signature(const Field& field) {
    FieldSignature sig;
    sig.name = field.name();
    sig.bounds = field.bounds();
    float p[24];
    for (int k = 0; k < 8; ++k)
        for (int a = 0; a < 3; ++a)
            p[3 * k + a] = static_cast<float>(sig.bounds.lo[a] + (((k >> a) & 1) ? 0.7 : 0.3) *
                                                                     (sig.bounds.hi[a] - sig.bounds.lo[a]));
    field.values(p, 8, sig.probes.data());
    return sig;
}

bool MinMaxOctree::FieldSignature::operator==(const FieldSignature& o) const {
    // Bitwise for the probes: NaN (outside the domain) equals NaN.
    return name == o.name && bounds.lo == o.bounds.lo && bounds.hi == o.bounds.hi &&
           std::memcmp(probes.data(), o.probes.data(), sizeof(float) * probes.size()) == 0;
}

bool MinMaxOctree::built_for(const Field& field) const {
    return m_signature.name.empty() || m_signature == signature(field);
}

MinMaxOctree MinMaxOctree::build(const Field& field, int depth, const ProgressCallback& progress, bool view_stages) {
    const auto t_start = std::chrono::steady_clock::now();
    check_depth("MinMaxOctree.build", depth);
    if (!supports(field))
        throw_error<InvalidArgument>("MinMaxOctree.build: field '", field.name(),
                                     "' has no min-max bounds; expected a field with has_range_bounds() "
                                     "(ProjectionField, GridField; analytic fields render without culling)");
    if (depth == 0) depth = automatic_depth(field);
    const std::size_t n = std::size_t(1) << depth, cells = n * n * n;
    std::vector<std::size_t> ends = view_stages ? field.view_stages() : std::vector<std::size_t>{};
    const Bytes bytes = estimate_bytes(depth, ends.size());
    check_allocation("MinMaxOctree.build", {{"leaf bounds", bytes.leaf_bounds}, {"nodes", bytes.held}});
    const Aabb box = field.bounds();
    std::vector<float> lo(cells), hi(cells);
    std::vector<std::int16_t> rest;
    float rest_scale = 1.0f;
    if (ends.empty()) {
        field.range_over_cells(CellLattice::over(box, n), lo.data(), hi.data(), progress);
    } else {
        rest.resize(2 * ends.size() * stage_plane_size(n));
        field.range_over_cells_staged(CellLattice::over(box, n), lo.data(), hi.data(), rest.data(), &rest_scale,
                                      progress);
    }
    MinMaxOctree t(box, depth, std::move(lo), std::move(hi));
    t.m_stage_ends = std::move(ends);
    t.m_rest = std::move(rest);
    t.m_rest_scale = rest_scale;
    t.m_build_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
    t.m_signature = signature(field);
    if (progress) progress(1.0);
    return t;
}

MinMaxOctree MinMaxOctree::tightened(const Field& field, const ProgressCallback& progress) const {
    const auto t_start = std::chrono::steady_clock::now();
    if (!built_for(field) || m_signature.name.empty())
        throw_error<InvalidArgument>("MinMaxOctree.tightened: the octree was built for field '", m_signature.name,
                                     "', not for '", field.name(), "'; expected the field it bounds");
    const std::size_t n = std::size_t(1) << m_depth;
    // The new tree beside this one, as a build holds it (the old one is freed by its owner after).
    const Bytes bytes = estimate_bytes(m_depth, m_stage_ends.size());
    check_allocation("MinMaxOctree.tightened", {{"leaf bounds", bytes.leaf_bounds}, {"nodes", bytes.held}});
    std::vector<float> lo, hi;
    level_bounds(m_depth, lo, hi);
    const bool narrowed = field.tighten_cells(CellLattice::over(m_box, n), lo.data(), hi.data(), progress);
    MinMaxOctree t(m_box, m_depth, std::move(lo), std::move(hi));
    t.m_signature = m_signature;
    t.m_stage_ends = m_stage_ends;  // still conservative: tightening narrows the leaves' own bounds only
    t.m_rest = m_rest;
    t.m_rest_scale = m_rest_scale;
    t.m_tight = true;
    t.m_narrowed = narrowed;
    t.m_build_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
    return t;
}

// ---------------------------------------------------------------------------------------------
// Ray walk. For a node with ray interval [t0, t1] and centre planes c, the ray crosses the plane
// of axis a at tm_a = (c_a - o_a) / d_a. The child containing the ray at t0 has bit a set iff the
// ray is on the upper side there: for d_a > 0 iff t0 >= tm_a, for d_a < 0 iff t0 < tm_a, for
// d_a = 0 iff o_a >= c_a. Each crossing tm_a in (t0, t1), taken in order, flips bit a; the child
// intervals so partition [t0, t1] exactly (at most 4 children).

bool OctreeRayWalker::start(const MinMaxOctree& tree, const std::array<double, 3>& o,
                            const std::array<double, 3>& d, double t_min, double t_max) {
    m_depth = tree.depth();
    m_levels = tree.level_pointers();
    m_cell = tree.cell_sizes();
    m_o = o;
    m_d = d;
    m_top = 0;
    const Aabb& b = tree.box();
    for (int a = 0; a < 3; ++a) {
        m_inv[a] = d[a] != 0.0 ? 1.0 / d[a] : 0.0;
        m_origin[a] = b.lo[a];
    }
    double t0 = t_min, t1 = t_max;
    if (!clip_ray_to_box(b, o, d, t0, t1)) return false;
    m_t_enter = t0;
    m_t_exit = t1;
    m_stack[m_top++] = Entry{t0, t1, 0, 0, 0, 0, 0};
    return true;
}

void OctreeRayWalker::push_children(const Entry& parent) {
    // A copy first: `parent` is the slot just popped, which the children below overwrite.
    const Entry e = parent;
    // The children's bounds are one cache line (Morton order): ask for it now, the first child is
    // popped right after this.
    const MinMaxOctree::Node* kids_nodes = m_levels[e.level + 1] + 8 * std::size_t(e.code);
    __builtin_prefetch(kids_nodes);
    __builtin_prefetch(kids_nodes + 7);
    // The node's size comes from the tree's per-level table (extent * 2^-level, as exact as the
    // ldexp it replaces): the same centre planes, crossings and intervals bit for bit.
    const std::array<double, 3>& h = m_cell[e.level];
    const std::uint32_t idx[3] = {e.ix, e.iy, e.iz};
    double tm[3];
    int bits[3];
    for (int a = 0; a < 3; ++a) {
        const double c = m_origin[a] + (double(idx[a]) + 0.5) * h[a];
        if (m_d[a] == 0.0) {
            tm[a] = std::numeric_limits<double>::infinity();
            bits[a] = m_o[a] >= c ? 1 : 0;
        } else {
            tm[a] = (c - m_o[a]) * m_inv[a];
            bits[a] = m_d[a] > 0 ? (e.t0 >= tm[a] ? 1 : 0) : (e.t0 < tm[a] ? 1 : 0);
        }
    }
    // Crossings inside (t0, t1) as (t, axis) pairs, the others at +inf, sorted by t with the three
    // adjacent compare-exchanges of an insertion sort of 3 (stable: equal t keep axis order, as the
    // insertion sort over the inside crossings alone did), all in registers: the index arrays it
    // replaces were stored and reloaded per step (perf: the loads after them stalled). (Tried
    // before: a branch-free network writing all four children, the missing ones to a scratch
    // slot: 21 % more instructions, no faster.)
    constexpr double kInf = std::numeric_limits<double>::infinity();
    double c0 = tm[0] > e.t0 && tm[0] < e.t1 ? tm[0] : kInf, c1 = tm[1] > e.t0 && tm[1] < e.t1 ? tm[1] : kInf,
           c2 = tm[2] > e.t0 && tm[2] < e.t1 ? tm[2] : kInf;
    const int nc = int(c0 < kInf) + int(c1 < kInf) + int(c2 < kInf);
    int a0 = 0, a1 = 1, a2 = 2;
    auto exchange = [](double& x, int& ax, double& y, int& ay) {
        if (y < x) {
            std::swap(x, y);
            std::swap(ax, ay);
        }
    };
    exchange(c0, a0, c1, a1);
    exchange(c1, a1, c2, a2);
    exchange(c0, a0, c1, a1);
    // Child s spans [crossing s - 1, crossing s] (t0, t1 at the ends), its octant `m` (bit a: the
    // upper half along axis a), flipped at each crossing; pushed in reverse, so child 0 is popped
    // first.
    unsigned m = unsigned(bits[0]) | unsigned(bits[1]) << 1 | unsigned(bits[2]) << 2;
    Entry* top = m_stack + m_top + nc;
    double ts = e.t0;
    for (int s = 0; s <= nc; ++s) {
        const double te = s < nc ? (s == 0 ? c0 : s == 1 ? c1 : c2) : e.t1;
        top[-s] = Entry{ts, te, 2 * e.ix + (m & 1u), 2 * e.iy + ((m >> 1) & 1u), 2 * e.iz + ((m >> 2) & 1u),
                        8 * e.code + m, e.level + 1};
        if (s < nc) m ^= 1u << (s == 0 ? a0 : s == 1 ? a1 : a2);
        ts = te;
    }
    m_top += nc + 1;
}

}  // namespace d2vr
