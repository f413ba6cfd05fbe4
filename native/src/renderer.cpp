// SPDX-License-Identifier: GPL-3.0-or-later
// The ray caster. Work is organised so a D2VR sample's K look-ups stay vectorised:
//  - tiles (tile_size^2 rays) run in parallel on TBB; inside a tile the rays advance together in
//    "wavefront" rounds: every live ray asks for its next samples (about 256 / live rays of them,
//    so one sample each while the tile is full), all requests of the tile go to ONE Field::values
//    call (vectorised across rays), and each ray then consumes its values in order. Rays that hit
//    or terminate waste nothing while the tile is full, and little once few rays are left.
//  - samples sit on the fixed grid t_k = t_near + k dt (points computed in double, then rounded
//    to float), so with or without culling a sample k is the very same float point and gives the
//    very same value: images with and without the octree are equal, not merely close.
//  - the octree walk decides which k are evaluated. DVR/MIP skip culled nodes outright (alpha = 0
//    exactly there / no sample can raise the maximum). The isosurface needs more care, because the
//    crossing test compares consecutive samples: a culled node has all its values on one known side
//    of the iso value (or none, if empty), so consecutive culled nodes with compatible sides are
//    merged into one run and only the run's first and last samples are evaluated. Every pair
//    (k, k+1) that could change sign then has both values, and interior pairs of a run cannot.
//  - iso refinement (Illinois) and gradients at the hits are batched over the tile's rays.
//  - pre-integrated DVR composites steps between consecutive samples, so each visible run is
//    widened by one sample on each side (the steps into and out of it); see next_run.
#include <d2vr/error.hpp>
#include <d2vr/grid_field.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/renderer.hpp>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <mutex>

namespace d2vr {

// ---------------------------------------------------------------------------------------------
// Names and validation

RenderMode parse_render_mode(const std::string& name) {
    std::string s = name;
    std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return char(std::tolower(c)); });
    if (s == "iso" || s == "isosurface") return RenderMode::isosurface;
    if (s == "dvr") return RenderMode::dvr;
    if (s == "mip") return RenderMode::mip;
    if (s == "drr" || s == "line-integral" || s == "line_integral") return RenderMode::drr;
    throw_error<InvalidArgument>("RenderSettings.mode: unknown mode; expected one of iso, dvr, mip, drr, got '",
                                 name, "'");
}

std::string to_string(RenderMode m) {
    switch (m) {
        case RenderMode::isosurface: return "iso";
        case RenderMode::dvr: return "dvr";
        case RenderMode::mip: return "mip";
        case RenderMode::drr: return "drr";
    }
    return "?";
}

CullingPolicy parse_culling_policy(const std::string& name) {
    if (name == "auto" || name == "automatic") return CullingPolicy::automatic;
    if (name == "off" || name == "false" || name == "none") return CullingPolicy::off;
    if (name == "on" || name == "true") return CullingPolicy::on;
    throw_error<InvalidArgument>("RenderSettings.culling: unknown policy; expected one of auto, on, off, got '",
                                 name, "'");
}

std::string to_string(CullingPolicy c) {
    return c == CullingPolicy::automatic ? "auto" : c == CullingPolicy::on ? "on" : "off";
}

void RenderSettings::validate() const {
    const char* w = "RenderSettings.validate";
    if (!(step_mm >= 0) || !std::isfinite(step_mm))
        throw_error<InvalidArgument>(w, ": step_mm must be >= 0 (0 = automatic) and finite; got ", step_mm);
    if (!std::isfinite(iso_value))
        throw_error<InvalidArgument>(w, ": iso_value must be finite; got ", iso_value);
    if (!(refine_tolerance > 0 && refine_tolerance <= 1))
        throw_error<InvalidArgument>(w, ": refine_tolerance must be in (0, 1] (fraction of the step); got ",
                                     refine_tolerance);
    if (refine_max_iterations < 0 || refine_max_iterations > 200)
        throw_error<InvalidArgument>(w, ": refine_max_iterations must be in 0..200; got ", refine_max_iterations);
    if (!(early_termination > 0 && early_termination <= 1))
        throw_error<InvalidArgument>(w, ": early_termination must be in (0, 1]; got ", early_termination);
    if (tile_size < 1 || tile_size > 1024)
        throw_error<InvalidArgument>(w, ": tile_size must be in 1..1024; got ", tile_size);
    if (samples_per_batch < 1 || samples_per_batch > 4096)
        throw_error<InvalidArgument>(w, ": samples_per_batch must be in 1..4096; got ", samples_per_batch);
    if (octree_depth < 0 || octree_depth > MinMaxOctree::kMaxDepth)
        throw_error<InvalidArgument>(w, ": octree_depth must be in 0..", MinMaxOctree::kMaxDepth,
                                     " (0 = automatic); got ", octree_depth);
    if (!(shading.shininess >= 0))
        throw_error<InvalidArgument>(w, ": shading.shininess must be >= 0; got ", shading.shininess);
    if (!std::isfinite(value_window[0]) || !std::isfinite(value_window[1]))
        throw_error<InvalidArgument>(w, ": value_window must be finite; got [", value_window[0], ", ",
                                     value_window[1], "]");
    // Premultiplied RGBA composited as C + T * background: a NaN would fill every pixel a ray
    // leaves transparent, and alpha outside [0, 1] is not an opacity (colour may exceed 1: HDR).
    if (!std::isfinite(background[0]) || !std::isfinite(background[1]) || !std::isfinite(background[2]) ||
        !(background[3] >= 0.0f && background[3] <= 1.0f))
        throw_error<InvalidArgument>(w, ": background must be finite premultiplied RGBA with alpha in [0, 1]; got (",
                                     background[0], ", ", background[1], ", ", background[2], ", ", background[3], ")");
    for (int c = 0; c < 3; ++c)
        if (!std::isfinite(surface_color[c]) || !std::isfinite(shading.light_camera[c]))
            throw_error<InvalidArgument>(w, ": surface_color and light_camera must be finite; got (", surface_color[0],
                                         ", ", surface_color[1], ", ", surface_color[2], ") and (",
                                         shading.light_camera[0], ", ", shading.light_camera[1], ", ",
                                         shading.light_camera[2], ")");
}

