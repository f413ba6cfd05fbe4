// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Direct volume rendering integrator (a TileWalker policy): emission-absorption front to back,
// alpha_k = 1 - exp(-sigma dt), C += T alpha c, T *= 1 - alpha, with sigma, c the transfer
// function at sample k (point) or its exact mean over [f_k, f_k+1] (pre-integrated, the step
// k -> k+1); optionally Blinn-Phong shaded (shading.hpp); rays stop once T <= 1 - early_termination.
// With the octree, nodes where the transfer function is transparent are skipped (alpha = 0 exactly
// there); pre-integration widens each visible run by one sample on each side (the steps into and
// out of it).
#include "shading.hpp"
#include "tile_walker.hpp"

namespace d2vr::detail {

class DvrIntegrator : public IntegratorDefaults {
public:
    struct State {
        float T = 1.0f, C[3] = {0, 0, 0};
        bool terminated = false;
        // the previous sample on the grid (pre-integration's step start)
        float last_v = 0.0f;
        std::int64_t last_k = -2;
    };
    using Ray = TileRay<State>;
    static constexpr std::size_t kMinRequest = 1;

    explicit DvrIntegrator(const TileContext& c)
        : m_c(c),
          m_tf(c.s->transfer),
          m_pre(c.s->preintegrated),
          m_shade(c.s->dvr_shade),
          m_et_transmittance(float(1.0 - c.s->early_termination)) {}

    // Point classification needs a sample's value only through the transfer function: a sample
    // in one of its transparent or constant ranges may come as that range's proxy value. (The
    // pre-integrated step k -> k+1 needs both values themselves.)
    const ValueClasses* value_classes() const {
        return !m_pre && m_tf.point_classes().n > 0 ? &m_tf.point_classes() : nullptr;
    }

    bool walk(Ray& r, OctreeRayWalker::Node& node, Counters& cnt) {
        const TransferFunction& tf = m_tf;
        // A node whose whole range has extinction has no invisible part: no descent.
        return r.walker.next([&tf](float lo, float hi) { return tf.max_sigma(lo, hi) == 0.0f; },
                             [&tf](float lo, float hi) { return tf.min_sigma(lo, hi) > 0.0f; }, node, cnt.visited);
    }

    // Pre-integrated DVR integrates steps k -> k+1, so a visible run needs the samples on both
    // sides of it too (even a leaf no sample falls in: the step across it); r.run0 is where the
    // previous run ended. Steps between two culled samples stay invisible: consecutive culled nodes
    // along the ray share a boundary point, whose value lies in both nodes' (conservative) bounds,
    // so their transparent ranges overlap and cover the step's [f_k, f_k+1].
    void widen(const Ray& r, std::int64_t& k0, std::int64_t& k1) {
        if (!m_pre) return;
        k0 = std::max(k0 - 1, r.run0);
        k1 = std::min(k1 + 1, r.k_hi);
    }

    // Pass 1: opacities and where each ray stops (depends on alpha only), then (if shading)
    // gradients of the samples that contribute, then pass 2: colours.
    void consume(std::vector<Ray>& rays, const Batch& b, Counters& cnt) {
        const std::size_t n = b.k.size(), nr = rays.size();
        const float dt = float(m_c.dt);
        m_rgba.resize(4 * n);  // r, g, b, alpha per sample
        m_shade_idx.clear();
        std::vector<std::size_t> used(nr, 0);
        for (std::uint32_t id = 0; id < nr; ++id) {
            if (b.count[id] == 0) continue;
            State& s = rays[id].s;
            float T = s.T;
            std::size_t q = b.begin[id], e = q + b.count[id];
            for (; q < e; ++q) {
                float* x = &m_rgba[4 * q];
                if (m_pre) {
                    // The step from the previous sample on the grid (if adjacent) to this one.
                    if (s.last_k + 1 == b.k[q])
                        m_tf.segment(s.last_v, b.vals[q], x);
                    else
                        x[0] = x[1] = x[2] = x[3] = 0.0f;
                    s.last_k = b.k[q];
                    s.last_v = b.vals[q];
                } else {
                    m_tf.lookup(b.vals[q], x);
                }
                const float alpha = 1.0f - std::exp(-x[3] * dt);
                x[3] = alpha;
                if (alpha > 0.0f) {
                    if (m_shade) m_shade_idx.push_back(std::uint32_t(q));
                    T *= 1.0f - alpha;
                    if (T <= m_et_transmittance) {
                        ++q;
                        break;
                    }
                }
            }
            used[id] = q - b.begin[id];
        }
        if (m_shade && !m_shade_idx.empty()) shade(rays, b, cnt);
        for (std::uint32_t id = 0; id < nr; ++id) {
            if (b.count[id] == 0) continue;
            Ray& r = rays[id];
            State& s = r.s;
            const std::size_t q0 = b.begin[id], e = q0 + used[id];
            for (std::size_t q = q0; q < e; ++q) {
                const float* x = &m_rgba[4 * q];
                const float alpha = x[3];
                if (alpha > 0.0f) {
                    const float w = s.T * alpha;
                    s.C[0] += w * x[0];
                    s.C[1] += w * x[1];
                    s.C[2] += w * x[2];
                    s.T *= 1.0f - alpha;
                }
            }
            if (s.T <= m_et_transmittance) {
                s.terminated = true;
                r.live = false;
                const bool more = used[id] < b.count[id] || !r.gen_done;
                if (more) ++cnt.early;
            }
        }
    }

