/* SPDX-License-Identifier: GPL-3.0-or-later */
/* D2VR shading, ONE source for the C++ renderer (native/src/shading.hpp includes this file with
 * vec3/vec4/dot/length/max/pow defined over double) and the GLSL preview (addon/preview/shaders.py
 * splices it in front of the sampling library, D2VR_REAL = float). Write only the common subset
 * of C++ and GLSL here: no swizzles but .x .y .z .w, no GLSL-only built-ins, literals that are
 * valid in both (0.0), D2VR_REAL for scalars, D2VR_FN before each function (C++: inline;
 * GLSL: empty). The model is stated in docs/rendering_model.md. */
#ifndef D2VR_SHADING_GLSL
#define D2VR_SHADING_GLSL

/* The normal of an isosurface at a hit from the field's gradient g: g / |g|, or facing the
 * viewer (-dir) where the gradient vanishes or is not finite. */
D2VR_FN vec3 d2vr_surface_normal(vec3 g, vec3 dir)
{
  D2VR_REAL len = length(g);
  return (len > 0.0 && !isinf(len)) ? g / len : -dir;
}

/* Blinn-Phong, two-sided, white light: n is a unit normal, dir the unit ray direction (from the
 * eye), l the unit direction towards the light, k = (ambient, diffuse, specular, shininess).
 * The normal is flipped to face the viewer (n . v >= 0 with v = -dir) before BOTH n . l and n . h
 * are taken, so a back-facing surface is lit, highlight included, exactly as its front would be
 * seen from behind. The specular term is the light's colour (white): it is added untinted, the
 * base colour scales only the ambient and diffuse terms.
 *   rgb = base (k_a + k_d max(0, n . l)) + k_s max(0, n . h)^shininess,  h = (l + v) / |l + v| */
D2VR_FN vec3 d2vr_blinn_phong(vec3 base, vec3 n, vec3 dir, vec3 l, vec4 k)
{
  if (dot(n, dir) > 0.0) {
    n = -n;
  }
  D2VR_REAL ndl = max(0.0, dot(n, l));
  vec3 h = l - dir;
  D2VR_REAL hl = length(h);
  D2VR_REAL ndh = hl > 0.0 ? max(0.0, dot(n, h) / hl) : 0.0;
  return base * (k.x + k.y * ndl) + vec3(k.z * pow(ndh, k.w));
}

#endif /* D2VR_SHADING_GLSL */