double default_step_mm(const Field& field) {
    const double t = field.sampling_pitch_mm();
    if (t > 0 && std::isfinite(t)) return 0.5 * t;
    const auto s = field.bounds().size();
    const double diag = std::sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
    return diag > 0 ? diag / 256.0 : 1.0;
}

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

using Vec3 = std::array<double, 3>;

// Evaluation in pieces that keep the field's own work serial (the tiles are the parallelism).
constexpr std::size_t kEvalPiece = 512;

void eval_values(const Field& f, const std::vector<float>& pts, std::size_t n, std::vector<float>& out) {
    out.resize(n);
    for (std::size_t s = 0; s < n; s += kEvalPiece)
        f.values(pts.data() + 3 * s, std::min(kEvalPiece, n - s), out.data() + s);
}

void eval_gradients(const Field& f, const std::vector<float>& pts, std::size_t n, std::vector<float>& out) {
    out.resize(3 * n);
    for (std::size_t s = 0; s < n; s += kEvalPiece)
        f.gradients(pts.data() + 3 * s, std::min(kEvalPiece, n - s), out.data() + 3 * s);
}

struct Counters {
    std::uint64_t samples = 0, refine = 0, grads = 0, visited = 0, culled = 0, leaves = 0, skipped = 0,
                  early = 0, hits = 0, in_domain = 0, boundary = 0;
    void add(const Counters& o) {
        samples += o.samples, refine += o.refine, grads += o.grads, visited += o.visited, culled += o.culled;
        leaves += o.leaves, skipped += o.skipped, early += o.early, hits += o.hits, in_domain += o.in_domain;
        boundary += o.boundary;
    }
};

// Everything constant over a render.
struct Context {
    const Field* field;
    const Camera* camera;
    const RenderSettings* s;
    const MinMaxOctree* tree;  // null: no culling
    RenderMode mode;
    double dt, inv_dt;
    float iso;
    float et_transmittance;  // stop DVR once T <= this (1 - early_termination)
    bool shade_iso, shade_dvr;
    Vec3 light_world;        // unit, towards the light
    std::size_t width, height;
};

int side_of(float g) { return g == g ? (g >= 0.0f ? 1 : -1) : 0; }

enum class Phase : std::uint8_t { all, walk, done };

struct RayState {
    RayState() {}  // user-provided, so vector<RayState>(n) does not zero the walkers' stacks first
    Vec3 o{}, d{};
    double t0 = 0;       // t of sample 0
    double t1 = 0;       // end of the ray inside the domain
    std::int64_t n = 0;  // samples on the grid
    bool live = false, gen_done = false;
    Phase phase = Phase::done;
    std::int64_t run0 = 0, run1 = 0;  // current visible run of samples
    std::int64_t k_exit = 0;         // first sample after the octree box
    OctreeRayWalker walker;
    // iso: pending merged culled run
    bool pend = false;
    int pend_side = 0;
    std::int64_t pend0 = 0, pend1 = 0;
    // iso: a culled run's last sample, evaluated only if the sample after it is on the other side
    bool defer = false, verify = false;
    int defer_side = 0;
    std::int64_t defer_k = 0;
    // iso
    bool has_prev = false, hit = false;
    int prev_side = 0;
    std::int64_t prev_k = 0;
    float prev_g = 0, hit_ga = 0, hit_gb = 0;
    // dvr
    float T = 1.0f, C[3] = {0, 0, 0};
    bool terminated = false;
    // mip / drr (last_v, last_k: also the previous sample of pre-integrated dvr)
    float vmax = -std::numeric_limits<float>::infinity();
    bool any = false;
    double sum = 0.0;
    float last_v = 0.0f;
    std::int64_t last_k = -2;

    // Back to the defaults above, except the walker (which start() resets): RayState{} would
    // zero and copy the walker's stack for every ray.
    void reset() {
        t0 = t1 = 0;
        n = 0;
        live = gen_done = false;
        phase = Phase::done;
        run0 = run1 = k_exit = 0;
        pend = false;
        pend_side = 0;
        pend0 = pend1 = 0;
        defer = verify = false;
        defer_side = 0;
        defer_k = 0;
        has_prev = hit = false;
        prev_side = 0;
        prev_k = 0;
        prev_g = hit_ga = hit_gb = 0;
        T = 1.0f;
        C[0] = C[1] = C[2] = 0.0f;
        terminated = false;
        vmax = -std::numeric_limits<float>::infinity();
        any = false;
        sum = 0.0;
        last_v = 0.0f;
        last_k = -2;
    }

    std::int64_t first_at_or_after(double t, double inv_dt) const {
        const double x = std::ceil((t - t0) * inv_dt);
        if (!(x > 0)) return 0;
        return x >= double(n) ? n : std::int64_t(x);
    }
};

// Per-tile batch of sample requests.
struct Batch {
    std::vector<std::int64_t> k;       // sample index
    std::vector<std::uint32_t> ray;    // owning ray (index in the tile)
    std::vector<std::size_t> begin;    // per ray: first request in this round
    std::vector<std::size_t> count;    // per ray: number of requests in this round
    std::vector<float> pts, vals, grads, extra;
};

class TileRenderer {
public:
    TileRenderer(const Context& c, Counters& cnt) : m_c(c), m_cnt(cnt) {}

