// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// What renders of one field share: the acceleration structures (min-max octrees, one per depth,
// built on first use) and the gradient preparation (Field::prepare_gradients, timed once), with
// the one octree decision (whether a scene culls, at which depth). render() asks its context and
// reports the stages the context gives, unchanged. A context made per render call caches nothing
// beyond that call; one kept with a field (the Python binding keeps one per Field object) makes
// every later frame reuse the octree. Thread-safe: renders of one field may share its context.
#include <d2vr/field.hpp>
#include <d2vr/minmax_octree.hpp>
#include <d2vr/progress.hpp>
#include <d2vr/render_stats.hpp>

#include <atomic>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace d2vr {

struct Camera;
struct RenderSettings;

/// The per-field render state: octrees by depth and the gradient preparation.
class RenderContext {
public:
    /// A context of `field`, which must outlive it.
    explicit RenderContext(const Field& field);
    /// A context that shares (keeps alive) `field`; InvalidArgument if null.
    explicit RenderContext(std::shared_ptr<const Field> field);
    RenderContext(const RenderContext&) = delete;
    RenderContext& operator=(const RenderContext&) = delete;

    const Field& field() const { return *m_field; }

    /// The octree depth for this scene (the one rule): settings.octree_depth, or the field's
    /// automatic depth limited to 32 leaves per pixel (so building costs ~10 samples a pixel),
    /// scaled by the field's octree_leaf_cost. The budget grows with the culling renders this
    /// context has made that built nothing (n of them: n + 1 times it), so a field whose leaves are dear (cone beam)
    /// starts coarse and deepens as the view is rendered again, the builds staying a fixed share
    /// of the frames; a deeper tree already held is kept. Once renders reuse the context, the
    /// ceiling is one level past the automatic depth (finest_depth). Images do not depend on the
    /// depth (culling is exact).
    int octree_depth(const Camera& camera, const RenderSettings& settings) const;
    /// The deepest tree octree_depth may choose after `reusing` renders reused the context: the
    /// field's automatic depth for a first render, one level finer (leaves half a texel wide)
    /// after that where its build fits a quarter of memory_budget().
    int finest_depth(std::size_t reusing) const;

    /// The octree a render of this scene culls with and its "octree build" stage.
    struct OctreeUse {
        std::shared_ptr<const MinMaxOctree> tree;  ///< null: no culling (`skip_reason` says why)
        StageStats stage;
        std::string skip_reason;
    };
    /// Decides whether the scene culls (culling_skip_reason) and at which depth (octree_depth),
    /// and gives the octree of that depth: built here on first use (stage timed, note "built
    /// depth D, N nodes") or reused (stage skipped, note "cached from an earlier render, ...").
    /// Once kTightenAfter renders have reused a tree of at most the automatic depth (an orbit, an
    /// animation), it is replaced by its MinMaxOctree::tightened() (stage timed, note "tightened
    /// ..."): tighter leaves cost ~4
    /// builds once and cut the later frames' samples by 10-21 % (render_bench's scene), which
    /// repays them within about 6 (MIP) to 18 (iso) frames, so a first image never pays for it.
    /// `cancel` (optional) is polled during a build (Cancelled). Throws InvalidArgument for
    /// culling = on with a field that has no octree.
    OctreeUse octree_for(const Camera& camera, const RenderSettings& settings, const std::atomic<bool>* cancel = nullptr);
    static constexpr std::size_t kTightenAfter = 12;

    /// The octree of `depth` (1..MinMaxOctree::kMaxDepth; 0 = automatic_depth), built on first
    /// use; `built` (optional) says whether this call built it. InvalidArgument for fields
    /// MinMaxOctree::supports refuses.
    std::shared_ptr<const MinMaxOctree> octree(int depth, bool* built = nullptr, const ProgressCallback& progress = {});
    /// The octree of `depth` tightened (MinMaxOctree::tightened), replacing the one held; the
    /// held one if already tight. InvalidArgument if none of that depth is held.
    std::shared_ptr<const MinMaxOctree> tightened(int depth, const ProgressCallback& progress = {});

    /// Makes the field's gradient tables (Field::prepare_gradients: ProjectionField's derivative
    /// projections) and gives the "derivative projections" stage: timed when it made something,
    /// skipped with the field's note when there was nothing to make (already present, or direct).
    StageStats prepare_gradients();

    /// The depths of the octrees held, ascending.
    std::vector<int> octree_depths() const;
    /// Bytes the context holds: its octrees (MinMaxOctree::estimate_bytes(depth).held each); the
    /// gradient tables are the field's (ProjectionField::memory_bytes).
    std::size_t memory_bytes() const;
    /// Drops the octrees held and the render count that grew the budget (the field keeps its
    /// gradient tables).
    void clear();

private:
    std::shared_ptr<const Field> m_keep;  ///< null when the caller guarantees the lifetime
    const Field* m_field;
    mutable std::mutex m_mutex;  ///< guards m_octrees; held during a build (same depth built once)
    std::map<int, std::shared_ptr<const MinMaxOctree>> m_octrees;
    std::atomic<std::size_t> m_reusing_renders{0};  ///< culling renders that built nothing
};

}  // namespace d2vr
