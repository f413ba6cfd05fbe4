// SPDX-License-Identifier: GPL-3.0-or-later
// d2vr._native: the thin binding of the native core. Order matters: errors first, so every later
// area can raise them; base classes before the classes that derive from them.
#include "bindings.hpp"

PYBIND11_MODULE(_native, m) {
    m.doc() = "D2VR native core: projection sets, filtering, D2VR and grid fields, phantoms, rendering";
    using namespace d2vr::python;
    bind_errors(m);
    bind_enums(m);
    bind_geometry(m);
    bind_xtek(m);
    bind_filter(m);
    bind_fields(m);
    bind_phantoms(m);
    bind_render(m);
    bind_io(m);
    bind_slabs(m);
    bind_device(m);
}
