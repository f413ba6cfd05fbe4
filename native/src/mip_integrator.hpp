// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Maximum intensity projection integrator (a TileWalker policy): the largest finite sample along
// the ray; rgb = that value (through value_window if set), alpha = 1 where the ray met the domain.
// With the octree (culling = on), a node is skipped when nothing in it can raise the maximum found
// so far, or the ray's floor (TileContext::mip_floor, a seeded render): then the ray's maximum is
// exact if it beats the floor (every skipped node held values <= floor < maximum), and otherwise
// the pixel is flagged for a cast without floor (TileContext::mip_redo).
#include "tile_walker.hpp"

namespace d2vr::detail {

class MipIntegrator : public IntegratorDefaults {
public:
    struct State {
        float vmax = -std::numeric_limits<float>::infinity();
        float floor = -std::numeric_limits<float>::infinity();
        bool any = false;
    };
    using Ray = TileRay<State>;
    static constexpr std::size_t kMinRequest = 16;  // every sample is needed anyway

    explicit MipIntegrator(const TileContext& c) : m_c(c) {}

    void start(Ray& r, std::size_t pixel) {
        if (m_c.mip_floor) r.s.floor = m_c.mip_floor[pixel];
        if (m_c.mip_start && m_c.mip_start[pixel] > -std::numeric_limits<float>::infinity()) {
            r.s.vmax = m_c.mip_start[pixel];
            r.s.any = true;
        }
    }

    bool walk(Ray& r, OctreeRayWalker::Node& node, Counters& cnt) {
        const float m = std::max(r.s.vmax, r.s.floor);
        return r.walker.next([m](float lo, float hi) { return !(lo <= hi) || hi <= m; }, node, cnt.visited);
    }

    void consume(std::vector<Ray>& rays, const Batch& b, Counters&) {
        for (std::uint32_t id = 0; id < rays.size(); ++id) {
            if (b.count[id] == 0) continue;
            State& s = rays[id].s;
            const float* v = &b.vals[b.begin[id]];
            for (std::size_t q = 0, n = b.count[id]; q < n; ++q)
                if (v[q] == v[q]) {
                    s.any = true;
                    s.vmax = std::max(s.vmax, v[q]);
                }
        }
    }

    void write(std::vector<Ray>& rays, const TileRect& t, float* rgba, float* depth, Counters&) {
        for (std::size_t j = 0; j < t.h; ++j)
            for (std::size_t i = 0; i < t.w; ++i) {
                const State& s = rays[j * t.w + i].s;
                if (m_c.partial) {  // (max, any): PartialImage
                    float* px = rgba + 4 * t.pixel(i, j);
                    px[0] = s.any ? s.vmax : 0.0f, px[1] = s.any ? 1.0f : 0.0f, px[2] = px[3] = 0.0f;
                    depth[t.pixel(i, j)] = float(rays[j * t.w + i].t_key);
                    continue;
                }
                const std::size_t p = t.pixel(i, j);
                if (m_c.mip_value) m_c.mip_value[p] = s.any ? s.vmax : -std::numeric_limits<float>::infinity();
                if (m_c.mip_redo && s.floor > -std::numeric_limits<float>::infinity() && !(s.any && s.vmax > s.floor))
                    m_c.mip_redo[p] = 1;
                write_value_pixel(rgba + 4 * p, s.any, double(s.vmax), *m_c.s);
            }
    }

private:
    const TileContext& m_c;
};

}  // namespace d2vr::detail
