// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// The brute-force D2VR ray caster as one pixel's work, written once for two compilers: g++ runs it
// on the CPU (DeviceRenderer's host target, TBB over pixels; the reference the tests hold the GPU
// to, and what keeps this code tested on machines without a GPU) and nvcc runs it as a CUDA kernel
// (native/src/cuda/cuda_backend.cu, -DD2VR_CUDA=ON). Plain structs of pointers and numbers, no
// std:: containers, no virtual calls, no exceptions: what device code may hold.
//
// What it computes is the CPU renderer's model (native/src/renderer.cpp), without its octree and
// wavefronts: samples on the grid t_k = t0 + k dt of the ray clipped to the field's domain (points
// in double rounded to float); f = sum_i w_i Q_i(u_i, v_i), bilinear, float partial sums per block
// of kViewBlock views added into double (projection_sampler.hpp); isosurface = the first pair
// (k, k+1) of opposite sides, Illinois-refined, shaded from finite-difference gradients
// (shaders/d2vr_stencil.glsl) with Blinn-Phong (shaders/d2vr_shading.glsl); DVR emission-absorption,
// point-sampled or pre-integrated (tf_segment.hpp), optionally shaded, with early termination; MIP
// the maximum; DRR the trapezoid rule (drr_integrator.hpp). The GLSL files
// are the ones the C++ renderer and the preview compile: the formulas live there.
#include "camera_ray.hpp"
#include "host_device.hpp"
#include "iso_refine.hpp"
#include "pixel_output.hpp"
#include "ray_box.hpp"
#include "tf_segment.hpp"

#include <cmath>
#include <cstdint>

