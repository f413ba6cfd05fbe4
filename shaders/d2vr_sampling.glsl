// SPDX-License-Identifier: GPL-3.0-or-later
// D2VR slice preview, sampling library: the field f(x) = sum_i w_i Q_i(M_i x) evaluated from the
// filtered projections exactly as the C++ sampler does (native/src/projection_field.cpp), the
// FBP grid baseline, and the transfer function.
//
// Conventions shared with C++ (one source of truth: the matrices and tables come packed from
// d2vr.ProjectionField.matrices / .packed_tables):
//  - view i maps data-space x (mm) to detector (u w, v w, w) by its 3x4 matrix rows r0, r1, r2;
//    pixel centres sit at integer + 0.5; a point is in the field's domain when every view sees it:
//    0 <= u <= cols and 0 <= v <= rows (else the sample is skipped, as C++ gives NaN);
//  - index space: stored texel j of a view table sits at s = j, and s = u - 0.5 + apron_u
//    (v likewise), so hardware bilinear filtering at texcoord (s + 0.5) / size is the C++ linear
//    kernel (GL texel centres are at (j + 0.5) / size);
//  - cubic kernels (Catmull-Rom, B-spline on prefiltered tables) use 4 x 4 texelFetch taps from
//    floor(s) - 1 with the weights of d2vr_kernels.glsl (compiled into interpolation.hpp too).
// Defines chosen by Python: D2VR_VIEWS (K), D2VR_MATRIX_TEXTURE (matrices in a texture instead of
// the uniform block), D2VR_PROJECTIVE (cone beam: ProjectionField.projective), D2VR_INTERP_{NEAREST,LINEAR,CATMULL_ROM,BSPLINE}, D2VR_SOURCE_{PROJ,GRID}.

/* The ray x + t dir inside the box: t in [t0, t1] (t0 <= 0 <= t1 for x in the box). */
void d2vr_clip_box(vec3 x, vec3 dir, inout float t0, inout float t1)
{
  for (int a = 0; a < 3; a++) {
    if (dir[a] != 0.0) {
      float ta = (P.box_lo[a] - x[a]) / dir[a], tb = (P.box_hi[a] - x[a]) / dir[a];
      t0 = max(t0, min(ta, tb));
      t1 = min(t1, max(ta, tb));
    }
  }
}

#ifdef D2VR_SOURCE_PROJ

vec4 d2vr_row(int i, int r)
{
#ifdef D2VR_MATRIX_TEXTURE
  return texelFetch(mat_tex, ivec2(r, i), 0);
#else
  return V.rows[3 * i + r];
#endif
}

float d2vr_weight(int i)
{
#ifdef D2VR_MATRIX_TEXTURE
  return texelFetch(mat_tex, ivec2(3, i), 0).x;
#else
  return V.weights[i / 4][i % 4];
#endif
}

/* Detector coordinates (pixels) of x in view i, and the view's distance weight there: affine
 * views (parallel beam) u = r0.x, v = r1.x, weight 1; with D2VR_PROJECTIVE (cone beam) the
 * numerators divided by w = r2.x and the FDK weight 1 / w^2 (projection_model.hpp's project();
 * w <= 0, behind the source, is a miss: the weight is then 0 and d2vr_sees refuses it). */
vec2 d2vr_uv(int i, vec3 x, out float weight)
{
  vec4 xh = vec4(x, 1.0);
#ifdef D2VR_PROJECTIVE
  float w = dot(d2vr_row(i, 2), xh);
  float inv = 1.0 / w;
  weight = w > 0.0 ? inv * inv : 0.0;
  return vec2(dot(d2vr_row(i, 0), xh), dot(d2vr_row(i, 1), xh)) * inv;
#else
  weight = 1.0;
  return vec2(dot(d2vr_row(i, 0), xh), dot(d2vr_row(i, 1), xh));
#endif
}

vec2 d2vr_uv(int i, vec3 x)
{
  float unused;
  return d2vr_uv(i, x, unused);
}