    void render(std::size_t x0, std::size_t y0, std::size_t x1, std::size_t y1, float* rgba, float* depth);

private:
    void setup_ray(RayState& r, std::size_t i, std::size_t j);
    void generate(RayState& r, std::uint32_t id, std::size_t want);
    bool next_run(RayState& r, std::uint32_t id, std::size_t& got);
    void emit(RayState& r, std::uint32_t id, std::int64_t k, std::size_t& got) {
        (void)r;
        m_b.k.push_back(k);
        m_b.ray.push_back(id);
        ++got;
    }
    void flush_pending(RayState& r, std::uint32_t id, std::size_t& got, bool may_defer);
    void consume_iso(RayState& r, const float* v, const std::int64_t* k, std::size_t n);
    void consume_mip(RayState& r, const float* v, std::size_t n);
    void consume_drr(RayState& r, const float* v, const std::int64_t* k, std::size_t n);
    void refine_and_shade_iso(std::vector<RayState>& rays, float* rgba, float* depth, std::size_t tw,
                              std::size_t x0, std::size_t y0);
    void fill_points(const RayState& r, const double* t, std::size_t n, float* p) const {
        for (std::size_t q = 0; q < n; ++q)
            for (int a = 0; a < 3; ++a) p[3 * q + a] = float(r.o[a] + t[q] * r.d[a]);
    }

    const Context& m_c;
    Counters& m_cnt;
    Batch m_b;
};

void TileRenderer::setup_ray(RayState& r, std::size_t i, std::size_t j) {
    const Ray ray = m_c.camera->ray(i, j);
    double t0 = ray.t_min, t1 = ray.t_max;
    r.reset();
    r.o = ray.o;
    r.d = ray.d;
    if (!m_c.field->clip_ray(ray.o, ray.d, t0, t1) || !(t1 >= t0)) return;
    ++m_cnt.in_domain;
    r.t0 = t0;
    r.t1 = t1;
    const double steps = std::floor((t1 - t0) / m_c.dt);
    r.n = std::int64_t(std::min(steps, 1e9)) + 1;
    r.live = true;
    if (m_c.tree && r.walker.start(*m_c.tree, r.o, r.d, t0, t1)) {
        r.k_exit = r.first_at_or_after(r.walker.t_exit(), m_c.inv_dt);
        // Samples before the octree box (only from rounding: the domain lies inside the box).
        r.run0 = 0;
        r.run1 = r.first_at_or_after(r.walker.t_enter(), m_c.inv_dt);
        r.phase = Phase::walk;
    } else {
        r.phase = Phase::all;
    }
}

void TileRenderer::flush_pending(RayState& r, std::uint32_t id, std::size_t& got, bool may_defer) {
    if (!r.pend) return;
    r.pend = false;
    const std::int64_t len = r.pend1 - r.pend0;
    if (len <= 0) return;
    // The first sample is only needed to test the pair (pend0 - 1, pend0): if sample pend0 - 1 is
    // already consumed and not on the opposite side, that pair cannot cross (pend0's side is the
    // run's side or NaN), so a run of >= 2 samples needs only its last one.
    const bool prev_known = r.has_prev && r.prev_k + 1 == r.pend0 && r.prev_side * r.pend_side >= 0;
    const bool need_first = !(prev_known && len >= 2);
    if (need_first) emit(r, id, r.pend0, got), ++m_cnt.boundary;
    // The last sample is only needed to test the pair (pend1 - 1, pend1). When the next sample to
    // be emitted is pend1 itself (a visible run or the end of the walk follows, not another culled
    // run), it is deferred: consume_iso asks for it only if pend1 lands on the other side.
    bool emitted_last = false;
    if (len >= 2) {
        if (may_defer && !r.defer) {
            r.defer = true;
            r.defer_k = r.pend1 - 1;
            r.defer_side = r.pend_side;
        } else {
            emit(r, id, r.pend1 - 1, got);
            ++m_cnt.boundary;
            emitted_last = true;
        }
    }
    m_cnt.skipped += std::uint64_t(len - (need_first ? 1 : 0) - (emitted_last ? 1 : 0));
}

bool TileRenderer::next_run(RayState& r, std::uint32_t id, std::size_t& got) {
    switch (r.phase) {
        case Phase::all:
            r.run0 = 0;
            r.run1 = r.n;
            r.phase = Phase::done;
            return true;
        case Phase::walk: {
            const RenderMode mode = m_c.mode;
            const float iso = m_c.iso;
            const TransferFunction& tf = m_c.s->transfer;
            const bool pre = mode == RenderMode::dvr && m_c.s->preintegrated;
            OctreeRayWalker::Node node;
            for (;;) {
                bool ok;
                if (mode == RenderMode::isosurface) {
                    ok = r.walker.next([iso](float lo, float hi) { return !(lo <= iso && iso <= hi); }, node,
                                       m_cnt.visited);
                } else if (mode == RenderMode::dvr) {
                    // A node whose whole range has extinction has no invisible part: no descent.
                    ok = r.walker.next([&tf](float lo, float hi) { return tf.max_sigma(lo, hi) == 0.0f; },
                                       [&tf](float lo, float hi) { return tf.min_sigma(lo, hi) > 0.0f; }, node,
                                       m_cnt.visited);
                } else {  // mip: nothing in the node can raise the maximum found so far
                    const float m = r.vmax;
                    ok = r.walker.next([m](float lo, float hi) { return !(lo <= hi) || hi <= m; }, node,
                                       m_cnt.visited);
                }
                if (!ok) {
                    flush_pending(r, id, got, true);
                    // (Pre-integrated DVR: also the sample before, for the step into this run.)
                    r.run0 = pre ? std::max(r.k_exit - 1, r.run0) : r.k_exit;
                    r.run1 = r.n;
                    r.phase = Phase::done;
                    return true;
                }
                const std::int64_t ka = r.first_at_or_after(node.t0, m_c.inv_dt);
                const std::int64_t kb = r.first_at_or_after(node.t1, m_c.inv_dt);
                if (node.culled) {
                    ++m_cnt.culled;
                    if (mode != RenderMode::isosurface) {
                        m_cnt.skipped += std::uint64_t(std::max<std::int64_t>(0, kb - ka));
                        continue;
                    }
                    const int side = !(node.lo <= node.hi) ? 0 : (node.hi < iso ? -1 : 1);
                    if (kb <= ka) continue;
                    if (r.pend && (r.pend_side == 0 || side == 0 || r.pend_side == side)) {
                        r.pend1 = kb;
                        if (r.pend_side == 0) r.pend_side = side;
                    } else {
                        flush_pending(r, id, got, false);
                        r.pend = true;
                        r.pend_side = side;
                        r.pend0 = ka;
                        r.pend1 = kb;
                    }
                    continue;
                }
                ++m_cnt.leaves;  // (a visible leaf, or a node whose subtree is all visible)
                std::int64_t k0 = ka, k1 = kb;
                if (pre) {
                    // Pre-integrated DVR integrates steps k -> k+1, so a visible leaf needs the
                    // samples on both sides of it too (even a leaf no sample falls in: the step
                    // across it). r.run0 is where the previous run ended. Steps between two
                    // culled samples stay invisible: consecutive culled nodes along the ray share
                    // a boundary point, whose value lies in both nodes' (conservative) bounds, so
                    // their transparent ranges overlap and cover the step's [f_k, f_k+1].
                    k0 = std::max(ka - 1, r.run0);
                    k1 = std::min(kb + 1, r.n);
                }
                if (k1 <= k0) continue;
                flush_pending(r, id, got, true);
                r.run0 = k0;
                r.run1 = k1;
                return true;
            }
        }
        case Phase::done: return false;
    }
    return false;
}

