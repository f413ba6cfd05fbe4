// SPDX-License-Identifier: GPL-3.0-or-later
// D2VR slice preview, final pass: the slice image into the viewport (premultiplied "over").
// mode 0 (DVR, ISO): as it is. mode 1 (MIP, DRR): red holds the raw value, alpha > 0 marks rays
// that met the domain; the value window maps it to grey, rgb = (v - lo) / (hi - lo) (lo >= hi: v).
// exact = 1 (same size as the target): the texel under this pixel, unfiltered; else bilinear.
void main()
{
  vec4 c = exact != 0 ? texelFetch(image, ivec2(gl_FragCoord.xy), 0) : texture(image, uv);
  if (mode == 0) {
    frag_color = c;
    return;
  }
  if (c.a <= 0.0) {
    frag_color = vec4(0.0);
    return;
  }
  float v = c.r;
  if (window.x < window.y) {
    v = (v - window.x) / (window.y - window.x);
  }
  if (clamp_output != 0) {
    v = clamp(v, 0.0, 1.0);
  }
  frag_color = vec4(v, v, v, 1.0);
}
