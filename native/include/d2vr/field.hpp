// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// The one interface every scalar field answers: D2VR (ProjectionField), the grid baseline
// (GridField) and the analytic ground truths (phantoms). One renderer, one octree builder and one
// error report serve them all, so every comparison is apples to apples.
// Points are world millimetres, packed xyz (N x 3 floats). Points outside the field's domain give
// NaN (never silent garbage); `clip_ray` tells a renderer where the domain is along a ray.
#include <array>
#include <cstddef>
#include <limits>
#include <string>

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
};

/// Clips the ray o + t d to the box; narrows [t0, t1]; false if it misses (slab method).
bool clip_ray_to_box(const Aabb& box, const std::array<double, 3>& o, const std::array<double, 3>& d,
                     double& t0, double& t1);

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

}  // namespace d2vr
