// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// The one error hierarchy of D2VR. Every public function validates at its boundary and throws one
// of these with a message "<Type.method>: <param> <problem>; expected <X>, got <Y>[. <hint>]".
// The Python binding maps each to a class that also subclasses the matching builtin.
#include <initializer_list>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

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

// ---- Memory budget
// One budget for every large allocation: the smallest of
//  - half of physical memory, and what the kernel reports available (MemAvailable),
//  - the cgroup limit of the process's own cgroup and its ancestors (v2 memory.max, v1
//    memory.limit_in_bytes), less what the cgroup already uses (its usage minus inactive file cache),
//  - RLIMIT_AS (less VmSize) and RLIMIT_DATA (less VmData) where set,
//  - the user's limits: the D2VR_MEMORY_LIMIT environment variable, set_memory_limit(), and a
//    caller's own limit (LoadOptions::memory_limit_bytes, ...), each a cap on one request.

/// Where the budget came from and how large it is.
struct MemoryBudget {
    double bytes = 0.0;  ///< what one request may take now
    std::string source;  ///< the smallest source, e.g. "cgroup v1 memory.limit_in_bytes of /a (...)"
};

/// What the system says about memory; read by `read_system_memory`, or filled by tests.
/// Values < 0 are unknown / unlimited.
struct SystemMemory {
    double physical_bytes = -1, available_bytes = -1;   ///< /proc/meminfo MemTotal, MemAvailable
    struct CgroupLimit {
        std::string file;        ///< the limit file read
        double limit_bytes = -1; ///< its value (finite limits only)
        double used_bytes = 0;   ///< the cgroup's usage less its inactive file cache
    };
    std::vector<CgroupLimit> cgroup;                    ///< every finite limit from the process's cgroup up
    double rlimit_as_bytes = -1, vm_size_bytes = 0;      ///< RLIMIT_AS, /proc/self/status VmSize
    double rlimit_data_bytes = -1, vm_data_bytes = 0;    ///< RLIMIT_DATA, VmData
};

/// Reads the system's memory limits; `root` prefixes every path ("/proc/self/cgroup",
/// "/sys/fs/cgroup/...", "/proc/meminfo", "/proc/self/status"), so tests can point it at a fake
/// tree. With `with_rlimits`, also the process's RLIMIT_AS and RLIMIT_DATA.
SystemMemory read_system_memory(const std::string& root = "", bool with_rlimits = true);

/// The budget from `system` and the user's limits (`limit_bytes` > 0: the caller's own; the
/// global from set_memory_limit() and D2VR_MEMORY_LIMIT). Throws InvalidArgument for a NaN or
/// negative `limit_bytes` or a D2VR_MEMORY_LIMIT that is not a size.
MemoryBudget memory_budget(const SystemMemory& system, double limit_bytes = 0.0);
/// The budget now, for this process.
MemoryBudget memory_budget(double limit_bytes = 0.0);

/// Sets the process-wide user limit in bytes (0: none). Throws InvalidArgument for NaN or < 0.
void set_memory_limit(double bytes);
/// The process-wide user limit (0: none).
double memory_limit();
/// Parses a size "1073741824", "512M", "1.5 GiB", "2g" (K, M, G, T are powers of 1024).
double parse_memory_size(const std::string& text, const char* where);
/// Throws InvalidArgument "<where>: memory_limit_bytes is <v>; expected >= 0 (0: no limit of its own)".
void validate_memory_limit(const char* where, double limit_bytes);

/// Refuses an allocation of `bytes` above the memory budget (`limit_bytes` > 0 caps it further)
/// with a ResourceError naming the figure, the budget and where the budget came from.
void check_allocation(const char* where, double bytes, double limit_bytes = 0.0);

/// One part of what a build will hold, for check_allocation's itemised form.
struct MemoryPart {
    const char* what;
    double bytes;
};
/// Checks the sum of `parts` once; the message lists every part.
void check_allocation(const char* where, std::initializer_list<MemoryPart> parts, double limit_bytes = 0.0);

}  // namespace d2vr
