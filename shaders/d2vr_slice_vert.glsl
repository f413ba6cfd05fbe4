// SPDX-License-Identifier: GPL-3.0-or-later
// D2VR slice preview, vertex stage: view-aligned slice quads given in the object's data space
// (mm). The interface (inputs, the Params uniform block, outputs) is declared in Python with
// gpu.types.GPUShaderCreateInfo (addon/preview/shaders.py).
void main()
{
  p_data = pos;
  gl_Position = P.mvp * vec4(pos, 1.0);
}
