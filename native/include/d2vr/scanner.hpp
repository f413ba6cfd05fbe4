// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// A virtual parallel-beam scanner: one ray through each detector pixel centre of each view,
// the line integral of an analytic field (closed form or quadrature) or of a voxel volume
// (trilinear, fine trapezoid steps), optionally with Poisson noise at a photon count.
#include <d2vr/grid_field.hpp>
#include <d2vr/phantom.hpp>
#include <d2vr/projection_set.hpp>

#include <cstdint>

namespace d2vr {

/// Scan parameters.
struct ScanOptions {
    std::size_t rows = 64, cols = 64;  ///< detector V x U pixels
    double noise_photons = 0.0;        ///< incident photons per pixel; 0 = noiseless
    std::uint64_t seed = 1;            ///< noise RNG seed
    double voxel_step = 0.25;          ///< trapezoid step (in voxels) for volume scans
};

/// Projects an analytic field with the given geometry (angles, pitch, centre).
ProjectionSet scan(const AnalyticField& field, const ParallelGeometry& geometry,
                   const ScanOptions& options, const ProgressCallback& progress = {});
/// Projects a voxel volume (trilinear interpolation, numeric line integrals).
ProjectionSet scan(const GridField& volume, const ParallelGeometry& geometry,
                   const ScanOptions& options, const ProgressCallback& progress = {});

/// A uniform geometry: K views over [0, span) (span pi or 2 pi), pitch chosen so that `cols`
/// pixels cover [-radius_mm, radius_mm] and `rows` pixels cover [z_lo, z_hi].
ParallelGeometry uniform_geometry(std::size_t views, std::size_t rows, std::size_t cols,
                                  double radius_mm, double z_lo_mm, double z_hi_mm,
                                  double span_rad = 3.14159265358979323846);

/// Adds Poisson noise in place: I = Poisson(N0 exp(-p)), p = -log(max(I, 0.5) / N0).
void add_poisson_noise(std::vector<float>& line_integrals, double photons, std::uint64_t seed);

}  // namespace d2vr