/* Whether the view sees x (weight > 0: in front of the source). */
bool d2vr_sees(vec2 uv, float weight)
{
  return weight > 0.0 && uv.x >= 0.0 && uv.x <= P.detector.x && uv.y >= 0.0 && uv.y <= P.detector.y;
}

/* Whether every view (of the subset summed) sees x. */
bool d2vr_in_domain(vec3 x)
{
  int first = int(P.views.x), stride = int(P.views.y);
  for (int i = first; i < D2VR_VIEWS; i += stride) {
    float weight;
    vec2 uv = d2vr_uv(i, x, weight);
    if (!d2vr_sees(uv, weight)) {
      return false;
    }
  }
  return true;
}

#ifdef D2VR_MODE_DRR
/* Where the ray x + t dir is in the domain, as ProjectionField::clip_ray: the box, then every
 * view's slab 0 <= u <= U, 0 <= v <= V shrunk by D2VR_CLIP_MARGIN of the detector (parallel
 * beam: u and v are affine along the ray; cone beam: the numerators a and w are, so lo <= a / w
 * <= hi is the pair of half-lines a - lo w >= 0, hi w - a >= 0, as ViewDomain::clip_projective). */
#ifdef D2VR_PROJECTIVE
void d2vr_half_line(float g0, float g1, inout float t0, inout float t1)
{
  if (g1 > 0.0) {
    t0 = max(t0, -g0 / g1);
  }
  else if (g1 < 0.0) {
    t1 = min(t1, -g0 / g1);
  }
  else if (g0 < 0.0) {
    t1 = -1e30; /* parallel to the edge and outside it: a miss */
  }
}
#endif

void d2vr_domain_interval(vec3 x, vec3 dir, out float t0, out float t1)
{
  t0 = -1e30;
  t1 = 1e30;
  d2vr_clip_box(x, dir, t0, t1);
  int first = int(P.views.x), stride = int(P.views.y);
  vec2 lo = D2VR_CLIP_MARGIN * P.detector.xy, hi = (1.0 - D2VR_CLIP_MARGIN) * P.detector.xy;
#ifdef D2VR_PROJECTIVE
  vec4 xh = vec4(x, 1.0);
  for (int i = first; i < D2VR_VIEWS; i += stride) {
    float w0 = dot(d2vr_row(i, 2), xh), w1 = dot(d2vr_row(i, 2).xyz, dir);
    for (int c = 0; c < 2; c++) {
      float a0 = dot(d2vr_row(i, c), xh), a1 = dot(d2vr_row(i, c).xyz, dir);
      d2vr_half_line(a0 - lo[c] * w0, a1 - lo[c] * w1, t0, t1);
      d2vr_half_line(hi[c] * w0 - a0, hi[c] * w1 - a1, t0, t1);
    }
  }
#else
  for (int i = first; i < D2VR_VIEWS; i += stride) {
    vec2 a0 = d2vr_uv(i, x);
    vec2 a1 = vec2(dot(d2vr_row(i, 0).xyz, dir), dot(d2vr_row(i, 1).xyz, dir));
    for (int c = 0; c < 2; c++) {
      if (a1[c] != 0.0) {
        float ta = (lo[c] - a0[c]) / a1[c], tb = (hi[c] - a0[c]) / a1[c];
        t0 = max(t0, min(ta, tb));
        t1 = min(t1, max(ta, tb));
      }
    }
  }
#endif
}
#endif

/* The cubic kernels of d2vr_kernels.glsl (the C++ sampler's source too). */
void d2vr_kernel(float f, out vec4 w, out vec4 dw)
{
#if defined(D2VR_INTERP_CATMULL_ROM)
  w = d2vr_catmull_rom_weights(f);
  dw = d2vr_catmull_rom_derivatives(f);
#else /* cubic B-spline */
  w = d2vr_bspline_weights(f);
  dw = d2vr_bspline_derivatives(f);
#endif
}

/* Q_i at index-space position s (and, with grad, dQ/du from dq_tex and dQ/dv from the kernel;
 * D2VR_GRADIENT_SPECTRAL shaders only, the others have no dq_tex). */