    void write(std::vector<Ray>& rays, const TileRect& t, float*rgba, float* depth, Counters&) {
        for (std::size_t j = 0; j < t.h; ++j)
            for (std::size_t i = 0; i < t.w; ++i) {
                const Ray& r = rays[j * t.w + i];
                const State& s = r.s;
                float* px = rgba + 4 * t.pixel(i, j);
                float C[3] = {s.C[0], s.C[1], s.C[2]}, T = s.T;
                if (m_pre && !s.terminated && r.n > 0 && s.last_k == r.n - 1) {
                    // Pre-integration: the last sample to the domain's exit (less than a step) with
                    // that sample's value, so the ray's whole interval is integrated (a ray with a
                    // single sample too).
                    const double t_last = r.t0 + double(r.n - 1) * m_c.dt;
                    const float ds = float(std::max(0.0, r.t1 - t_last));
                    float e[4];
                    m_tf.lookup(s.last_v, e);
                    const float a = 1.0f - std::exp(-e[3] * ds);
                    for (int c = 0; c < 3; ++c) C[c] += T * a * e[c];
                    T *= 1.0f - a;
                }
                if (m_c.partial) {  // (C, T) and the segment's first t: PartialImage
                    px[0] = C[0], px[1] = C[1], px[2] = C[2], px[3] = T;
                    depth[t.pixel(i, j)] = float(r.t_key);
                    continue;
                }
                write_dvr_pixel(px, C, T, *m_c.s);
            }
    }

private:
    // Blinn-Phong (shading.hpp) on the colours of the samples that contribute. A sample where the
    // gradient vanishes (a homogeneous region: no surface to light) keeps its unshaded colour.
    void shade(const std::vector<Ray>& rays, const Batch& b, Counters& cnt) {
        std::vector<float> gp(3 * m_shade_idx.size());
        for (std::size_t s = 0; s < m_shade_idx.size(); ++s)
            for (int a = 0; a < 3; ++a) gp[3 * s + a] = b.pts[3 * m_shade_idx[s] + a];
        eval_gradients(*m_c.field, gp, m_shade_idx.size(), m_grads);
        cnt.grads += m_shade_idx.size();
        const Shading& sh = m_c.s->shading;
        const glsl::vec4 k = shading_coefficients(sh.ambient, sh.diffuse, sh.specular, sh.shininess);
        const glsl::vec3 light = to_glsl(m_c.light_world);
        for (std::size_t s = 0; s < m_shade_idx.size(); ++s) {
            const std::uint32_t q = m_shade_idx[s];
            const glsl::vec3 g{m_grads[3 * s], m_grads[3 * s + 1], m_grads[3 * s + 2]};
            const double len = glsl::length(g);
            if (!(len > 0 && std::isfinite(len))) continue;
            float* x = &m_rgba[4 * q];
            const glsl::vec3 rgb = glsl::d2vr_blinn_phong(glsl::vec3{x[0], x[1], x[2]}, g / len,
                                                          to_glsl(rays[b.ray[q]].d), light, k);
            x[0] = float(rgb.x);
            x[1] = float(rgb.y);
            x[2] = float(rgb.z);
        }
    }

    const TileContext& m_c;
    const TransferFunction& m_tf;
    bool m_pre, m_shade;
    float m_et_transmittance;  // stop once T <= this (1 - early_termination)
    std::vector<float> m_rgba, m_grads;
    std::vector<std::uint32_t> m_shade_idx;
};

}  // namespace d2vr::detail
