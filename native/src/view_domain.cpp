// SPDX-License-Identifier: GPL-3.0-or-later
// ViewDomain: the clip of a ray to the points every view sees (moved here from ProjectionField,
// which clips with one, so a slab render and the field share the one formula).
#include <d2vr/projection_model.hpp>
#include <d2vr/projection_set.hpp>
#include <d2vr/shared_kernels.hpp>
#include <d2vr/view_domain.hpp>

#include <cstdint>
#include <cstring>
#include <limits>

namespace d2vr {

namespace {
constexpr std::size_t kLanes = 4;  // views clipped at once (a 256-bit vector of doubles)
constexpr std::size_t kAffineRows = 8, kProjectiveRows = 12;  // coefficient arrays per view
// The views rounded up to whole lanes (the padding views see every point).
std::size_t padded_views(std::size_t views) { return (views + kLanes - 1) / kLanes * kLanes; }

using Lanes = double __attribute__((vector_size(8 * kLanes)));
using Mask = std::int64_t __attribute__((vector_size(8 * kLanes)));

Lanes load_lanes(const double* p) {
    Lanes x;
    std::memcpy(&x, p, sizeof x);
    return x;
}

// Both clips' running interval: per lane (view) an entry and exit t and whether it missed;
// narrow() takes one constraint's crossing, finish() folds the lanes into [t0, t1] with
// std::max / std::min's semantics (order-free: bit for bit as one view after another).
struct LaneInterval {
    static constexpr double kInf = std::numeric_limits<double>::infinity();
    Lanes lo_t, hi_t;
    Mask miss = {};
    LaneInterval(double t0, double t1) {
        const Lanes zero = {};
        lo_t = zero + t0;
        hi_t = zero + t1;
    }
    void narrow(Lanes enter, Lanes leave, Mask missed) {
        lo_t = lo_t < enter ? enter : lo_t;  // std::max(lo_t, enter)
        hi_t = leave < hi_t ? leave : hi_t;  // std::min(hi_t, leave)
        miss |= missed;
    }
    bool finish(double& t0, double& t1) const {
        bool missed = false;
        for (std::size_t j = 0; j < kLanes; ++j) {
            t0 = t0 < lo_t[j] ? lo_t[j] : t0;
            t1 = hi_t[j] < t1 ? hi_t[j] : t1;
            missed = missed || miss[j] != 0;
        }
        return !missed && t0 <= t1;
    }
};
}  // namespace

ViewDomain::ViewDomain(const std::vector<ViewMatrix>& matrices, std::size_t rows, std::size_t cols, const Aabb& box,
                       bool projective)
    : m_matrices(matrices), m_rows(rows), m_cols(cols), m_box(box), m_projective(projective) {
    const std::size_t views = matrices.size();

    // clip_ray's per-lane coefficients: 8 rows (u, v) for affine views, 12 (u w, v w, w) for
    // projective ones; padding views see every point.
    const std::size_t np = padded_views(views);
    const std::size_t nr = m_projective ? kProjectiveRows : kAffineRows;
    std::vector<double>& c = m_clip;
    c.assign(nr * np, 0.0);
    for (std::size_t i = 0; i < np; ++i) {
        if (i >= views) {
            c[3 * np + i] = 0.5 * double(m_cols);
            c[7 * np + i] = 0.5 * double(m_rows);
            if (m_projective) c[11 * np + i] = 1.0;
            continue;
        }
        if (m_projective) {
            const ProjectiveView<double> a(matrices[i]);
            const double k[12] = {a.u_x, a.u_y, a.u_z, a.u_c, a.v_x, a.v_y, a.v_z, a.v_c, a.w_x, a.w_y, a.w_z, a.w_c};
            for (std::size_t r = 0; r < 12; ++r) c[r * np + i] = k[r];
            continue;
        }
        const AffineView<double> a(matrices[i]);
        const double k[8] = {a.u_x, a.u_y, a.u_z, a.u_c, a.v_x, a.v_y, a.v_z, a.v_c};
        for (std::size_t r = 0; r < 8; ++r) c[r * np + i] = k[r];
    }
}

ViewDomain ViewDomain::of(const ProjectionSet& set) {
    const auto box = set.covered_box_mm();
    Aabb b;
    b.lo = box[0];
    b.hi = box[1];
    return ViewDomain(set.matrices(), set.rows(), set.cols(), b, set.beam() == Beam::cone);
}

bool ViewDomain::clip_ray(const std::array<double, 3>& o, const std::array<double, 3>& d, double& t0,
                               double& t1) const {
    if (!clip_ray_to_box(m_box, o, d, t0, t1)) return false;
    return m_projective ? clip_projective(o, d, t0, t1) : clip_affine(o, d, t0, t1);
}

bool ViewDomain::clip_affine(const std::array<double, 3>& o, const std::array<double, 3>& d, double& t0,
                             double& t1) const {
    // Each view sees a slab 0 <= u <= U, 0 <= v <= V; u and v are affine along the ray (for a
    // projective view the slab u0 + t du >= lo (w0 + t dw) would still be linear in t). Shrunk by a
    // relative hair so float rounding at the very edge cannot flag a sample as missed (the margin
    // is shaders/d2vr_kernels.glsl's, shared with the GLSL preview).
    const double eps_u = D2VR_CLIP_MARGIN, eps_v = D2VR_CLIP_MARGIN;
    const double u_lo = eps_u * m_cols, u_hi = m_cols * (1.0 - eps_u);
    const double v_lo = eps_v * m_rows, v_hi = m_rows * (1.0 - eps_v);
    // Per view and slab, as a scalar loop would do it: the line (project_line's expressions, in its
    // order), the crossings ta = (lo - a0) / a1, tb = (hi - a0) / a1, entry t0 = max(t0, min) and
    // exit t1 = min(t1, max) with std::max / std::min's semantics (a NaN crossing leaves the
    // bound), a1 == 0 either inside (no bound) or a miss. Here kLanes views at a time, each
    // lane with its own running t0, t1 (the views' coefficients are laid out per lane, padded with
    // views that see everything), so the divisions vectorise and no branch depends on one; max and
    // min do not depend on the order, so t0, t1 come out bit for bit as one view after another
    // gives them (ProjectionField.ClipRayMatchesViewByViewSlabs), and the ray misses exactly when
    // one view misses or the final t0 > t1.
    const std::vector<double>& c = m_clip;
    const std::size_t np = c.size() / 8;
    const double* ux = c.data();
    const double *uy = ux + np, *uz = uy + np, *uc = uz + np, *vx = uc + np, *vy = vx + np, *vz = vy + np,
                 *vc = vz + np;
    const double ox = o[0], oy = o[1], oz = o[2], dx = d[0], dy = d[1], dz = d[2];
    const auto load = load_lanes;
    const Lanes inf = Lanes{} + LaneInterval::kInf;
    LaneInterval in(t0, t1);
    auto slab = [&](Lanes a0, Lanes a1, double lo, double hi) {
        const Lanes ta = (lo - a0) / a1, tb = (hi - a0) / a1;
        const Mask flat = a1 == 0.0, swap = ta > tb;
        in.narrow(flat ? -inf : (swap ? tb : ta), flat ? inf : (swap ? ta : tb),
                  flat & ~((a0 >= lo) & (a0 <= hi)));
    };
    for (std::size_t i = 0; i < np; i += kLanes) {
        const Lanes ux_ = load(ux + i), uy_ = load(uy + i), uz_ = load(uz + i), vx_ = load(vx + i),
                    vy_ = load(vy + i), vz_ = load(vz + i);
        slab(ux_ * ox + uy_ * oy + uz_ * oz + load(uc + i), ux_ * dx + uy_ * dy + uz_ * dz, u_lo, u_hi);
        slab(vx_ * ox + vy_ * oy + vz_ * oz + load(vc + i), vx_ * dx + vy_ * dy + vz_ * dz, v_lo, v_hi);
    }
    return in.finish(t0, t1);
}

bool ViewDomain::clip_projective(const std::array<double, 3>& o, const std::array<double, 3>& d,
                                          double& t0, double& t1) const {
    // Along the ray each view's numerators and w are affine in t (project_line): a(t) = a0 + t a1,
    // w(t) = w0 + t w1, and w > 0 on the whole bounding box (ProjectionSet refuses a source inside
    // it), so lo <= a / w <= hi is the pair of half-lines a - lo w >= 0, hi w - a >= 0: g0 + t g1
    // >= 0 gives t >= -g0 / g1 (g1 > 0), t <= -g0 / g1 (g1 < 0), or a miss where g1 = 0 and g0 < 0.
    // The same margin as the affine slabs; kLanes views at a time, as there.
    const double eps = D2VR_CLIP_MARGIN;
    const double u_lo = eps * m_cols, u_hi = m_cols * (1.0 - eps);
    const double v_lo = eps * m_rows, v_hi = m_rows * (1.0 - eps);
    const std::vector<double>& c = m_clip;
    const std::size_t np = c.size() / 12;
    const double* k[12];
    for (std::size_t r = 0; r < 12; ++r) k[r] = c.data() + r * np;
    const double ox = o[0], oy = o[1], oz = o[2], dx = d[0], dy = d[1], dz = d[2];
    const auto load = load_lanes;
    const Lanes inf = Lanes{} + LaneInterval::kInf;
    LaneInterval in(t0, t1);
    auto half = [&](Lanes g0, Lanes g1) {
        const Lanes t = -g0 / g1;
        const Mask flat = g1 == 0.0, up = g1 > 0.0;
        in.narrow(up ? t : -inf, (up | flat) ? inf : t, flat & (g0 < 0.0));
    };
    for (std::size_t i = 0; i < np; i += kLanes) {
        Lanes row0[3], row1[3];
        for (int r = 0; r < 3; ++r) {
            const Lanes x = load(k[4 * r] + i), y = load(k[4 * r + 1] + i), z = load(k[4 * r + 2] + i);
            row0[r] = x * ox + y * oy + z * oz + load(k[4 * r + 3] + i);
            row1[r] = x * dx + y * dy + z * dz;
        }
        half(row0[0] - u_lo * row0[2], row1[0] - u_lo * row1[2]);
        half(u_hi * row0[2] - row0[0], u_hi * row1[2] - row1[0]);
        half(row0[1] - v_lo * row0[2], row1[1] - v_lo * row1[2]);
        half(v_hi * row0[2] - row0[1], v_hi * row1[2] - row1[1]);
    }
    return in.finish(t0, t1);
}

std::size_t ViewDomain::coefficient_bytes(std::size_t views, bool projective) {
    return sizeof(double) * padded_views(views) * (projective ? kProjectiveRows : kAffineRows);
}

}  // namespace d2vr
