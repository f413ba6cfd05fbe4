// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Isosurface integrator (a TileWalker policy): the first sample pair (k, k+1) whose values f - iso
// have opposite signs (>= 0 counts as above, NaN = outside the domain has no side), refined by the
// Illinois method, shaded Blinn-Phong (shading.hpp) at the refined hit.
// With the octree, a culled node has all its values on one known side of the iso value (or none,
// if empty), so consecutive culled nodes with compatible sides are merged into one run and only the
// run's first and last samples are evaluated; the last is deferred until the sample after it says
// whether the pair across the run's end can cross at all. Every pair that could change sign then
// has both values, and interior pairs of a run cannot.
#include "iso_refine.hpp"
#include "shading.hpp"
#include "tile_walker.hpp"

namespace d2vr::detail {

class IsoIntegrator : public IntegratorDefaults {
public:
    struct State {
        // pending merged culled run
        bool pend = false;
        int pend_side = 0;
        std::int64_t pend0 = 0, pend1 = 0;
        // a culled run's last sample, evaluated only if the sample after it is on the other side
        bool defer = false, verify = false;
        int defer_side = 0;
        std::int64_t defer_k = 0;
        // the last consumed sample, and the bracketing pair once hit
        bool has_prev = false, hit = false;
        int prev_side = 0;
        std::int64_t prev_k = 0;
        float prev_g = 0, hit_ga = 0, hit_gb = 0;
    };
    using Ray = TileRay<State>;
    static constexpr std::size_t kMinRequest = 1;

    explicit IsoIntegrator(const TileContext& c)
        : m_c(c), m_iso(float(c.s->iso_value)), m_shade(c.s->shade), m_sides(ValueClasses::sides(m_iso)) {}

    // Until a pair crosses only sides matter: values may come as +-inf (their side, tile_walker.hpp).
    const ValueClasses* value_classes() const { return &m_sides; }

    bool walk(Ray& r, OctreeRayWalker::Node& node, Counters& cnt) {
        const float iso = m_iso;
        return r.walker.next([iso](float lo, float hi) { return !(lo <= iso && iso <= hi); }, node, cnt.visited);
    }

    void culled(Ray& r, std::uint32_t id, const OctreeRayWalker::Node& node, std::int64_t ka, std::int64_t kb,
                Batch& b, std::size_t& got, Counters& cnt) {
        State& s = r.s;
        const int side = !(node.lo <= node.hi) ? 0 : (node.hi < m_iso ? -1 : 1);
        if (kb <= ka) return;
        if (s.pend && (s.pend_side == 0 || side == 0 || s.pend_side == side)) {
            s.pend1 = kb;
            if (s.pend_side == 0) s.pend_side = side;
        } else {
            flush_pending(s, id, b, got, false, cnt);
            s.pend = true;
            s.pend_side = side;
            s.pend0 = ka;
            s.pend1 = kb;
        }
    }

    void before_run(Ray& r, std::uint32_t id, Batch& b, std::size_t& got, Counters& cnt) {
        flush_pending(r.s, id, b, got, true, cnt);
    }

    // The deferred last sample of a culled run, asked for by consume.
    bool first_request(Ray& r, std::uint32_t id, Batch& b, std::size_t& got, Counters& cnt) {
        if (!r.s.verify) return false;
        b.emit(id, r.s.defer_k, got);
        ++cnt.boundary;
        return true;
    }

    // The sample that decides a deferred sample ends the round's request: if it asks for the
    // deferred one, nothing after it may have been consumed yet.
    std::int64_t limit_take(const Ray& r, std::int64_t take, bool& stop) {
        const State& s = r.s;
        stop = s.defer && r.run0 <= s.defer_k + 1 && s.defer_k + 1 < r.run0 + take;
        return stop ? s.defer_k + 1 - r.run0 + 1 : take;
    }

    bool has_request(const Ray& r) { return r.s.verify; }

    void consume(std::vector<Ray>& rays, const Batch& b, Counters&) {
        for (std::uint32_t id = 0; id < rays.size(); ++id) {
            if (b.count[id] == 0) continue;
            const std::size_t q0 = b.begin[id];
            consume_ray(rays[id], &b.vals[q0], &b.k[q0], b.count[id]);
        }
    }

