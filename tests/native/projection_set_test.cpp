// SPDX-License-Identifier: GPL-3.0-or-later
#include <d2vr/error.hpp>
#include <d2vr/projection_set.hpp>

#include <gtest/gtest.h>

TEST(ProjectionSet, Placeholder) { SUCCEED(); }
