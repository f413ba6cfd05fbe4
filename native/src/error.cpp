// SPDX-License-Identifier: GPL-3.0-or-later
#include <d2vr/error.hpp>

#include <unistd.h>

namespace d2vr {

void check_allocation(const char* where, double bytes, double limit_bytes) {
    const bool own_limit = limit_bytes > 0.0;
    if (!own_limit) {
        // Half of physical memory: leaves room for the host (Blender) and a copy in flight.
        const double pages = static_cast<double>(sysconf(_SC_PHYS_PAGES));
        const double page = static_cast<double>(sysconf(_SC_PAGE_SIZE));
        limit_bytes = pages > 0 && page > 0 ? 0.5 * pages * page : 8.0 * (1ull << 30);
    }
    if (!(bytes >= 0.0) || bytes > limit_bytes)
        throw_error<ResourceError>(where, ": allocation of ", bytes / (1 << 20), " MiB refused; expected at most ",
                                   limit_bytes / (1 << 20), " MiB",
                                   own_limit ? " (the caller's limit)" : " (half of physical memory)");
}

}  // namespace d2vr
