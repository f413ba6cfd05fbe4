// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Shared helpers of the d2vr._native binding: one bind_<area>.cpp per header area registers its
// part of the module. Arrays are checked here with exact messages before C++ touches memory.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <d2vr/error.hpp>
#include <d2vr/progress.hpp>

#include <string>

namespace d2vr::python {

namespace py = pybind11;

/// Float32 C-contiguous array (a copy only when dtype/order differ).
using FloatArray = py::array_t<float, py::array::c_style | py::array::forcecast>;

/// Checks an N x 3 point array; returns N. `where` names the calling method for the message.
inline std::size_t check_points(const char* where, const FloatArray& p) {
    if (p.ndim() != 2 || p.shape(1) != 3)
        throw_error<ShapeError>(where, ": points must have shape (N, 3); got ndim ", p.ndim(),
                                p.ndim() >= 2 ? ", shape[1] " + std::to_string(p.shape(1)) : std::string());
    return static_cast<std::size_t>(p.shape(0));
}

/// Wraps an optional Python callable f(fraction) -> bool|None as a ProgressCallback that may be
/// called with the GIL released (it takes the GIL itself); None -> no callback. A callable that
/// returns False cancels; one that raises propagates its exception.
ProgressCallback make_progress(py::object f);

void bind_errors(py::module_& m);
void bind_geometry(py::module_& m);
void bind_filter(py::module_& m);
void bind_fields(py::module_& m);
void bind_phantoms(py::module_& m);
void bind_field_error(py::module_& m);  // needs AnalyticField: called by bind_phantoms
void bind_render(py::module_& m);
void bind_io(py::module_& m);

}  // namespace d2vr::python