float d2vr_table(int i, vec2 s, bool grad, out vec2 dq)
{
  dq = vec2(0.0);
  vec2 size = P.table.xy;
  float layer = float(i);
#if defined(D2VR_INTERP_NEAREST)
  ivec2 b = clamp(ivec2(floor(s + 0.5)), ivec2(0), ivec2(size) - 1);
#ifdef D2VR_GRADIENT_SPECTRAL
  if (grad) {
    dq.x = texelFetch(dq_tex, ivec3(b, i), 0).r;
  }
#endif
  return texelFetch(proj_tex, ivec3(b, i), 0).r;
#elif defined(D2VR_INTERP_LINEAR)
#ifdef D2VR_GRADIENT_SPECTRAL
  if (grad) {
    /* dQ/du: the dQ/du table, bilinear; dQ/dv: the linear kernel's derivative (row b+1 minus
     * row b, each interpolated along u only, i.e. sampled at exact texel-centre rows). */
    float b = clamp(floor(s.y), 0.0, size.y - 2.0);
    float r0 = texture(proj_tex, vec3((s.x + 0.5) / size.x, (b + 0.5) / size.y, layer)).r;
    float r1 = texture(proj_tex, vec3((s.x + 0.5) / size.x, (b + 1.5) / size.y, layer)).r;
    dq.x = texture(dq_tex, vec3((s + 0.5) / size, layer)).r;
    dq.y = r1 - r0;
  }
#endif
  return texture(proj_tex, vec3((s + 0.5) / size, layer)).r;
#else
  vec2 fl = floor(s);
  vec2 f = s - fl;
  ivec2 b = clamp(ivec2(fl) - 1, ivec2(0), ivec2(size) - 4);
  vec4 wu, wv, dwu, dwv;
  d2vr_kernel(f.x, wu, dwu);
  d2vr_kernel(f.y, wv, dwv);
  float val = 0.0;
  for (int a = 0; a < 4; a++) {
    float r = 0.0, dr = 0.0;
    for (int c = 0; c < 4; c++) {
      ivec3 t = ivec3(b.x + c, b.y + a, i);
      r += wu[c] * texelFetch(proj_tex, t, 0).r;
#ifdef D2VR_GRADIENT_SPECTRAL
      if (grad) {
        dr += wu[c] * texelFetch(dq_tex, t, 0).r;
      }
#endif
    }
    val += wv[a] * r;
    if (grad) {
      dq.x += wv[a] * dr;
      dq.y += dwv[a] * r;
    }
  }
  return val;
#endif
}

/* f(x) over the views first, first + stride, ... (weights scaled to the full set); false outside
 * the domain. */
bool d2vr_value(vec3 x, out float value)
{
  int first = int(P.views.x), stride = int(P.views.y);
  vec2 apron = P.detector.zw;
  float acc = 0.0;
  vec2 unused;
  for (int i = first; i < D2VR_VIEWS; i += stride) {
    float weight;
    vec2 uv = d2vr_uv(i, x, weight);
    if (!d2vr_sees(uv, weight)) {
      return false;
    }
    acc += d2vr_weight(i) * weight * d2vr_table(i, uv - 0.5 + apron, false, unused);
  }
  value = acc * P.table.z;
  return true;
}

#ifdef D2VR_GRADIENT_SPECTRAL
/* grad f(x) = sum_i w_i (dQ_i/du grad u_i + dQ_i/dv grad v_i) (parallel beam: the matrix rows). */
vec3 d2vr_gradient(vec3 x)
{
  int first = int(P.views.x), stride = int(P.views.y);
  vec2 apron = P.detector.zw;
  vec3 g = vec3(0.0);
  for (int i = first; i < D2VR_VIEWS; i += stride) {
    vec2 uv = d2vr_uv(i, x);
    vec2 dq;
    d2vr_table(i, uv - 0.5 + apron, true, dq);
    g += d2vr_weight(i) * (dq.x * d2vr_row(i, 0).xyz + dq.y * d2vr_row(i, 1).xyz);
  }
  return g * P.table.z;
}
#elif defined(D2VR_MODE_ISO)
/* ProjectionField::gradients with finite differences, steps P.grid_size.xyz mm (one detector
 * pixel): the stencil of d2vr_stencil.glsl, as in C++. Where it is undefined (x and a side outside
 * the domain; C++: NaN) the whole gradient is the zero vector, which d2vr_surface_normal treats as
 * it treats NaN. */
