// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// The generic half of the ray caster: tiles on TBB with progress and cancellation, each ray
// clipped to the field's domain, samples on the fixed grid t_k = t_near + k dt, the octree walk
// that decides which k are evaluated, wavefront rounds that send a whole tile's requests to one
// Field::values call, and the tile's output. What a mode does with its samples is a policy class
// (an "integrator", iso_integrator.hpp, dvr_integrator.hpp, mip_integrator.hpp,
// drr_integrator.hpp), a template argument of TileWalker, so the hot loop makes no virtual calls.
//
// An integrator I provides:
//   struct State;                       per-ray state; its default member initialisers are a fresh ray
//   static constexpr std::size_t kMinRequest;  fewest samples a live ray asks for per round
//   I(const TileContext&);              made per tile (may hold per-tile scratch)
//   bool walk(Ray&, Node&, Counters&);  the next octree node with the mode's cull predicate
//   void culled(Ray&, id, const Node&, ka, kb, Batch&, got, Counters&);  a culled node's samples [ka, kb)
//   void widen(const Ray&, k0&, k1&);   widens a visible run (pre-integrated DVR: one step each side)
//   void before_run(Ray&, id, Batch&, got, Counters&);  a visible run (or the walk's end) follows
//   bool first_request(Ray&, id, Batch&, got, Counters&);  a request that replaces the round's (iso)
//   std::int64_t limit_take(const Ray&, take, bool& stop);  shortens a run's request (iso)
//   bool has_request(const Ray&);       the ray still asks although its generation is done (iso)
//   void consume(std::vector<Ray>&, const Batch&, Counters&);  the round's values
//   void write(std::vector<Ray>&, const TileRect&, float* rgba, float* depth, Counters&);  the tile
// See native/src/renderer.cpp for the design notes (why the grid is fixed, how culling stays exact).
#include "camera_ray.hpp"
#include "pixel_output.hpp"

#include <d2vr/camera.hpp>
#include <d2vr/error.hpp>
#include <d2vr/field.hpp>
#include <d2vr/minmax_octree.hpp>
#include <d2vr/progress.hpp>
#include <d2vr/renderer.hpp>
#include <d2vr/view_domain.hpp>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>
#include <mutex>
#include <vector>

