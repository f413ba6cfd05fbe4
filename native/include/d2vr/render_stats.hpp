// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// What a render did, per stage, and what it left out because the scene did not need it. Counts are
// exact (summed over tiles); projection look-ups are value samples times the field's
// lookups_per_value(), or what a sign test made (gradient look-ups are counted as gradient
// evaluations, not texels).
#include <cstdint>
#include <string>
#include <vector>

namespace d2vr {

/// One stage of a render: "derivative projections", "octree build", "render".
struct StageStats {
    std::string name;
    double seconds = 0.0;
    bool skipped = false;
    std::string note;  ///< why it was skipped, or what it made ("depth 5, 37449 nodes")
};

/// Counters and timings of one render call.
struct RenderStats {
    std::vector<StageStats> stages;
    std::vector<std::string> skipped;  ///< e.g. "gradients: not needed (mip)", "octree: disabled"

    double total_seconds = 0.0;
    std::uint64_t rays = 0;                  ///< pixels whose ray was cast
    std::uint64_t pixels_interpolated = 0;   ///< pixel_stride > 1: pixels interpolated, not cast
    std::uint64_t blocks = 0;                ///< pixel_stride > 1: lattice blocks
    std::uint64_t blocks_refined = 0;        ///< of which cast in full (corners differed)
    std::uint64_t pixels_recast = 0;         ///< MIP with an octree: rays cast again (seed not beaten)
    std::uint64_t rays_in_domain = 0;        ///< rays that met the field's domain
    std::uint64_t samples = 0;               ///< value evaluations (marching + refinement)
    std::uint64_t refinement_samples = 0;    ///< of which iso refinement
    std::uint64_t gradient_evaluations = 0;  ///< gradient evaluations (shading only)
    double projection_lookups = 0.0;         ///< look-ups made: samples * field.lookups_per_value(), less what sign tests saved
    std::uint64_t sign_test_samples = 0;     ///< iso, point DVR: samples evaluated with view-stage sign tests (Field::values_sided)
    std::uint64_t bracket_resolves = 0;      ///< iso: crossing ends a sign test had decided, evaluated again
    std::uint64_t cells_visited = 0;         ///< octree nodes examined by the ray walks
    std::uint64_t cells_culled = 0;          ///< octree nodes skipped whole
    std::uint64_t leaves_sampled = 0;        ///< visible leaves the rays sampled
    std::uint64_t samples_skipped = 0;       ///< samples on the step grid skipped by culling
    std::uint64_t boundary_samples = 0;      ///< iso: first/last samples of culled runs (evaluated)
    std::uint64_t early_terminations = 0;    ///< DVR rays stopped at the opacity threshold
    std::uint64_t iso_hits = 0;              ///< isosurface rays that found a crossing
    std::uint64_t tiles = 0;
    int octree_depth = 0;                    ///< 0 when no octree was used
    double step_mm = 0.0;
    std::string mode, field_name;

    /// The stage with this name, or nullptr.
    const StageStats* stage(const std::string& name) const {
        for (const auto& s : stages)
            if (s.name == name) return &s;
        return nullptr;
    }
};

}  // namespace d2vr
