// SPDX-License-Identifier: GPL-3.0-or-later
// D2VR slice preview, fragment stage: one sample of the ray through this pixel on this slice.
// Slices are planes across the view axis, P.view_dir.w mm apart, drawn far to near. Modes
// (D2VR_MODE_*), matching the C++ renderer (native/include/d2vr/renderer.hpp):
//  - DVR: premultiplied (c alpha, alpha), alpha = 1 - exp(-sigma ds), blended "over" back to
//    front: the same sum C += T alpha c as front-to-back marching;
//  - MIP: the raw value in red, its order in gl_FragDepth (depth test LESS keeps the maximum);
//  - DRR: value x ds added up (trapezoid, constant to the domain's exit, as C++), path length in
//    alpha;
//  - ISO: a crossing between this sample and the previous one (one step nearer the eye), its
//    position interpolated linearly, shaded Blinn-Phong (d2vr_shading.glsl, the C++ renderer's
//    source too: two-sided headlight) with the field's gradient; the nearest crossing wins
//    through the depth test.
// The composite pass (d2vr_composite_frag.glsl) applies the MIP/DRR value window.

void main()
{
  vec3 x = p_data;
  vec3 eps = 1e-6 * (P.box_hi.xyz - P.box_lo.xyz);
  if (any(lessThan(x, P.box_lo.xyz - eps)) || any(greaterThan(x, P.box_hi.xyz + eps))) {
    discard;
  }
  /* Ray direction through this fragment (data space) and the step along it between slices. */
  vec3 dir = P.eye.w > 0.5 ? normalize(x - P.eye.xyz) : P.view_dir.xyz;
  float ds = P.view_dir.w / dot(dir, P.view_dir.xyz);

#if defined(D2VR_MODE_DVR)
  float v;
  if (!d2vr_value(x, v)) {
    discard;
  }
  vec4 tf = d2vr_transfer(v);
  float alpha = 1.0 - exp(-tf.a * ds);
  frag_color = vec4(tf.rgb * alpha, alpha);

#elif defined(D2VR_MODE_MIP)
  float v;
  if (!d2vr_value(x, v)) {
    discard;
  }
  /* Order-preserving map of any real value into (0, 1): larger values -> smaller depth. */
  float t = (v - P.tf.x) / max(P.tf.y - P.tf.x, 1e-30);
  gl_FragDepth = 0.5 - atan(t - 0.5) / 3.14159265358979;
  frag_color = vec4(v, v, v, 1.0);

#elif defined(D2VR_MODE_DRR)
  float v;
  if (!d2vr_value(x, v)) {
    discard;
  }
  /* The C++ rule: trapezoids between consecutive samples, and the value held constant from the
   * last sample to where the ray leaves the domain. With this sample at t = 0 and the domain at
   * [t0, t1] along the ray, its weight is (first ? -t0 : ds/2) + (last ? t1 : ds/2). */
  float t0, t1;
  d2vr_domain_interval(x, dir, t0, t1);
  float weight = (t0 > -ds ? max(-t0, 0.0) : 0.5 * ds) + (t1 < ds ? max(t1, 0.0) : 0.5 * ds);
  frag_color = vec4(v * weight, v * weight, v * weight, ds);

#else /* D2VR_MODE_ISO */
  float v1, v0;
  vec3 x0 = x - ds * dir;
  if (!d2vr_value(x, v1) || !d2vr_value(x0, v0)) {
    discard;
  }
  float iso = P.light.w;
  /* ">= iso counts as above", as in C++. */
  if ((v0 >= iso) == (v1 >= iso)) {
    discard;
  }
  float t = clamp((iso - v0) / (v1 - v0), 0.0, 1.0);
  vec3 hit = mix(x0, x, t);
  vec3 col = P.surface.rgb;
  if (P.surface.w > 0.5) {
    /* d2vr_shading.glsl: the renderer's Blinn-Phong (two-sided, untinted specular) */
    col = d2vr_blinn_phong(col, d2vr_surface_normal(d2vr_gradient(hit), dir), dir, P.light.xyz, P.shading);
  }
  /* Depth of the interpolated hit, so the nearest crossing wins between slices too. */
  vec4 clip = P.mvp * vec4(hit, 1.0);
  gl_FragDepth = clamp(0.5 * (clip.z / clip.w) + 0.5, 0.0, 1.0);
  frag_color = vec4(col, 1.0);
#endif
}
