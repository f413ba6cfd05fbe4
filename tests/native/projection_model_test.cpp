// SPDX-License-Identifier: GPL-3.0-or-later
// The projection model: the affine fast path agrees with the general (dividing) projection on
// parallel-beam views, box and ray projections contain what the point projection gives, and a
// set whose w row is not (0, 0, 0, 1) is refused where the affine path would be taken.
#include <d2vr/error.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/projection_model.hpp>
#include <d2vr/scanner.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

using namespace d2vr;

namespace {
std::vector<ViewMatrix> some_views() {
    ParallelGeometry g;
    g.angles_rad = {0.0, 0.4, 1.3, 2.9};
    g.du_mm = 0.7;
    g.dv_mm = 1.1;
    g.cor_offset_px = 1.25;
    g.center_u_px = 16.0;
    g.center_v_px = 9.0;
    return parallel_view_matrices(g);
}
}  // namespace

TEST(ProjectionModel, AffinePathEqualsTheGeneralProjectionOnParallelViews) {
    std::mt19937 rng(1);
    std::uniform_real_distribution<double> U(-5, 5);
    for (const ViewMatrix& m : some_views()) {
        ASSERT_TRUE(is_affine(m));
        const AffineView<double> a(m);
        EXPECT_TRUE(a.separates_z());
        for (int k = 0; k < 50; ++k) {
            const glm::dvec3 p(U(rng), U(rng), U(rng));
            const DetectorPoint q = project(m, p);
            // w = 1 exactly, so the division is exact: the two paths agree bit for bit.
            EXPECT_EQ(q.w, 1.0);
            EXPECT_EQ(q.weight, 1.0);
            EXPECT_EQ(q.u, a.u(p.x, p.y, p.z));
            EXPECT_EQ(q.v, a.v(p.x, p.y, p.z));
            EXPECT_EQ(a.u(p.x, p.y, p.z), a.u_xy(p.x, p.y));  // u_z = 0 exactly for parallel beam
        }
    }
}

TEST(ProjectionModel, BoxAndRayProjectionsHoldThePointProjections) {
    std::mt19937 rng(2);
    std::uniform_real_distribution<double> U(-3, 3), F(0, 1);
    ViewMatrix tilted = some_views()[1];
    tilted[2] = 0.3f;  // a general affine view: u depends on z, v on x
    tilted[4] = -0.2f;
    for (const ViewMatrix& m : {some_views()[2], tilted}) {
        const AffineView<double> a(m);
        for (int trial = 0; trial < 20; ++trial) {
            double lo[3], hi[3];
            for (int i = 0; i < 3; ++i) {
                const double x = U(rng), y = U(rng);
                lo[i] = std::min(x, y);
                hi[i] = std::max(x, y);
            }
            const DetectorRect r = project_range(a, lo, hi);
            for (int k = 0; k < 30; ++k) {
                const glm::dvec3 p(lo[0] + F(rng) * (hi[0] - lo[0]), lo[1] + F(rng) * (hi[1] - lo[1]),
                                   lo[2] + F(rng) * (hi[2] - lo[2]));
                const DetectorPoint q = project(m, p);
                // The rectangle's ends and q are sums of 3 products and a constant: each within
                // 4 ulps of the magnitudes (|u_c| + sum |u_i| max(|lo_i|, |hi_i|) <~ 40 here).
                const double tol = 16 * std::numeric_limits<double>::epsilon() * 64.0;
                EXPECT_GE(q.u, r.u_lo - tol);
                EXPECT_LE(q.u, r.u_hi + tol);
                EXPECT_GE(q.v, r.v_lo - tol);
                EXPECT_LE(q.v, r.v_hi + tol);
            }
            const std::array<double, 3> o{U(rng), U(rng), U(rng)}, d{U(rng), U(rng), U(rng)};
            const DetectorLine l = project_line(a, o, d);
            EXPECT_EQ(l.w0, 1.0);
            EXPECT_EQ(l.dw, 0.0);
            const double t = U(rng);
            const DetectorPoint q = project(m, glm::dvec3(o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]));
            // Both sides are ~6 double operations on terms of at most |u0| + |t du| (resp. v): a
            // few ulps of that, bounded by 16 eps.
            const double eps = std::numeric_limits<double>::epsilon();
            EXPECT_NEAR((l.u0 + t * l.du) / (l.w0 + t * l.dw), q.u, 16 * eps * (std::abs(l.u0) + std::abs(t * l.du) + 1));
            EXPECT_NEAR((l.v0 + t * l.dv) / (l.w0 + t * l.dw), q.v, 16 * eps * (std::abs(l.v0) + std::abs(t * l.dv) + 1));
        }
    }
}

TEST(ProjectionModel, ProjectiveViewsAreRefusedWhereTheAffinePathIsTaken) {
    std::vector<ViewMatrix> mats = some_views();
    EXPECT_NO_THROW(validate_affine(mats, "ProjectionSet"));
    mats[2][8] = 0.25f;  // a cone-beam-like w row on view 2
    try {
        validate_affine(mats, "ProjectionSet");
        FAIL() << "a w row != (0, 0, 0, 1) must be refused";
    } catch (const GeometryError& e) {
        const std::string msg = e.what();
        EXPECT_NE(msg.find("ProjectionSet: view 2 has the w row (0.25, 0, 0, 1)"), std::string::npos) << msg;
        EXPECT_NE(msg.find("expected (0, 0, 0, 1)"), std::string::npos) << msg;
    }
    mats[2][8] = 0.0f;
    mats[3][11] = 2.0f;  // w = 2: the same rays, but not the affine normalisation
    EXPECT_THROW(validate_affine(mats, "ProjectionSet"), GeometryError);
}

TEST(ProjectionModel, ProjectionFieldPreparesGradientsByMethod) {
    ScanOptions so;
    so.rows = 8;
    so.cols = 12;
    const ProjectionSet set = scan(MarschnerLobb(), uniform_geometry(8, 8, 12, 1.0, -1.0, 1.0), so);
    const ProjectionField fd(set);
    const GradientPreparation a = fd.prepare_gradients();
    EXPECT_TRUE(a.skipped);
    EXPECT_EQ(a.note, "finite differences of f");
    ProjectionFieldOptions o;
    o.gradient = GradientMethod::spectral;
    const ProjectionField sp(set, o);
    EXPECT_FALSE(sp.has_gradients());
    const GradientPreparation b = sp.prepare_gradients();
    EXPECT_FALSE(b.skipped);
    EXPECT_EQ(b.note, "made dQ/du");
    EXPECT_TRUE(sp.has_gradients());
    EXPECT_EQ(sp.prepare_gradients().note, "already present");
    EXPECT_EQ(MarschnerLobb().prepare_gradients().note, "field gives gradients directly");
}
