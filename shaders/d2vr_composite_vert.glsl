// SPDX-License-Identifier: GPL-3.0-or-later
// D2VR slice preview, final pass: a full-screen triangle pair in normalised device coordinates.
void main()
{
  uv = 0.5 * pos + 0.5;
  gl_Position = vec4(pos, 0.0, 1.0);
}
