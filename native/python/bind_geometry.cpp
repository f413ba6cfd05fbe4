// SPDX-License-Identifier: GPL-3.0-or-later
// Binding of geometry.hpp and projection_set.hpp.
#include "bindings.hpp"

#include <functional>

#include <d2vr/cone_geometry.hpp>
#include <d2vr/fdk_weights.hpp>
#include <d2vr/geometry.hpp>
#include <d2vr/projection_set.hpp>

namespace d2vr::python {

namespace {
std::array<double, 3> vec3(const char* where, const char* name, const std::vector<double>& v) {
    if (v.size() != 3) throw_error<ShapeError>(where, ": ", name, " has ", v.size(), " entries; expected 3 (x, y, z mm)");
    return {v[0], v[1], v[2]};
}
ProjectionSet make_set(const char* where, const py::object& data_obj, const std::function<ProjectionSet(std::vector<float>, std::size_t, std::size_t, std::size_t)>& make) {
    const FloatArray data = real_floats(where, "data", data_obj);
    if (data.ndim() != 3)
        throw_error<ShapeError>(where, ": data must have 3 dimensions (views, rows, cols); got ndim ", data.ndim());
    const auto k = static_cast<std::size_t>(data.shape(0)), v = static_cast<std::size_t>(data.shape(1)),
               u = static_cast<std::size_t>(data.shape(2));
    std::vector<float> copy(data.data(), data.data() + data.size());
    py::gil_scoped_release nogil;
    return make(std::move(copy), k, v, u);
}
/// Views from a (K, 12) array (ASTRA cone_vec rows) or a list of ConeView.
std::vector<ConeView> views_arg(const py::object& o) {
    constexpr const char* where = "ConeVectorGeometry";
    std::vector<ConeView> out;
    if (py::isinstance<py::list>(o) || py::isinstance<py::tuple>(o)) {
        bool all_views = true;
        for (const auto& item : o) all_views = all_views && py::isinstance<ConeView>(item);
        if (all_views) {
            for (const auto& item : o) out.push_back(item.cast<ConeView>());
            return out;
        }
    }
    check_real(where, "views", o);
    const auto a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(o);
    if (!a || a.ndim() != 2 || a.shape(1) != 12)
        throw_error<ShapeError>(where,
                                ": views must be (K, 12) numbers (source, detector centre, u, v per view: "
                                "ASTRA cone_vec) or a list of ConeView; got ndim ",
                                a ? a.ndim() : -1,
                                a && a.ndim() == 2 ? ", shape[1] " + std::to_string(a.shape(1)) : std::string());
    for (py::ssize_t i = 0; i < a.shape(0); ++i) {
        const double* r = a.data(i, 0);
        out.push_back({{r[0], r[1], r[2]}, {r[3], r[4], r[5]}, {r[6], r[7], r[8]}, {r[9], r[10], r[11]}});
    }
    return out;
}

py::array_t<double> views_array(const std::vector<ConeView>& views) {
    py::array_t<double> a({views.size(), std::size_t(12)});
    double* p = a.mutable_data();
    for (const ConeView& v : views)
        for (const auto* x : {&v.source, &v.detector, &v.u, &v.v}) p = std::copy(x->begin(), x->end(), p);
    return a;
}

}  // namespace

void bind_geometry(py::module_& m) {
    py::class_<ParallelGeometry>(m, "ParallelGeometry",
                                 "Parallel-beam geometry about world z: angles (rad), pixel pitch (mm), centre of rotation.")
        .def(py::init([](const py::object& angles_obj, double du_mm, double dv_mm, double cor_offset_px,
                         double center_u_px, double center_v_px, const std::string& weighting) {
                 ParallelGeometry g;
                 check_real("ParallelGeometry", "angles_rad", angles_obj);
                 g.angles_rad = angles_obj.cast<std::vector<double>>();
                 g.du_mm = du_mm;
                 g.dv_mm = dv_mm;
                 g.cor_offset_px = cor_offset_px;
                 g.center_u_px = center_u_px;
                 g.center_v_px = center_v_px;
                 g.weighting = parse_enum<AngularWeighting>(weighting);
                 return g;
             }),
             py::arg("angles_rad"), py::arg("du_mm") = 1.0, py::arg("dv_mm") = 1.0, py::arg("cor_offset_px") = 0.0,
             py::arg("center_u_px") = std::numeric_limits<double>::quiet_NaN(),
             py::arg("center_v_px") = std::numeric_limits<double>::quiet_NaN(), py::arg("weighting") = "auto")
        .def_property(
            "angles_rad", [](const ParallelGeometry& g) { return g.angles_rad; },
            [](ParallelGeometry& g, const py::object& v) {
                check_real("ParallelGeometry.angles_rad", "angles_rad", v);
                g.angles_rad = v.cast<std::vector<double>>();
            })
        .def_readwrite("du_mm", &ParallelGeometry::du_mm)
        .def_readwrite("dv_mm", &ParallelGeometry::dv_mm)
        .def_readwrite("cor_offset_px", &ParallelGeometry::cor_offset_px)
        .def_readwrite("center_u_px", &ParallelGeometry::center_u_px)
        .def_readwrite("center_v_px", &ParallelGeometry::center_v_px)
        .def_property(
            "weighting", [](const ParallelGeometry& g) { return to_string(g.weighting); },
            [](ParallelGeometry& g, const std::string& s) { g.weighting = parse_enum<AngularWeighting>(s); })
        .def("__repr__", [](const ParallelGeometry& g) {
            return detail::message("ParallelGeometry(views=", g.angles_rad.size(), ", du_mm=", g.du_mm, ", dv_mm=", g.dv_mm,
                                   ", cor_offset_px=", g.cor_offset_px, ")");
        });

    m.def(
        "angular_weights",
        [](const py::object& angles, const std::string& weighting) {
            check_real("angular_weights", "angles_rad", angles);
            return angular_weights(angles.cast<std::vector<double>>(), parse_enum<AngularWeighting>(weighting));
        },
        py::arg("angles_rad"), py::arg("weighting") = "auto", "FBP weights w_i (rad) for a list of angles.");

    py::class_<ConeView>(m, "ConeView",
                         "One cone-beam view (ASTRA cone_vec): source, detector centre, and the pixel vectors u (along "
                         "columns) and v (along rows), all mm in world coordinates.")
        .def(py::init([](std::vector<double> source, std::vector<double> detector, std::vector<double> u,
                         std::vector<double> v) {
                 return ConeView{vec3("ConeView", "source", source), vec3("ConeView", "detector", detector),
                                 vec3("ConeView", "u", u), vec3("ConeView", "v", v)};
             }),
             py::arg("source"), py::arg("detector"), py::arg("u"), py::arg("v"))
        .def_readwrite("source", &ConeView::source)
        .def_readwrite("detector", &ConeView::detector)
        .def_readwrite("u", &ConeView::u)
        .def_readwrite("v", &ConeView::v)
        .def("__repr__", [](const ConeView& c) {
            return detail::message("ConeView(source=(", c.source[0], ", ", c.source[1], ", ", c.source[2], "), detector=(",
                                   c.detector[0], ", ", c.detector[1], ", ", c.detector[2], "))");
        });

    py::class_<CircularConeGeometry>(m, "CircularConeGeometry",
                                     "Circular cone beam about world z: angles (rad), SOD, SDD (mm), detector pitch "
                                     "(mm, unmagnified), the central ray's piercing point (px), small tilts (rad).")
        .def(py::init([](const py::object& angles_obj, double sod, double sdd, double du_mm, double dv_mm, double cu,
                         double cv, double roll, double pitch, double yaw, const std::string& weighting,
                         const std::string& short_scan) {
                 CircularConeGeometry g;
                 check_real("CircularConeGeometry", "angles_rad", angles_obj);
                 g.angles_rad = angles_obj.cast<std::vector<double>>();
                 g.source_origin_mm = sod;
                 g.source_detector_mm = sdd;
                 g.du_mm = du_mm;
                 g.dv_mm = dv_mm;
                 g.center_u_px = cu;
                 g.center_v_px = cv;
                 g.detector_roll_rad = roll;
                 g.detector_pitch_rad = pitch;
                 g.detector_yaw_rad = yaw;
                 g.weighting = parse_enum<AngularWeighting>(weighting);
                 g.short_scan = parse_enum<ShortScanWeighting>(short_scan);
                 return g;
             }),
             py::arg("angles_rad"), py::arg("source_origin_mm"), py::arg("source_detector_mm"), py::arg("du_mm") = 1.0,
             py::arg("dv_mm") = 1.0, py::arg("center_u_px") = std::numeric_limits<double>::quiet_NaN(),
             py::arg("center_v_px") = std::numeric_limits<double>::quiet_NaN(), py::arg("detector_roll_rad") = 0.0,
             py::arg("detector_pitch_rad") = 0.0, py::arg("detector_yaw_rad") = 0.0, py::arg("weighting") = "auto",
             py::arg("short_scan") = "auto")
        .def_property(
            "angles_rad", [](const CircularConeGeometry& g) { return g.angles_rad; },
            [](CircularConeGeometry& g, const py::object& v) {
                check_real("CircularConeGeometry.angles_rad", "angles_rad", v);
                g.angles_rad = v.cast<std::vector<double>>();
            })
        .def_readwrite("source_origin_mm", &CircularConeGeometry::source_origin_mm)
        .def_readwrite("source_detector_mm", &CircularConeGeometry::source_detector_mm)
        .def_readwrite("du_mm", &CircularConeGeometry::du_mm)
        .def_readwrite("dv_mm", &CircularConeGeometry::dv_mm)
        .def_readwrite("center_u_px", &CircularConeGeometry::center_u_px)
        .def_readwrite("center_v_px", &CircularConeGeometry::center_v_px)
        .def_readwrite("detector_roll_rad", &CircularConeGeometry::detector_roll_rad)
        .def_readwrite("detector_pitch_rad", &CircularConeGeometry::detector_pitch_rad)
        .def_readwrite("detector_yaw_rad", &CircularConeGeometry::detector_yaw_rad)
        .def_property(
            "weighting", [](const CircularConeGeometry& g) { return to_string(g.weighting); },
            [](CircularConeGeometry& g, const std::string& s) { g.weighting = parse_enum<AngularWeighting>(s); })
        .def_property(
            "short_scan", [](const CircularConeGeometry& g) { return to_string(g.short_scan); },
            [](CircularConeGeometry& g, const std::string& s) { g.short_scan = parse_enum<ShortScanWeighting>(s); })
        .def("__repr__", [](const CircularConeGeometry& g) {
            return detail::message("CircularConeGeometry(views=", g.angles_rad.size(), ", source_origin_mm=",
                                   g.source_origin_mm, ", source_detector_mm=", g.source_detector_mm, ", du_mm=", g.du_mm,
                                   ", dv_mm=", g.dv_mm, ")");
        });

    py::class_<ConeVectorGeometry>(m, "ConeVectorGeometry",
                                   "Cone beam given per view: (K, 12) ASTRA cone_vec rows (source, detector centre, u, v) "
                                   "or a list of ConeView.")
        .def(py::init([](const py::object& views, const std::string& short_scan) {
                 return ConeVectorGeometry{views_arg(views), parse_enum<ShortScanWeighting>(short_scan)};
             }),
             py::arg("views"), py::arg("short_scan") = "auto")
        .def_property(
            "views", [](const ConeVectorGeometry& g) { return views_array(g.views); },
            [](ConeVectorGeometry& g, const py::object& v) { g.views = views_arg(v); },
            "(K, 12) ASTRA cone_vec rows.")
        .def_property(
            "short_scan", [](const ConeVectorGeometry& g) { return to_string(g.short_scan); },
            [](ConeVectorGeometry& g, const std::string& s) { g.short_scan = parse_enum<ShortScanWeighting>(s); })
        .def("__repr__", [](const ConeVectorGeometry& g) {
            return detail::message("ConeVectorGeometry(views=", g.views.size(), ")");
        });

    m.def(
        "cone_views",
        [](const CircularConeGeometry& g, std::size_t rows, std::size_t cols) { return views_array(cone_views(g, rows, cols)); },
        py::arg("geometry"), py::arg("rows"), py::arg("cols"),
        "The (K, 12) per-view vectors (ASTRA cone_vec rows) of a circular geometry on a rows x cols detector.");

    py::class_<ProjectionSet, std::shared_ptr<ProjectionSet>>(m, "ProjectionSet",
                              "K views x V rows x U columns of line integrals (float32, [view][row][column]) with geometry.")
        .def(py::init([](const py::object& data_obj, ParallelGeometry geometry) {
                 const FloatArray data = real_floats("ProjectionSet", "data", data_obj);
                 if (data.ndim() != 3)
                     throw_error<ShapeError>("ProjectionSet: data must have 3 dimensions (views, rows, cols); got ndim ", data.ndim());
                 const auto k = static_cast<std::size_t>(data.shape(0)), v = static_cast<std::size_t>(data.shape(1)),
                            u = static_cast<std::size_t>(data.shape(2));
                 std::vector<float> copy(data.data(), data.data() + data.size());
                 py::gil_scoped_release nogil;
                 return ProjectionSet(std::move(copy), k, v, u, std::move(geometry));
             }),
             py::arg("data"), py::arg("geometry"))
        .def(py::init([](const py::object& data_obj, CircularConeGeometry geometry) {
                 return make_set("ProjectionSet", data_obj, [&](std::vector<float> d, std::size_t k, std::size_t v, std::size_t u) {
                     return ProjectionSet(std::move(d), k, v, u, std::move(geometry));
                 });
             }),
             py::arg("data"), py::arg("geometry"))
        .def(py::init([](const py::object& data_obj, ConeVectorGeometry geometry) {
                 return make_set("ProjectionSet", data_obj, [&](std::vector<float> d, std::size_t k, std::size_t v, std::size_t u) {
                     return ProjectionSet(std::move(d), k, v, u, std::move(geometry));
                 });
             }),
             py::arg("data"), py::arg("geometry"))
        .def_property_readonly("beam", [](const ProjectionSet& s) { return to_string(s.beam()); })
        .def_property_readonly(
            "cone_views", [](const ProjectionSet& s) { return views_array(s.cone_views()); },
            "(K, 12) per-view vectors (ASTRA cone_vec rows) of a cone-beam set (empty for parallel beam).")
        .def_property_readonly("circular_cone",
                               [](const ProjectionSet& s) -> py::object {
                                   return s.circular_cone() ? py::cast(*s.circular_cone()) : py::none();
                               })
        .def_property_readonly("short_scan", [](const ProjectionSet& s) { return to_string(s.short_scan()); })
        .def_property_readonly("parker", [](const ProjectionSet& s) {
            if (s.beam() != Beam::cone) return false;
            py::gil_scoped_release nogil;
            return FdkWeights(s).plan().parker;
        }, "Whether FDK applies Parker's short-scan weights (cone beam).")
        .def_property_readonly("angles_rad", &ProjectionSet::angles_rad)
        .def_property_readonly("covered_box_mm", &ProjectionSet::covered_box_mm)
        .def_property_readonly("views", &ProjectionSet::views)
        .def_property_readonly("rows", &ProjectionSet::rows)
        .def_property_readonly("cols", &ProjectionSet::cols)
        .def_property_readonly("shape", [](const ProjectionSet& s) { return py::make_tuple(s.views(), s.rows(), s.cols()); })
        .def_property_readonly("geometry", &ProjectionSet::geometry)
        .def_property_readonly("data",
                               [](const ProjectionSet& s) {
                                   py::array_t<float> a({s.views(), s.rows(), s.cols()});
                                   std::copy(s.data().begin(), s.data().end(), a.mutable_data());
                                   return a;
                               })
        .def_property_readonly("weights", [](const ProjectionSet& s) { return py::array_t<double>(s.weights().size(), s.weights().data()); })
        .def_property_readonly("matrices",
                               [](const ProjectionSet& s) { return matrices_array(s.matrices()); },
                               "Per-view 3x4 world(mm) -> detector(pixel) matrices (pixel centres at +0.5).")
        .def_property_readonly("covered_radius_mm", &ProjectionSet::covered_radius_mm)
        .def_property_readonly("covered_z_mm", &ProjectionSet::covered_z_mm)
        .def("__repr__", [](const ProjectionSet& s) {
            return detail::message("ProjectionSet(views=", s.views(), ", rows=", s.rows(), ", cols=", s.cols(), ")");
        });
}

}  // namespace d2vr::python