vec3 d2vr_gradient(vec3 x)
{
  vec3 g = vec3(0.0);
  float c = 0.0;
  int have_c = -1; /* f(x) only at the edge of coverage, as C++: -1 not yet, 0 outside, 1 known */
  for (int a = 0; a < 3; a++) {
    float h = P.grid_size[a];
    vec3 xp = x, xm = x;
    xp[a] += h;
    xm[a] -= h;
    float fp, fm;
    bool ok_p = d2vr_value(xp, fp), ok_m = d2vr_value(xm, fm);
    bool ok_c = true;
    if (d2vr_fd_needs_center(ok_p, ok_m)) {
      if (have_c < 0) {
        have_c = d2vr_value(x, c) ? 1 : 0;
      }
      ok_c = have_c == 1;
    }
    if (!d2vr_fd_defined(ok_p, ok_m, ok_c)) {
      return vec3(0.0);
    }
    g[a] = d2vr_fd_derivative(fp, ok_p, fm, ok_m, c, h);
  }
  return g;
}
#endif

#endif /* D2VR_SOURCE_PROJ */

#ifdef D2VR_SOURCE_GRID

bool d2vr_in_box(vec3 x)
{
  return all(greaterThanEqual(x, P.box_lo.xyz)) && all(lessThanEqual(x, P.box_hi.xyz));
}

bool d2vr_in_domain(vec3 x)
{
  return d2vr_in_box(x);
}

void d2vr_domain_interval(vec3 x, vec3 dir, out float t0, out float t1)
{
  t0 = -1e30;
  t1 = 1e30;
  d2vr_clip_box(x, dir, t0, t1);
}

/* Trilinear, clamped to the edge voxels: hardware filtering of the 3-D texture whose voxel
 * centres are at lo + (i + 0.5) h, as GridField::sample. */
float d2vr_grid(vec3 x)
{
  return texture(grid_tex, (x - P.box_lo.xyz) / (P.box_hi.xyz - P.box_lo.xyz)).r;
}

bool d2vr_value(vec3 x, out float value)
{
  value = 0.0;
  if (!d2vr_in_box(x)) {
    return false;
  }
  value = d2vr_grid(x);
  return true;
}

/* GridField::gradients: central differences one voxel each way, the stencil clamped into the box. */
vec3 d2vr_gradient(vec3 x)
{
  vec3 h = (P.box_hi.xyz - P.box_lo.xyz) / P.grid_size.xyz;
  vec3 g;
  for (int a = 0; a < 3; a++) { /* GridField::gradients' stencil (d2vr_stencil.glsl) */
    vec3 lo = x, hi = x;
    lo[a] = d2vr_fd_clamped_lo(x[a], h[a], P.box_lo[a]);
    hi[a] = d2vr_fd_clamped_hi(x[a], h[a], P.box_hi[a]);
    g[a] = d2vr_fd_span_derivative(d2vr_grid(hi), d2vr_grid(lo), hi[a] - lo[a]);
  }
  return g;
}

#endif /* D2VR_SOURCE_GRID */

#ifdef D2VR_MODE_DVR
/* The transfer function: N RGBA entries (rgb, extinction sigma in 1/mm) over [vmin, vmax],
 * linearly interpolated and clamped, as TransferFunction::lookup (d2vr_kernels.glsl). */
vec4 d2vr_transfer(float v)
{
  float n = P.tf.z;
  float s = d2vr_tf_position(v, P.tf.x, P.tf.w, n - 1.0);
  int k = d2vr_tf_entry(s, int(n));
  float f = s - float(k);
  vec4 a = texelFetch(tf_tex, ivec2(k, 0), 0);
  vec4 b = texelFetch(tf_tex, ivec2(k + 1, 0), 0);
  return a + f * (b - a);
}
#endif
