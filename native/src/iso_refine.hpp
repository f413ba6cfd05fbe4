// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// The isosurface's side rule and the Illinois refinement of a hit, written once for the CPU
// renderer (iso_integrator.hpp, which batches the refinement over a tile's rays) and the GPU
// backend's pixel kernel (device_kernels.hpp, one ray per thread).
#include "host_device.hpp"

namespace d2vr::detail {

/// The side of a sample's f - iso: +1 at or above (a plateau f = iso counts as above, so a bracket
/// closes on the edge of {f >= iso}), -1 below, 0 for NaN (outside the domain: no side, no pair).
D2VR_HD inline int iso_side(float g) {
    return g == g ? (g >= 0.0f ? 1 : -1) : 0;
}

/// The bracket [ta, tb] of a crossing pair, with f - iso at its ends, refined by the Illinois
/// method (regula falsi that halves the value kept twice in a row at the same end, and bisects
/// after four steps that did not halve the bracket).
struct IsoBracket {
    double ta = 0, tb = 0;
    float ga = 0, gb = 0;  // real values of f - iso at the ends
    float ma = 0, mb = 0;  // Illinois-scaled copies
    int retained = 0;      // -1: a kept twice in a row, +1: b
    int stall = 0;

    D2VR_HD static IsoBracket of(double ta, double dt, float ga, float gb) {
        IsoBracket x;
        x.ta = ta;
        x.tb = ta + dt;
        x.ga = x.ma = ga;
        x.gb = x.mb = gb;
        return x;
    }
    /// Whether the bracket is still wider than `tol` (the refinement goes on).
    D2VR_HD bool open(double tol) const { return tb - ta > tol; }
    /// The next point to evaluate, inside the bracket.
    D2VR_HD double next() {
        if (stall >= 4) {  // rarely: Illinois already halves a stuck end
            stall = 0;
            return 0.5 * (ta + tb);
        }
        const double c = ta - double(ma) * (tb - ta) / (double(mb) - double(ma));
        return c > ta && c < tb ? c : 0.5 * (ta + tb);
    }
    /// Takes f - iso at c (from next()); false where c left the domain, which ends the bracket there.
    D2VR_HD bool take(double c, float g) {
        const double old = tb - ta;
        const int s = iso_side(g);
        if (s == 0) {
            ta = tb = c;
            return false;
        }
        if (s == iso_side(ga)) {
            ta = c;
            ga = ma = g;
            if (retained == 1) mb *= 0.5f;
            retained = 1;
        } else {
            tb = c;
            gb = mb = g;
            if (retained == -1) ma *= 0.5f;
            retained = -1;
        }
        stall = (tb - ta) > 0.5 * old ? stall + 1 : 0;
        return true;
    }
    /// The hit: the secant of the real end values, inside the bracket.
    D2VR_HD double hit() const {
        if (ta == tb) return ta;
        const double c = ta - double(ga) * (tb - ta) / (double(gb) - double(ga));
        return c >= ta && c <= tb ? c : 0.5 * (ta + tb);
    }
};

}  // namespace d2vr::detail
