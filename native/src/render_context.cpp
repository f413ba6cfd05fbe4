// SPDX-License-Identifier: GPL-3.0-or-later
// RenderContext: the octree decision (whether, which depth, build or reuse) and the gradient
// preparation of one field, for every render of it (see render_context.hpp).
#include <d2vr/error.hpp>
#include <d2vr/render_context.hpp>
#include <d2vr/renderer.hpp>

#include "pixel_lattice.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>

namespace d2vr {

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// Leaves finer than the field's texels (automatic_depth + 1: half a detector pixel for D2VR)
// still bound tighter (render_bench's scene, frames at depth 8 against 7, README "Deeper
// octrees": iso 0.67-0.74x, DVR 0.78-0.89x, MIP 0.77-0.83x; samples 0.47x, 0.70x, 0.58x), but
// cost 8x the leaves to build (1.7 s) and hold (150 MB): only for renders that reuse the field
// (the budget rule then builds it once the renders so far took about as long) ...
int ceiling_depth(int automatic, std::size_t reusing) {
    return reusing == 0 ? automatic : std::min(automatic + 1, MinMaxOctree::kMaxDepth);
}
// ... and only where its build takes at most a quarter of the memory budget (read from /proc and
// the cgroup, so asked only for a depth past the automatic one) ...
bool fits_memory(int depth) { return MinMaxOctree::estimate_bytes(depth).build_peak() <= 0.25 * memory_budget().bytes; }
// ... and without view-stage codes (the sign tests, view_stages.hpp): finer leaves already bound
// tightly, so on render_bench's scene the codes would add 192 MiB at depth 8 (to 146 MiB of
// nodes) for 0.95-0.97x iso frames, against 0.84-0.90x for 24 MiB at the automatic depth 7.
bool with_view_stages(int depth, int automatic) { return depth <= automatic; }

std::string describe(const MinMaxOctree& tree) {
    return "depth " + std::to_string(tree.depth()) + ", " + std::to_string(tree.node_count()) + " nodes";
}

}  // namespace

RenderContext::RenderContext(const Field& field) : m_field(&field) {}

RenderContext::RenderContext(std::shared_ptr<const Field> field) : m_keep(std::move(field)), m_field(m_keep.get()) {
    if (!m_field) throw_error<InvalidArgument>("RenderContext: field is null; expected a field");
}

int RenderContext::octree_depth(const Camera& camera, const RenderSettings& settings) const {
    if (settings.octree_depth > 0) return settings.octree_depth;
    // A leaf costs a K-view range query (~0.8 ns per view measured), a sample K gathers (~2.3 ns
    // per view): keeping the leaves below 32 per ray bounds the build by ~10 samples per pixel,
    // a small part of any frame (Marschner-Lobb 256^2: depth 7 builds in 0.2 s, the frame without
    // the octree takes 0.76 s, with it 0.21 s).
    // Fields whose leaves cost more to bound (cone beam) scale the leaf count down alike.
    // The rays the render casts: a pixel-stride image that refines nothing casts one per lattice
    // point (a coarse first image then gets the shallow tree it can pay for; the full frames
    // after it build their own); one that refines may cast any share, so it is sized as a full one.
    double rays = double(camera.resolution_x) * double(camera.resolution_y);
    if (settings.pixel_stride > 1 && settings.refine_threshold < 0) {
        const std::size_t s = std::size_t(settings.pixel_stride);
        rays = double(detail::PixelLattice::points_along(camera.resolution_x, s)) *
               double(detail::PixelLattice::points_along(camera.resolution_y, s));
    }
    const double leaf_cost = std::max(m_field->octree_leaf_cost(), 1e-3);
    const std::size_t reusing = m_reusing_renders.load();
    const double budget = 32.0 * rays * double(1 + reusing);
    const auto pick = [&](int finest) {
        int depth = finest;
        while (depth > 1 && std::ldexp(1.0, 3 * depth) * leaf_cost > budget) --depth;
        std::lock_guard<std::mutex> lock(m_mutex);
        for (const auto& e : m_octrees)
            if (e.first > depth && e.first <= finest) depth = e.first;  // already paid for
        return depth;
    };
    // Under the ceiling finest_depth gives, the memory check last: a pick at most automatic is
    // the same under either ceiling, so the budget is read only for a pick past it.
    const int automatic = MinMaxOctree::automatic_depth(*m_field);
    const int depth = pick(ceiling_depth(automatic, reusing));
    return depth > automatic && !fits_memory(depth) ? pick(automatic) : depth;
}

