// SPDX-License-Identifier: GPL-3.0-or-later
// C++ error types become Python classes that also subclass the matching builtin, so callers can
// catch either d2vr.ShapeError or ValueError.
// Messages are UTF-8 where D2VR writes them, but quote file names and file contents, which may
// hold any bytes: they are decoded with errors='backslashreplace', so the text always arrives.
// Also here: the argument conversions every binding shares (paths, real arrays) and the Ctrl-C
// check of long native calls.
#include "bindings.hpp"

#include <chrono>
#include <condition_variable>
#include <cstring>
#include <filesystem>
#include <memory>
#include <mutex>
#include <thread>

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

// PyErr_SetString decodes strictly: a message with one undecodable byte would leave the exception
// without any text (args == ()).
void set_error(PyObject* type, const char* what) {
    PyObject* msg = PyUnicode_DecodeUTF8(what, static_cast<Py_ssize_t>(std::strlen(what)), "backslashreplace");
    if (!msg) {
        PyErr_Clear();
        msg = PyUnicode_FromString("(message could not be decoded)");
    }
    PyErr_SetObject(type, msg);
    Py_XDECREF(msg);
}
}  // namespace

std::string fs_path(const py::handle& path) {
    PyObject* bytes = nullptr;
    if (!PyUnicode_FSConverter(path.ptr(), &bytes)) throw py::error_already_set();
    const py::object owner = py::reinterpret_steal<py::object>(bytes);
    return std::string(PyBytes_AS_STRING(bytes), static_cast<std::size_t>(PyBytes_GET_SIZE(bytes)));
}

py::str fs_str(const std::string& path) {
    PyObject* s = PyUnicode_DecodeFSDefaultAndSize(path.data(), static_cast<Py_ssize_t>(path.size()));
    if (!s) throw py::error_already_set();
    return py::reinterpret_steal<py::str>(s);
}

void check_real(const char* where, const char* param, const py::handle& value) {
    if (!py::isinstance<py::array>(value)) return;
    const py::dtype dt = py::reinterpret_borrow<py::array>(value).dtype();
    const char kind = dt.kind();
    if (kind != 'f' && kind != 'i' && kind != 'u' && kind != 'b')
        throw py::type_error(std::string(where) + ": " + param + " has dtype " +
                             dt.attr("name").cast<std::string>() +
                             "; expected real numbers (float or integer)" +
                             (kind == 'c' ? ". Pass np.real(x) or np.abs(x) explicitly" : ""));
}

FloatArray real_floats(const char* where, const char* param, const py::handle& value) {
    check_real(where, param, value);
    FloatArray a = FloatArray::ensure(value);
    if (!a)
        throw py::type_error(std::string(where) + ": " + param + " is not an array of numbers; got " +
                             py::str(py::type::of(value)).cast<std::string>());
    return a;
}

void run_interruptible(const std::function<void(const std::atomic<bool>& interrupted)>& work) {
    std::atomic<bool> interrupted{false};
    const bool main_thread =
        PyThread_get_thread_ident() ==
        py::module_::import("threading").attr("main_thread")().attr("ident").cast<unsigned long>();
    if (!main_thread) {
        py::gil_scoped_release nogil;
        work(interrupted);
        return;
    }
    std::exception_ptr failure;
    std::mutex mutex;
    std::condition_variable finished;
    bool done = false;
    PyObject *type = nullptr, *value = nullptr, *trace = nullptr;
    {
        py::gil_scoped_release nogil;
        std::thread worker([&] {
            try {
                work(interrupted);
            } catch (...) {
                failure = std::current_exception();
            }
            std::lock_guard<std::mutex> lock(mutex);
            done = true;
            finished.notify_one();
        });
        std::unique_lock<std::mutex> lock(mutex);
        while (!done) {
            finished.wait_for(lock, std::chrono::milliseconds(100));
            if (done || interrupted.load()) continue;
            lock.unlock();
            {
                py::gil_scoped_acquire gil;
                if (PyErr_CheckSignals() != 0) {
                    PyErr_Fetch(&type, &value, &trace);
                    interrupted.store(true);
                }
            }
            lock.lock();
        }
        lock.unlock();
        worker.join();
    }
    if (type) {
        failure = nullptr;  // (the work's Cancelled, destroyed here with the GIL held)
        PyErr_Restore(type, value, trace);
        throw py::error_already_set();
    }
    if (failure) std::rethrow_exception(failure);
}

ProgressCallback interruptible(ProgressCallback progress, const std::atomic<bool>& interrupted) {
    return [progress = std::move(progress), &interrupted](double fraction) {
        if (interrupted.load(std::memory_order_relaxed)) return false;
        return progress ? progress(fraction) : true;
    };
}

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
    m.def("memory_budget", [](double limit_bytes) {
        const MemoryBudget b = memory_budget(limit_bytes);
        py::dict d;
        d["bytes"] = b.bytes;
        d["source"] = b.source;
        return d;
    }, py::arg("limit_bytes") = 0.0,
          "What one large allocation may take now: {'bytes', 'source'}, the smallest of half of physical memory,\n"
          "MemAvailable, the cgroup limit less its usage, RLIMIT_AS/RLIMIT_DATA less what is mapped,\n"
          "D2VR_MEMORY_LIMIT, set_memory_limit() and limit_bytes.");
    m.def("set_memory_limit", [](py::object bytes) { set_memory_limit(bytes.is_none() ? 0.0 : bytes.cast<double>()); },
          py::arg("bytes"), "Caps every large allocation of this process at `bytes` (0 or None: no cap of its own).");
    m.def("memory_limit", &memory_limit, "The cap set by set_memory_limit (0: none).");
    py::register_exception_translator([](std::exception_ptr p) {
        try {
            if (p) std::rethrow_exception(p);
        } catch (const ShapeError& e) {
            set_error(shape, e.what());
        } catch (const GeometryError& e) {
            set_error(geometry, e.what());
        } catch (const InvalidArgument& e) {
            set_error(invalid, e.what());
        } catch (const IoError& e) {
            set_error(io, e.what());
        } catch (const ResourceError& e) {
            set_error(resource, e.what());
        } catch (const Cancelled& e) {
            set_error(cancelled, e.what());
        } catch (const InternalError& e) {
            set_error(internal, e.what());
        } catch (const Error& e) {
            set_error(error, e.what());
        } catch (const std::filesystem::filesystem_error& e) {
            // (a symlink loop, a permission): the library's file errors, not a bare RuntimeError
            set_error(io, e.what());
        }
    });
}

}  // namespace d2vr::python