namespace d2vr::detail {

using Vec3 = std::array<double, 3>;

// Evaluation in pieces that keep the field's own work serial (the tiles are the parallelism).
constexpr std::size_t kEvalPiece = 512;

inline void eval_values(const Field& f, const std::vector<float>& pts, std::size_t n, std::vector<float>& out) {
    out.resize(n);
    for (std::size_t s = 0; s < n; s += kEvalPiece)
        f.values(pts.data() + 3 * s, std::min(kEvalPiece, n - s), out.data() + s);
}

// values_sided in the same pieces: rest holds 2 T floats a point (Field::values_sided).
// Returns the look-ups made.
inline double eval_values_sided(const Field& f, const std::vector<float>& pts, const std::vector<float>& rest,
                                std::size_t T, std::size_t n, const ValueClasses& classes,
                                std::vector<float>& out) {
    out.resize(n);
    double lookups = 0.0;
    for (std::size_t s = 0; s < n; s += kEvalPiece)
        lookups += f.values_sided(pts.data() + 3 * s, std::min(kEvalPiece, n - s), rest.data() + 2 * T * s,
                                  classes, out.data() + s);
    return lookups;
}

inline void eval_gradients(const Field& f, const std::vector<float>& pts, std::size_t n, std::vector<float>& out) {
    out.resize(3 * n);
    for (std::size_t s = 0; s < n; s += kEvalPiece)
        f.gradients(pts.data() + 3 * s, std::min(kEvalPiece, n - s), out.data() + 3 * s);
}

/// What a tile did (summed into RenderStats).
struct Counters {
    std::uint64_t samples = 0, refine = 0, grads = 0, visited = 0, culled = 0, leaves = 0, skipped = 0,
                  early = 0, hits = 0, in_domain = 0, boundary = 0, resolved = 0, sided = 0;
    double sided_lookups = 0;  // look-ups of the `sided` samples (the others: lookups_per_value each)
    void add(const Counters& o) {
        samples += o.samples, refine += o.refine, grads += o.grads, visited += o.visited, culled += o.culled;
        leaves += o.leaves, skipped += o.skipped, early += o.early, hits += o.hits, in_domain += o.in_domain;
        boundary += o.boundary, resolved += o.resolved, sided += o.sided, sided_lookups += o.sided_lookups;
    }
};

/// Everything constant over a render.
struct TileContext {
    const Field* field;
    CameraFrame camera;  // the render's camera, flattened once (camera_ray.hpp)
    const RenderSettings* s;
    const MinMaxOctree* tree;  // null: no culling
    double dt, inv_dt;
    Vec3 light_world;          // unit, towards the light
    std::size_t width, height;
    // Sort-last (render_partial): rays are clipped to `lattice` (the whole set's domain), so the
    // samples t_k = t_near + k dt are the unsplit render's, and each ray evaluates only the samples
    // whose z lies in the segment [z0, z1) (z1 included if closed_top), widened by `before` samples
    // (the previous sample of a step k-1 -> k: pre-integrated DVR, DRR) and `after` (the next
    // sample of a pair k, k+1: iso). `partial`: integrators write their raw per-ray state.
    const RayDomain* lattice = nullptr;
    double seg_z0 = 0, seg_z1 = 0;
    bool seg_closed_top = false, partial = false;
    std::int64_t before = 0, after = 0;
    // Seeded MIP (pixel_passes.hpp), per pixel of the image: the maximum each ray found (out,
    // -inf where none), a floor below which nodes are culled from the start (in, -inf: none), and
    // whether the floor was not beaten, so the pixel must be cast again without it (out).
    // A ray cast again starts from the maximum its first cast found (mip_start, a sample of the
    // ray, so culling below it is exact as in any walk).
    float* mip_value = nullptr;
    const float* mip_floor = nullptr;
    const float* mip_start = nullptr;
    unsigned char* mip_redo = nullptr;
};

/// A tile's pixels [x0, x0 + w) x [y0, y0 + h) of an image `width` wide, or, with `list`, the w x h
/// pixel indices list[x0 ...] (row-major: a sparse pixel lattice, or the pixels a coarse pass left
/// to refine; pixel_lattice.hpp).
struct TileRect {
    std::size_t x0, y0, w, h, width;
    const std::uint32_t* list = nullptr;
    std::size_t pixel(std::size_t i, std::size_t j) const {
        return list ? std::size_t(list[x0 + j * w + i]) : (y0 + j) * width + (x0 + i);
    }
};

enum class Phase : std::uint8_t { all, walk, done };

/// A ray of a tile: what the walker needs (where it is on the sample grid, its octree walk) and
/// the integrator's own state `s`.
template <class State>
struct TileRay {
    TileRay() {}  // user-provided, so vector<TileRay>(n) does not zero the walkers' stacks first
    Vec3 o{}, d{};
    double t0 = 0;       // t of sample 0
    double t1 = 0;       // end of the ray inside the domain
    std::int64_t n = 0;  // samples on the grid
    bool live = false, gen_done = false;
    Phase phase = Phase::done;
    std::int64_t run0 = 0, run1 = 0;  // current visible run of samples
    std::int64_t k_exit = 0;         // first sample after the octree box
    std::int64_t k_lo = 0, k_hi = 0;  // the samples this render evaluates: [k_lo, k_hi) of [0, n)
    double t_key = std::numeric_limits<double>::infinity();  // t of the segment's first own sample
    OctreeRayWalker walker;
    State s;

    // Back to the defaults above, except the walker (which start() resets): TileRay{} would
    // zero and copy the walker's stack for every ray.
    void reset() {
        t0 = t1 = 0;
        n = 0;
        live = gen_done = false;
        phase = Phase::done;
        run0 = run1 = k_exit = k_lo = k_hi = 0;
        t_key = std::numeric_limits<double>::infinity();
        s = State{};
    }

