// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// The one interface every scalar field answers: D2VR (ProjectionField), the grid baseline
// (GridField) and the analytic ground truths (phantoms). One renderer, one octree builder and one
// error report serve them all, so every comparison is apples to apples.
// Points are world millimetres, packed xyz (N x 3 floats). Points outside the field's domain give
// NaN (never silent garbage); `clip_ray` tells a renderer where the domain is along a ray.
// A field that can bound its values over a box (`range_over`, `range_over_cells`) gets a min-max
// octree and empty-space culling; the octree knows no field type (as pbrt-v4's majorant grid).
#include <d2vr/progress.hpp>
#include <d2vr/value_classes.hpp>
#include <d2vr/view_stages.hpp>

#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

namespace d2vr {

/// Axis-aligned box in world millimetres.
struct Aabb {
    std::array<double, 3> lo{0, 0, 0};
    std::array<double, 3> hi{0, 0, 0};
    std::array<double, 3> size() const { return {hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]}; }
    bool contains(double x, double y, double z) const {
        return x >= lo[0] && x <= hi[0] && y >= lo[1] && y <= hi[1] && z >= lo[2] && z <= hi[2];
    }
};

/// The n x n x n cells of a box, as the min-max octree's leaves: cell (ix, iy, iz) spans
/// [edge(0, ix), edge(0, ix + 1)] x ... widened by `widen` on every side (a float sample point may
/// sit a few ulps outside the cell it was assigned to).
struct CellLattice {
    Aabb box;
    std::size_t n = 1;
    std::array<double, 3> h{0, 0, 0};      ///< cell size per axis (mm)
    std::array<double, 3> widen{0, 0, 0};  ///< rounding margin per axis (mm)
    /// The lattice of n^3 cells over `box`, widened by 1e-5 of a cell plus 4 float ulps of the box.
    static CellLattice over(const Aabb& box, std::size_t n);
    /// Coordinate of cell edge e along axis a (edge 0 = box.lo[a]), unwidened.
    double edge(int a, std::size_t e) const { return box.lo[a] + double(e) * h[a]; }
    /// The widened box of cell (ix, iy, iz).
    Aabb cell(std::size_t ix, std::size_t iy, std::size_t iz) const;
};

/// What Field::prepare_gradients did, for the render report's "derivative projections" stage.
struct GradientPreparation {
    bool skipped = true;                               ///< nothing to make (no time counted)
    std::string note = "field gives gradients directly";  ///< e.g. "made dQ/du", "already present"
};

/// Scalar field f: R^3 -> R with gradient, sampled in batches.
class Field {
public:
    virtual ~Field() = default;

    /// f at n points (xyz packed), written to out[n]. NaN outside the domain. Thread-safe.
    virtual void values(const float* p_world, std::size_t n, float* out) const = 0;
    /// grad f at n points, written to out[3n] (xyz packed, 1/mm). NaN outside the domain.
    virtual void gradients(const float* p_world, std::size_t n, float* out) const = 0;

    /// f at o + (t0 + k*dt) * d for k < n: the ray-marching fast path (default: build the points).
    virtual void values_along_ray(const std::array<float, 3>& o, const std::array<float, 3>& d,
                                  float t0, float dt, std::size_t n, float* out) const;

    /// The box that holds the field's domain (the reconstruction region).
    virtual Aabb bounds() const = 0;
    /// Clips the ray o + t d to the domain: narrows [t0, t1]; false if it misses.
    virtual bool clip_ray(const std::array<double, 3>& o, const std::array<double, 3>& d,
                          double& t0, double& t1) const;
    /// Projection look-ups (texel fetches) per value sample: K*taps for D2VR, 8 for trilinear.
    virtual double lookups_per_value() const { return 0.0; }
    /// Finest sampling pitch of the data (mm): a detector pixel for D2VR, a voxel for grids,
    /// 0 for analytic fields (no natural step).
    virtual double sampling_pitch_mm() const { return 0.0; }
    /// Human-readable name for reports ("d2vr linear K=64", "grid 64^3 trilinear", ...).
    virtual std::string name() const = 0;

