// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Progress reporting and cancellation for long work (reconstruction, scanning, rendering).
#include <functional>

namespace d2vr {

/// Called with the fraction done (0..1) from the calling thread or a worker (serialise inside if
/// needed); return false to cancel, and the work throws Cancelled at the next check.
using ProgressCallback = std::function<bool(double)>;

}  // namespace d2vr