    std::int64_t first_at_or_after(double t, double inv_dt) const {
        const double x = std::ceil((t - t0) * inv_dt);
        if (!(x > double(k_lo))) return k_lo;
        return x >= double(k_hi) ? k_hi : std::int64_t(x);
    }
    /// The point of sample k (computed in double, rounded to float: the same float with or
    /// without culling).
    void point(double t, float* p) const {
        for (int a = 0; a < 3; ++a) p[a] = float(o[a] + t * d[a]);
    }
};

/// Per-tile batch of sample requests.
struct Batch {
    std::vector<std::int64_t> k;       // sample index
    std::vector<std::uint32_t> ray;    // owning ray (index in the tile)
    std::vector<std::size_t> begin;    // per ray: first request in this round
    std::vector<std::size_t> count;    // per ray: number of requests in this round
    std::vector<float> pts, vals;
    std::vector<float> rest;  // sign tests: each point's leaf's rest bounds (Field::values_sided)

    void emit(std::uint32_t id, std::int64_t kk, std::size_t& got) {
        k.push_back(kk);
        ray.push_back(id);
        ++got;
    }
};

/// MIP and DRR output (pixel_output.hpp), with the render's background and value window.
inline void write_value_pixel(float* px, bool any, double v, const RenderSettings& s) {
    value_pixel(px, any, v, s.background.data(), s.value_window[0], s.value_window[1]);
}

/// DVR output (pixel_output.hpp): the premultiplied colour C and transmittance T over the background.
inline void write_dvr_pixel(float* px, const float* C, float T, const RenderSettings& s) {
    dvr_pixel(px, C, T, s.background.data());
}

/// Integrator-independent defaults for the hooks most modes do not need.
struct IntegratorDefaults {
    /// The value classes (value_classes.hpp) that are all the mode needs of a sample's value,
    /// or null where it needs the values: with them, values come from Field::values_sided where
    /// the octree carries view stages.
    const ValueClasses* value_classes() const { return nullptr; }
    /// Called once per ray after its set-up, with its pixel (index in the image).
    template <class Ray>
    void start(Ray&, std::size_t) {}
    template <class Ray>
    void culled(Ray&, std::uint32_t, const OctreeRayWalker::Node&, std::int64_t ka, std::int64_t kb, Batch&,
                std::size_t&, Counters& cnt) {
        cnt.skipped += std::uint64_t(std::max<std::int64_t>(0, kb - ka));
    }
    template <class Ray>
    void widen(const Ray&, std::int64_t&, std::int64_t&) {}
    template <class Ray>
    void before_run(Ray&, std::uint32_t, Batch&, std::size_t&, Counters&) {}
    template <class Ray>
    bool first_request(Ray&, std::uint32_t, Batch&, std::size_t&, Counters&) {
        return false;
    }
    template <class Ray>
    std::int64_t limit_take(const Ray&, std::int64_t take, bool& stop) {
        stop = false;
        return take;
    }
    template <class Ray>
    bool has_request(const Ray&) {
        return false;
    }
};

/// One tile of rays marched in wavefront rounds, the integrator I deciding what samples mean.
template <class I>
class TileWalker {
public:
    using Ray = TileRay<typename I::State>;

    TileWalker(const TileContext& c, Counters& cnt) : m_c(c), m_cnt(cnt), m_i(c), m_classes(m_i.value_classes()) {}

