// SPDX-License-Identifier: GPL-3.0-or-later
// Binding of the renderer (camera, transfer function, octree, render, image output).
#include "bindings.hpp"

namespace d2vr::python {
void bind_render(py::module_&) {}
}  // namespace d2vr::python
