// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// The one error hierarchy of D2VR. Every public function validates at its boundary and throws one
// of these with a message "<Type.method>: <param> <problem>; expected <X>, got <Y>[. <hint>]".
// The Python binding maps each to a class that also subclasses the matching builtin.
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

namespace d2vr {

/// Base of every D2VR error.
class Error : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};
/// A caller passed a value outside what the function accepts (Python: ValueError).
class InvalidArgument : public Error {
public:
    using Error::Error;
};
/// Array shapes that do not fit together (Python: ValueError).
class ShapeError : public InvalidArgument {
public:
    using InvalidArgument::InvalidArgument;
};
/// Geometry that is degenerate or inconsistent: angles, spacing, matrices (Python: ValueError).
class GeometryError : public InvalidArgument {
public:
    using InvalidArgument::InvalidArgument;
};
/// A file could not be read or written (Python: OSError).
class IoError : public Error {
public:
    using Error::Error;
};
/// Memory or another resource would be exceeded; raised before allocating (Python: MemoryError).
class ResourceError : public Error {
public:
    using Error::Error;
};
/// The caller's cancel flag stopped the work (Python: RuntimeError subclass `Cancelled`).
class Cancelled : public Error {
public:
    using Error::Error;
};
/// A bug in D2VR: an invariant did not hold (Python: RuntimeError).
class InternalError : public Error {
public:
    using Error::Error;
};

namespace detail {
/// Concatenates streamable parts into one message.
template <class... Parts>
std::string message(Parts&&... parts) {
    std::ostringstream os;
    os.precision(9);
    (os << ... << std::forward<Parts>(parts));
    return os.str();
}
}  // namespace detail

/// Throws `E` with the streamed parts as message: `throw_error<ShapeError>("A.b: x ", n, ...)`.
template <class E, class... Parts>
[[noreturn]] void throw_error(Parts&&... parts) {
    throw E(detail::message(std::forward<Parts>(parts)...));
}

/// Refuses an allocation of `bytes` above `limit_bytes` (default: a fraction of physical memory).
void check_allocation(const char* where, double bytes, double limit_bytes = 0.0);

}  // namespace d2vr