    void render(const TileRect& t, float* rgba, float* depth) {
        const std::size_t nr = t.w * t.h;
        std::vector<Ray> rays(nr);
        for (std::size_t j = 0; j < t.h; ++j)
            for (std::size_t i = 0; i < t.w; ++i) {
                const std::size_t p = t.pixel(i, j);
                setup_ray(rays[j * t.w + i], p);
            }

        const std::size_t max_req = m_c.s->samples_per_batch;
        Batch& b = m_b;
        b.begin.assign(nr, 0);
        b.count.assign(nr, 0);
        // Rays advance in rounds; each round's requests go to one values() call of about
        // kBatchTarget points (vectorised across rays). A ray asks for target / live samples, at
        // least I::kMinRequest (iso and DVR: 1, no look-ahead wasted past a hit or a termination
        // while many rays are live; MIP, DRR: 16, every sample is needed anyway), at most
        // samples_per_batch.
        constexpr std::size_t kBatchTarget = 256;
        const std::size_t min_req = I::kMinRequest;
        std::vector<std::uint32_t> live;
        for (std::uint32_t id = 0; id < nr; ++id)
            if (rays[id].live) live.push_back(id);
        for (;;) {
            b.k.clear();
            b.ray.clear();
            std::size_t kept = 0;
            const std::size_t want = live.empty() ? 1
                                                  : std::clamp((kBatchTarget + live.size() - 1) / live.size(),
                                                               std::min(min_req, max_req), max_req);
            for (std::uint32_t id : live) b.count[id] = 0;
            for (std::uint32_t id : live) {
                Ray& r = rays[id];
                if (!r.live) continue;
                if (r.gen_done && !m_i.has_request(r)) {
                    r.live = false;
                    continue;
                }
                b.begin[id] = b.k.size();
                generate(r, id, want);
                b.count[id] = b.k.size() - b.begin[id];
                if (b.count[id] == 0) {
                    r.live = false;
                    continue;
                }
                live[kept++] = id;
            }
            live.resize(kept);
            const std::size_t n = b.k.size();
            if (n == 0) break;
            b.pts.resize(3 * n);
            for (std::size_t q = 0; q < n; ++q) {
                const Ray& r = rays[b.ray[q]];
                r.point(r.t0 + double(b.k[q]) * m_c.dt, &b.pts[3 * q]);
            }
            if (m_classes && !m_sided_off && m_c.tree && !m_c.tree->stage_ends().empty()) {
                eval_sided(b, n, *m_classes);
            } else {
                eval_values(*m_c.field, b.pts, n, b.vals);
            }
            m_cnt.samples += n;
            m_i.consume(rays, b, m_cnt);
        }
        m_i.write(rays, t, rgba, depth, m_cnt);
    }

private:
    // The batch's values by sign tests against `classes`. Each point's rest bounds are those of
    // the octree leaf holding it (any leaf whose widened cell holds a point bounds it; the cell is
    // found in double from the float point).
    void eval_sided(Batch& b, std::size_t n, const ValueClasses& classes) {
        const MinMaxOctree& tree = *m_c.tree;
        const std::size_t T = tree.stage_ends().size(), cells = tree.cells_per_axis(tree.depth());
        const Aabb& box = tree.box();
        const std::array<double, 3>& h = tree.cell_sizes()[tree.depth()];
        b.rest.resize(2 * T * n);
        for (std::size_t q = 0; q < n; ++q) {
            std::size_t c[3];
            for (int a = 0; a < 3; ++a) {
                const double x = std::floor((double(b.pts[3 * q + a]) - box.lo[a]) / h[a]);
                c[a] = x > 0 ? std::min(std::size_t(x), cells - 1) : 0;  // NaN and below: cell 0
            }
            tree.leaf_rest(c[0], c[1], c[2], &b.rest[2 * T * q]);
        }
        const double made = eval_values_sided(*m_c.field, b.pts, b.rest, T, n, classes, b.vals);
        m_cnt.sided_lookups += made;
        m_cnt.sided += n;
        // The stages cost more per look-up than one pass over all views (fewer neighbours share
        // row windows once decided lanes are compacted out), so they pay only where they save
        // enough: a tile whose first kSidedProbe samples saved less than 1 - kSidedKeep of their
        // look-ups sums the rest of its samples over all views at once.
        m_sided_made += made;
        m_sided_full += double(n) * m_c.field->lookups_per_value();
        m_sided_samples += n;
        if (m_sided_samples >= kSidedProbe && m_sided_made > kSidedKeep * m_sided_full) m_sided_off = true;
    }