int RenderContext::finest_depth(std::size_t reusing) const {
    const int automatic = MinMaxOctree::automatic_depth(*m_field);
    const int ceiling = ceiling_depth(automatic, reusing);
    return ceiling > automatic && !fits_memory(ceiling) ? automatic : ceiling;
}

std::shared_ptr<const MinMaxOctree> RenderContext::octree(int depth, bool* built, const ProgressCallback& progress) {
    if (depth == 0) depth = MinMaxOctree::automatic_depth(*m_field);
    if (built) *built = false;
    // Held during the build: a second render asking for the same depth waits for it instead of
    // building it again (a build is parallel itself, so little is lost for other depths).
    std::lock_guard<std::mutex> lock(m_mutex);
    auto it = m_octrees.find(depth);
    if (it != m_octrees.end()) return it->second;
    const bool stages = with_view_stages(depth, MinMaxOctree::automatic_depth(*m_field));
    auto tree = std::make_shared<const MinMaxOctree>(MinMaxOctree::build(*m_field, depth, progress, stages));
    m_octrees.emplace(depth, tree);
    if (built) *built = true;
    return tree;
}

std::shared_ptr<const MinMaxOctree> RenderContext::tightened(int depth, const ProgressCallback& progress) {
    std::lock_guard<std::mutex> lock(m_mutex);  // held during the tightening, as during a build
    auto it = m_octrees.find(depth);
    if (it == m_octrees.end())
        throw_error<InvalidArgument>("RenderContext.tightened: no octree of depth ", depth, " is held");
    if (!it->second->tight()) it->second = std::make_shared<const MinMaxOctree>(it->second->tightened(*m_field, progress));
    return it->second;
}

RenderContext::OctreeUse RenderContext::octree_for(const Camera& camera, const RenderSettings& settings,
                                                   const std::atomic<bool>* cancel) {
    OctreeUse use;
    use.stage.name = "octree build";
    use.skip_reason = culling_skip_reason(*m_field, settings);
    if (!use.skip_reason.empty()) {
        use.stage.skipped = true;
        use.stage.note = use.skip_reason;
        return use;
    }
    // The build stays cancellable by the flag; `progress` is kept for the tiles (one call per tile
    // is its contract), so a callback cancels from the first tile on.
    const ProgressCallback poll = [cancel](double) { return !(cancel && cancel->load()); };
    const auto t = Clock::now();
    bool built = false;
    const int depth = octree_depth(camera, settings);
    use.tree = octree(depth, &built, poll);
    const std::size_t reusing = built ? m_reusing_renders.load() : ++m_reusing_renders;
    // Trees finer than the automatic depth are not tightened: that costs ~4 of their (8x dearer)
    // builds, and the finer leaves already bound about as tightly (render_bench: iso 0.154 s at
    // depth 8 against 0.187 s at depth 7 tightened; DVR, MIP within 4 %).
    const bool tighten = !built && !use.tree->tight() && reusing >= kTightenAfter &&
                         use.tree->depth() <= MinMaxOctree::automatic_depth(*m_field);
    if (tighten) use.tree = tightened(use.tree->depth(), poll);
    use.stage.seconds = built || tighten ? seconds_since(t) : 0.0;
    use.stage.skipped = !built && !tighten;
    use.stage.note = (built     ? "built "
                      : tighten ? (use.tree->narrowed() ? "tightened (first-order leaf bounds) after "
                                                          : "not tightened (the field has no tighter bounds) after ") +
                                      std::to_string(reusing) + " renders reused it, "
                                : "cached from an earlier render, ") +
                     describe(*use.tree);
    return use;
}

StageStats RenderContext::prepare_gradients() {
    const auto t = Clock::now();
    const GradientPreparation prep = m_field->prepare_gradients();
    return {"derivative projections", prep.skipped ? 0.0 : seconds_since(t), prep.skipped, prep.note};
}

std::size_t RenderContext::memory_bytes() const {
    std::lock_guard<std::mutex> lock(m_mutex);
    std::size_t bytes = 0;
    for (const auto& [depth, tree] : m_octrees) bytes += tree->memory_bytes();
    return bytes;
}

std::vector<int> RenderContext::octree_depths() const {
    std::lock_guard<std::mutex> lock(m_mutex);
    std::vector<int> d;
    for (const auto& e : m_octrees) d.push_back(e.first);
    return d;
}

void RenderContext::clear() {
    std::lock_guard<std::mutex> lock(m_mutex);
    m_octrees.clear();
    m_reusing_renders = 0;  // what they paid for is gone
}

}  // namespace d2vr
