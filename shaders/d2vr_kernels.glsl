/* SPDX-License-Identifier: GPL-3.0-or-later */
/* D2VR interpolation kernels and transfer-function indexing, ONE source for the C++ sampler
 * (native/include/d2vr/shared_kernels.hpp includes this file with a float vec4 defined, for
 * interpolation.hpp and transfer_function.hpp) and the GLSL preview (addon/preview/shaders.py splices it in, D2VR_FLOAT =
 * float, D2VR_FN empty; C++: inline). Common subset of C++ and GLSL only: vec4 built from four scalars, scalar * vec4,
 * vec4 / scalar, float literals with an f suffix (so C++ computes in float as GLSL does), D2VR_FN
 * before each function (C++: inline; GLSL: empty). */
#ifndef D2VR_KERNELS_GLSL
#define D2VR_KERNELS_GLSL

/* Tap weights of the 4 taps floor(s) - 1 .. floor(s) + 2 at fraction f = s - floor(s) in [0, 1),
 * and their derivatives d w / d s. Catmull-Rom: C1, interpolating. */
D2VR_FN vec4 d2vr_catmull_rom_weights(D2VR_FLOAT f)
{
  D2VR_FLOAT f2 = f * f;
  D2VR_FLOAT f3 = f2 * f;
  return 0.5f * vec4(-f3 + 2.0f * f2 - f, 3.0f * f3 - 5.0f * f2 + 2.0f, -3.0f * f3 + 4.0f * f2 + f, f3 - f2);
}

D2VR_FN vec4 d2vr_catmull_rom_derivatives(D2VR_FLOAT f)
{
  D2VR_FLOAT f2 = f * f;
  return 0.5f * vec4(-3.0f * f2 + 4.0f * f - 1.0f, 9.0f * f2 - 10.0f * f, -9.0f * f2 + 8.0f * f + 1.0f,
                     3.0f * f2 - 2.0f * f);
}

/* Cubic B-spline (C2; interpolating on prefiltered coefficients). */
D2VR_FN vec4 d2vr_bspline_weights(D2VR_FLOAT f)
{
  D2VR_FLOAT g = 1.0f - f;
  D2VR_FLOAT f2 = f * f;
  D2VR_FLOAT f3 = f2 * f;
  return vec4(g * g * g, 3.0f * f3 - 6.0f * f2 + 4.0f, -3.0f * f3 + 3.0f * f2 + 3.0f * f + 1.0f, f3) / 6.0f;
}

D2VR_FN vec4 d2vr_bspline_derivatives(D2VR_FLOAT f)
{
  D2VR_FLOAT g = 1.0f - f;
  D2VR_FLOAT f2 = f * f;
  return vec4(-0.5f * g * g, 1.5f * f2 - 2.0f * f, -1.5f * f2 + f + 0.5f, 0.5f * f2);
}

/* Transfer function: position of value v in its table of `entries` RGBA entries over [vmin, vmax],
 * s = (v - vmin) index_scale clamped to [0, last], last = entries - 1 and index_scale =
 * (entries - 1) / (vmax - vmin) (rounded once to float by TransferFunction::index_scale, which
 * d2vr.PreviewParams packs for the shader); the value is entry k = d2vr_tf_entry(s) and the next,
 * mixed linearly by the fraction s - k. */
D2VR_FN D2VR_FLOAT d2vr_tf_position(D2VR_FLOAT v, D2VR_FLOAT vmin, D2VR_FLOAT index_scale, D2VR_FLOAT last)
{
  D2VR_FLOAT s = (v - vmin) * index_scale;
  return s < 0.0f ? 0.0f : (s > last ? last : s);
}

/* (Compared in float, so a NaN position, from a degenerate window, reads the last entry pair
 * instead of converting NaN to int.) */
D2VR_FN int d2vr_tf_entry(D2VR_FLOAT s, int entries)
{
  return s < D2VR_FLOAT(entries - 2) ? int(s) : entries - 2;
}

/* A D2VR ray is clipped to where every view sees it: 0 <= u <= cols, 0 <= v <= rows, each slab
 * shrunk by this fraction of the detector so float rounding at the very edge cannot flag a sample
 * as outside (ProjectionField::clip_ray; the preview's d2vr_domain_interval). A macro, so it is
 * the double 1e-4 in C++ and the float 1e-4 in GLSL. */
#define D2VR_CLIP_MARGIN 1e-4

#endif /* D2VR_KERNELS_GLSL */