    /// Whether the field bounds its values over boxes (range_over, range_over_cells): then it has
    /// a min-max octree and renders with empty-space culling. Default false (analytic fields).
    virtual bool has_range_bounds() const { return false; }
    /// A conservative [lo, hi] of f over the closed box (mm): every value `values` returns for a
    /// point of the box lies inside. Empty ([+inf, -inf]) when no point of the box is in the
    /// domain. Only called where has_range_bounds(); the default throws InvalidArgument.
    virtual std::array<float, 2> range_over(const Aabb& box) const;
    /// range_over of every (widened) cell of the lattice, into lo[q], hi[q] with q = (iz n + iy) n + ix
    /// (n^3 each): the octree's leaves. Fields override it with a bulk algorithm sharing work
    /// between cells; the default calls range_over per cell on TBB. `progress` gets fractions up to
    /// 0.95 and may cancel (Cancelled is thrown).
    virtual void range_over_cells(const CellLattice& cells, float* lo, float* hi,
                                  const ProgressCallback& progress = {}) const;
    /// Narrows range_over_cells' bounds lo, hi of the same lattice with a costlier model (still
    /// conservative); false, leaving them as they are, where the field has none (the default).
    /// `progress` gets fractions up to 1 and may cancel (Cancelled is thrown; lo, hi are then
    /// partly narrowed, still conservative).
    virtual bool tighten_cells(const CellLattice& cells, float* lo, float* hi,
                               const ProgressCallback& progress = {}) const;
    /// Sign tests on partial sums ("view stages"). D2VR's f is a sum over views: once the views
    /// summed so far plus a bound of the rest's sum lie wholly in one value class (an iso value's
    /// side, a transfer function's transparent or constant range: value_classes.hpp), the rest need
    /// not be looked up. view_stages() lists the view counts after which
    /// values_sided tests (increasing, at most kMaxViewStages); empty, the default: none.
    virtual const std::vector<std::size_t>& view_stages() const;
    /// range_over_cells, and for cell (ix, iy, iz) and stage j a conservative bound of
    /// the sum over the views after view_stages()[j]: rest[2 (P j + c)] (lower) and
    /// rest[2 (P j + c) + 1] (upper), c = stage_code_index(n, ix, iy, iz), P = stage_plane_size(n),
    /// StageRestCode codes in units of *rest_scale (one scale for all). Only called where
    /// view_stages() is not empty; the default throws InvalidArgument.
    virtual void range_over_cells_staged(const CellLattice& cells, float* lo, float* hi, std::int16_t* rest,
                                         float* rest_scale, const ProgressCallback& progress = {}) const;
    /// `values`, where rest + 2 T k holds point k's bounds (as range_over_cells_staged gives them
    /// for a cell holding it): a point whose bounds put it in one of `classes` gets that class's
    /// proxy, or NaN where it lies outside the domain; every other point its value, bit for bit. Returns the projection look-ups it made (n lookups_per_value() at
    /// most). The default returns every value.
    virtual double values_sided(const float* p_world, std::size_t n, const float* rest, const ValueClasses& classes,
                                float* out) const {
        (void)rest, (void)classes;
        values(p_world, n, out);
        return double(n) * lookups_per_value();
    }
    /// Leaf width, in texels of sampling_pitch_mm, the octree's automatic depth aims at (D2VR
    /// bounds are sums over views and tighten only with small footprints: 1; grids: 4).
    virtual double octree_leaf_texels() const { return 4.0; }
    /// What bounding one octree leaf costs, relative to what RenderContext's depth rule assumes
    /// (a parallel-beam D2VR leaf: one O(1) range query per view). Fields whose leaves cost more
    /// get coarser automatic octrees, so the build stays a small part of the first frame.
    virtual double octree_leaf_cost() const { return 1.0; }
    /// Makes what gradients() needs before a render times its samples (thread-safe,
    /// idempotent); says what it did. Default: nothing to make.
    virtual GradientPreparation prepare_gradients() const { return {}; }
    /// Whether values_on_slice has a faster path than the point sampler (GridField::reconstruct
    /// then splits work by slices).
    virtual bool has_fast_slices() const { return false; }
    /// f on the nx x ny lattice (x0 + i dx, y0 + j dy, z) of one z-slice, out[j * nx + i]; the
    /// default builds the float points and calls `values`.
    virtual void values_on_slice(double z, std::size_t nx, std::size_t ny, double x0, double dx, double y0,
                                 double dy, float* out) const;

protected:
    /// range_over for a field whose bulk range_over_cells is the real algorithm: the box as a
    /// lattice of one cell (its own range_over override calls this).
    std::array<float, 2> range_over_as_one_cell(const Aabb& box) const;
};

/// Clips the ray o + t d to the box; narrows [t0, t1]; false if it misses (slab method).
bool clip_ray_to_box(const Aabb& box, const std::array<double, 3>& o, const std::array<double, 3>& d,
                     double& t0, double& t1);

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

}  // namespace d2vr
