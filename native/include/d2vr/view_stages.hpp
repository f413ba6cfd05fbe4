// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// View stages: sign tests on D2VR's partial sums. f(x) is a sum over views, so once the views
// summed so far plus a bound of the sum over the views still to come lie wholly in one value class
// (an isosurface's side, a transfer function's transparent or constant range: value_classes.hpp),
// the rest need not be looked up (Field::view_stages, Field::values_sided). The bounds of the rest come with the min-max octree's leaves (one per
// stage and leaf), stored here in 16-bit fixed point with a power-of-two scale per z-layer of
// leaves: decoding is exact, encoding rounds outwards, 4 bytes a stage and leaf.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>

namespace d2vr {

/// The most view stages a field tests at.
constexpr std::size_t kMaxViewStages = 3;

/// Whether this build has the sign-test sampler (x86 with AVX2 and FMA, the window look-up loop);
/// without it every field's view_stages() is empty.
bool view_stages_supported();

/// Where cell (ix, iy, iz) of an n^3 lattice keeps its codes in a stage's plane: bricks of
/// kStageBrick z-layers, a column's layers side by side (as the octree builder's slab groups sum
/// them, so it writes them in order). A plane holds stage_plane_size(n) (lo, hi) pairs.
constexpr std::size_t kStageBrick = 32;
inline std::size_t stage_code_index(std::size_t n, std::size_t ix, std::size_t iy, std::size_t iz) {
    return ((iz / kStageBrick) * n * n + iy * n + ix) * kStageBrick + iz % kStageBrick;
}
inline std::size_t stage_plane_size(std::size_t n) {
    return (n + kStageBrick - 1) / kStageBrick * n * n * kStageBrick;
}

/// The octree's 16-bit codes of rest bounds.
struct StageRestCode {
    static constexpr std::int16_t kNegInf = std::numeric_limits<std::int16_t>::min();  // lower bound -inf
    static constexpr std::int16_t kPosInf = std::numeric_limits<std::int16_t>::max();  // upper bound +inf
    static constexpr double kMaxCode = 32000.0;  // finite codes stay within +-kMaxCode

    /// The smallest power of two s with magnitude / s <= kMaxCode (magnitude >= 0).
    static float scale_for(double magnitude) {
        int e = 0;
        std::frexp(magnitude / kMaxCode, &e);  // magnitude / kMaxCode < 2^e
        return std::ldexp(1.0f, std::max(e, -120));
    }
    /// A code whose value is <= x (kNegInf where none fits). (x * (1 / s) is x / s exactly: s is
    /// a power of two, and a loop hoists the division.)
    static std::int16_t lo(double x, float s) {
        const double q = std::floor(x * (1.0 / double(s)));
        return q >= -kMaxCode && q <= kMaxCode ? std::int16_t(q) : q > kMaxCode ? std::int16_t(kMaxCode) : kNegInf;
    }
    /// A code whose value is >= x (kPosInf where none fits).
    static std::int16_t hi(double x, float s) {
        const double q = std::ceil(x * (1.0 / double(s)));
        return q >= -kMaxCode && q <= kMaxCode ? std::int16_t(q) : q < -kMaxCode ? std::int16_t(-kMaxCode) : kPosInf;
    }
    /// The value of a code (exact: |q| < 2^15 times a power of two).
    static float decode(std::int16_t q, float s) {
        if (q == kNegInf) return -std::numeric_limits<float>::infinity();
        if (q == kPosInf) return std::numeric_limits<float>::infinity();
        return float(q) * s;
    }
};

}  // namespace d2vr
