// SPDX-License-Identifier: GPL-3.0-or-later
// Binding of projection-set I/O and OpenVDB export.
#include "bindings.hpp"

namespace d2vr::python {
void bind_io(py::module_&) {}
}  // namespace d2vr::python
