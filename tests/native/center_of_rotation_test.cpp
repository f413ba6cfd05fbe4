// SPDX-License-Identifier: GPL-3.0-or-later
// Centre of rotation from opposite views: known offsets on analytic scans (both conventions, the
// index one and the geometry's offset), agreement with the scanner, and clear refusals.
#include "io_test_util.hpp"

#include <d2vr/center_of_rotation.hpp>
#include <d2vr/error.hpp>
#include <d2vr/phantom.hpp>
#include <d2vr/scanner.hpp>

#include <gtest/gtest.h>

namespace {

using namespace d2vr;
using namespace d2vr_io_test;

TEST(CenterOfRotation, RecoversKnownOffsetsOnAnalyticScans) {
    // Noise-free Gaussian blobs (sigma >= 2.4 px): the mirror SSD is smooth, and the parabola
    // through three integer shifts finds its vertex to a few hundredths of a shift; the centre is
    // half the shift, so 0.05 px is a comfortable bound. Offsets include half and odd fractions.
    for (double cor : {0.0, 6.3, -4.75, 2.5, 11.1}) {
        const ProjectionSet set = blob_set(37, 6, 64, cor, 180.0, true);  // 0..180 deg: views 0 and 36 opposite
        const CenterEstimate e = estimate_center_of_rotation(set);
        SCOPED_TRACE(cor);
        EXPECT_NEAR(e.cor_offset_px, cor, 0.05);
        EXPECT_NEAR(e.center_px, 32.0 + cor - 0.5, 0.05);  // index convention: U/2 + cor - 0.5
        EXPECT_NEAR(center_of_rotation_px(set), 32.0 + cor - 0.5, 1e-12);
        EXPECT_EQ(e.view_a, 0u);
        EXPECT_EQ(e.view_b, 36u);
        // The residual is the parabola's vertex value, exact only at integer shifts: a few 1e-2
        // of the view's RMS at fractional ones. Views 90 deg apart are no mirror pair: far larger.
        EXPECT_LT(e.residual, 0.03);
        double wrong = 0.0;
        center_from_opposite_views(set.view(0), set.view(18), set.rows(), set.cols(), 0.5, &wrong);
        EXPECT_GT(wrong, 10.0 * e.residual);
    }
}

TEST(CenterOfRotation, UsesSeveralPairsOnAFullTurn) {
    const ProjectionSet set = blob_set(40, 4, 48, -3.2, 360.0, false);  // 9 deg steps: 20 exact pairs
    CenterOptions o;
    o.max_pairs = 5;
    const CenterEstimate e = estimate_center_of_rotation(set, o);
    EXPECT_EQ(e.pairs_used, 5u);
    for (double c : e.per_pair_px) EXPECT_NEAR(c, 24.0 - 3.2 - 0.5, 0.05);
    EXPECT_LE(e.spread_px, 0.1);
}

TEST(CenterOfRotation, AgreesWithTheScannersGeometry) {
    // The scanner (another module) projects an off-centre phantom with cor_offset_px = 5.4; the
    // estimate must find the same axis: both sides use u = (x cos + y sin)/du + U/2 + cor.
    ParallelGeometry g = uniform_geometry(61, 4, 64, 1.0, -0.1, 0.1);
    // Make it 0..180 inclusive so that view 0 and view 60 are opposite.
    for (std::size_t i = 0; i < 61; ++i) g.angles_rad[i] = kPi * static_cast<double>(i) / 60.0;
    g.cor_offset_px = 5.4;
    std::vector<Gaussian> blobs = {{{0.3, -0.2, 0.0}, 0.12, 1.0}, {{-0.4, 0.25, 0.0}, 0.08, 2.0}};
    const GaussianPhantom ph(blobs, Aabb{{-1, -1, -1}, {1, 1, 1}});
    ScanOptions so;
    so.rows = 4;
    so.cols = 64;
    const ProjectionSet set = scan(ph, g, so);
    const CenterEstimate e = estimate_center_of_rotation(set);
    EXPECT_NEAR(e.cor_offset_px, 5.4, 0.05);
}

TEST(CenterOfRotation, RefusesWithoutAnOppositePair) {
    const ProjectionSet set = blob_set(10, 2, 32, 0.0, 90.0, true);  // 0..90 deg
    try {
        estimate_center_of_rotation(set);
        ADD_FAILURE() << "no exception";
    } catch (const GeometryError& e) {
        const std::string m = e.what();
        EXPECT_NE(m.find("no two views are 180 deg apart"), std::string::npos) << m;
        EXPECT_NE(m.find("closest views 0 and 9"), std::string::npos) << m;
    }
}

TEST(CenterOfRotation, RefusesBadArguments) {
    const ProjectionSet set = blob_set(5, 2, 32, 0.0, 180.0, true);
    CenterOptions o;
    o.rows = std::array<std::size_t, 2>{1, 5};
    EXPECT_THROW(estimate_center_of_rotation(set, o), InvalidArgument);
    std::vector<double> angles(4, 0.0);
    EXPECT_THROW(estimate_center_of_rotation(set.data().data(), 5, 2, 32, angles), ShapeError);
}

TEST(CenterOfRotation, ConventionHelpersInvertEachOther) {
    // Savu (U = 160): index 85.8 <-> offset 6.3 (the brief's worked example).
    EXPECT_NEAR(cor_offset_from_center(85.8, 160), 6.3, 1e-12);
    EXPECT_NEAR(center_from_cor_offset(6.3, 160), 85.8, 1e-12);
}

}  // namespace