namespace d2vr::device {

// ---- GLSL's few types and built-ins, for the shared shader sources ------------------------------

D2VR_HD inline double max(double a, double b) {
    return a > b ? a : b;
}
D2VR_HD inline double min(double a, double b) {
    return a < b ? a : b;
}
D2VR_HD inline double pow(double a, double b) {
    return ::pow(a, b);
}
D2VR_HD inline bool isinf(double a) {
    return a == a && (a - a) != (a - a);
}

struct vec3 {
    double x = 0, y = 0, z = 0;
    D2VR_HD constexpr vec3() {}
    D2VR_HD constexpr vec3(double a, double b, double c) : x(a), y(b), z(c) {}
    D2VR_HD constexpr explicit vec3(double s) : x(s), y(s), z(s) {}
};
struct vec4 {
    double x = 0, y = 0, z = 0, w = 0;
};
D2VR_HD inline vec3 operator-(const vec3& a) {
    return {-a.x, -a.y, -a.z};
}
D2VR_HD inline vec3 operator+(const vec3& a, const vec3& b) {
    return {a.x + b.x, a.y + b.y, a.z + b.z};
}
D2VR_HD inline vec3 operator-(const vec3& a, const vec3& b) {
    return {a.x - b.x, a.y - b.y, a.z - b.z};
}
D2VR_HD inline vec3 operator*(const vec3& a, double s) {
    return {a.x * s, a.y * s, a.z * s};
}
D2VR_HD inline vec3 operator/(const vec3& a, double s) {
    return {a.x / s, a.y / s, a.z / s};
}
D2VR_HD inline double dot(const vec3& a, const vec3& b) {
    return a.x * b.x + a.y * b.y + a.z * b.z;
}
D2VR_HD inline double length(const vec3& a) {
    return ::sqrt(dot(a, a));
}

// The host headers compile these files too, in their own namespaces (shading.hpp,
// shared_kernels.hpp, shared_stencil.hpp): the include guards are reset before and after, so
// each namespace gets its copy whatever the order of includes.
#undef D2VR_SHADING_GLSL
#undef D2VR_STENCIL_GLSL
#undef D2VR_KERNELS_GLSL
#undef D2VR_CLIP_MARGIN
#define D2VR_REAL double
#define D2VR_FLOAT float
#define D2VR_FN D2VR_HD inline
#include <d2vr_shading.glsl>
#include <d2vr_stencil.glsl>
/// d2vr_kernels.glsl (the transfer function's table position, the clip margin) over GLSL's float vec4.
namespace glslf {
struct vec4 {
    float x, y, z, w;
    D2VR_HD constexpr vec4(float a, float b, float c, float d) : x(a), y(b), z(c), w(d) {}
};
D2VR_HD inline vec4 operator*(float s, const vec4& a) {
    return {s * a.x, s * a.y, s * a.z, s * a.w};
}
D2VR_HD inline vec4 operator/(const vec4& a, float s) {
    return {a.x / s, a.y / s, a.z / s, a.w / s};
}
#include <d2vr_kernels.glsl>
}  // namespace glslf
#undef D2VR_FN
#undef D2VR_FLOAT
#undef D2VR_REAL
#undef D2VR_SHADING_GLSL
#undef D2VR_STENCIL_GLSL
#undef D2VR_KERNELS_GLSL

// ---- The scene ----------------------------------------------------------------------------------

constexpr int kViewBlock = 32;  // sampler_geometry.hpp's: float partial sums per block of views

/// A ProjectionField's sampling tables and views (linear interpolation).
struct FieldView {
    const float* tables = nullptr;    // views x rows_padded x pitch, float values
    const float* matrices = nullptr;  // 12 per view: the u, v, w rows (ViewMatrix)
    const float* weights = nullptr;   // per view
    int views = 0, pitch = 0, rows_padded = 0, max_base_u = 0, max_base_v = 0;
    float cols = 0, rows = 0, apron_u = 0, apron_v = 0;
    bool projective = false;
    double box_lo[3] = {0, 0, 0}, box_hi[3] = {0, 0, 0};  // the covered box (clip_ray's first clip)
    float fd_step[3] = {1, 1, 1};                         // finite-difference steps (mm)
};

enum class Mode : int { isosurface = 0, dvr = 1, mip = 2, drr = 3 };

struct SceneSettings {
    Mode mode = Mode::isosurface;
    double dt = 1;
    float iso = 0.5f;
    double refine_tolerance = 1e-2;  // of dt
    int refine_max_iterations = 40;
    bool shade = true, dvr_shade = false, preintegrated = false;
    float surface[3] = {0.9f, 0.9f, 0.9f};
    vec4 k;                                       // ambient, diffuse, specular, shininess
    vec3 light;                                   // unit, towards the light (world)
    detail::LutView tf{nullptr, 0, 0, 1, 1e30f};  // the transfer function (table: N x 4, rgb and sigma)
    float et_transmittance = 0.005f;              // stop once T <= this
    float background[4] = {0, 0, 0, 0};
    double window[2] = {0, 0};
};

struct Scene {
    FieldView f;
    detail::CameraFrame cam;
    SceneSettings s;
};

// ---- The field ----------------------------------------------------------------------------------

/// f(x) into `out`; false (out untouched) where some view does not see x (the CPU field's NaN).
D2VR_HD inline bool field_value(const FieldView& f, float x, float y, float z, float& out) {
    double total = 0.0;
    float acc = 0.0f;
    bool miss = false;
    const int P = f.pitch;
    for (int i = 0; i < f.views; ++i) {
        const float* m = f.matrices + 12 * i;
        float su, sv, w = f.weights[i];
        if (f.projective) {  // projection_sampler.hpp's accumulate_chunk_projective, offsets folded
            const float ou = f.apron_u - 0.5f, ov = f.apron_v - 0.5f;
            const float ww = m[8] * x + m[9] * y + m[10] * z + m[11];
            const float inv = 1.0f / ww;
            su =
                ((m[0] + ou * m[8]) * x + (m[1] + ou * m[9]) * y + (m[2] + ou * m[10]) * z + (m[3] + ou * m[11])) * inv;
            sv =
                ((m[4] + ov * m[8]) * x + (m[5] + ov * m[9]) * y + (m[6] + ov * m[10]) * z + (m[7] + ov * m[11])) * inv;
            miss = miss || !(ww > 0.0f) || su < ou || su > f.cols + ou || sv < ov || sv > f.rows + ov;
            w *= inv * inv;
        } else {  // accumulate_chunk
            const float u = m[0] * x + m[1] * y + m[2] * z + m[3];
            const float v = m[4] * x + m[5] * y + m[6] * z + m[7];
            miss = miss || u < 0.0f || u > f.cols || v < 0.0f || v > f.rows;
            su = u - 0.5f + f.apron_u;
            sv = v - 0.5f + f.apron_v;
        }
        if (miss) return false;
        const float fu0 = ::floorf(su), fv0 = ::floorf(sv);
        const float fu = su - fu0, fv = sv - fv0;
        int bu = int(fu0), bv = int(fv0);
        bu = bu < 0 ? 0 : (bu > f.max_base_u ? f.max_base_u : bu);
        bv = bv < 0 ? 0 : (bv > f.max_base_v ? f.max_base_v : bv);
        const float* q = f.tables + std::size_t(i) * std::size_t(f.rows_padded) * std::size_t(P) +
                         std::size_t(bv) * std::size_t(P) + std::size_t(bu);
        const float r0 = (1.0f - fu) * q[0] + fu * q[1];
        const float r1 = (1.0f - fu) * q[P] + fu * q[P + 1];
        acc += w * ((1.0f - fv) * r0 + fv * r1);
        if ((i + 1) % kViewBlock == 0 || i + 1 == f.views) {
            total += double(acc);
            acc = 0.0f;
        }
    }
    out = float(total);
    return true;
}

/// grad f at x by the finite-difference stencil of ProjectionField::gradients (d2vr_stencil.glsl);
/// false where it is undefined (x and a side outside the domain: the CPU field's NaN).
D2VR_HD inline bool field_gradient(const FieldView& f, const float p[3], float g[3]) {
    float c = 0.0f;
    int have_c = -1;  // f(x) only at the edge of coverage: -1 not asked, 0 outside, 1 known
    for (int a = 0; a < 3; ++a) {
        const float h = f.fd_step[a];
        float xp[3] = {p[0], p[1], p[2]}, xm[3] = {p[0], p[1], p[2]};
        xp[a] += h;
        xm[a] -= h;
        float fp = 0.0f, fm = 0.0f;
        const bool ok_p = field_value(f, xp[0], xp[1], xp[2], fp), ok_m = field_value(f, xm[0], xm[1], xm[2], fm);
        bool ok_c = true;
        if (d2vr_fd_needs_center(ok_p, ok_m)) {
            if (have_c < 0) have_c = field_value(f, p[0], p[1], p[2], c) ? 1 : 0;
            ok_c = have_c == 1;
        }
        if (!d2vr_fd_defined(ok_p, ok_m, ok_c)) return false;
        g[a] = d2vr_fd_derivative(fp, ok_p, fm, ok_m, c, h);
    }
    return true;
}

// ---- Rays ---------------------------------------------------------------------------------------

using DeviceRay = detail::FrameRay;

/// Narrows [t0, t1] to lo <= a0 + t a1 <= hi (ViewDomain's affine slab); false for a miss.
D2VR_HD inline bool clip_slab(double a0, double a1, double lo, double hi, double& t0, double& t1) {
    if (a1 == 0.0) return a0 >= lo && a0 <= hi;
    detail::narrow((lo - a0) / a1, (hi - a0) / a1, t0, t1);
    return true;
}

/// Narrows [t0, t1] to g0 + t g1 >= 0 (ViewDomain's projective half-line).
D2VR_HD inline bool clip_half(double g0, double g1, double& t0, double& t1) {
    if (g1 == 0.0) return !(g0 < 0.0);
    const double t = -g0 / g1;
    if (g1 > 0.0)
        t0 = t0 < t ? t : t0;
    else
        t1 = t < t1 ? t : t1;
    return true;
}

/// ProjectionField::clip_ray (view_domain.cpp): the covered box, then every view's detector shrunk
/// by D2VR_CLIP_MARGIN; false where the ray misses the domain.
D2VR_HD inline bool clip_to_domain(const FieldView& f, const DeviceRay& r, double& t0, double& t1) {
    if (!detail::clip_to_box(f.box_lo, f.box_hi, r.o, r.d, t0, t1)) return false;
    const double eps = D2VR_CLIP_MARGIN;
    const double u_lo = eps * f.cols, u_hi = double(f.cols) * (1.0 - eps);
    const double v_lo = eps * f.rows, v_hi = double(f.rows) * (1.0 - eps);
    bool in = true;
    for (int i = 0; i < f.views; ++i) {
        const float* m = f.matrices + 12 * i;
        double a0[3] = {0, 0, 1}, a1[3] = {0, 0, 0};
        for (int row = 0; row < (f.projective ? 3 : 2); ++row) {  // project_line, in double
            const double k[4] = {m[4 * row], m[4 * row + 1], m[4 * row + 2], m[4 * row + 3]};
            a0[row] = k[0] * r.o[0] + k[1] * r.o[1] + k[2] * r.o[2] + k[3];
            a1[row] = k[0] * r.d[0] + k[1] * r.d[1] + k[2] * r.d[2];
        }
        if (f.projective) {
            in = clip_half(a0[0] - u_lo * a0[2], a1[0] - u_lo * a1[2], t0, t1) && in;
            in = clip_half(u_hi * a0[2] - a0[0], u_hi * a1[2] - a1[0], t0, t1) && in;
            in = clip_half(a0[1] - v_lo * a0[2], a1[1] - v_lo * a1[2], t0, t1) && in;
            in = clip_half(v_hi * a0[2] - a0[1], v_hi * a1[2] - a1[1], t0, t1) && in;
        } else {
            in = clip_slab(a0[0], a1[0], u_lo, u_hi, t0, t1) && in;
            in = clip_slab(a0[1], a1[1], v_lo, v_hi, t0, t1) && in;
        }
    }
    return in && t0 <= t1;
}

D2VR_HD inline void ray_point(const DeviceRay& r, double t, float p[3]) {
    for (int a = 0; a < 3; ++a) p[a] = float(r.o[a] + t * r.d[a]);
}

// ---- One pixel ----------------------------------------------------------------------------------

/// The transfer function at v: rgb and sigma (TransferFunction::lookup, d2vr_kernels.glsl's rules).
D2VR_HD inline void tf_lookup(const SceneSettings& s, float v, float out[4]) {
    const float x = glslf::d2vr_tf_position(v, s.tf.vmin, s.tf.index_scale, float(s.tf.n - 1));
    const int k = glslf::d2vr_tf_entry(x, int(s.tf.n));
    const float fr = x - float(k);
    const float* a = s.tf.table + 4 * k;
    for (int c = 0; c < 4; ++c) out[c] = a[c] + fr * (a[4 + c] - a[c]);
}

D2VR_HD inline void background(const SceneSettings& s, float* px) {
    for (int c = 0; c < 4; ++c) px[c] = s.background[c];
}

/// The pixel (i, j): premultiplied RGBA into px[4], the isosurface's hit distance into *depth
/// (+inf where none; other modes leave it).
D2VR_HD inline void render_pixel(const Scene& sc, int i, int j, float* px, float* depth) {
    const SceneSettings& s = sc.s;
    const FieldView& f = sc.f;
    const DeviceRay r = detail::camera_ray_at(sc.cam, double(i) + 0.5, double(j) + 0.5);  // Camera::ray(i, j)
    double t0 = r.t_min, t1 = r.t_max;
    const bool in = clip_to_domain(f, r, t0, t1);
    const double dt = s.dt;
    const double steps = ::floor((t1 - t0) / dt);  // tile_walker.hpp's setup_ray, its cap included
    const long long n = in && t1 >= t0 ? (long long)(steps < 1e9 ? steps : 1e9) + 1 : 0;
    const vec3 dir{r.d[0], r.d[1], r.d[2]};
    float p[3];
    if (s.mode == Mode::mip || s.mode == Mode::drr) {
        const bool drr = s.mode == Mode::drr;  // MIP needs no sum
        bool any = false;
        float vmax = -INFINITY, last_v = 0.0f;
        double sum = 0.0;
        long long last_k = -2;
        for (long long k = 0; k < n; ++k) {
            ray_point(r, t0 + double(k) * dt, p);
            float v;
            if (!field_value(f, p[0], p[1], p[2], v) || !(v == v)) {
                last_k = -2;
                continue;
            }
            any = true;
            vmax = v > vmax ? v : vmax;
            if (drr && last_k + 1 == k) sum += 0.5 * (double(last_v) + double(v)) * dt;  // drr_integrator.hpp
            last_k = k;
            last_v = v;
        }
        double v = vmax;
        if (drr) {
            v = sum;
            if (any && last_k == n - 1) v += double(last_v) * max(0.0, t1 - (t0 + double(n - 1) * dt));  // to the exit
        }
        return detail::value_pixel(px, any, v, s.background, s.window[0], s.window[1]);
    }
    if (s.mode == Mode::dvr) {
        const auto lookup = [&s](float v, float* o) { tf_lookup(s, v, o); };
        float T = 1.0f, C[3] = {0, 0, 0}, last_v = 0.0f;
        const float dtf = float(dt);
        bool terminated = false;
        for (long long k = 0; k < n; ++k) {
            ray_point(r, t0 + double(k) * dt, p);
            float v = NAN, e[4] = {0, 0, 0, 0};
            if (!field_value(f, p[0], p[1], p[2], v)) v = NAN;
            if (s.preintegrated) {  // the step from sample k - 1 to k (none before the first)
                if (k > 0) detail::tf_segment(s.tf, last_v, v, lookup, e);
                last_v = v;
            } else if (v == v) {
                tf_lookup(s, v, e);
            }
            const float alpha = 1.0f - ::expf(-e[3] * dtf);
            if (!(alpha > 0.0f)) continue;
            if (s.dvr_shade) {
                float g[3];
                if (field_gradient(f, p, g)) {
                    const vec3 gv{g[0], g[1], g[2]};
                    const double len = length(gv);
                    if (len > 0 && !isinf(len)) {
                        const vec3 rgb = d2vr_blinn_phong(vec3{e[0], e[1], e[2]}, gv / len, dir, s.light, s.k);
                        e[0] = float(rgb.x), e[1] = float(rgb.y), e[2] = float(rgb.z);
                    }
                }
            }
            const float w = T * alpha;
            for (int c = 0; c < 3; ++c) C[c] += w * e[c];
            T *= 1.0f - alpha;
            if (T <= s.et_transmittance) {
                terminated = true;
                break;
            }
        }
        if (s.preintegrated && !terminated && n > 0) {
            // The last sample to the domain's exit with that sample's value (dvr_integrator.hpp).
            const float ds = float(max(0.0, t1 - (t0 + double(n - 1) * dt)));
            float e[4];
            if (last_v == last_v) {
                tf_lookup(s, last_v, e);
            } else {
                e[0] = e[1] = e[2] = e[3] = 0.0f;
            }
            const float a = 1.0f - ::expf(-e[3] * ds);
            for (int c = 0; c < 3; ++c) C[c] += T * a * e[c];
            T *= 1.0f - a;
        }
        return detail::dvr_pixel(px, C, T, s.background);
    }
    // Isosurface: the first pair (k - 1, k) of opposite sides.
    if (depth) *depth = INFINITY;
    background(s, px);
    float prev_g = 0.0f;
    int prev_side = 0;
    long long hit_k = -1;
    float ga = 0.0f, gb = 0.0f;
    for (long long k = 0; k < n; ++k) {
        ray_point(r, t0 + double(k) * dt, p);
        float v = NAN;
        if (!field_value(f, p[0], p[1], p[2], v)) v = NAN;
        const float g = v - s.iso;
        const int side = detail::iso_side(g);
        if (k > 0 && prev_side * side < 0) {
            hit_k = k - 1, ga = prev_g, gb = g;
            break;
        }
        prev_g = g;
        prev_side = side;
    }
    if (hit_k < 0) return;
    // The Illinois refinement of iso_refine.hpp, as iso_integrator.hpp runs it for a tile.
    detail::IsoBracket br = detail::IsoBracket::of(t0 + double(hit_k) * dt, dt, ga, gb);
    const double tol = s.refine_tolerance * dt;
    for (int it = 0; it < s.refine_max_iterations && br.open(tol); ++it) {
        const double c = br.next();
        ray_point(r, c, p);
        float v = NAN;
        if (!field_value(f, p[0], p[1], p[2], v)) v = NAN;
        if (!br.take(c, v - s.iso)) break;  // left the domain inside the bracket: stop here
    }
    const double t_hit = br.hit();
    if (depth) *depth = float(t_hit);
    px[3] = 1.0f;
    if (!s.shade) {
        for (int c = 0; c < 3; ++c) px[c] = s.surface[c];
        return;
    }
    ray_point(r, t_hit, p);
    float g[3];
    vec3 gv{NAN, NAN, NAN};
    if (field_gradient(f, p, g)) gv = vec3{g[0], g[1], g[2]};
    const vec3 rgb = d2vr_blinn_phong(vec3{s.surface[0], s.surface[1], s.surface[2]}, d2vr_surface_normal(gv, dir), dir,
                                      s.light, s.k);
    px[0] = float(rgb.x), px[1] = float(rgb.y), px[2] = float(rgb.z);
}

}  // namespace d2vr::device
