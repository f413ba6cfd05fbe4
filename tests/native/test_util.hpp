// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Helpers shared by native tests of any unit.
#include <exception>
#include <functional>
#include <string>

namespace d2vr_test {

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
