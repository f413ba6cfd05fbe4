// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// A 1-D RGBA transfer function for emission-absorption volume rendering: a LUT of N entries spread
// uniformly over the value window [vmin, vmax] (entry k at vmin + k (vmax - vmin) / (N - 1)),
// linearly interpolated, clamped to the end entries outside the window; NaN maps to nothing.
// Colour is emitted colour (linear, in [0, 1]). The alpha channel is stored as an extinction
// coefficient sigma (1/mm) so that a step ds has opacity alpha = 1 - exp(-sigma ds) exactly (very
// dense media stay exact: sigma = inf gives alpha = 1, never NaN). A LUT may be given either as
//   - extinction (sigma, 1/mm) directly, or
//   - opacity per reference step ds_ref: sigma = -ln(1 - a) / ds_ref (a = 1 -> sigma = +inf),
// which is the usual "opacity correction": a sample at step ds then has 1 - (1 - a)^(ds / ds_ref).
#include <d2vr/enum_table.hpp>
#include <d2vr/shared_kernels.hpp>
#include <d2vr/value_classes.hpp>

#include <array>
#include <cstddef>
#include <string>
#include <vector>

namespace d2vr {

class TransferFunction;
namespace detail {
struct LutView;
LutView lut_view(const TransferFunction& tf);  // native/src/tf_segment.hpp
}  // namespace detail

/// How the A channel of a LUT given to TransferFunction is to be read.
enum class OpacityUnit {
    extinction,        ///< sigma in 1/mm
    opacity_per_step,  ///< opacity in [0, 1] of a slab of thickness reference_step_mm
};
template <>
struct EnumTable<OpacityUnit> {
    static constexpr std::string_view what = "TransferFunction unit", python_name = "OpacityUnit", glsl_prefix = "";
    static constexpr std::array entries{
        EnumEntry<OpacityUnit>{OpacityUnit::extinction, "extinction", "Extinction", "A is sigma in 1/mm", "sigma"},
        EnumEntry<OpacityUnit>{OpacityUnit::opacity_per_step, "opacity_per_step", "Opacity per step",
                               "A is the opacity of a slab reference_step_mm thick", "opacity"},
    };
};

/// One control point of a piecewise-linear transfer function.
struct TransferPoint {
    double value = 0;                  ///< field value
    std::array<float, 4> rgba{0, 0, 0, 0};  ///< colour and A (in the function's opacity unit)
};

/// The RGBA transfer function.
class TransferFunction {
public:
    /// Largest finite extinction kept (1/mm); larger values and +inf are clamped to it, which still
    /// gives alpha = 1 exactly for any step above 1e-20 mm and never overflows in interpolation.
    static constexpr float kMaxSigma = 1e30f;

    /// A grey ramp: colour = opacity rising linearly over [vmin, vmax], 256 entries, extinction
    /// from 0 to `max_sigma` per mm.
    TransferFunction(double vmin = 0.0, double vmax = 1.0, double max_sigma = 10.0);
    /// From a LUT of N >= 2 RGBA entries (N x 4 floats) over [vmin, vmax].
    TransferFunction(std::vector<std::array<float, 4>> lut, double vmin, double vmax,
                     OpacityUnit unit = OpacityUnit::extinction, double reference_step_mm = 1.0);
    /// Samples piecewise-linear control points (sorted by value, >= 1) into an N-entry LUT over
    /// [first value, last value] (or the given window if vmin < vmax).
    static TransferFunction from_points(const std::vector<TransferPoint>& points, std::size_t n = 256,
                                        OpacityUnit unit = OpacityUnit::extinction,
                                        double reference_step_mm = 1.0, double vmin = 0.0,
                                        double vmax = 0.0);

    /// Colour and extinction at field value v: rgb in out[0..2], sigma (1/mm) in out[3].
    /// NaN gives all zeros.
    void lookup(float v, float* out) const {
        if (!(v == v)) { out[0] = out[1] = out[2] = out[3] = 0.0f; return; }
        const float s = position(v);
        const std::size_t k = std::size_t(detail::glslf::d2vr_tf_entry(s, int(m_n)));
        const float f = s - float(k);
        const float* a = &m_table[4 * k];
        for (int c = 0; c < 4; ++c) out[c] = a[c] + f * (a[4 + c] - a[c]);
    }
    /// Opacity of a step of ds mm at value v: 1 - exp(-sigma(v) ds).
    float alpha(float v, float ds_mm) const;
    /// Largest extinction over all values in [lo, hi] (0 means a cell in that range is invisible).
    /// Exact for the piecewise-linear LUT (max over the entries the range touches), O(1).
    float max_sigma(float lo, float hi) const;
    /// Smallest extinction over all values in [lo, hi] (> 0 means no sub-range of it is invisible,
    /// so an octree walk need not look below a node with that range). O(1).
    float min_sigma(float lo, float hi) const;
    /// Pre-integration of one ray segment along which the field runs linearly from `front` to
    /// `back`: out[3] = the mean extinction over the values in [front, back] (1/mm) and out[0..2] =
    /// the extinction-weighted mean colour, both exact integrals of the piecewise-linear LUT
    /// (clamped outside the window as lookup() is). A segment of length ds then has opacity
    /// 1 - exp(-out[3] ds) (exact for any ds, so thin features between two samples are not
    /// missed) and premultiplied colour out[0..2] times that opacity. front == back is lookup();
    /// NaN gives all zeros. Costs O(LUT entries between front and back); reads only entries
    /// max_sigma(min, max) reads, so a range it calls invisible gives exactly 0.
    void segment(float front, float back, float* out) const;

    /// The value ranges over which lookup() gives the same result to a point-classified DVR
    /// sample (value_classes.hpp): extinction exactly 0 (the sample adds nothing, whatever its
    /// colour), or all four channels constant; the kMax widest, each range's proxy a value in it.
    /// lookup() of any value in a range equals lookup() of its proxy in every channel that
    /// matters (all four, or the extinction of a transparent range), bit for bit.
    const ValueClasses& point_classes() const { return m_point_classes; }
    std::size_t size() const { return m_n; }
    /// (entries - 1) / (vmax - vmin) rounded to float: value -> table position (entry units), as
    /// lookup() and the GLSL preview (PreviewParams packs it) use it.
    static float index_scale(std::size_t entries, double vmin, double vmax) {
        return float(double(entries - 1) / (vmax - vmin));
    }
    /// Table position of v in entry units, clamped to [0, N - 1] (shaders/d2vr_kernels.glsl).
    float position(float v) const { return detail::glslf::d2vr_tf_position(v, m_vmin_f, m_inv_width, m_last); }
    double vmin() const { return m_vmin; }
    double vmax() const { return m_vmax; }
    /// The LUT as rgb + sigma (1/mm), N x 4 floats.
    const std::vector<float>& table() const { return m_table; }

private:
    friend detail::LutView detail::lut_view(const TransferFunction&);  // tf_segment.hpp
    void finish();
    void find_point_classes();
    std::size_t m_n = 0;
    double m_vmin = 0, m_vmax = 1;
    float m_vmin_f = 0, m_inv_width = 1, m_last = 1;
    std::vector<float> m_table;             // N x 4: r, g, b, sigma
    std::vector<std::vector<float>> m_sparse;  // range-max table of sigma: level l covers 2^l entries
    std::vector<std::vector<float>> m_sparse_min;  // the same for the minimum
    ValueClasses m_point_classes;
};

}  // namespace d2vr