    void write(std::vector<Ray>& rays, const TileRect& t, float* rgba, float* depth, Counters& cnt);

private:
    void flush_pending(State& s, std::uint32_t id, Batch& b, std::size_t& got, bool may_defer, Counters& cnt) {
        if (!s.pend) return;
        s.pend = false;
        const std::int64_t len = s.pend1 - s.pend0;
        if (len <= 0) return;
        // The first sample is only needed to test the pair (pend0 - 1, pend0): if sample pend0 - 1
        // is already consumed and not on the opposite side, that pair cannot cross (pend0's side is
        // the run's side or NaN), so a run of >= 2 samples needs only its last one.
        const bool prev_known = s.has_prev && s.prev_k + 1 == s.pend0 && s.prev_side * s.pend_side >= 0;
        const bool need_first = !(prev_known && len >= 2);
        if (need_first) b.emit(id, s.pend0, got), ++cnt.boundary;
        // The last sample is only needed to test the pair (pend1 - 1, pend1). When the next sample
        // to be emitted is pend1 itself (a visible run or the end of the walk follows, not another
        // culled run), it is deferred: consume asks for it only if pend1 lands on the other side.
        bool emitted_last = false;
        if (len >= 2) {
            if (may_defer && !s.defer) {
                s.defer = true;
                s.defer_k = s.pend1 - 1;
                s.defer_side = s.pend_side;
            } else {
                b.emit(id, s.pend1 - 1, got);
                ++cnt.boundary;
                emitted_last = true;
            }
        }
        cnt.skipped += std::uint64_t(len - (need_first ? 1 : 0) - (emitted_last ? 1 : 0));
    }

    void consume_ray(Ray& r, const float* v, const std::int64_t* k, std::size_t n) {
        State& s = r.s;
        if (s.verify) {  // v[0] is the deferred sample defer_k; prev is sample defer_k + 1
            s.verify = false;
            const float g = v[0] - m_iso;
            if (iso_side(g) * s.prev_side < 0) {
                s.hit = true;
                s.prev_k = s.defer_k;
                s.hit_ga = g;
                s.hit_gb = s.prev_g;
                r.live = false;
            }
            return;
        }
        for (std::size_t q = 0; q < n; ++q) {
            const float g = v[q] - m_iso;
            const int side = iso_side(g);
            if (s.defer && k[q] == s.defer_k + 1) {
                // Sample defer_k's side is the run's side or NaN: the pair can cross only if this
                // sample is on the other side; then evaluate defer_k next round (generate() made
                // this the ray's last sample of the round).
                s.defer = false;
                if (side * s.defer_side < 0) {
                    s.verify = true;
                    s.has_prev = true;
                    s.prev_k = k[q];
                    s.prev_side = side;
                    s.prev_g = g;
                    return;
                }
            }
            if (s.has_prev && s.prev_k + 1 == k[q] && s.prev_side * side < 0) {
                s.hit = true;
                s.hit_ga = s.prev_g;
                s.hit_gb = g;
                r.live = false;
                return;
            }
            s.has_prev = true;
            s.prev_k = k[q];
            s.prev_side = side;
            s.prev_g = g;
        }
    }