void TileRenderer::generate(RayState& r, std::uint32_t id, std::size_t want) {
    std::size_t got = 0;
    if (r.verify) {  // the deferred last sample of a culled run, asked for by consume_iso
        emit(r, id, r.defer_k, got);
        ++m_cnt.boundary;
        return;
    }
    while (got < want) {
        if (r.run0 < r.run1) {
            std::int64_t take = std::min<std::int64_t>(r.run1 - r.run0, std::int64_t(want - got));
            // The sample that decides a deferred sample ends the round's request: if it asks for
            // the deferred one, nothing after it may have been consumed yet.
            const bool decides = r.defer && r.run0 <= r.defer_k + 1 && r.defer_k + 1 < r.run0 + take;
            if (decides) take = r.defer_k + 1 - r.run0 + 1;
            for (std::int64_t q = 0; q < take; ++q) emit(r, id, r.run0 + q, got);
            r.run0 += take;
            if (decides) break;
            continue;
        }
        if (!next_run(r, id, got)) {
            r.gen_done = true;
            return;
        }
    }
    if (r.run0 >= r.run1 && r.phase == Phase::done) r.gen_done = true;
}

void TileRenderer::consume_iso(RayState& r, const float* v, const std::int64_t* k, std::size_t n) {
    if (r.verify) {  // v[0] is the deferred sample defer_k; prev is sample defer_k + 1
        r.verify = false;
        const float g = v[0] - m_c.iso;
        if (side_of(g) * r.prev_side < 0) {
            r.hit = true;
            r.prev_k = r.defer_k;
            r.hit_ga = g;
            r.hit_gb = r.prev_g;
            r.live = false;
        }
        return;
    }
    for (std::size_t q = 0; q < n; ++q) {
        const float g = v[q] - m_c.iso;
        const int side = side_of(g);
        if (r.defer && k[q] == r.defer_k + 1) {
            // Sample defer_k's side is the run's side or NaN: the pair can cross only if this
            // sample is on the other side; then evaluate defer_k next round (generate() made this
            // the ray's last sample of the round).
            r.defer = false;
            if (side * r.defer_side < 0) {
                r.verify = true;
                r.has_prev = true;
                r.prev_k = k[q];
                r.prev_side = side;
                r.prev_g = g;
                return;
            }
        }
        if (r.has_prev && r.prev_k + 1 == k[q] && r.prev_side * side < 0) {
            r.hit = true;
            r.hit_ga = r.prev_g;
            r.hit_gb = g;
            r.live = false;
            return;
        }
        r.has_prev = true;
        r.prev_k = k[q];
        r.prev_side = side;
        r.prev_g = g;
    }
}

void TileRenderer::consume_mip(RayState& r, const float* v, std::size_t n) {
    for (std::size_t q = 0; q < n; ++q)
        if (v[q] == v[q]) {
            r.any = true;
            r.vmax = std::max(r.vmax, v[q]);
        }
}

void TileRenderer::consume_drr(RayState& r, const float* v, const std::int64_t* k, std::size_t n) {
    // Trapezoid rule over consecutive samples inside the domain (NaN = outside = no contribution).
    for (std::size_t q = 0; q < n; ++q) {
        const float x = v[q];
        if (!(x == x)) {
            r.last_k = -2;
            continue;
        }
        r.any = true;
        if (r.last_k + 1 == k[q]) r.sum += 0.5 * (double(r.last_v) + double(x)) * m_c.dt;
        r.last_k = k[q];
        r.last_v = x;
    }
}