    void setup_ray(Ray& r, std::size_t p) {  // p: the pixel's index in the image
        // Camera::ray(i, j): the pixel centre's ray.
        const FrameRay ray = camera_ray_at(m_c.camera, double(p % m_c.width) + 0.5, double(p / m_c.width) + 0.5);
        double t0 = ray.t_min, t1 = ray.t_max;
        r.reset();
        r.o = {ray.o[0], ray.o[1], ray.o[2]};
        r.d = {ray.d[0], ray.d[1], ray.d[2]};
        const bool in = m_c.lattice ? m_c.lattice->clip_ray(r.o, r.d, t0, t1) : m_c.field->clip_ray(r.o, r.d, t0, t1);
        if (!in || !(t1 >= t0)) return;
        r.t0 = t0;
        r.t1 = t1;
        const double steps = std::floor((t1 - t0) / m_c.dt);
        r.n = std::int64_t(std::min(steps, 1e9)) + 1;
        r.k_lo = 0;
        r.k_hi = r.n;
        if (m_c.lattice && !restrict_to_segment(r)) return;
        ++m_cnt.in_domain;
        r.live = true;
        if (m_c.tree && r.walker.start(*m_c.tree, r.o, r.d, t0, t1)) {
            r.k_exit = r.first_at_or_after(r.walker.t_exit(), m_c.inv_dt);
            // Samples before the octree box (only from rounding: the domain lies inside the box).
            r.run0 = r.k_lo;
            r.run1 = r.first_at_or_after(r.walker.t_enter(), m_c.inv_dt);
            r.phase = Phase::walk;
        } else {
            r.phase = Phase::all;
        }
        m_i.start(r, p);
    }

    // The samples whose z lies in the segment: [ka, kb) of [0, n) (z is monotonic along the ray,
    // so each bound is a binary search on the sample's own z, computed as point() computes it),
    // widened by before / after. False if the ray has none there.
    bool restrict_to_segment(Ray& r) const {
        const double z0 = m_c.seg_z0, z1 = m_c.seg_z1, oz = r.o[2], dz = r.d[2];
        auto z_of = [&](std::int64_t k) { return oz + (r.t0 + double(k) * m_c.dt) * dz; };
        auto below_top = [&](double z) { return m_c.seg_closed_top ? z <= z1 : z < z1; };
        auto first = [&](auto&& pred) {  // the first k in [0, n] with pred(k) (pred monotonic)
            std::int64_t lo = 0, hi = r.n;
            while (lo < hi) {
                const std::int64_t mid = lo + (hi - lo) / 2;
                if (pred(mid)) hi = mid;
                else lo = mid + 1;
            }
            return lo;
        };
        std::int64_t ka = 0, kb = 0;
        if (dz > 0) {
            ka = first([&](std::int64_t k) { return z_of(k) >= z0; });
            kb = first([&](std::int64_t k) { return !below_top(z_of(k)); });
        } else if (dz < 0) {
            ka = first([&](std::int64_t k) { return below_top(z_of(k)); });
            kb = first([&](std::int64_t k) { return z_of(k) < z0; });
        } else {
            const bool own = oz >= z0 && below_top(oz);
            kb = own ? r.n : 0;
        }
        if (!(ka < kb)) return false;
        r.t_key = r.t0 + double(ka) * m_c.dt;
        r.k_lo = std::max<std::int64_t>(0, ka - m_c.before);
        r.k_hi = std::min<std::int64_t>(r.n, kb + m_c.after);
        return true;
    }

    // The next run of samples to evaluate, from the octree walk; false when the ray has no more.
    bool next_run(Ray& r, std::uint32_t id, std::size_t& got) {
        switch (r.phase) {
            case Phase::all:
                r.run0 = r.k_lo;
                r.run1 = r.k_hi;
                r.phase = Phase::done;
                return true;
            case Phase::walk: {
                OctreeRayWalker::Node node;
                for (;;) {
                    if (!m_i.walk(r, node, m_cnt)) {
                        m_i.before_run(r, id, m_b, got, m_cnt);
                        std::int64_t k0 = std::max(r.k_exit, r.k_lo), k1 = r.k_hi;
                        m_i.widen(r, k0, k1);
                        r.run0 = k0;
                        r.run1 = k1;
                        r.phase = Phase::done;
                        return true;
                    }
                    const std::int64_t ka = r.first_at_or_after(node.t0, m_c.inv_dt);
                    const std::int64_t kb = r.first_at_or_after(node.t1, m_c.inv_dt);
                    if (node.culled) {
                        ++m_cnt.culled;
                        m_i.culled(r, id, node, ka, kb, m_b, got, m_cnt);
                        continue;
                    }
                    ++m_cnt.leaves;  // (a visible leaf, or a node whose subtree is all visible)
                    std::int64_t k0 = ka, k1 = kb;
                    m_i.widen(r, k0, k1);
                    if (k1 <= k0) continue;
                    m_i.before_run(r, id, m_b, got, m_cnt);
                    r.run0 = k0;
                    r.run1 = k1;
                    return true;
                }
            }
            case Phase::done: return false;
        }
        return false;
    }