    const TileContext& m_c;
    float m_iso;
    bool m_shade;
    ValueClasses m_sides;  // below / at or above m_iso
};

// Refines every hit of the tile (Illinois, batched over the tile's rays), then writes the tile:
// background everywhere, the (shaded) surface colour and the depth at the hits.
inline void IsoIntegrator::write(std::vector<Ray>& rays, const TileRect& t, float* rgba, float* depth,
                                 Counters& cnt) {
    const double dt = m_c.dt, tol = m_c.s->refine_tolerance * dt;
    struct Br {
        std::uint32_t id;
        IsoBracket b;
        bool active = true;
        double t_hit = 0;
    };
    std::vector<Br> br;
    std::vector<float> pts, vals;
    // A sign test (values_sided) gave some bracket ends only their side (+-inf): their values,
    // as values() gives them, in one batch.
    std::vector<float*> unknown;
    for (std::uint32_t id = 0; id < rays.size(); ++id) {
        State& s = rays[id].s;
        if (!s.hit) continue;
        for (int e = 0; e < 2; ++e) {
            float& g = e == 0 ? s.hit_ga : s.hit_gb;
            if (std::isfinite(g)) continue;
            pts.resize(pts.size() + 3);
            rays[id].point(rays[id].t0 + double(s.prev_k + e) * dt, &pts[pts.size() - 3]);
            unknown.push_back(&g);
        }
    }
    if (!unknown.empty()) {
        eval_values(*m_c.field, pts, unknown.size(), vals);
        cnt.samples += unknown.size();
        cnt.resolved += unknown.size();
        for (std::size_t q = 0; q < unknown.size(); ++q) *unknown[q] = vals[q] - m_iso;
    }
    for (std::uint32_t id = 0; id < rays.size(); ++id) {
        const State& s = rays[id].s;
        if (!s.hit) continue;
        br.push_back({id, IsoBracket::of(rays[id].t0 + double(s.prev_k) * dt, dt, s.hit_ga, s.hit_gb)});
    }
    cnt.hits += br.size();
    std::vector<double> tc(br.size());
    for (int it = 0; it < m_c.s->refine_max_iterations; ++it) {
        std::size_t n = 0;
        pts.resize(3 * br.size());
        for (std::size_t q = 0; q < br.size(); ++q) {
            Br& x = br[q];
            if (!x.active) continue;
            if (!x.b.open(tol)) {
                x.active = false;
                continue;
            }
            tc[q] = x.b.next();
            rays[x.id].point(tc[q], &pts[3 * n]);
            ++n;
        }
        if (n == 0) break;
        eval_values(*m_c.field, pts, n, vals);
        cnt.samples += n;
        cnt.refine += n;
        std::size_t v = 0;
        for (std::size_t q = 0; q < br.size(); ++q) {
            Br& x = br[q];
            if (!x.active || !x.b.open(tol)) continue;
            if (!x.b.take(tc[q], vals[v++] - m_iso)) x.active = false;  // left the domain: stop there
        }
    }
    for (Br& x : br) x.t_hit = x.b.hit();
    // Gradients at the hits (only when shading).
    std::vector<float> grads;
    if (m_shade && !br.empty()) {
        pts.resize(3 * br.size());
        for (std::size_t q = 0; q < br.size(); ++q) rays[br[q].id].point(br[q].t_hit, &pts[3 * q]);
        eval_gradients(*m_c.field, pts, br.size(), grads);
        cnt.grads += br.size();
    }
    // Background everywhere (a partial image: nothing, alpha 0), then the hits.
    static constexpr std::array<float, 4> kNone{0.0f, 0.0f, 0.0f, 0.0f};
    const auto& bg = m_c.partial ? kNone : m_c.s->background;
    for (std::size_t j = 0; j < t.h; ++j)
        for (std::size_t i = 0; i < t.w; ++i) {
            const std::size_t p = t.pixel(i, j);
            for (int c = 0; c < 4; ++c) rgba[4 * p + c] = bg[c];
            if (depth) depth[p] = std::numeric_limits<float>::infinity();
        }
    const Shading& sh = m_c.s->shading;
    const auto& col = m_c.s->surface_color;
    const glsl::vec4 k = shading_coefficients(sh.ambient, sh.diffuse, sh.specular, sh.shininess);
    const glsl::vec3 base{col[0], col[1], col[2]}, light = to_glsl(m_c.light_world);
    for (std::size_t q = 0; q < br.size(); ++q) {
        const Br& x = br[q];
        const std::size_t p = t.pixel(x.id % t.w, x.id / t.w);
        if (depth) depth[p] = float(x.t_hit);
        float* px = rgba + 4 * p;
        px[3] = 1.0f;
        if (!m_shade) {
            for (int c = 0; c < 3; ++c) px[c] = col[c];
            continue;
        }
        const glsl::vec3 dir = to_glsl(rays[x.id].d);
        const glsl::vec3 g{grads[3 * q], grads[3 * q + 1], grads[3 * q + 2]};
        const glsl::vec3 rgb = glsl::d2vr_blinn_phong(base, glsl::d2vr_surface_normal(g, dir), dir, light, k);
        px[0] = float(rgb.x);
        px[1] = float(rgb.y);
        px[2] = float(rgb.z);
    }
}

}  // namespace d2vr::detail