void TileRenderer::render(std::size_t x0, std::size_t y0, std::size_t x1, std::size_t y1, float* rgba,
                          float* depth) {
    const std::size_t tw = x1 - x0, th = y1 - y0, nr = tw * th;
    std::vector<RayState> rays(nr);
    for (std::size_t j = 0; j < th; ++j)
        for (std::size_t i = 0; i < tw; ++i) setup_ray(rays[j * tw + i], x0 + i, y0 + j);

    const RenderMode mode = m_c.mode;
    const std::size_t max_req = m_c.s->samples_per_batch;
    Batch& b = m_b;
    b.begin.assign(nr, 0);
    b.count.assign(nr, 0);
    // Rays advance in rounds; each round's requests go to one values() call of about kBatchTarget
    // points (vectorised across rays). A ray asks for target / live samples, at least one (iso and
    // DVR: no look-ahead wasted past a hit or a termination while many rays are live) or 16
    // (MIP, DRR: every sample is needed anyway), at most samples_per_batch.
    constexpr std::size_t kBatchTarget = 256;
    const std::size_t min_req = mode == RenderMode::isosurface || mode == RenderMode::dvr ? 1 : 16;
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
            RayState& r = rays[id];
            if (!r.live) continue;
            if (r.gen_done && !r.verify) {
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
            const RayState& r = rays[b.ray[q]];
            const double t = r.t0 + double(b.k[q]) * m_c.dt;
            for (int a = 0; a < 3; ++a) b.pts[3 * q + a] = float(r.o[a] + t * r.d[a]);
        }
        eval_values(*m_c.field, b.pts, n, b.vals);
        m_cnt.samples += n;

        if (mode == RenderMode::dvr) {
            // Pass 1: opacities and where each ray stops (depends on alpha only), then (if shading)
            // gradients of the samples that contribute, then pass 2: colours.
            const TransferFunction& tf = m_c.s->transfer;
            const float dt = float(m_c.dt);
            const bool pre = m_c.s->preintegrated;
            b.extra.resize(4 * n);  // r, g, b, alpha per sample
            std::vector<std::uint32_t> shade_idx;
            std::vector<std::size_t> used(nr, 0);
            for (std::uint32_t id = 0; id < nr; ++id) {
                if (b.count[id] == 0) continue;
                RayState& r = rays[id];
                float T = r.T;
                std::size_t q = b.begin[id], e = q + b.count[id];
                for (; q < e; ++q) {
                    float* x = &b.extra[4 * q];
                    if (pre) {
                        // The step from the previous sample on the grid (if adjacent) to this one.
                        if (r.last_k + 1 == b.k[q])
                            tf.segment(r.last_v, b.vals[q], x);
                        else
                            x[0] = x[1] = x[2] = x[3] = 0.0f;
                        r.last_k = b.k[q];
                        r.last_v = b.vals[q];
                    } else {
                        tf.lookup(b.vals[q], x);
                    }
                    const float alpha = 1.0f - std::exp(-x[3] * dt);
                    x[3] = alpha;
                    if (alpha > 0.0f) {
                        if (m_c.shade_dvr) shade_idx.push_back(std::uint32_t(q));
                        T *= 1.0f - alpha;
                        if (T <= m_c.et_transmittance) {
                            ++q;
                            break;
                        }
                    }
                }
                used[id] = q - b.begin[id];
            }
            if (m_c.shade_dvr && !shade_idx.empty()) {
                std::vector<float> gp(3 * shade_idx.size());
                for (std::size_t s = 0; s < shade_idx.size(); ++s)
                    for (int a = 0; a < 3; ++a) gp[3 * s + a] = b.pts[3 * shade_idx[s] + a];
                eval_gradients(*m_c.field, gp, shade_idx.size(), b.grads);
                m_cnt.grads += shade_idx.size();
                const Shading& sh = m_c.s->shading;
                for (std::size_t s = 0; s < shade_idx.size(); ++s) {
                    const std::uint32_t q = shade_idx[s];
                    const RayState& r = rays[b.ray[q]];
                    Vec3 nrm{b.grads[3 * s], b.grads[3 * s + 1], b.grads[3 * s + 2]};
                    const double len = std::sqrt(nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]);
                    float lit = 1.0f;
                    if (len > 0 && std::isfinite(len)) {
                        for (double& c : nrm) c /= len;
                        double ndl = nrm[0] * m_c.light_world[0] + nrm[1] * m_c.light_world[1] +
                                     nrm[2] * m_c.light_world[2];
                        double ndv = -(nrm[0] * r.d[0] + nrm[1] * r.d[1] + nrm[2] * r.d[2]);
                        if (ndv < 0) ndl = -ndl, ndv = -ndv;  // two-sided
                        Vec3 h{m_c.light_world[0] - r.d[0], m_c.light_world[1] - r.d[1], m_c.light_world[2] - r.d[2]};
                        const double hl = std::sqrt(h[0] * h[0] + h[1] * h[1] + h[2] * h[2]);
                        double ndh = 0;
                        if (hl > 0) ndh = (nrm[0] * h[0] + nrm[1] * h[1] + nrm[2] * h[2]) / hl;
                        if (ndv == 0) ndh = std::abs(ndh);
                        lit = float(sh.ambient + sh.diffuse * std::max(0.0, ndl) +
                                    sh.specular * std::pow(std::max(0.0, ndh), double(sh.shininess)));
                    }
                    for (int c = 0; c < 3; ++c) b.extra[4 * q + c] *= lit;
                }
            }
            for (std::uint32_t id = 0; id < nr; ++id) {
                if (b.count[id] == 0) continue;
                RayState& r = rays[id];
                const std::size_t q0 = b.begin[id], e = q0 + used[id];
                for (std::size_t q = q0; q < e; ++q) {
                    const float* x = &b.extra[4 * q];
                    const float alpha = x[3];
                    if (alpha > 0.0f) {
                        const float w = r.T * alpha;
                        r.C[0] += w * x[0];
                        r.C[1] += w * x[1];
                        r.C[2] += w * x[2];
                        r.T *= 1.0f - alpha;
                    }
                }
                if (r.T <= m_c.et_transmittance) {
                    r.terminated = true;
                    r.live = false;
                    const bool more = used[id] < b.count[id] || !r.gen_done;
                    if (more) ++m_cnt.early;
                }
            }
            continue;
        }
        for (std::uint32_t id = 0; id < nr; ++id) {
            if (b.count[id] == 0) continue;
            RayState& r = rays[id];
            const std::size_t q0 = b.begin[id], c = b.count[id];
            switch (mode) {
                case RenderMode::isosurface: consume_iso(r, &b.vals[q0], &b.k[q0], c); break;
                case RenderMode::mip: consume_mip(r, &b.vals[q0], c); break;
                case RenderMode::drr: consume_drr(r, &b.vals[q0], &b.k[q0], c); break;
                default: break;
            }
        }
    }

    // Write the tile.
    const std::size_t W = m_c.width;
    const auto& bg = m_c.s->background;
    if (mode == RenderMode::isosurface) {
        refine_and_shade_iso(rays, rgba, depth, tw, x0, y0);
        return;
    }
    const auto& win = m_c.s->value_window;
    const bool map = win[0] < win[1];
    for (std::size_t j = 0; j < th; ++j)
        for (std::size_t i = 0; i < tw; ++i) {
            const RayState& r = rays[j * tw + i];
            float* px = rgba + 4 * ((y0 + j) * W + (x0 + i));
            if (mode == RenderMode::dvr) {
                float C[3] = {r.C[0], r.C[1], r.C[2]}, T = r.T;
                if (m_c.s->preintegrated && !r.terminated && r.n > 0 && r.last_k == r.n - 1) {
                    // Pre-integration: the last sample to the domain's exit (less than a step) with
                    // that sample's value, so the ray's whole interval is integrated (a ray with a
                    // single sample too).
                    const double t_last = r.t0 + double(r.n - 1) * m_c.dt;
                    const float ds = float(std::max(0.0, r.t1 - t_last));
                    float e[4];
                    m_c.s->transfer.lookup(r.last_v, e);
                    const float a = 1.0f - std::exp(-e[3] * ds);
                    for (int c = 0; c < 3; ++c) C[c] += T * a * e[c];
                    T *= 1.0f - a;
                }
                for (int c = 0; c < 3; ++c) px[c] = C[c] + T * bg[c];
                px[3] = (1.0f - T) + T * bg[3];
                continue;
            }
            if (!r.any) {
                for (int c = 0; c < 4; ++c) px[c] = bg[c];
                continue;
            }
            double v = mode == RenderMode::mip ? double(r.vmax) : r.sum;
            if (mode == RenderMode::drr && r.last_k == r.n - 1) {
                // The last sample to the domain's exit: constant extrapolation over the remainder.
                const double t_last = r.t0 + double(r.n - 1) * m_c.dt;
                v += double(r.last_v) * std::max(0.0, r.t1 - t_last);
            }
            if (map) v = (v - win[0]) / (win[1] - win[0]);
            px[0] = px[1] = px[2] = float(v);
            px[3] = 1.0f;
        }
}