    void generate(Ray& r, std::uint32_t id, std::size_t want) {
        std::size_t got = 0;
        if (m_i.first_request(r, id, m_b, got, m_cnt)) return;
        while (got < want) {
            if (r.run0 < r.run1) {
                bool stop = false;
                const std::int64_t take =
                    m_i.limit_take(r, std::min<std::int64_t>(r.run1 - r.run0, std::int64_t(want - got)), stop);
                for (std::int64_t q = 0; q < take; ++q) m_b.emit(id, r.run0 + q, got);
                r.run0 += take;
                if (stop) break;
                continue;
            }
            if (!next_run(r, id, got)) {
                r.gen_done = true;
                return;
            }
        }
        if (r.run0 >= r.run1 && r.phase == Phase::done) r.gen_done = true;
    }

    const TileContext& m_c;
    Counters& m_cnt;
    I m_i;
    const ValueClasses* m_classes;  // the integrator's (null: it needs the values)
    static constexpr std::size_t kSidedProbe = 1024;
    static constexpr double kSidedKeep = 0.8;
    double m_sided_made = 0, m_sided_full = 0;  // look-ups the sign tests made, and would have without
    std::size_t m_sided_samples = 0;
    bool m_sided_off = false;
    Batch m_b;
};

/// Renders `tiles` with integrator I on TBB: the cancel flag is polled and the progress callback
/// called (in order, rising to 1) once per tile. Returns the summed counters.
template <class I>
Counters render_rects(const TileContext& c, RenderImage& img, const std::vector<TileRect>& tiles,
                      const ProgressCallback& progress, const std::atomic<bool>* cancel) {
    const std::size_t ntiles = tiles.size();
    std::atomic<std::size_t> done{0};
    std::atomic<bool> stop{false};
    std::mutex mtx;
    Counters total;
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, ntiles, 1), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t tile = r.begin(); tile < r.end(); ++tile) {
            if (stop.load(std::memory_order_relaxed) || (cancel && cancel->load(std::memory_order_relaxed))) {
                stop = true;
                throw_error<Cancelled>("render: cancelled after ", done.load(), " of ", ntiles, " tiles");
            }
            Counters cnt;
            TileWalker<I> tw(c, cnt);
            tw.render(tiles[tile], img.rgba.data(), img.depth.empty() ? nullptr : img.depth.data());
            // Count under the lock that orders the callbacks, so the fractions reported rise
            // monotonically and the last one is 1 (counted outside it, a tile finishing just
            // before the last could report after it).
            std::lock_guard<std::mutex> lock(mtx);
            const std::size_t now_done = done.fetch_add(1) + 1;
            total.add(cnt);
            if (progress && !stop.load()) {
                if (!progress(double(now_done) / double(ntiles))) {
                    stop = true;
                    throw_error<Cancelled>("render: cancelled by the progress callback after ", now_done, " of ",
                                           ntiles, " tiles");
                }
            }
        }
    });
    return total;
}

/// The image's tile_size^2 tiles, row-major.
inline std::vector<TileRect> image_tiles(std::size_t W, std::size_t H, std::size_t ts) {
    std::vector<TileRect> tiles;
    for (std::size_t y0 = 0; y0 < H; y0 += ts)
        for (std::size_t x0 = 0; x0 < W; x0 += ts) tiles.push_back({x0, y0, std::min(ts, W - x0), std::min(ts, H - y0), W});
    return tiles;
}

}  // namespace d2vr::detail
