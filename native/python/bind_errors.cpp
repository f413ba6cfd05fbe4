// SPDX-License-Identifier: GPL-3.0-or-later
// C++ error types become Python classes that also subclass the matching builtin, so callers can
// catch either d2vr.ShapeError or ValueError.
#include "bindings.hpp"

#include <memory>

namespace d2vr::python {

namespace {
PyObject* make_class(py::module_& m, const char* name, std::initializer_list<PyObject*> bases, const char* doc) {
    py::tuple b(bases.size());
    std::size_t i = 0;
    for (PyObject* base : bases) b[i++] = py::reinterpret_borrow<py::object>(base);
    const std::string qualified = std::string("d2vr.") + name;
    PyObject* cls = PyErr_NewExceptionWithDoc(qualified.c_str(), doc, b.ptr(), nullptr);
    if (!cls) throw py::error_already_set();
    m.add_object(name, py::reinterpret_borrow<py::object>(cls));
    return cls;
}
}  // namespace

ProgressCallback make_progress(py::object f) {
    if (f.is_none()) return {};
    // The Python object must be copied and released with the GIL held.
    auto holder = std::shared_ptr<py::object>(new py::object(std::move(f)), [](py::object* o) {
        py::gil_scoped_acquire gil;
        delete o;
    });
    return [holder](double fraction) {
        py::gil_scoped_acquire gil;
        py::object r = (*holder)(fraction);
        return r.is_none() || r.cast<bool>();
    };
}

void bind_errors(py::module_& m) {
    static PyObject* error = make_class(m, "Error", {PyExc_Exception}, "Base of every D2VR error.");
    static PyObject* invalid = make_class(m, "InvalidArgument", {error, PyExc_ValueError}, "A value outside what is accepted.");
    static PyObject* shape = make_class(m, "ShapeError", {invalid}, "Array shapes that do not fit together.");
    static PyObject* geometry = make_class(m, "GeometryError", {invalid}, "Degenerate or inconsistent geometry.");
    static PyObject* io = make_class(m, "IoError", {error, PyExc_OSError}, "A file could not be read or written.");
    static PyObject* resource = make_class(m, "ResourceError", {error, PyExc_MemoryError}, "Memory would be exceeded.");
    static PyObject* cancelled = make_class(m, "Cancelled", {error, PyExc_RuntimeError}, "Work stopped by its cancel flag.");
    static PyObject* internal = make_class(m, "InternalError", {error, PyExc_RuntimeError}, "A bug in D2VR.");
    py::register_exception_translator([](std::exception_ptr p) {
        try {
            if (p) std::rethrow_exception(p);
        } catch (const ShapeError& e) {
            PyErr_SetString(shape, e.what());
        } catch (const GeometryError& e) {
            PyErr_SetString(geometry, e.what());
        } catch (const InvalidArgument& e) {
            PyErr_SetString(invalid, e.what());
        } catch (const IoError& e) {
            PyErr_SetString(io, e.what());
        } catch (const ResourceError& e) {
            PyErr_SetString(resource, e.what());
        } catch (const Cancelled& e) {
            PyErr_SetString(cancelled, e.what());
        } catch (const InternalError& e) {
            PyErr_SetString(internal, e.what());
        } catch (const Error& e) {
            PyErr_SetString(error, e.what());
        }
    });
}

}  // namespace d2vr::python
