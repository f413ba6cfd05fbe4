// SPDX-License-Identifier: GPL-3.0-or-later
// Binding of the renderer: Camera, TransferFunction, RenderSettings, MinMaxOctree, RenderContext
// (Field.render_context), CancelFlag, render(), write_image()/read_image(). Enumerations are strings in Python ("iso", "ortho",
// "auto", ...), parsed by the C++ parsers so the error messages list the accepted values.
// render() releases the GIL; the progress callback (and a Python cancel object) take it back.
#include "bindings.hpp"

#include <d2vr/camera.hpp>
#include <d2vr/image_io.hpp>
#include <d2vr/minmax_octree.hpp>
#include <d2vr/preview_params.hpp>
#include <d2vr/render_context.hpp>
#include <d2vr/renderer.hpp>
#include <d2vr/transfer_function.hpp>

#include <algorithm>
#include <atomic>
#include <memory>

namespace d2vr::python {

namespace {

std::array<double, 3> vec3(const char* where, const py::handle& h) {
    check_real(where, "the point", h);
    const auto v = h.cast<std::vector<double>>();
    if (v.size() != 3) throw_error<ShapeError>(where, ": expected 3 coordinates (x, y, z), got ", v.size());
    return {v[0], v[1], v[2]};
}

// A row-major 4x4 matrix as a (4, 4) array.
py::array_t<double> matrix_array(const std::array<double, 16>& mat) {
    py::array_t<double> a({4, 4});
    std::copy(mat.begin(), mat.end(), a.mutable_data());
    return a;
}

template <std::size_t N>
std::array<float, N> floats(const char* where, const py::handle& h) {
    check_real(where, "the value", h);
    const auto v = h.cast<std::vector<float>>();
    if (v.size() != N) throw_error<ShapeError>(where, ": expected ", N, " values, got ", v.size());
    std::array<float, N> a{};
    std::copy(v.begin(), v.end(), a.begin());
    return a;
}

std::array<double, 16> matrix4(const py::handle& h) {
    check_real("Camera.matrix_world", "matrix_world", h);
    py::array_t<double, py::array::c_style | py::array::forcecast> a = py::array_t<double>::ensure(h);
    if (!a || a.ndim() != 2 || a.shape(0) != 4 || a.shape(1) != 4)
        throw_error<ShapeError>("Camera.matrix_world: expected a 4 x 4 matrix (np.array(obj.matrix_world)), got ",
                                a ? std::to_string(a.ndim()) + "-d array" : std::string("something else"));
    std::array<double, 16> m{};
    std::copy(a.data(), a.data() + 16, m.begin());
    return m;
}

// Applies Python keyword arguments as attribute assignments (so constructors take any property).
void apply_kwargs(py::object self, const py::kwargs& kw) {
    for (auto item : kw) py::setattr(self, item.first, item.second);
}

// A deprecated float member of Shading, reachable under its old flat name on RenderSettings.
void deprecated_member(py::class_<RenderSettings>& cls, const char* old_name, const char* new_name,
                       float Shading::*member) {
    const std::string old_full = std::string("RenderSettings.") + old_name;
    cls.def_property(
        old_name,
        [=](const RenderSettings& s) {
            warn_deprecated(old_full.c_str(), new_name);
            return s.shading.*member;
        },
        [=](RenderSettings& s, float v) {
            warn_deprecated(old_full.c_str(), new_name);
            s.shading.*member = v;
        },
        (std::string("deprecated: ") + new_name).c_str());
}

/// A cancel flag C++ polls without the GIL.
struct CancelFlag {
    std::shared_ptr<std::atomic<bool>> flag = std::make_shared<std::atomic<bool>>(false);
};


py::object stats_to_dict(const RenderStats& s) {
    py::dict d;
    d["total_seconds"] = s.total_seconds;
    d["rays"] = s.rays;
    d["rays_in_domain"] = s.rays_in_domain;
    d["pixels_interpolated"] = s.pixels_interpolated;
    d["blocks"] = s.blocks;
    d["blocks_refined"] = s.blocks_refined;
    d["pixels_recast"] = s.pixels_recast;
    d["samples"] = s.samples;
    d["refinement_samples"] = s.refinement_samples;
    d["gradient_evaluations"] = s.gradient_evaluations;
    d["projection_lookups"] = s.projection_lookups;
    d["sign_test_samples"] = s.sign_test_samples;
    d["bracket_resolves"] = s.bracket_resolves;
    d["cells_visited"] = s.cells_visited;
    d["cells_culled"] = s.cells_culled;
    d["leaves_sampled"] = s.leaves_sampled;
    d["samples_skipped"] = s.samples_skipped;
    d["boundary_samples"] = s.boundary_samples;
    d["early_terminations"] = s.early_terminations;
    d["iso_hits"] = s.iso_hits;
    d["tiles"] = s.tiles;
    d["octree_depth"] = s.octree_depth;
    d["step_mm"] = s.step_mm;
    d["mode"] = s.mode;
    d["field_name"] = s.field_name;
    d["skipped"] = s.skipped;
    py::dict stages;
    for (const auto& st : s.stages) {
        py::dict x;
        x["seconds"] = st.seconds;
        x["skipped"] = st.skipped;
        x["note"] = st.note;
        stages[py::str(st.name)] = x;
    }
    d["stages"] = stages;
    return py::module_::import("d2vr._records").attr("render_stats")(d);
}

std::string camera_repr(const Camera& c) {
    return "<d2vr.Camera " + to_string(c.type) + " " + std::to_string(c.resolution_x) + "x" +
           std::to_string(c.resolution_y) + ">";
}

}  // namespace

// The render context of a field object: kept in the object's __dict__ (Field has dynamic
// attributes), so its octrees live exactly as long as the field and every render of the field
// reuses them (fields are immutable).
std::shared_ptr<RenderContext> context_of(const py::object& field_obj) {
    py::dict d = field_obj.attr("__dict__");
    if (d.contains("_render_context")) return d["_render_context"].cast<std::shared_ptr<RenderContext>>();
    auto ctx = std::make_shared<RenderContext>(std::shared_ptr<const Field>(field_obj.cast<std::shared_ptr<Field>>()));
    d["_render_context"] = py::cast(ctx);
    return ctx;
}

void bind_render(py::module_& m) {
    py::class_<PreviewParams>(m, "PreviewParams",
                              "The slice preview's per-draw uniform block: fields in data space (mm); "
                              "glsl_struct() declares it, pack() gives its std140 floats.")
        .def(py::init<>())
        .def_readwrite("mvp", &PreviewParams::mvp, "data (mm) -> clip, row-major 4x4 flattened (16)")
        .def_readwrite("box_lo", &PreviewParams::box_lo)
        .def_readwrite("box_hi", &PreviewParams::box_hi)
        .def_readwrite("eye", &PreviewParams::eye)
        .def_readwrite("perspective", &PreviewParams::perspective)
        .def_readwrite("view_dir", &PreviewParams::view_dir)
        .def_readwrite("slice_spacing_mm", &PreviewParams::slice_spacing_mm)
        .def_readwrite("light", &PreviewParams::light)
        .def_readwrite("iso_value", &PreviewParams::iso_value)
        .def_readwrite("detector", &PreviewParams::detector, "cols, rows, apron_u, apron_v")
        .def_readwrite("table", &PreviewParams::table, "pitch, rows_padded, weight scale, K")
        .def_readwrite("views", &PreviewParams::views, "first view, stride, views summed, unused")
        .def_readwrite("tf", &PreviewParams::tf, "DVR: vmin, vmax, entries, (index scale, by pack()); MIP: window lo, hi")
        .def_readwrite("surface_color", &PreviewParams::surface_color)
        .def_readwrite("shade", &PreviewParams::shade)
        .def_readwrite("shading", &PreviewParams::shading, "ambient, diffuse, specular, shininess")
        .def_readwrite("grid_size", &PreviewParams::grid_size, "GRID: nx, ny, nz; PROJ: finite-difference steps (mm)")
        .def_static("glsl_struct", &PreviewParams::glsl_struct)
        .def("pack", [](const PreviewParams& p) {
            const std::vector<float> v = p.pack();
            py::array_t<float> a(v.size());
            std::copy(v.begin(), v.end(), a.mutable_data());
            return a;
        }, "The block's std140 floats (float32).");

    // ---- Camera
    py::class_<Camera>(m, "Camera",
                       "Blender-compatible camera: matrix_world (4x4, camera -> world), lens/sensor/fit/shift "
                       "(perspective) or ortho_scale, resolution. Looks down local -Z, +Y up; pixel (i, j) has j = 0 "
                       "at the top row.")
        .def(py::init([](const py::kwargs& kw) {
                 auto c = py::cast(Camera{});
                 apply_kwargs(c, kw);
                 return c.cast<Camera>();
             }),
             "Camera(**properties): e.g. Camera(type='ortho', ortho_scale=3, resolution_x=256).")
        .def_property(
            "type", [](const Camera& c) { return to_string(c.type); },
            [](Camera& c, const std::string& s) { c.type = parse_enum<CameraType>(s); }, "'perspective' or 'orthographic'")
        .def_property(
            "matrix_world",
            [](const Camera& c) {
                return matrix_array(c.matrix_world);
            },
            [](Camera& c, const py::object& o) { c.matrix_world = matrix4(o); }, "4x4 camera -> world (row-major)")
        .def_readwrite("lens_mm", &Camera::lens_mm)
        .def_readwrite("sensor_width_mm", &Camera::sensor_width_mm)
        .def_readwrite("sensor_height_mm", &Camera::sensor_height_mm)
        .def_property(
            "sensor_fit", [](const Camera& c) { return to_string(c.sensor_fit); },
            [](Camera& c, const std::string& s) { c.sensor_fit = parse_enum<SensorFit>(s); }, "'auto', 'horizontal' or 'vertical'")
        .def_readwrite("shift_x", &Camera::shift_x)
        .def_readwrite("shift_y", &Camera::shift_y)
        .def_readwrite("ortho_scale", &Camera::ortho_scale)
        .def_readwrite("resolution_x", &Camera::resolution_x)
        .def_readwrite("resolution_y", &Camera::resolution_y)
        .def_readwrite("clip_start_mm", &Camera::clip_start_mm)
        .def_readwrite("clip_end_mm", &Camera::clip_end_mm)
        .def("validate", &Camera::validate)
        .def(
            "ray",
            [](const Camera& c, double x, double y) {
                const Ray r = c.ray_at(x, y);
                return py::make_tuple(r.o, r.d, r.t_min, r.t_max);
            },
            py::arg("x"), py::arg("y"),
            "Ray through the image position (x, y) (pixel centres at i + 0.5): (origin, direction, t_min, t_max).")
        .def(
            "project",
            [](const Camera& c, const py::object& p) {
                const ImagePoint ip = c.project(vec3("Camera.project", p));
                return py::make_tuple(ip.x, ip.y, ip.depth_mm, ip.in_front);
            },
            py::arg("point"), "World point -> (x, y, depth_mm, in_front), image coordinates from the top-left.")
        .def_property_readonly(
            "view_matrix", [](const Camera& c) { return matrix_array(c.view_matrix()); }, "4x4 world -> view (rigid, looking down -Z), row-major.")
        .def_property_readonly(
            "projection_matrix", [](const Camera& c) { return matrix_array(c.projection_matrix()); }, "4x4 view -> clip (OpenGL; the pixel grid of ray() and project()), row-major.")
        .def_property_readonly("location", &Camera::location)
        .def_property_readonly("forward", &Camera::forward)
        .def_static(
            "look_at",
            [](const py::object& eye, const py::object& target, const py::object& up, const std::string& type) {
                return Camera::look_at(vec3("Camera.look_at eye", eye), vec3("Camera.look_at target", target),
                                       vec3("Camera.look_at up", up), parse_enum<CameraType>(type));
            },
            py::arg("eye"), py::arg("target"), py::arg("up") = std::vector<double>{0, 0, 1},
            py::arg("type") = "perspective")
        .def_static(
            "frame_box",
            [](const py::object& lo, const py::object& hi, double azimuth, double elevation, std::size_t rx, std::size_t ry,
               const std::string& type, double lens, double margin) {
                return Camera::frame_box(Aabb{vec3("Camera.frame_box lo", lo), vec3("Camera.frame_box hi", hi)}, azimuth,
                                         elevation, rx, ry, parse_enum<CameraType>(type), lens, margin);
            },
            py::arg("lo"), py::arg("hi"), py::arg("azimuth_rad") = 0.6, py::arg("elevation_rad") = 0.45,
            py::arg("resolution_x") = 256, py::arg("resolution_y") = 256, py::arg("type") = "perspective",
            py::arg("lens_mm") = 50.0, py::arg("margin") = 1.05,
            "A camera orbiting the box centre (azimuth about z from +x, elevation) that frames the box.")
        .def("__repr__", &camera_repr);

    // ---- TransferFunction
    py::class_<TransferFunction>(m, "TransferFunction",
                                 "1-D RGBA transfer function: a LUT over [vmin, vmax]; colour plus extinction "
                                 "sigma (1/mm), alpha = 1 - exp(-sigma ds).")
        .def(py::init<double, double, double>(), py::arg("vmin") = 0.0, py::arg("vmax") = 1.0, py::arg("max_sigma") = 10.0,
             "A grey ramp: colour and extinction rising over [vmin, vmax].")
        .def_static(
            "from_lut",
            [](const py::object& lut_obj, double vmin, double vmax, const std::string& unit, double ref) {
                const FloatArray lut = real_floats("TransferFunction.from_lut", "lut", lut_obj);
                if (lut.ndim() != 2 || lut.shape(1) != 4)
                    throw_error<ShapeError>("TransferFunction.from_lut: lut must have shape (N, 4); got ndim ", lut.ndim(),
                                            lut.ndim() == 2 ? ", shape[1] " + std::to_string(lut.shape(1)) : std::string());
                std::vector<std::array<float, 4>> v(std::size_t(lut.shape(0)));
                for (std::size_t k = 0; k < v.size(); ++k)
                    for (int c = 0; c < 4; ++c) v[k][c] = lut.data()[4 * k + c];
                return TransferFunction(std::move(v), vmin, vmax, parse_enum<OpacityUnit>(unit), ref);
            },
            py::arg("lut"), py::arg("vmin"), py::arg("vmax"), py::arg("unit") = "extinction",
            py::arg("reference_step_mm") = 1.0,
            "From an (N, 4) RGBA LUT; unit 'extinction' (A = sigma, 1/mm) or 'opacity_per_step' (A = opacity of "
            "reference_step_mm).")
        .def_static(
            "from_points",
            [](const std::vector<std::vector<double>>& pts, std::size_t n, const std::string& unit, double ref, double vmin,
               double vmax) {
                std::vector<TransferPoint> tp;
                for (const auto& p : pts) {
                    if (p.size() != 5)
                        throw_error<ShapeError>("TransferFunction.from_points: each point is (value, r, g, b, a); got ",
                                                p.size(), " numbers");
                    tp.push_back(TransferPoint{p[0], {float(p[1]), float(p[2]), float(p[3]), float(p[4])}});
                }
                return TransferFunction::from_points(tp, n, parse_enum<OpacityUnit>(unit), ref, vmin, vmax);
            },
            py::arg("points"), py::arg("n") = 256, py::arg("unit") = "extinction", py::arg("reference_step_mm") = 1.0,
            py::arg("vmin") = 0.0, py::arg("vmax") = 0.0,
            "Piecewise-linear control points [(value, r, g, b, a), ...] sampled into an n-entry LUT.")
        .def(
            "lookup",
            [](const TransferFunction& tf, const py::object& values) {
                const FloatArray v = real_floats("TransferFunction.lookup", "values", values);
                py::array_t<float> out({std::size_t(v.size()), std::size_t(4)});
                float* o = out.mutable_data();
                for (py::ssize_t k = 0; k < v.size(); ++k) tf.lookup(v.data()[k], o + 4 * k);
                return out;
            },
            py::arg("values"), "(N,) values -> (N, 4): rgb and sigma (1/mm).")
        .def("alpha", &TransferFunction::alpha, py::arg("value"), py::arg("ds_mm"))
        .def("max_sigma", &TransferFunction::max_sigma, py::arg("lo"), py::arg("hi"))
        .def_property_readonly("vmin", &TransferFunction::vmin)
        .def_property_readonly("vmax", &TransferFunction::vmax)
        .def_property_readonly("size", &TransferFunction::size)
        .def_property_readonly(
            "point_classes",
            [](const TransferFunction& tf) {
                const ValueClasses& c = tf.point_classes();
                py::list out;
                for (std::size_t k = 0; k < c.n; ++k) out.append(py::make_tuple(c.lo[k], c.hi[k], c.proxy[k]));
                return out;
            },
            "[(lo, hi, proxy)]: the value ranges a point-classified DVR sample needs no more of "
            "(zero extinction, or all channels constant; value_classes.hpp)")
        .def_property_readonly("table", [](const TransferFunction& tf) {
            py::array_t<float> a({tf.size(), std::size_t(4)});
            std::copy(tf.table().begin(), tf.table().end(), a.mutable_data());
            return a;
        });

    // ---- Shading (RenderSettings.shading)
    py::class_<Shading>(m, "Shading",
                        "Blinn-Phong parameters (docs/rendering_model.md); the light is a direction in camera space "
                        "(x right, y up, z towards the viewer), (0, 0, 1) a headlight.")
        .def(py::init([](const py::kwargs& kw) {
                 auto s = py::cast(Shading{});
                 apply_kwargs(s, kw);
                 return s.cast<Shading>();
             }),
             "Shading(**properties): e.g. Shading(specular=0.5, shininess=64).")
        .def_readwrite("ambient", &Shading::ambient)
        .def_readwrite("diffuse", &Shading::diffuse)
        .def_readwrite("specular", &Shading::specular)
        .def_readwrite("shininess", &Shading::shininess)
        .def_property(
            "light_camera", [](const Shading& s) { return s.light_camera; },
            [](Shading& s, const py::object& v) { s.light_camera = floats<3>("Shading.light_camera", v); },
            "light direction in camera space (x right, y up, z towards the viewer)")
        .def("__repr__", [](const Shading& s) {
            return "<d2vr.Shading ambient " + std::to_string(s.ambient) + " diffuse " + std::to_string(s.diffuse) +
                   " specular " + std::to_string(s.specular) + " shininess " + std::to_string(s.shininess) + ">";
        });

    // ---- RenderSettings
    py::class_<RenderSettings> settings_class(m, "RenderSettings",
                                              "Everything a render needs besides the field and the camera.");
    settings_class
        .def(py::init([](const py::kwargs& kw) {
                 auto s = py::cast(RenderSettings{});
                 apply_kwargs(s, kw);
                 return s.cast<RenderSettings>();
             }),
             "RenderSettings(**properties): e.g. RenderSettings(mode='dvr', transfer=tf, step_mm=0.01).")
        .def_property(
            "mode", [](const RenderSettings& s) { return to_string(s.mode); },
            [](RenderSettings& s, const std::string& v) { s.mode = parse_enum<RenderMode>(v); }, "'iso', 'dvr', 'mip' or 'drr'")
        .def_readwrite("step_mm", &RenderSettings::step_mm, "ray step (mm); 0 = half a texel")
        .def_readwrite("iso_value", &RenderSettings::iso_value)
        .def_readwrite("refine_tolerance", &RenderSettings::refine_tolerance, "fraction of the step")
        .def_readwrite("refine_max_iterations", &RenderSettings::refine_max_iterations)
        .def_readwrite("shade", &RenderSettings::shade, "Blinn-Phong for iso (needs gradients)")
        .def_property(
            "surface_color", [](const RenderSettings& s) { return s.surface_color; },
            [](RenderSettings& s, const py::object& v) { s.surface_color = floats<3>("RenderSettings.surface_color", v); })
        .def_readwrite("shading", &RenderSettings::shading, "Blinn-Phong parameters (a d2vr.Shading, edited in place)")
        .def_readwrite("transfer", &RenderSettings::transfer)
        .def_readwrite("dvr_shade", &RenderSettings::dvr_shade)
        .def_readwrite("early_termination", &RenderSettings::early_termination)
        .def_readwrite("preintegrated", &RenderSettings::preintegrated,
                       "dvr: integrate the transfer function exactly over each step (no slab artefacts)")
        .def_property(
            "value_window", [](const RenderSettings& s) { return s.value_window; },
            [](RenderSettings& s, const py::object& v) {
                const auto w = v.cast<std::vector<double>>();
                if (w.size() != 2)
                    throw_error<ShapeError>("RenderSettings.value_window: expected (lo, hi), got ", w.size(), " values");
                s.value_window = {w[0], w[1]};
            },
            "mip/drr: rgb = (v - lo) / (hi - lo) if lo < hi, else the raw value")
        .def_property(
            "culling", [](const RenderSettings& s) { return to_string(s.culling); },
            [](RenderSettings& s, const py::object& v) {
                if (py::isinstance<py::bool_>(v))
                    s.culling = v.cast<bool>() ? CullingPolicy::on : CullingPolicy::off;
                else
                    s.culling = parse_enum<CullingPolicy>(v.cast<std::string>());
            },
            "'auto', 'on' or 'off' (or a bool)")
        .def_readwrite("octree_depth", &RenderSettings::octree_depth, "0 = automatic")
        .def_readwrite("tile_size", &RenderSettings::tile_size)
        .def_readwrite("samples_per_batch", &RenderSettings::samples_per_batch)
        .def_readwrite("pixel_stride", &RenderSettings::pixel_stride,
                       "cast every pixel_stride-th pixel; refine blocks whose corners differ (1 = every pixel)")
        .def_readwrite("refine_threshold", &RenderSettings::refine_threshold,
                       "pixel_stride > 1: refine a block whose corners differ by more than this (RGBA); < 0: never")
        .def_property(
            "background", [](const RenderSettings& s) { return s.background; },
            [](RenderSettings& s, const py::object& v) { s.background = floats<4>("RenderSettings.background", v); },
            "premultiplied RGBA composited under the volume")
        .def("validate", &RenderSettings::validate);
    // Deprecated (one release): Shading's members flattened into RenderSettings.
    deprecated_member(settings_class, "ambient", "RenderSettings.shading.ambient", &Shading::ambient);
    deprecated_member(settings_class, "diffuse", "RenderSettings.shading.diffuse", &Shading::diffuse);
    deprecated_member(settings_class, "specular", "RenderSettings.shading.specular", &Shading::specular);
    deprecated_member(settings_class, "shininess", "RenderSettings.shading.shininess", &Shading::shininess);
    settings_class.def_property(
        "light_camera",
        [](const RenderSettings& s) {
            warn_deprecated("RenderSettings.light_camera", "RenderSettings.shading.light_camera");
            return s.shading.light_camera;
        },
        [](RenderSettings& s, const py::object& v) {
            warn_deprecated("RenderSettings.light_camera", "RenderSettings.shading.light_camera");
            s.shading.light_camera = floats<3>("RenderSettings.shading.light_camera", v);
        },
        "deprecated: RenderSettings.shading.light_camera");

    // ---- MinMaxOctree
    py::class_<MinMaxOctree, std::shared_ptr<MinMaxOctree>>(m, "MinMaxOctree",
                                                            "Conservative min-max octree of a ProjectionField or GridField.")
        .def_static(
            "build",
            [](const Field& field, int depth, py::object progress, bool view_stages) {
                auto cb = make_progress(progress);
                std::shared_ptr<MinMaxOctree> tree;
                run_interruptible([&](const std::atomic<bool>& interrupted) {
                    tree = std::make_shared<MinMaxOctree>(
                        MinMaxOctree::build(field, depth, interruptible(cb, interrupted), view_stages));
                });
                return tree;
            },
            py::arg("field"), py::arg("depth") = 0, py::arg("progress") = py::none(), py::arg("view_stages") = true,
            "Build the octree of a ProjectionField or GridField (depth 0 = automatic_depth); view_stages=False\n"
            "leaves out the leaves' view-stage bounds (iso and DVR sign tests, Field.view_stages).")
        .def(
            "tightened",
            [](const MinMaxOctree& t, const Field& field, py::object progress) {
                auto cb = make_progress(progress);
                std::shared_ptr<MinMaxOctree> out;
                run_interruptible([&](const std::atomic<bool>& interrupted) {
                    out = std::make_shared<MinMaxOctree>(t.tightened(field, interruptible(cb, interrupted)));
                });
                return out;
            },
            py::arg("field"), py::arg("progress") = py::none(),
            "This octree with the field's first-order leaf bounds (linear parallel-beam ProjectionField;\n"
            "the same leaves otherwise); RenderContext does this once kTightenAfter renders reused a tree.")
        .def_property_readonly("tight", &MinMaxOctree::tight)
        .def_property_readonly("narrowed", &MinMaxOctree::narrowed,
                               "whether tightened() narrowed the leaves (False: the field has no tighter model)")
        .def_static("supports", &MinMaxOctree::supports, py::arg("field"))
        .def_static("automatic_depth", &MinMaxOctree::automatic_depth, py::arg("field"), py::arg("leaf_texels") = 0.0)
        .def_property_readonly("depth", &MinMaxOctree::depth)
        .def_property_readonly("box", [](const MinMaxOctree& t) { return py::make_tuple(t.box().lo, t.box().hi); })
        .def_property_readonly("node_count", &MinMaxOctree::node_count)
        .def_property_readonly("memory_bytes", &MinMaxOctree::memory_bytes,
                               "Bytes held: 8 per node, 4 per leaf and view stage.")
        .def_static(
            "estimate_bytes",
            [](int depth, std::size_t stages) {
                const MinMaxOctree::Bytes b = MinMaxOctree::estimate_bytes(depth, stages);
                py::dict d;
                d["held"] = b.held;
                d["leaf_bounds"] = b.leaf_bounds;
                d["build_peak"] = b.build_peak();
                return d;
            },
            py::arg("depth"), py::arg("stages") = 0,
            "The memory model of an octree of `depth` (C++ MinMaxOctree::estimate_bytes): held (8 bytes a\n"
            "node, 4 a leaf and view stage), leaf_bounds (the transient leaf lo/hi), build_peak (their sum,\n"
            "build's check).")
        .def_property_readonly("stage_ends", &MinMaxOctree::stage_ends,
                               "View stages the leaves carry rest bounds for (Field.view_stages; [] for none).")
        .def(
            "stage_bounds",
            [](const MinMaxOctree& t) {
                const py::ssize_t n = py::ssize_t(t.cells_per_axis(t.depth())), T = py::ssize_t(t.stage_ends().size());
                std::vector<float> out(std::size_t(n * n * n * T * 2));
                for (py::ssize_t z = 0; z < n; ++z)
                    for (py::ssize_t y = 0; y < n; ++y)
                        for (py::ssize_t x = 0; x < n; ++x)
                            t.leaf_rest(std::size_t(x), std::size_t(y), std::size_t(z),
                                        out.data() + 2 * T * ((z * n + y) * n + x));
                return own(std::move(out), {n, n, n, T, py::ssize_t(2)});
            },
            "The leaves' view-stage bounds, decoded: [z][y][x][stage][lo, hi], the bound of the sum over the\n"
            "views after stage_ends[stage].")
        .def_property_readonly("build_seconds", &MinMaxOctree::build_seconds)
        .def(
            "bounds",
            [](const MinMaxOctree& t, int level) {
                if (level < 0 || level > t.depth())
                    throw_error<InvalidArgument>("MinMaxOctree.bounds: level out of range; expected 0..", t.depth(),
                                                 ", got ", level);
                const py::ssize_t n = py::ssize_t(t.cells_per_axis(level));
                std::vector<float> l, h;
                t.level_bounds(level, l, h);
                return py::make_tuple(own(std::move(l), {n, n, n}), own(std::move(h), {n, n, n}));
            },
            py::arg("level"), "(lo, hi) arrays [z][y][x] of a level; empty nodes have lo = inf > hi = -inf.");

    // ---- RenderContext (one per Field object: Field.render_context)
    py::class_<RenderContext, std::shared_ptr<RenderContext>>(
        m, "RenderContext",
        "What the renders of one field share: its min-max octrees (one per depth, built by the first render "
        "that culls) and its gradient preparation. Every Field has one (Field.render_context); render() uses it.")
        .def_property_readonly("octree_depths", &RenderContext::octree_depths, "depths of the octrees held")
        .def_property_readonly("memory_bytes", &RenderContext::memory_bytes,
                               "bytes of the octrees held (the field's tables are the field's memory_bytes)")
        .def(
            "octree_depth",
            [](const RenderContext& c, const Camera& camera, const RenderSettings& settings) {
                return c.octree_depth(camera, settings);
            },
            py::arg("camera"), py::arg("settings"), "The octree depth render() uses for this scene.")
        .def("clear", &RenderContext::clear, "Drop the octrees held (the next culling render builds again).");
    py::reinterpret_borrow<py::class_<Field, std::shared_ptr<Field>>>(m.attr("Field"))
        .def_property_readonly(
            "render_context", [](const py::object& self) { return context_of(self); },
            "The RenderContext render() uses for this field (made on first use, kept with the field).");

    // ---- CancelFlag
    py::class_<CancelFlag>(m, "CancelFlag", "A flag render() polls once per tile without the GIL.")
        .def(py::init<>())
        .def("set", [](CancelFlag& c) { c.flag->store(true); })
        .def("clear", [](CancelFlag& c) { c.flag->store(false); })
        .def("is_set", [](const CancelFlag& c) { return c.flag->load(); });

    // ---- render
    m.def(
        "render",
        [](py::object field_obj, const Camera& camera_obj, py::object settings_obj, py::object progress,
           py::object cancel, std::shared_ptr<MinMaxOctree> octree, bool return_depth) -> py::object {
            if (field_obj.is_none()) throw_error<InvalidArgument>("render: field is None; expected a d2vr.Field");
            if (!py::isinstance<Field>(field_obj))
                throw_error<InvalidArgument>("render: field must be a d2vr.Field; got ",
                                             std::string(py::str(py::type::of(field_obj))));
            const std::shared_ptr<RenderContext> context = context_of(field_obj);
            // Copies: another Python thread may change the Camera while the GIL is released.
            const Camera camera = camera_obj;
            const RenderSettings settings = settings_obj.is_none() ? RenderSettings{} : settings_obj.cast<RenderSettings>();
            // Cancellation: a CancelFlag is polled per tile in C++; any other object with is_set()
            // (threading.Event) or a callable is polled with the GIL at each progress step.
            std::shared_ptr<std::atomic<bool>> flag;
            py::object poll;
            if (!cancel.is_none()) {
                if (py::isinstance<CancelFlag>(cancel))
                    flag = cancel.cast<CancelFlag&>().flag;
                else if (py::hasattr(cancel, "is_set"))
                    poll = cancel.attr("is_set");
                else if (PyCallable_Check(cancel.ptr()))
                    poll = cancel;
                else
                    throw_error<InvalidArgument>("render: cancel must be a d2vr.CancelFlag, an object with is_set() "
                                                 "(threading.Event) or a callable; got ",
                                                 std::string(py::str(py::type::of(cancel))));
            }
            ProgressCallback cb;
            if (!progress.is_none() || poll) {
                // Python objects are held and released with the GIL.
                auto holder = std::shared_ptr<std::pair<py::object, py::object>>(
                    new std::pair<py::object, py::object>(progress, poll), [](std::pair<py::object, py::object>* p) {
                        py::gil_scoped_acquire gil;
                        delete p;
                    });
                cb = [holder](double fraction) {
                    py::gil_scoped_acquire gil;
                    if (holder->second && holder->second().cast<bool>()) return false;
                    if (holder->first.is_none()) return true;
                    py::object r = holder->first(fraction);
                    return r.is_none() || r.cast<bool>();
                };
            }
            RenderStats stats;
            RenderImage img;
            // Ctrl-C cancels (checked every 0.1 s on the main thread, see run_interruptible).
            run_interruptible([&](const std::atomic<bool>& interrupted) {
                img = render(*context, camera, settings, &stats, interruptible(cb, interrupted), flag.get(), octree.get());
            });
            const auto h = py::ssize_t(img.height), w = py::ssize_t(img.width);
            py::array_t<float> rgba = own(std::move(img.rgba), {h, w, 4});
            py::object st = stats_to_dict(stats);
            if (!return_depth) return py::make_tuple(rgba, st);
            py::object depth = py::none();
            if (!img.depth.empty()) depth = own(std::move(img.depth), {h, w});
            return py::make_tuple(rgba, depth, st);
        },
        py::arg("field"), py::arg("camera"), py::arg("settings") = py::none(), py::arg("progress") = py::none(),
        py::arg("cancel") = py::none(), py::arg("octree") = nullptr, py::arg("return_depth") = false,
        "Render a field -> (rgba (H, W, 4) float32 premultiplied, stats dict); with return_depth=True -> (rgba, "
        "depth (H, W) or None, stats). progress(fraction) -> False cancels; cancel: CancelFlag, threading.Event or "
        "callable. Raises d2vr.Cancelled when cancelled.");

    m.def("default_step_mm", &default_step_mm, py::arg("field"), "The step render() uses for step_mm = 0.");
    // ---- images
    m.def(
        "image_bits", [](const py::object& path, int bits) { return image_bits(fs_path(path), bits); },
        py::arg("path"), py::arg("bits") = 0,
        "The bit depth write_image uses for path: bits checked against the extension's format (raises\n"
        "d2vr.InvalidArgument), or its default for bits=0 (8 for PNG/TIFF, 32 for EXR).");
    m.def(
        "write_image",
        [](const py::object& path_obj, const py::object& pixels_obj, int bits) {
            const std::string path = fs_path(path_obj);
            const FloatArray pixels = real_floats("write_image", "pixels", pixels_obj);
            if (pixels.ndim() != 3 && pixels.ndim() != 2)
                throw_error<ShapeError>("write_image: pixels must have shape (H, W, C) or (H, W); got ndim ", pixels.ndim());
            const std::size_t h = std::size_t(pixels.shape(0)), w = std::size_t(pixels.shape(1));
            const std::size_t c = pixels.ndim() == 3 ? std::size_t(pixels.shape(2)) : 1;
            const float* data = pixels.data();
            py::gil_scoped_release nogil;
            write_image(path, data, w, h, c, bits);
        },
        py::arg("path"), py::arg("pixels"), py::arg("bits") = 8,
        "Write (H, W, C) float pixels (C = 1..4, premultiplied alpha): .png (bits 8/16, clamped, quantised), .exr "
        "(bits 16 half / 32 float), .tif. Written to a temporary file and renamed.");
    m.def(
        "read_image",
        [](const py::object& path_obj, bool normalize) {
            const std::string path = fs_path(path_obj);
            FloatImage img;
            {
                py::gil_scoped_release nogil;
                img = read_image(path, normalize);
            }
            return own(std::move(img.pixels),
                       {py::ssize_t(img.height), py::ssize_t(img.width), py::ssize_t(img.channels)});
        },
        py::arg("path"), py::kw_only(), py::arg("normalize") = false,
        "Read an image as float32 (H, W, C): the stored values (a uint16 pixel of 40000 reads 40000.0, as the\n"
        "projection loader reads counts); normalize=True scales 8/16-bit integers to [0, 1] (the inverse of\n"
        "write_image). Float images (EXR) read exactly.");
}

}  // namespace d2vr::python