void TileRenderer::refine_and_shade_iso(std::vector<RayState>& rays, float* rgba, float* depth, std::size_t tw,
                                        std::size_t x0, std::size_t y0) {
    const std::size_t W = m_c.width;
    const double dt = m_c.dt, tol = m_c.s->refine_tolerance * dt;
    struct Br {
        std::uint32_t id;
        double ta, tb;
        float ga, gb;      // real values of f - iso at the ends
        float ma, mb;      // Illinois-scaled copies
        int retained = 0;  // -1: a kept twice in a row direction, +1: b
        int stall = 0;
        bool active = true;
        double t_hit = 0;
    };
    std::vector<Br> br;
    for (std::uint32_t id = 0; id < rays.size(); ++id) {
        const RayState& r = rays[id];
        if (!r.hit) continue;
        Br x{};
        x.id = id;
        x.ta = r.t0 + double(r.prev_k) * dt;
        x.tb = x.ta + dt;
        x.ga = x.ma = r.hit_ga;
        x.gb = x.mb = r.hit_gb;
        x.active = true;
        br.push_back(x);
    }
    m_cnt.hits += br.size();
    std::vector<float> pts, vals;
    std::vector<double> tc(br.size());
    for (int it = 0; it < m_c.s->refine_max_iterations; ++it) {
        std::size_t n = 0;
        pts.resize(3 * br.size());
        for (std::size_t q = 0; q < br.size(); ++q) {
            Br& x = br[q];
            if (!x.active) continue;
            // (An end value exactly at the iso value is not taken as the root: on a plateau f = iso
            // that would stop anywhere on the plateau. It counts as "above", as in the crossing
            // test, so the bracket closes on the edge of {f >= iso}; at an ordinary root it closes
            // on the root all the same.)
            if (x.tb - x.ta <= tol) {
                x.active = false;
                continue;
            }
            double c;
            if (x.stall >= 4) {  // rarely: Illinois already halves a stuck end
                c = 0.5 * (x.ta + x.tb);
                x.stall = 0;
            } else {
                c = x.ta - double(x.ma) * (x.tb - x.ta) / (double(x.mb) - double(x.ma));
                if (!(c > x.ta && c < x.tb)) c = 0.5 * (x.ta + x.tb);
            }
            tc[q] = c;
            const RayState& r = rays[x.id];
            for (int a = 0; a < 3; ++a) pts[3 * n + a] = float(r.o[a] + c * r.d[a]);
            ++n;
        }
        if (n == 0) break;
        eval_values(*m_c.field, pts, n, vals);
        m_cnt.samples += n;
        m_cnt.refine += n;
        std::size_t v = 0;
        for (std::size_t q = 0; q < br.size(); ++q) {
            Br& x = br[q];
            if (!x.active || x.tb - x.ta <= tol) continue;
            const float g = vals[v++] - m_c.iso;
            const double c = tc[q], old = x.tb - x.ta;
            const int s = side_of(g);
            if (s == 0) {  // left the domain inside the bracket: stop here
                x.ta = x.tb = c;
                x.active = false;
                continue;
            }
            if (s == side_of(x.ga)) {
                x.ta = c;
                x.ga = x.ma = g;
                if (x.retained == 1) x.mb *= 0.5f;
                x.retained = 1;
            } else {
                x.tb = c;
                x.gb = x.mb = g;
                if (x.retained == -1) x.ma *= 0.5f;
                x.retained = -1;
            }
            x.stall = (x.tb - x.ta) > 0.5 * old ? x.stall + 1 : 0;
        }
    }
    // Final estimate: the secant of the real end values, inside the bracket.
    for (Br& x : br) {
        if (x.ta == x.tb) {
            x.t_hit = x.ta;
            continue;
        }
        double c = x.ta - double(x.ga) * (x.tb - x.ta) / (double(x.gb) - double(x.ga));
        if (!(c >= x.ta && c <= x.tb)) c = 0.5 * (x.ta + x.tb);
        x.t_hit = c;
    }
    // Gradients at the hits (only when shading).
    std::vector<float> grads;
    if (m_c.shade_iso && !br.empty()) {
        pts.resize(3 * br.size());
        for (std::size_t q = 0; q < br.size(); ++q) {
            const RayState& r = rays[br[q].id];
            for (int a = 0; a < 3; ++a) pts[3 * q + a] = float(r.o[a] + br[q].t_hit * r.d[a]);
        }
        eval_gradients(*m_c.field, pts, br.size(), grads);
        m_cnt.grads += br.size();
    }
    // Background everywhere, then the hits.
    const std::size_t th = rays.size() / tw;
    const auto& bg = m_c.s->background;
    for (std::size_t j = 0; j < th; ++j)
        for (std::size_t i = 0; i < tw; ++i) {
            const std::size_t p = (y0 + j) * W + (x0 + i);
            for (int c = 0; c < 4; ++c) rgba[4 * p + c] = bg[c];
            if (depth) depth[p] = std::numeric_limits<float>::infinity();
        }
    const Shading& sh = m_c.s->shading;
    const auto& col = m_c.s->surface_color;
    for (std::size_t q = 0; q < br.size(); ++q) {
        const Br& x = br[q];
        const RayState& r = rays[x.id];
        const std::size_t i = x.id % tw, j = x.id / tw;
        const std::size_t p = (y0 + j) * W + (x0 + i);
        if (depth) depth[p] = float(x.t_hit);
        float* px = rgba + 4 * p;
        if (!m_c.shade_iso) {
            for (int c = 0; c < 3; ++c) px[c] = col[c];
            px[3] = 1.0f;
            continue;
        }
        Vec3 nrm{grads[3 * q], grads[3 * q + 1], grads[3 * q + 2]};
        double len = std::sqrt(nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]);
        if (!(len > 0) || !std::isfinite(len)) {
            nrm = {-r.d[0], -r.d[1], -r.d[2]};
            len = 1.0;
        }
        for (double& c : nrm) c /= len;
        if (nrm[0] * r.d[0] + nrm[1] * r.d[1] + nrm[2] * r.d[2] > 0)  // two-sided: face the viewer
            for (double& c : nrm) c = -c;
        const Vec3& L = m_c.light_world;
        const double ndl = std::max(0.0, nrm[0] * L[0] + nrm[1] * L[1] + nrm[2] * L[2]);
        Vec3 h{L[0] - r.d[0], L[1] - r.d[1], L[2] - r.d[2]};
        const double hl = std::sqrt(h[0] * h[0] + h[1] * h[1] + h[2] * h[2]);
        const double ndh = hl > 0 ? std::max(0.0, (nrm[0] * h[0] + nrm[1] * h[1] + nrm[2] * h[2]) / hl) : 0.0;
        const double spec = sh.specular * std::pow(ndh, double(sh.shininess));
        for (int c = 0; c < 3; ++c) px[c] = float(col[c] * (sh.ambient + sh.diffuse * ndl) + spec);
        px[3] = 1.0f;
    }
}

}  // namespace

