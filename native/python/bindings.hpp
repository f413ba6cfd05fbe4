// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Shared helpers of the d2vr._native binding: one bind_<area>.cpp per header area registers its
// part of the module. Arrays are checked here with exact messages before C++ touches memory.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <d2vr/enum_table.hpp>
#include <d2vr/error.hpp>
#include <d2vr/progress.hpp>

#include <algorithm>
#include <array>
#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace d2vr::python {

namespace py = pybind11;

/// DeprecationWarning "<old_name> is deprecated; use <new_name>" at the Python caller's line (an
/// error where warnings are errors). For the old spellings kept one release (README "API names").
inline void warn_deprecated(const char* old_name, const char* new_name) {
    const std::string msg = std::string(old_name) + " is deprecated; use " + new_name + " (the old name goes in the next release)";
    if (PyErr_WarnEx(PyExc_DeprecationWarning, msg.c_str(), 1) != 0) throw py::error_already_set();
}

/// Float32 C-contiguous array (a copy only when dtype/order differ).
using FloatArray = py::array_t<float, py::array::c_style | py::array::forcecast>;

/// Checks an N x 3 point array; returns N. `where` names the calling method for the message.
inline std::size_t check_points(const char* where, const FloatArray& p) {
    if (p.ndim() != 2 || p.shape(1) != 3)
        throw_error<ShapeError>(where, ": points must have shape (N, 3); got ndim ", p.ndim(),
                                p.ndim() >= 2 ? ", shape[1] " + std::to_string(p.shape(1)) : std::string());
    return static_cast<std::size_t>(p.shape(0));
}

/// A numpy array that owns a moved std::vector (no copy).
inline py::array_t<float> own(std::vector<float>&& v, std::vector<py::ssize_t> shape) {
    auto* heap = new std::vector<float>(std::move(v));
    py::capsule free_when_done(heap, [](void* p) { delete static_cast<std::vector<float>*>(p); });
    return py::array_t<float>(shape, heap->data(), free_when_done);
}

/// Per-view 3 x 4 matrices as a (K, 3, 4) float array.
inline py::array_t<float> matrices_array(const std::vector<std::array<float, 12>>& mats) {
    py::array_t<float> a({py::ssize_t(mats.size()), py::ssize_t(3), py::ssize_t(4)});
    float* p = a.mutable_data();
    for (const auto& mat : mats) p = std::copy(mat.begin(), mat.end(), p);
    return a;
}

/// The bytes of a file-system path given as str, bytes or os.PathLike, as os.fsencode gives them
/// (a str holding undecodable bytes as surrogate escapes gets those bytes back). Raises the
/// TypeError/ValueError of os.fsencode (wrong type, embedded NUL).
std::string fs_path(const py::handle& path);
/// A path (bytes) as Python str, as os.fsdecode makes it (undecodable bytes as surrogate escapes).
py::str fs_str(const std::string& path);

/// Refuses complex numpy arrays (and other non-real dtypes) where floats are expected, instead of
/// numpy's silent cast to the real part: TypeError "<where>: <param> has dtype complex128; expected
/// real numbers". Passes anything that is not a numpy array (lists, scalars) to the usual cast.
void check_real(const char* where, const char* param, const py::handle& value);
/// `check_real`, then the float32 C-contiguous array of `value` (ShapeError naming the parameter if
/// it is not an array of numbers).
FloatArray real_floats(const char* where, const char* param, const py::handle& value);

/// Runs `work` with the GIL released while the calling thread, if it is Python's main thread, takes
/// the GIL every 0.1 s and runs Python's signal handlers (PyErr_CheckSignals works on the main thread
/// only, and the native work gives no opening of its own without a progress callback). When a
/// handler raises (Ctrl-C: KeyboardInterrupt), `interrupted` becomes true, which `work` must treat
/// as a cancel (see `interruptible`); once it has stopped, the handler's exception is raised.
/// The work runs on a helper thread then; from other threads it runs inline. Call with the GIL held.
void run_interruptible(const std::function<void(const std::atomic<bool>& interrupted)>& work);
/// `progress` extended to cancel once `interrupted` is set (the progress to give the native call
/// inside run_interruptible; with no `progress`, a callback that only polls the flag).
ProgressCallback interruptible(ProgressCallback progress, const std::atomic<bool>& interrupted);

/// Wraps an optional Python callable f(fraction) -> bool|None as a ProgressCallback that may be
/// called with the GIL released (it takes the GIL itself); None -> no callback. A callable that
/// returns False cancels; one that raises propagates its exception.
ProgressCallback make_progress(py::object f);

void bind_errors(py::module_& m);
void bind_enums(py::module_& m);
void bind_geometry(py::module_& m);
void bind_xtek(py::module_& m);
void bind_filter(py::module_& m);
void bind_fields(py::module_& m);
void bind_phantoms(py::module_& m);
void bind_field_error(py::module_& m);  // needs AnalyticField: called by bind_phantoms
void bind_render(py::module_& m);
void bind_io(py::module_& m);
void bind_slabs(py::module_& m);
void bind_device(py::module_& m);

}  // namespace d2vr::python
namespace d2vr {
class RenderContext;
}
namespace d2vr::python {
/// The RenderContext of a Field object, kept with it (bind_render.cpp).
std::shared_ptr<RenderContext> context_of(const py::object& field_obj);

}  // namespace d2vr::python
