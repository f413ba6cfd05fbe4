// SPDX-License-Identifier: GPL-3.0-or-later
// ProjectionField: filters the set into per-view sampling tables and serves values, gradients,
// slices and coverage from them; the sampler's loops are projection_sampler.hpp.
#include "projection_sampler.hpp"

#include <d2vr/error.hpp>
#include <d2vr/half.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/shared_stencil.hpp>
#include <d2vr/projection_model.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <mutex>
#include <sstream>

namespace d2vr {

namespace {
using sampler::Geometry1;
using sampler::kHalfPad;
using sampler::kViewBlock;
constexpr std::size_t kApronV = 3;  // replicated rows above and below the detector
}  // namespace

struct ProjectionField::Tables {
    std::vector<float> q;   // views * rows_padded * pitch (float32 storage)
    std::vector<float> dq;  // same, d Q / d u per pixel, or empty
    // float16 storage instead: the same layouts in half, value = half * scale of the view (a power
    // of two putting the view's largest |Q| at 2^15, so no value nears half's range ends).
    std::vector<std::uint16_t> qh, dqh;
    std::vector<float> scale_q, scale_dq;
    std::size_t pitch = 0, rows_padded = 0, apron_u = 0, apron_v = kApronV;
    std::once_flag gradient_once;
    /// The sampler's view of the tables (not view_table's: float16 is read in place, not decoded).
    Geometry1 geometry(std::size_t rows, std::size_t cols, int taps) const;
};

namespace {

// Copies one view's filtered rows into the sampling layout: (rows + 2 kApronV) x pitch with rows
// replicated at the top and bottom edges (so a kernel straddling the edge sees the edge value, not
// a fall to zero), then prefilters for B-splines.
void layout_view_table(const float* s, std::size_t rows, std::size_t pitch, Interpolation interp, float* d) {
    const std::size_t rows_padded = rows + 2 * kApronV;
    for (std::size_t r = 0; r < rows_padded; ++r) {
        const std::size_t from = static_cast<std::size_t>(
            std::clamp<long>(static_cast<long>(r) - static_cast<long>(kApronV), 0, static_cast<long>(rows) - 1));
        std::copy_n(s + from * pitch, pitch, d + r * pitch);
    }
    if (interp == Interpolation::bspline) {
        for (std::size_t r = 0; r < rows_padded; ++r) bspline_prefilter(d + r * pitch, pitch, 1);
        for (std::size_t c = 0; c < pitch; ++c) bspline_prefilter(d + c, rows_padded, pitch);
    }
}

// Largest |Q| of a filtered view (inf if any value is not finite), before any prefilter.
float max_abs(const float* q, std::size_t n) {
    float m = 0.0f;
    bool finite = true;
    for (std::size_t k = 0; k < n; ++k) {
        finite = finite && std::isfinite(q[k]);
        m = std::max(m, std::abs(q[k]));
    }
    return finite ? m : std::numeric_limits<float>::infinity();
}

// The power of two that puts a view's largest |value| at 2^15 in half (1 for an all-zero view):
// exact, so the stored value times it is the rounded value, and 2^15 leaves headroom below
// half's 65504 while its normal range reaches 2^-29 of the largest.
float half_scale(float max_abs_value) {
    if (!(max_abs_value > 0.0f)) return 1.0f;
    int e = 0;
    std::frexp(max_abs_value, &e);  // max = m 2^e, 0.5 <= m < 1
    return std::ldexp(1.0f, e - 15);
}

// Stores n floats as halves of `scale`.
void encode_half(const float* src, std::size_t n, float scale, std::uint16_t* dst) {
    const float inv = 1.0f / scale;  // a power of two: exact
    for (std::size_t k = 0; k < n; ++k) dst[k] = float_to_half(src[k] * inv);
}

// One view's filtered rows stored as half: laid out (and prefiltered) in float in `scratch`, then
// rounded once on the view's own scale (returned), so the halves are the float32 tables' values to
// 2^-11 relative.
float store_half(const float* filtered, std::size_t rows, std::size_t pitch, Interpolation interp,
                 std::vector<float>& scratch, std::uint16_t* out) {
    layout_view_table(filtered, rows, pitch, interp, scratch.data());
    const float scale = half_scale(max_abs(scratch.data(), scratch.size()));
    encode_half(scratch.data(), scratch.size(), scale, out);
    return scale;
}

// f = sum_i w_i Q_i(u, v) is accumulated in float: refuse data whose filtered values (or their
// weighted sum over views) leave float's range, instead of returning inf. The margin 16 covers
// the kernels' overshoot (Catmull-Rom: 1.25^2; B-spline coefficients: up to 3^2 the data).
void check_float_range(const std::vector<float>& view_max, const std::vector<float>& weights) {
    double q_max = 0.0, sum = 0.0;
    for (std::size_t i = 0; i < view_max.size(); ++i) {
        q_max = std::max(q_max, double(view_max[i]));
        sum += double(weights[i]) * double(view_max[i]);
    }
    const double limit = double(std::numeric_limits<float>::max()) / 16.0;
    if (!(sum <= limit))
        throw_error<InvalidArgument>("ProjectionField: the filtered projections overflow float: max |Q_i| = ", q_max,
                                     ", sum_i w_i max |Q_i| = ", sum, "; expected at most ", limit,
                                     ". Rescale the projections (the field is linear in them)");
}
}  // namespace

namespace {
const ProjectionSet& non_null(const std::shared_ptr<const ProjectionSet>& set) {
    if (!set) throw_error<InvalidArgument>("ProjectionField: set is null; expected a ProjectionSet");
    return *set;
}
}  // namespace

ProjectionField::ProjectionField(const ProjectionSet& set, ProjectionFieldOptions options)
    : ProjectionField(set, nullptr, std::move(options)) {}

ProjectionField::ProjectionField(std::shared_ptr<const ProjectionSet> set, ProjectionFieldOptions options)
    : ProjectionField(non_null(set), set, std::move(options)) {}

ProjectionField::ProjectionField(const ProjectionSet& set, std::shared_ptr<const ProjectionSet> shared,
                                 ProjectionFieldOptions options)
    : m_views(set.views()),
      m_rows(set.rows()),
      m_cols(set.cols()),
      m_matrices(set.matrices()),
      m_options(options),
      m_projective(set.beam() == Beam::cone),
      m_tables(std::make_shared<Tables>()) {
    if (m_projective) {
        // The pitch at the isocentre: FDK's ramp and the finite-difference steps (in mm).
        const auto pitch = isocentre_pitch_mm(set.cone_views().front());
        m_du_mm = pitch[0];
        m_dv_mm = pitch[1];
        if (options.gradient == GradientMethod::spectral)
            throw_error<InvalidArgument>("ProjectionField: gradient 'spectral' is not supported for cone-beam sets "
                                         "(dQ/dv and the distance weight's gradient are not made); expected "
                                         "'finite-difference'");
    } else {
        m_du_mm = set.geometry().du_mm;
        m_dv_mm = set.geometry().dv_mm;
        validate_affine(m_matrices, "ProjectionField");
    }
    for (double w : set.weights()) m_weights.push_back(static_cast<float>(w));
    const bool need_du = options.with_gradients && options.gradient == GradientMethod::spectral;
    // The set is read again only to make dQ/du on demand (spectral, not made now): keep it then,
    // shared with the caller where it holds a shared_ptr, else as a private copy.
    const bool keep_set = options.gradient == GradientMethod::spectral && !need_du;
    const bool copy_set = keep_set && !shared;
    m_options.filter.derivative_u = need_du;
    {
        // Everything the build holds at its peak, checked once before any of it is allocated
        // (the memory model, estimate_bytes: the retained copy of the set if one is kept, the
        // block of filtered views that filter_views holds, the sampling tables and, made now, the
        // derivative tables).
        const ProjectionFieldBytes b = estimate_bytes(set, options, shared != nullptr);
        check_allocation("ProjectionField",
                         {{"retained set copy", b.retained_set},
                          {"filtered projections", b.filter_block},
                          {"sampling tables", b.tables},
                          {"clip coefficients", b.clip},
                          {"derivative tables", need_du ? b.derivative_tables : 0.0}});
    }
    if (keep_set) m_set = copy_set ? std::make_shared<const ProjectionSet>(set) : std::move(shared);
    m_set_is_copy = copy_set;
    build_tables(*m_tables, set);
    if (need_du) std::call_once(m_tables->gradient_once, [] {});
    m_shares_rows = std::all_of(m_matrices.begin(), m_matrices.end(), [&](const ViewMatrix& m) {
        const AffineView<float> a(m), a0(m_matrices.front());
        return a.v_x == 0.0f && a.v_y == 0.0f && a.v_z == a0.v_z && a.v_c == a0.v_c && is_affine(m);
    });
    m_separates_z = !m_projective && std::all_of(m_matrices.begin(), m_matrices.end(), [](const ViewMatrix& m) {
        return AffineView<double>(m).separates_z();
    });
    m_domain = ViewDomain::of(set);
    m_bounds = m_domain.box();
    m_view_stages = stages_for_options();
}

ProjectionFieldBytes ProjectionField::estimate_bytes(std::size_t views, std::size_t rows, std::size_t cols,
                                                    const ProjectionFieldOptions& options, bool cone, bool set_shared) {
    if (options.filter.apron < 3)
        throw_error<InvalidArgument>("ProjectionField: filter.apron is ", options.filter.apron,
                                     "; expected >= 3 (the cubic kernels reach 2 columns beyond the detector)");
    const bool spectral = options.gradient == GradientMethod::spectral;
    const bool need_du = options.with_gradients && spectral;
    const double e = options.storage == TableStorage::float16 ? 2.0 : 4.0;
    const double V = double(views), P = double(cols + 2 * options.filter.apron), R = double(rows + 2 * kApronV);
    const double block = double(filter_views_block(views, rows));
    ProjectionFieldBytes b;
    b.tables = V * R * P * e + (e < 4.0 ? kHalfPad * e : 0.0);  // float16: the last 32-bit load's pad
    b.derivative_tables = spectral ? b.tables : 0.0;
    b.retained_set = spectral && !need_du && !set_shared ? V * double(rows) * double(cols) * sizeof(float) : 0.0;
    b.clip = double(ViewDomain::coefficient_bytes(views, cone));
    b.filter_block = block * double(rows) * P * sizeof(float) * (need_du ? 2.0 : 1.0) +
                     (e < 4.0 ? block * R * P * sizeof(float) : 0.0);  // float16: one layout scratch a view
    b.per_view_held = views ? b.held() / V : 0.0;
    return b;
}

ProjectionFieldBytes ProjectionField::estimate_bytes(const ProjectionSet& set, const ProjectionFieldOptions& options,
                                                    bool set_shared) {
    return estimate_bytes(set.views(), set.rows(), set.cols(), options, set.beam() == Beam::cone, set_shared);
}

// Filters view by view straight into the tables (filter_views): the set is the build's only other
// copy (no FilteredProjections of the whole set beside the tables, issue 15's peak memory).
void ProjectionField::build_tables(Tables& t, const ProjectionSet& set) const {
    const FilterOptions& fo = m_options.filter;
    t.pitch = m_cols + 2 * fo.apron;
    t.apron_u = fo.apron;
    t.rows_padded = m_rows + 2 * kApronV;
    const std::size_t stride = t.rows_padded * t.pitch;
    std::vector<float> view_max(m_views);
    const Interpolation interp = m_options.interpolation;
    if (m_options.storage == TableStorage::float16) {
        t.qh.resize(m_views * stride + kHalfPad);
        t.scale_q.assign(m_views, 1.0f);
        if (fo.derivative_u) t.dqh.resize(m_views * stride + kHalfPad), t.scale_dq.assign(m_views, 1.0f);
        filter_views(set, fo, [&](std::size_t i, const float* q, const float* dq) {
            view_max[i] = max_abs(q, m_rows * t.pitch);
            std::vector<float> scratch(stride);
            t.scale_q[i] = store_half(q, m_rows, t.pitch, interp, scratch, t.qh.data() + i * stride);
            if (dq) t.scale_dq[i] = store_half(dq, m_rows, t.pitch, interp, scratch, t.dqh.data() + i * stride);
        });
    } else {
        t.q.resize(m_views * stride);
        if (fo.derivative_u) t.dq.resize(m_views * stride);
        filter_views(set, fo, [&](std::size_t i, const float* q, const float* dq) {
            view_max[i] = max_abs(q, m_rows * t.pitch);
            layout_view_table(q, m_rows, t.pitch, interp, t.q.data() + i * stride);
            if (dq) layout_view_table(dq, m_rows, t.pitch, interp, t.dq.data() + i * stride);
        });
    }
    check_float_range(view_max, m_weights);
}

bool ProjectionField::has_gradients() const { return !m_tables->dq.empty() || !m_tables->dqh.empty(); }

void ProjectionField::ensure_gradients() const {
    if (m_options.gradient != GradientMethod::spectral) return;
    std::call_once(m_tables->gradient_once, [this] {
        FilterOptions fo = m_options.filter;
        fo.derivative_u = true;
        // The memory model with dQ/du made now: its tables and the block filtered beside Q.
        ProjectionFieldOptions now = m_options;
        now.with_gradients = true;
        const ProjectionFieldBytes b = estimate_bytes(m_views, m_rows, m_cols, now, m_projective, true);
        check_allocation("ProjectionField.ensure_gradients",
                         {{"filtered projections and dQ/du", b.filter_block}, {"derivative tables", b.derivative_tables}});
        // (Q is filtered again beside dQ/du, and dropped: the tables hold it already.)
        Tables& t = *m_tables;
        const std::size_t stride = t.rows_padded * t.pitch;
        if (m_options.storage == TableStorage::float16) {
            std::vector<std::uint16_t> dqh(m_views * stride + kHalfPad);
            std::vector<float> scale(m_views, 1.0f);
            filter_views(*m_set, fo, [&](std::size_t i, const float*, const float* dq_du) {
                std::vector<float> scratch(stride);
                scale[i] = store_half(dq_du, m_rows, t.pitch, m_options.interpolation, scratch, dqh.data() + i * stride);
            });
            t.scale_dq = std::move(scale);
            t.dqh = std::move(dqh);
        } else {
            std::vector<float> dq(m_views * stride);
            filter_views(*m_set, fo, [&](std::size_t i, const float*, const float* dq_du) {
                layout_view_table(dq_du, m_rows, t.pitch, m_options.interpolation, dq.data() + i * stride);
            });
            t.dq = std::move(dq);
        }
    });
}

GradientPreparation ProjectionField::prepare_gradients() const {
    if (m_options.gradient != GradientMethod::spectral) return {true, "finite differences of f"};
    const bool had = has_gradients();
    ensure_gradients();
    return {false, had ? "already present" : "made dQ/du"};
}

std::size_t ProjectionField::memory_bytes() const {
    const Tables& t = *m_tables;
    std::size_t bytes = sizeof(float) * (t.q.size() + t.dq.size()) + sizeof(std::uint16_t) * (t.qh.size() + t.dqh.size()) +
                        m_domain.coefficient_bytes();
    if (m_set && m_set_is_copy) bytes += sizeof(float) * m_set->data().size();
    return bytes;
}

ViewTable ProjectionField::view_table(std::size_t i, bool with_derivative) const {
    if (i >= m_views)
        throw_error<InvalidArgument>("ProjectionField.view_table: view ", i, " out of range; expected < ", m_views);
    const Tables& t = *m_tables;
    const std::size_t stride = t.rows_padded * t.pitch;
    if (m_options.storage == TableStorage::float16) {
        // The float values the sampler reads (half times the view's scale), in a copy of this view.
        const bool with_dq = with_derivative && !t.dqh.empty();
        auto d = std::make_shared<std::vector<float>>(stride * (with_dq ? 2 : 1));
        for (std::size_t k = 0; k < stride; ++k) (*d)[k] = half_to_float(t.qh[i * stride + k]) * t.scale_q[i];
        if (with_dq)
            for (std::size_t k = 0; k < stride; ++k)
                (*d)[stride + k] = half_to_float(t.dqh[i * stride + k]) * t.scale_dq[i];
        return ViewTable{d->data(), with_dq ? d->data() + stride : nullptr, t.pitch, t.rows_padded, t.apron_u,
                         t.apron_v, d};
    }
    return ViewTable{t.q.data() + i * stride, !with_derivative || t.dq.empty() ? nullptr : t.dq.data() + i * stride, t.pitch,
                     t.rows_padded, t.apron_u, t.apron_v, nullptr};
}

namespace {
template <class T>
const T* data_or_null(const std::vector<T>& v) {
    return v.empty() ? nullptr : v.data();
}
}  // namespace

Geometry1 ProjectionField::Tables::geometry(std::size_t rows, std::size_t cols, int taps) const {
    Geometry1 g{};
    g.q = data_or_null(q);
    g.dq = data_or_null(dq);
    g.qh = data_or_null(qh);
    g.dqh = data_or_null(dqh);
    g.scale_q = data_or_null(scale_q);
    g.scale_dq = data_or_null(scale_dq);
    g.pitch = pitch;
    g.rows_padded = rows_padded;
    g.view_stride = rows_padded * pitch;
    g.apron_u = static_cast<float>(apron_u);
    g.apron_v = static_cast<float>(apron_v);
    g.cols = static_cast<float>(cols);
    g.rows = static_cast<float>(rows);
    g.max_base_u = static_cast<int>(pitch) - taps;
    g.max_base_v = static_cast<int>(rows_padded) - taps;
    return g;
}

void ProjectionField::values(const float* p_world, std::size_t n, float* out) const {
    const Tables& t = *m_tables;
    const Geometry1 g = t.geometry(m_rows, m_cols, kernel_taps(m_options.interpolation));
    if (m_options.storage == TableStorage::float16)
        sampler::values<std::uint16_t>(m_options.interpolation, g, m_matrices, m_weights, p_world, n, out,
                                       m_shares_rows, m_projective);
    else
        sampler::values<float>(m_options.interpolation, g, m_matrices, m_weights, p_world, n, out, m_shares_rows,
                               m_projective);
}

bool view_stages_supported() { return sampler::kWindowLookup; }

// The rule of ProjectionField::view_stages, applied once by the constructor (values_sided reads
// the stages for every piece of every round).
std::vector<std::size_t> ProjectionField::stages_for_options() const {
    constexpr std::size_t B = sampler::kViewBlock;
    if (!sampler::kWindowLookup || m_projective || !m_shares_rows || !m_separates_z ||
        m_options.interpolation != Interpolation::linear || m_options.storage != TableStorage::float32)
        return {};
    const std::size_t blocks = m_views / B;  // whole blocks; a partial last block is never a stage end
    std::vector<std::size_t> ends;
    for (std::size_t j = 1; j <= kMaxViewStages; ++j) {
        const std::size_t e = B * ((blocks * j + (kMaxViewStages + 1) / 2) / (kMaxViewStages + 1));
        if (e > 0 && e < m_views && (ends.empty() || e > ends.back())) ends.push_back(e);
    }
    return ends;
}

double ProjectionField::values_sided(const float* p_world, std::size_t n, const float* rest,
                                     const ValueClasses& classes, float* out) const {
    if (m_view_stages.empty()) return Field::values_sided(p_world, n, rest, classes, out);
    const Tables& t = *m_tables;
    const sampler::Geometry1 g = t.geometry(m_rows, m_cols, kernel_taps(m_options.interpolation));
    return 4.0 *
           double(sampler::values_sided(g, m_matrices, m_weights, p_world, n, rest, m_view_stages, classes, out));
}

void ProjectionField::gradients(const float* p_world, std::size_t n, float* out) const {
    if (m_options.gradient == GradientMethod::finite_difference) {
        // The seed's estimate: central differences of f itself, one detector pixel each way. Where
        // one side leaves the domain (NaN) the difference is one-sided, as GridField clamps its
        // stencil into the box, so surfaces touching the edge of coverage still get normals. The
        // rule is shaders/d2vr_stencil.glsl, which the preview's d2vr_gradient uses too.
        const auto steps = finite_difference_steps_mm();
        // All six neighbours in one batch (x+h, x-h, y+h, y-h, z+h, z-h; n points each): one pass
        // over the views instead of six.
        std::vector<float> shifted(18 * n), f6(6 * n), f0;
        for (int a = 0; a < 3; ++a)
            for (int side = 0; side < 2; ++side) {
                float* dst = shifted.data() + 3 * n * (2 * a + side);
                std::copy_n(p_world, 3 * n, dst);
                const float d = side == 0 ? static_cast<float>(steps[a]) : -static_cast<float>(steps[a]);
                for (std::size_t k = 0; k < n; ++k) dst[3 * k + a] += d;
            }
        values(shifted.data(), 6 * n, f6.data());
        for (int a = 0; a < 3; ++a) {
            const float h = static_cast<float>(steps[a]);
            const float* fp = f6.data() + n * (2 * a);
            const float* fm = fp + n;
            for (std::size_t k = 0; k < n; ++k) {
                const bool p_ok = !std::isnan(fp[k]), m_ok = !std::isnan(fm[k]);
                float c = 0.0f;
                bool c_ok = true;
                if (detail::glsls::d2vr_fd_needs_center(p_ok, m_ok)) {
                    if (f0.empty()) {  // rare: only rays at the edge of coverage pay for f(x)
                        f0.resize(n);
                        values(p_world, n, f0.data());
                    }
                    c = f0[k];
                    c_ok = !std::isnan(c);
                }
                // Undefined (x and a side outside the domain): NaN, as f(x) is there.
                out[3 * k + a] = detail::glsls::d2vr_fd_defined(p_ok, m_ok, c_ok)
                                     ? detail::glsls::d2vr_fd_derivative(fp[k], p_ok, fm[k], m_ok, c, h)
                                     : std::numeric_limits<float>::quiet_NaN();
            }
        }
        return;
    }
    ensure_gradients();
    const Tables& t = *m_tables;
    const Geometry1 g = t.geometry(m_rows, m_cols, kernel_taps(m_options.interpolation));
    if (m_options.storage == TableStorage::float16)
        sampler::gradients<std::uint16_t>(m_options.interpolation, g, m_matrices, m_weights, p_world, n, out);
    else
        sampler::gradients<float>(m_options.interpolation, g, m_matrices, m_weights, p_world, n, out);
}

namespace {
// One view's contribution to a slice: `row` is the view's Q blended at the slice's v (pitch
// floats, index space as the tables); u is affine in (i, j): u = u00 + i du_di + j du_dj.
template <Interpolation I>
void accumulate_slice_view(const float* __restrict row, int max_base, float apron, float cols, float u00,
                           float du_di, float du_dj, std::size_t nx, std::size_t ny, float w, float* __restrict acc,
                           std::int32_t* __restrict lo, std::int32_t* __restrict hi) {
    constexpr int T = I == Interpolation::nearest ? 1 : I == Interpolation::linear ? 2 : 4;
    constexpr int first = T == 4 ? -1 : 0;
    for (std::size_t j = 0; j < ny; ++j) {
        const float uj = u00 + static_cast<float>(j) * du_dj;
        // The voxels of this row the view sees, 0 <= u <= cols, form one interval of i (u is
        // affine in i): narrow the row's covered interval instead of testing every voxel.
        double i0 = 0.0, i1 = static_cast<double>(nx) - 1.0;
        if (du_di != 0.0f) {
            double a = (0.0 - uj) / du_di, b = (cols - uj) / du_di;
            if (a > b) std::swap(a, b);
            i0 = std::max(i0, std::ceil(a - 1e-6));
            i1 = std::min(i1, std::floor(b + 1e-6));
        } else if (uj < 0.0f || uj > cols) {
            i1 = -1.0;
        }
        lo[j] = std::max(lo[j], static_cast<std::int32_t>(std::max(i0, -1.0)));
        hi[j] = std::min(hi[j], static_cast<std::int32_t>(std::min(i1, double(nx))));
        // Voxels outside the interval every view so far sees come out NaN whatever they hold:
        // skip them (a square slice over the covered circle saves ~21 %).
        float* a = acc + j * nx;
        const std::size_t i_end = hi[j] < lo[j] ? 0 : static_cast<std::size_t>(hi[j]) + 1;
        for (std::size_t i = static_cast<std::size_t>(std::max<std::int32_t>(lo[j], 0)); i < i_end; ++i) {
            const float u = uj + static_cast<float>(i) * du_di;
            float su = u - 0.5f + apron;
            if constexpr (I == Interpolation::nearest) su += 0.5f;
            const float f0 = std::floor(su);
            const int b = std::min(std::max(static_cast<int>(f0) + first, 0), max_base);
            float wu[T];
            detail::kernel_weights<I>(su - f0, wu, nullptr);
            float v = 0.0f;
            for (int t = 0; t < T; ++t) v += wu[t] * row[b + t];
            a[i] += w * v;
        }
    }
}
}  // namespace

void ProjectionField::values_on_slice(double z, std::size_t nx, std::size_t ny, double x0, double dx, double y0,
                                      double dy, float* out) const {
    const std::size_t n = nx * ny;
    if (!m_shares_rows) {  // general geometry: the point sampler on the lattice
        Field::values_on_slice(z, nx, ny, x0, dx, y0, dy, out);
        return;
    }
    const Interpolation interp = m_options.interpolation;
    const ViewTable t0 = view_table(0, false);
    const int taps = kernel_taps(interp);
    // The slice's row weights, shared by every view (v depends on z only).
    const float v = static_cast<float>(AffineView<double>(m_matrices.front()).v_z_only(z));
    const bool v_inside = v >= 0.0f && v <= static_cast<float>(m_rows);
    float sv = v - 0.5f + static_cast<float>(t0.apron_v);
    if (interp == Interpolation::nearest) sv += 0.5f;
    const float fv0 = std::floor(sv);
    const int bv = std::clamp(static_cast<int>(fv0) + kernel_first_offset(interp), 0,
                              static_cast<int>(t0.rows_padded) - taps);
    float wv[4] = {0, 0, 0, 0};
    switch (interp) {
        case Interpolation::nearest: detail::kernel_weights<Interpolation::nearest>(sv - fv0, wv, nullptr); break;
        case Interpolation::linear: detail::kernel_weights<Interpolation::linear>(sv - fv0, wv, nullptr); break;
        case Interpolation::catmull_rom: detail::kernel_weights<Interpolation::catmull_rom>(sv - fv0, wv, nullptr); break;
        case Interpolation::bspline: detail::kernel_weights<Interpolation::bspline>(sv - fv0, wv, nullptr); break;
    }
    // Blend every view's rows at v(z) once; then, per lattice row (its accumulator stays in L1),
    // sweep the views (their blended rows stay in L2).
    std::vector<float> rows(m_views * t0.pitch);
    const Tables& tabs = *m_tables;
    const std::size_t stride = tabs.rows_padded * tabs.pitch;
    const bool half = m_options.storage == TableStorage::float16;
    for (std::size_t i = 0; i < m_views; ++i) {
        float* row = rows.data() + i * t0.pitch;
        for (std::size_t c = 0; c < t0.pitch; ++c) {
            float r = 0.0f;
            const std::size_t at = i * stride + static_cast<std::size_t>(bv) * t0.pitch + c;
            for (int a = 0; a < taps; ++a)
                r += wv[a] * (half ? half_to_float(tabs.qh[at + a * t0.pitch]) : tabs.q[at + a * t0.pitch]);
            row[c] = half ? r * tabs.scale_q[i] : r;
        }
    }
    std::vector<float> acc(nx, 0.0f);
    std::vector<double> total(n, 0.0);
    // Per lattice row, the interval of i every view sees so far (NaN outside it).
    std::vector<std::int32_t> lo(ny, 0), hi(ny, static_cast<std::int32_t>(nx) - 1);
    const int max_base = static_cast<int>(t0.pitch) - taps;
    const float apron = static_cast<float>(t0.apron_u), cols = static_cast<float>(m_cols);
    for (std::size_t j = 0; j < ny; ++j) {
        double* tot = total.data() + j * nx;
        const double yj = y0 + static_cast<double>(j) * dy;
        for (std::size_t i = 0; i < m_views; ++i) {
            const AffineView<double> a(m_matrices[i]);
            const float u0 = static_cast<float>(a.u(x0, yj, z));
            const float du_di = static_cast<float>(a.u_x * dx);
            const float* row = rows.data() + i * t0.pitch;
            switch (interp) {
                case Interpolation::nearest: accumulate_slice_view<Interpolation::nearest>(row, max_base, apron, cols, u0, du_di, 0.0f, nx, 1, m_weights[i], acc.data(), &lo[j], &hi[j]); break;
                case Interpolation::linear: accumulate_slice_view<Interpolation::linear>(row, max_base, apron, cols, u0, du_di, 0.0f, nx, 1, m_weights[i], acc.data(), &lo[j], &hi[j]); break;
                case Interpolation::catmull_rom: accumulate_slice_view<Interpolation::catmull_rom>(row, max_base, apron, cols, u0, du_di, 0.0f, nx, 1, m_weights[i], acc.data(), &lo[j], &hi[j]); break;
                case Interpolation::bspline: accumulate_slice_view<Interpolation::bspline>(row, max_base, apron, cols, u0, du_di, 0.0f, nx, 1, m_weights[i], acc.data(), &lo[j], &hi[j]); break;
            }
            if ((i + 1) % kViewBlock == 0 || i + 1 == m_views)
                for (std::size_t k = 0; k < nx; ++k) tot[k] += acc[k], acc[k] = 0.0f;
        }
    }
    for (std::size_t j = 0; j < ny; ++j)
        for (std::size_t i = 0; i < nx; ++i) {
            const bool seen = v_inside && static_cast<std::int32_t>(i) >= lo[j] && static_cast<std::int32_t>(i) <= hi[j];
            out[j * nx + i] = seen ? static_cast<float>(total[j * nx + i]) : kNaN;
        }
}

void ProjectionField::coverage(const float* p, std::size_t n, float* out) const {
    if (m_projective) {
        for (std::size_t k = 0; k < n; ++k) {
            std::size_t seen = 0;
            for (const ViewMatrix& m : m_matrices) {
                const ProjectiveView<float> a(m);
                const float x = p[3 * k], y = p[3 * k + 1], z = p[3 * k + 2];
                const float w = a.w(x, y, z), inv = 1.0f / w;
                const float u = a.uw(x, y, z) * inv, v = a.vw(x, y, z) * inv;
                seen += (w > 0.0f && u >= 0.0f && u <= static_cast<float>(m_cols) && v >= 0.0f &&
                         v <= static_cast<float>(m_rows));
            }
            out[k] = static_cast<float>(seen) / static_cast<float>(m_views);
        }
        return;
    }
    for (std::size_t k = 0; k < n; ++k) {
        std::size_t seen = 0;
        for (const ViewMatrix& m : m_matrices) {
            const AffineView<float> a(m);
            const float u = a.u(p[3 * k], p[3 * k + 1], p[3 * k + 2]);
            const float v = a.v(p[3 * k], p[3 * k + 1], p[3 * k + 2]);
            seen += (u >= 0.0f && u <= static_cast<float>(m_cols) && v >= 0.0f && v <= static_cast<float>(m_rows));
        }
        out[k] = static_cast<float>(seen) / static_cast<float>(m_views);
    }
}

bool ProjectionField::clip_ray(const std::array<double, 3>& o, const std::array<double, 3>& d, double& t0,
                               double& t1) const {
    return m_domain.clip_ray(o, d, t0, t1);
}

double ProjectionField::lookups_per_value() const {
    const double taps = kernel_taps(m_options.interpolation);
    return static_cast<double>(m_views) * taps * taps;
}

std::string ProjectionField::name() const {
    std::ostringstream os;
    os << "d2vr " << to_string(m_options.interpolation) << " K=" << m_views << " " << m_rows << "x" << m_cols << " "
       << to_string(m_options.filter.window);
    return os.str();
}

}  // namespace d2vr