std::string culling_skip_reason(const Field& field, const RenderSettings& settings, bool have_octree) {
    const RenderMode mode = settings.mode;
    if (settings.culling == CullingPolicy::off) return "disabled";
    if (mode == RenderMode::drr) return "not useful for drr (every sample counts)";
    // MIP culls a node only once the running maximum exceeds its upper bound, which on dense data
    // comes late: measured on Marschner-Lobb the walk cost more than the 20% of samples it saved.
    if (mode == RenderMode::mip && settings.culling == CullingPolicy::automatic)
        return "not used for mip by default (culling = on enables it)";
    if (mode == RenderMode::dvr) {
        const auto& t = settings.transfer.table();
        bool any_clear = false, any_opaque = false;
        for (std::size_t k = 3; k < t.size(); k += 4) {
            any_clear = any_clear || t[k] == 0.0f;
            any_opaque = any_opaque || t[k] > 0.0f;
        }
        if (!any_opaque) return "transfer function is transparent everywhere";
        if (!any_clear) return "transfer function has no transparent value range";
    }
    if (!have_octree && !MinMaxOctree::supports(field)) {
        if (settings.culling == CullingPolicy::on)
            throw_error<InvalidArgument>("render: culling is on but field '", field.name(),
                                         "' has no min-max octree; expected a field that bounds its range "
                                         "(ProjectionField, GridField), or culling = off/auto");
        return "not available for " + field.name();
    }
    return {};
}

int render_octree_depth(const Field& field, const Camera& camera, const RenderSettings& settings) {
    if (settings.octree_depth > 0) return settings.octree_depth;
    // A leaf costs a K-view range query (~0.8 ns per view measured), a sample K gathers (~2.3 ns
    // per view): keeping the leaves below 32 per ray bounds the build by ~10 samples per pixel,
    // a small part of any frame (Marschner-Lobb 256^2: depth 7 builds in 0.2 s, the frame without
    // the octree takes 0.76 s, with it 0.21 s).
    const double rays = double(camera.resolution_x) * double(camera.resolution_y);
    int depth = MinMaxOctree::automatic_depth(field);
    while (depth > 1 && std::ldexp(1.0, 3 * depth) > 32.0 * rays) --depth;
    return depth;
}

