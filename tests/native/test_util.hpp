// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Helpers shared by native tests of any unit.
#include <d2vr/error.hpp>

#include <cstdlib>
#include <exception>
#include <functional>
#include <string>

namespace d2vr_test {

/// Restores the process-wide memory limit and D2VR_MEMORY_LIMIT when a test ends.
struct LimitGuard {
    ~LimitGuard() {
        d2vr::set_memory_limit(0.0);
        ::unsetenv("D2VR_MEMORY_LIMIT");
    }
};

/// The what() of the exception f throws, or "" if it throws none.
inline std::string message_of(const std::function<void()>& f) {
    try {
        f();
    } catch (const std::exception& e) {
        return e.what();
    }
    return "";
}

}  // namespace d2vr_test
