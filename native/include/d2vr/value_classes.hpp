// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Value classes: what a render needs of a sample's value, as closed ranges of values that all give
// it the same result. An isosurface needs only a sample's side until a pair crosses: two classes,
// [-inf, below the iso value] and [iso value, +inf]. Point-classified DVR needs a sample's value
// only through the transfer function: a range where its extinction is zero (the sample adds
// nothing) or where all four channels are constant is one class. The sign tests on partial sums
// (view_stages.hpp, Field::values_sided) stop summing a sample's views once the views summed so
// far, plus a bound of the rest, lie in one class, and give the sample that class's proxy: a value
// with the same result (+-inf for the iso sides, a value of the range for a transfer function).
#include <array>
#include <cmath>
#include <cstddef>
#include <limits>

namespace d2vr {

struct ValueClasses {
    /// The most classes a render tests against (a transfer function keeps its widest ranges).
    static constexpr std::size_t kMax = 8;
    std::size_t n = 0;
    /// Class c holds the values in [lo[c], hi[c]]; sorted and disjoint (hi[c] < lo[c + 1]).
    std::array<float, kMax> lo{}, hi{}, proxy{};

    /// An isosurface's sides of `threshold`: below ([-inf, the float under it], proxy -inf) and at
    /// or above ([threshold, +inf], proxy +inf). A double sum in a side's range rounds to a float
    /// in it, as the bounds are floats.
    static ValueClasses sides(float threshold) {
        constexpr float inf = std::numeric_limits<float>::infinity();
        ValueClasses c;
        c.n = 2;
        c.lo[0] = -inf, c.hi[0] = std::nextafter(threshold, -inf), c.proxy[0] = -inf;
        c.lo[1] = threshold, c.hi[1] = inf, c.proxy[1] = inf;
        return c;
    }

    /// The class whose range holds all of [a, b], or -1 (also for NaN). Only the first class
    /// reaching a can (the ranges are sorted and disjoint).
    int find(double a, double b) const {
        for (std::size_t c = 0; c < n; ++c)
            if (double(hi[c]) >= a) return double(lo[c]) <= a && b <= double(hi[c]) ? int(c) : -1;
        return -1;
    }
};

}  // namespace d2vr
