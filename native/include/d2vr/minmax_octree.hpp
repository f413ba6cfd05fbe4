// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Min-max octree (the seed's §3.3): a complete octree over a field's bounding box whose every node
// holds a conservative [lo, hi] of the field over the node's closed box. Leaves come from the field
// itself (Field::range_over_cells: D2VR footprint sums over views, Eq. 4-5, in
// projection_field_bounds.cpp; the grid's voxel hull in grid_field_bounds.cpp; any other field
// that overrides range_over); inner nodes propagate the children's bounds upwards (tighter than
// recomputing). The octree knows no field type.
// Empty nodes (no point of the node inside the field's domain) have lo = +inf, hi = -inf.
// Level 0 is the root; level `depth` holds (2^depth)^3 leaves. Nodes are stored per level in
// Morton order with lo and hi side by side, so a node's 8 children are one 64-byte cache line
// (child c of node p is node 8 p + c, c = x | y << 1 | z << 2): ray walks touch few lines.
#include <d2vr/field.hpp>
#include <d2vr/progress.hpp>

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace d2vr {

/// A conservative min-max octree over a field.
class MinMaxOctree {
public:
    /// Largest supported depth (2^10 leaves per axis would already need 8 GB).
    static constexpr int kMaxDepth = 9;

    /// From leaf bounds given by the caller (n^3 each, n = 2^depth, [z][y][x]); inner nodes are
    /// propagated. For tests and for fields this file does not know.
    MinMaxOctree(const Aabb& box, int depth, std::vector<float> leaf_lo, std::vector<float> leaf_hi);

    /// Whether `build` can bound this field: field.has_range_bounds().
    static bool supports(const Field& field);
    /// Builds the octree of a field that bounds its range; depth 0 picks automatic_depth(field).
    /// Its leaves carry the field's view-stage bounds (view_stages.hpp) unless `view_stages` is
    /// false (4 bytes a leaf and stage fewer; isosurfaces and DVR then look every view up). Throws
    /// InvalidArgument for other fields (e.g. analytic ones).
    static MinMaxOctree build(const Field& field, int depth = 0, const ProgressCallback& progress = {},
                              bool view_stages = true);
    /// This octree with `field`'s tighter leaf bounds (Field::tighten_cells, the inner nodes
    /// propagated again; the same leaves where the field has no tighter model). tight() is set
    /// either way, so an owner asks once. InvalidArgument if it was not built for `field`.
    MinMaxOctree tightened(const Field& field, const ProgressCallback& progress = {}) const;
    /// Whether this octree is the result of tightened().
    bool tight() const { return m_tight; }
    /// Whether tightened() narrowed its leaves (false: the field has no tighter model, so the
    /// leaves are the built ones).
    bool narrowed() const { return m_narrowed; }
    /// The depth `build` picks for a field: leaves about `leaf_texels` texels of
    /// field.sampling_pitch_mm() wide (0: field.octree_leaf_texels(), 1 detector pixel for D2VR,
    /// 4 voxels for grids), between 1 and 7; 5 for fields with no pitch.
    static int automatic_depth(const Field& field, double leaf_texels = 0.0);

    /// What identifies the field an octree bounds: its name, bounds and its values at 8 fixed
    /// points of its box. Fields with equal signatures hold the same data in any practical sense
    /// (an octree is reusable between them); another field's octree is refused by render().
    struct FieldSignature {
        std::string name;
        Aabb bounds;
        std::array<float, 8> probes{};
        bool operator==(const FieldSignature& o) const;
    };
    static FieldSignature signature(const Field& field);
    /// Whether this octree was built for `field` (true for octrees made from given leaves, which
    /// make no claim). The octree bounds field values only, so any transfer function may use it.
    bool built_for(const Field& field) const;
    /// The name of the field it was built for ("" when made from given leaves).
    const std::string& field_name() const { return m_signature.name; }

    /// One node's bounds.
    struct Node {
        float lo, hi;
    };

    int depth() const { return m_depth; }
    const Aabb& box() const { return m_box; }
    /// Nodes per axis at a level: 2^level.
    std::size_t cells_per_axis(int level) const { return std::size_t(1) << level; }
    /// Bounds of node (ix, iy, iz) at `level`.
    float lo(int level, std::size_t ix, std::size_t iy, std::size_t iz) const {
        return m_nodes[level][morton(ix, iy, iz)].lo;
    }
    float hi(int level, std::size_t ix, std::size_t iy, std::size_t iz) const {
        return m_nodes[level][morton(ix, iy, iz)].hi;
    }
    /// The nodes of a level in Morton order (see the header comment).
    const Node* level_nodes(int level) const { return m_nodes[level].data(); }
    /// The bounds of a level in [z][y][x] order (copies).
    void level_bounds(int level, std::vector<float>& lo, std::vector<float>& hi) const;
    /// The world box of node (ix, iy, iz) at `level`.
    Aabb cell_box(int level, std::size_t ix, std::size_t iy, std::size_t iz) const;
    /// Seconds spent building (0 when built from leaves).
    double build_seconds() const { return m_build_seconds; }
    /// Total nodes over all levels.
    std::size_t node_count() const;
    /// Bytes held: the nodes and the leaves' view-stage codes.
    std::size_t memory_bytes() const {
        return sizeof(Node) * node_count() + sizeof(std::int16_t) * m_rest.size();
    }
    /// The memory model of an octree of `depth` (docs/memory_model.md): `held` = 8 bytes (lo, hi)
    /// per node, (8^(depth+1) - 1) / 7 nodes, plus 4 bytes per leaf and view stage (`stages`, the
    /// field's view_stages().size(); leaves rounded up to whole 32-layer bricks); `leaf_bounds` = the 2 n^3 floats (n = 2^depth) the field's
    /// range_over_cells fills before the nodes are made (transient); build's check is their sum.
    /// InvalidArgument outside 0..kMaxDepth.
    struct Bytes {
        double held = 0, leaf_bounds = 0;
        double build_peak() const { return held + leaf_bounds; }
    };
    static Bytes estimate_bytes(int depth, std::size_t stages = 0);

    /// The node arrays of every level (level_nodes(l) for l = 0 .. depth), for the ray walk.
    const Node* const* level_pointers() const { return m_level_ptr.data(); }
    /// A node's extent along each axis at every level: extent * 2^-level, [level][axis] (exact).
    const std::array<double, 3>* cell_sizes() const { return m_cell.data(); }

    /// View stages (Field::view_stages) the leaves carry rest bounds for: the field's own at
    /// build, none for trees made from given leaves or fields without them.
    const std::vector<std::size_t>& stage_ends() const { return m_stage_ends; }
    /// Leaf (ix, iy, iz)'s rest bounds (view_stages.hpp), decoded into out[2 j] (lower) and
    /// out[2 j + 1] (upper) for each stage j; nothing where there are no stages.
    void leaf_rest(std::size_t ix, std::size_t iy, std::size_t iz, float* out) const {
        const std::size_t T = m_stage_ends.size(), n = cells_per_axis(m_depth), plane = stage_plane_size(n);
        const std::int16_t* q = m_rest.data() + 2 * stage_code_index(n, ix, iy, iz);
        for (std::size_t j = 0; j < T; ++j, q += 2 * plane) {
            out[2 * j] = StageRestCode::decode(q[0], m_rest_scale);
            out[2 * j + 1] = StageRestCode::decode(q[1], m_rest_scale);
        }
    }

    /// Morton index of (ix, iy, iz): bits interleaved x0 y0 z0 x1 y1 z1 ...
    static std::size_t morton(std::size_t ix, std::size_t iy, std::size_t iz) {
        std::size_t m = 0;
        for (int b = 0; b < kMaxDepth; ++b)
            m |= (((ix >> b) & 1u) << (3 * b)) | (((iy >> b) & 1u) << (3 * b + 1)) | (((iz >> b) & 1u) << (3 * b + 2));
        return m;
    }

private:
    MinMaxOctree() = default;
    void propagate();

    Aabb m_box;
    int m_depth = 0;
    std::vector<std::vector<Node>> m_nodes;  // per level, Morton order
    std::array<const Node*, kMaxDepth + 1> m_level_ptr{};     // m_nodes[l].data()
    std::array<std::array<double, 3>, kMaxDepth + 1> m_cell{};  // per level, per axis
    double m_build_seconds = 0.0;
    FieldSignature m_signature;  // empty name: made from given leaves
    std::vector<std::size_t> m_stage_ends;  // view stages of m_rest (empty: none)
    std::vector<std::int16_t> m_rest;       // per stage, per leaf (stage_code_index): (lo, hi) codes
    float m_rest_scale = 1.0f;              // of every code
    bool m_tight = false, m_narrowed = false;
};

/// Front-to-back walk of a ray through an octree: yields either a node the caller culls (whole
/// subtree skipped) or a visible leaf, each with its ray interval [t0, t1]. The intervals of the
/// yielded nodes partition the ray's interval inside the octree box exactly, in order.
class OctreeRayWalker {
public:
    struct Node {
        double t0 = 0, t1 = 0;
        float lo = 0, hi = 0;
        int level = 0;
        bool culled = false;
    };

    OctreeRayWalker() {}  // user-provided: the stack is not zeroed (rays set up thousands a frame)
    /// Starts a walk of o + t d over [t_min, t_max] ∩ the octree box; false if they do not meet.
    bool start(const MinMaxOctree& tree, const std::array<double, 3>& o, const std::array<double, 3>& d,
               double t_min, double t_max);
    /// The next node; `cull(lo, hi)` says whether a node with those bounds may be skipped, and
    /// `whole(lo, hi)` (optional) that no descendant of such a node could be culled, so the walk
    /// yields it as a visible node without descending. Returns false when the ray has left the
    /// box. `visited` counts the nodes examined.
    template <class Cull>
    bool next(Cull&& cull, Node& out, std::uint64_t& visited) {
        return next(cull, [](float, float) { return false; }, out, visited);
    }
    template <class Cull, class Whole>
    bool next(Cull&& cull, Whole&& whole, Node& out, std::uint64_t& visited);
    /// The ray interval inside the box (valid after a successful start).
    double t_enter() const { return m_t_enter; }
    double t_exit() const { return m_t_exit; }

private:
    struct Entry {
        double t0, t1;
        std::uint32_t ix, iy, iz;
        std::uint32_t code;  // Morton index at its level
        int level;
    };
    static constexpr int kStack = 4 * MinMaxOctree::kMaxDepth + 4;  // a line meets <= 4 octants
    void push_children(const Entry& e);

    const MinMaxOctree::Node* const* m_levels = nullptr;   // node arrays per level (the tree's)
    const std::array<double, 3>* m_cell = nullptr;         // node sizes per level (the tree's)
    int m_depth = 0;
    std::array<double, 3> m_o{}, m_d{}, m_inv{};
    std::array<double, 3> m_origin{};
    double m_t_enter = 0, m_t_exit = 0;
    Entry m_stack[kStack];
    int m_top = 0;
};

template <class Cull, class Whole>
bool OctreeRayWalker::next(Cull&& cull, Whole&& whole, Node& out, std::uint64_t& visited) {
    while (m_top > 0) {
        // By reference, field by field: a whole-Entry copy loads 16-byte halves that span the
        // separate stores push_children just made, which the CPU cannot forward from (a stall).
        const Entry& e = m_stack[--m_top];
        ++visited;
        const MinMaxOctree::Node nd = m_levels[e.level][e.code];
        const float lo = nd.lo, hi = nd.hi;
        const bool culled = cull(lo, hi);
        if (culled || e.level == m_depth || whole(lo, hi)) {
            out = Node{e.t0, e.t1, lo, hi, e.level, culled};
            return true;
        }
        push_children(e);
    }
    return false;
}

}  // namespace d2vr
