// SPDX-License-Identifier: GPL-3.0-or-later
#include <d2vr/error.hpp>
#include <d2vr/projection_set.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>

namespace {
d2vr::ParallelGeometry geometry(std::size_t k) {
    d2vr::ParallelGeometry g;
    for (std::size_t i = 0; i < k; ++i) g.angles_rad.push_back(3.14159265358979 * static_cast<double>(i) / static_cast<double>(k));
    return g;
}

// Expects `f` to throw E with a message containing every fragment.
template <class E, class F>
void expect_error(F f, std::initializer_list<const char*> fragments) {
    try {
        f();
        FAIL() << "no exception";
    } catch (const E& e) {
        const std::string msg = e.what();
        for (const char* frag : fragments) EXPECT_NE(msg.find(frag), std::string::npos) << msg << " lacks '" << frag << "'";
    }
}
}  // namespace

TEST(ProjectionSet, DefaultsCentreToDetectorMiddle) {
    d2vr::ProjectionSet s(std::vector<float>(4 * 3 * 6, 0.0f), 4, 3, 6, geometry(4));
    EXPECT_DOUBLE_EQ(s.geometry().center_u_px, 3.0);
    EXPECT_DOUBLE_EQ(s.geometry().center_v_px, 1.5);
    EXPECT_DOUBLE_EQ(s.covered_radius_mm(), 3.0);
    EXPECT_EQ(s.matrices().size(), 4u);
    EXPECT_EQ(s.weights().size(), 4u);
}

TEST(ProjectionSet, ExplicitZeroCentreIsKept) {
    auto g = geometry(2);
    g.center_v_px = 0.0;  // z = 0 on the bottom edge of the detector
    d2vr::ProjectionSet s(std::vector<float>(2 * 4 * 4, 0.0f), 2, 4, 4, g);
    EXPECT_DOUBLE_EQ(s.geometry().center_v_px, 0.0);
    EXPECT_DOUBLE_EQ(s.covered_z_mm()[0], 0.0);
}

TEST(ProjectionSet, CoveredRadiusShrinksWithOffCentreAxis) {
    auto g = geometry(2);
    g.cor_offset_px = 6.3;  // Savu: axis at u = 86.3 of 160 columns -> 73.7 px to the right edge
    d2vr::ProjectionSet s(std::vector<float>(2 * 1 * 160, 0.0f), 2, 1, 160, g);
    EXPECT_NEAR(s.covered_radius_mm(), 73.7, 1e-9);
}

TEST(ProjectionSet, RejectsZeroViews) {
    expect_error<d2vr::ShapeError>([] { d2vr::ProjectionSet({}, 0, 1, 1, geometry(0)); }, {"views is 0"});
}

TEST(ProjectionSet, RejectsDataSizeMismatch) {
    expect_error<d2vr::ShapeError>([] { d2vr::ProjectionSet(std::vector<float>(10), 2, 2, 2, geometry(2)); },
                                   {"data has 10 values", "2*2*2 = 8"});
}

TEST(ProjectionSet, RejectsAngleCountMismatch) {
    expect_error<d2vr::ShapeError>([] { d2vr::ProjectionSet(std::vector<float>(8), 2, 2, 2, geometry(3)); },
                                   {"angles_rad has 3", "expected 2"});
}

TEST(ProjectionSet, RejectsNonFiniteData) {
    std::vector<float> d(2 * 2 * 3, 1.0f);
    d[1 * 6 + 1 * 3 + 2] = std::numeric_limits<float>::infinity();
    expect_error<d2vr::InvalidArgument>([&] { d2vr::ProjectionSet(d, 2, 2, 3, geometry(2)); }, {"data[1][1][2]", "inf"});
    d[0] = std::numeric_limits<float>::quiet_NaN();
    expect_error<d2vr::InvalidArgument>([&] { d2vr::ProjectionSet(d, 2, 2, 3, geometry(2)); }, {"data[0][0][0]", "nan"});
}

TEST(ProjectionSet, RejectsNonFiniteAngle) {
    auto g = geometry(2);
    g.angles_rad[1] = std::numeric_limits<double>::quiet_NaN();
    expect_error<d2vr::GeometryError>([&] { d2vr::ProjectionSet(std::vector<float>(8), 2, 2, 2, g); }, {"angles_rad[1]"});
}

TEST(ProjectionSet, RejectsDuplicateAnglesModuloFullTurn) {
    auto g = geometry(3);
    g.angles_rad[2] = g.angles_rad[0] + 2.0 * 3.14159265358979323846;
    expect_error<d2vr::GeometryError>([&] { d2vr::ProjectionSet(std::vector<float>(12), 3, 2, 2, g); },
                                      {"duplicate angle", "views 0 and 2"});
}

TEST(ProjectionSet, AcceptsOppositeAngles) {
    // 0 and 180 degrees see the same lines mirrored: a valid (redundant) pair, not a duplicate.
    auto g = geometry(2);
    g.angles_rad = {0.0, 3.14159265358979323846};
    EXPECT_NO_THROW(d2vr::ProjectionSet(std::vector<float>(8), 2, 2, 2, g));
}

TEST(ProjectionSet, RejectsNonPositiveSpacing) {
    auto g = geometry(2);
    g.du_mm = 0.0;
    expect_error<d2vr::GeometryError>([&] { d2vr::ProjectionSet(std::vector<float>(8), 2, 2, 2, g); }, {"du_mm is 0"});
    g.du_mm = 1.0;
    g.dv_mm = -1.0;
    expect_error<d2vr::GeometryError>([&] { d2vr::ProjectionSet(std::vector<float>(8), 2, 2, 2, g); }, {"dv_mm is -1"});
}

TEST(ProjectionSet, RejectsInfiniteCentre) {
    auto g = geometry(2);
    g.cor_offset_px = std::numeric_limits<double>::infinity();
    expect_error<d2vr::GeometryError>([&] { d2vr::ProjectionSet(std::vector<float>(8), 2, 2, 2, g); }, {"cor_offset_px"});
}