RenderImage render(const Field& field, const Camera& camera, const RenderSettings& settings, RenderStats* stats_out,
                   const ProgressCallback& progress, const std::atomic<bool>* cancel, const MinMaxOctree* octree) {
    const auto t_start = Clock::now();
    camera.validate();
    settings.validate();
    RenderStats st;
    st.mode = to_string(settings.mode);
    st.field_name = field.name();
    const double dt = settings.step_mm > 0 ? settings.step_mm : default_step_mm(field);
    {
        // A ray inside the field's box is at most its diagonal long: refuse steps that would put
        // more samples on it than the per-ray limit below, rather than cut rays short.
        const auto sz = field.bounds().size();
        const double diag = std::sqrt(sz[0] * sz[0] + sz[1] * sz[1] + sz[2] * sz[2]);
        if (!(diag / dt <= 1e9))
            throw_error<InvalidArgument>("render: step_mm = ", dt, " mm puts up to ", diag / dt,
                                         " samples on a ray across the field's box (diagonal ", diag,
                                         " mm); expected at most 1e9. Use a larger step");
    }
    st.step_mm = dt;
    const RenderMode mode = settings.mode;

    // What this scene needs.
    const bool shade_iso = mode == RenderMode::isosurface && settings.shade;
    const bool shade_dvr = mode == RenderMode::dvr && settings.dvr_shade;
    const bool need_gradients = shade_iso || shade_dvr;
    if (need_gradients) {
        const auto t = Clock::now();
        const GradientPreparation prep = field.prepare_gradients();
        st.stages.push_back({"derivative projections", prep.skipped ? 0.0 : seconds_since(t), prep.skipped, prep.note});
    } else {
        const std::string why = mode == RenderMode::isosurface ? "unshaded iso"
                                : mode == RenderMode::dvr      ? "unshaded dvr"
                                                               : to_string(mode);
        st.skipped.push_back("gradients: not needed (" + why + ")");
        st.stages.push_back({"derivative projections", 0.0, true, "not needed (" + why + ")"});
    }
    if (mode == RenderMode::mip || mode == RenderMode::drr)
        st.skipped.push_back("transfer function: not needed (" + to_string(mode) + ")");

    // Octree only where culling can pay.
    const MinMaxOctree* tree = nullptr;
    MinMaxOctree built = MinMaxOctree(Aabb{{0, 0, 0}, {1, 1, 1}}, 0, {0.0f}, {0.0f});
    std::string no_tree = culling_skip_reason(field, settings, octree != nullptr);
    if (octree && !octree->built_for(field))
        throw_error<InvalidArgument>("render: octree was built for field '", octree->field_name(),
                                     "'; expected the octree of this field '", field.name(),
                                     "' (its bounds would cull the wrong samples). Build one with "
                                     "MinMaxOctree.build(field) or leave octree unset");
    if (no_tree.empty()) {
        if (octree) {
            tree = octree;
            st.stages.push_back({"octree build", 0.0, true, "given by the caller"});
        } else {
            const auto t = Clock::now();
            built = MinMaxOctree::build(field, render_octree_depth(field, camera, settings));
            tree = &built;
            st.stages.push_back({"octree build", seconds_since(t), false,
                                 "depth " + std::to_string(built.depth()) + ", " + std::to_string(built.node_count()) +
                                     " nodes"});
        }
    }
    if (!tree) {
        st.skipped.push_back("octree: " + no_tree);
        st.stages.push_back({"octree build", 0.0, true, no_tree});
    } else {
        st.octree_depth = tree->depth();
    }

    Context c{};
    c.field = &field;
    c.camera = &camera;
    c.s = &settings;
    c.tree = tree;
    c.mode = mode;
    c.dt = dt;
    c.inv_dt = 1.0 / dt;
    c.iso = float(settings.iso_value);
    c.et_transmittance = float(1.0 - settings.early_termination);
    c.shade_iso = shade_iso;
    c.shade_dvr = shade_dvr;
    c.width = camera.resolution_x;
    c.height = camera.resolution_y;
    {
        const auto& m = camera.matrix_world;
        const auto& l = settings.shading.light_camera;
        Vec3 L{0, 0, 0};  // R * light_camera with R the normalised rotation of matrix_world
        for (int row = 0; row < 3; ++row) {
            double acc = 0;
            for (int col = 0; col < 3; ++col) {
                const double n = std::sqrt(m[col] * m[col] + m[4 + col] * m[4 + col] + m[8 + col] * m[8 + col]);
                acc += (n > 0 ? m[4 * row + col] / n : 0.0) * double(l[col]);
            }
            L[row] = acc;
        }
        const double n = std::sqrt(L[0] * L[0] + L[1] * L[1] + L[2] * L[2]);
        if (n > 0)
            for (double& x : L) x /= n;
        c.light_world = L;
    }

    const std::size_t W = c.width, H = c.height, ts = settings.tile_size;
    check_allocation("render", double(W) * double(H) * 4.0 * sizeof(float) * (mode == RenderMode::isosurface ? 1.25 : 1.0));
    RenderImage img;
    img.width = W;
    img.height = H;
    img.rgba.assign(W * H * 4, 0.0f);
    if (mode == RenderMode::isosurface) img.depth.assign(W * H, std::numeric_limits<float>::infinity());
    const std::size_t ntx = (W + ts - 1) / ts, nty = (H + ts - 1) / ts, ntiles = ntx * nty;
    std::atomic<std::size_t> done{0};
    std::atomic<bool> stop{false};
    std::mutex mtx;
    Counters total;
    const auto t_render = Clock::now();
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, ntiles, 1), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t tile = r.begin(); tile < r.end(); ++tile) {
            if (stop.load(std::memory_order_relaxed) || (cancel && cancel->load(std::memory_order_relaxed))) {
                stop = true;
                throw_error<Cancelled>("render: cancelled after ", done.load(), " of ", ntiles, " tiles");
            }
            const std::size_t tx = tile % ntx, ty = tile / ntx;
            const std::size_t x0 = tx * ts, y0 = ty * ts, x1 = std::min(W, x0 + ts), y1 = std::min(H, y0 + ts);
            Counters cnt;
            TileRenderer tr(c, cnt);
            tr.render(x0, y0, x1, y1, img.rgba.data(), img.depth.empty() ? nullptr : img.depth.data());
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
    st.stages.push_back({"render", seconds_since(t_render), false,
                         std::to_string(ntiles) + " tiles of " + std::to_string(ts) + "x" + std::to_string(ts)});
    st.rays = std::uint64_t(W) * H;
    st.rays_in_domain = total.in_domain;
    st.samples = total.samples;
    st.refinement_samples = total.refine;
    st.gradient_evaluations = total.grads;
    st.projection_lookups = double(total.samples) * field.lookups_per_value();
    st.cells_visited = total.visited;
    st.cells_culled = total.culled;
    st.leaves_sampled = total.leaves;
    st.samples_skipped = total.skipped;
    st.boundary_samples = total.boundary;
    st.early_terminations = total.early;
    st.iso_hits = total.hits;
    st.tiles = ntiles;
    st.total_seconds = seconds_since(t_start);
    if (stats_out) *stats_out = std::move(st);
    return img;
}

}  // namespace d2vr
