// SPDX-License-Identifier: GPL-3.0-or-later
// Binding of DeviceRenderer (device_renderer.hpp), the optional GPU backend: render() and values()
// release the GIL; the target is a DeviceTarget name ("host", "cuda").
#include "bindings.hpp"

#include <d2vr/device_renderer.hpp>
#include <d2vr/error.hpp>

namespace d2vr::python {

void bind_device(py::module_& m) {
    py::class_<DeviceRenderer>(
        m, "DeviceRenderer",
        "Brute-force D2VR ray casting of a ProjectionField with the pixel kernel that also runs on CUDA GPUs\n"
        "(native/src/device_kernels.hpp): target 'host' (the CPU, TBB) or 'cuda' (a build with -DD2VR_CUDA=ON\n"
        "and a GPU; DeviceRenderer.cuda_unavailable_reason() says why not). Images equal d2vr.render's up to\n"
        "float rounding; every mode, linear interpolation, finite-difference gradients (other settings are refused).")
        .def(py::init([](const ProjectionField& field, const std::string& target) {
                 const DeviceTarget t = parse_enum<DeviceTarget>(target);
                 py::gil_scoped_release nogil;
                 return std::make_unique<DeviceRenderer>(field, t);
             }),
             py::arg("field"), py::arg("target") = "host", py::keep_alive<1, 2>())
        .def_static("cuda_unavailable_reason", &DeviceRenderer::cuda_unavailable_reason,
                    "'' where the CUDA target can run, else why not.")
        .def_property_readonly("target", [](const DeviceRenderer& d) { return to_string(d.target()); })
        .def(
            "render",
            [](const DeviceRenderer& d, const Camera& camera_obj, const RenderSettings& settings_obj,
               py::object progress) {
                const Camera camera = camera_obj;  // copies: the GIL is released below
                const RenderSettings settings = settings_obj;
                const ProgressCallback cb = make_progress(std::move(progress));
                DeviceRenderTiming timing;
                RenderImage img;
                // Ctrl-C cancels between bands (run_interruptible), as a progress callback's False does.
                run_interruptible([&](const std::atomic<bool>& interrupted) {
                    img = d.render(camera, settings, &timing, interruptible(cb, interrupted));
                });
                const auto h = py::ssize_t(img.height), w = py::ssize_t(img.width);
                py::dict t;
                t["kernel_seconds"] = timing.kernel_seconds;
                t["total_seconds"] = timing.total_seconds;
                return py::make_tuple(own(std::move(img.rgba), {h, w, 4}), t);
            },
            py::arg("camera"), py::arg("settings"), py::arg("progress") = py::none(),
            "-> (rgba (H, W, 4) float32 premultiplied, {'kernel_seconds', 'total_seconds'}); progress(fraction)\n"
            "after each band of rows, False cancels (d2vr.Cancelled).")
        .def(
            "values",
            [](const DeviceRenderer& d, const py::object& points) {
                const FloatArray p = real_floats("DeviceRenderer.values", "points", points);
                const std::size_t n = check_points("DeviceRenderer.values", p);
                std::vector<float> out(n);
                {
                    py::gil_scoped_release nogil;
                    d.values(p.data(), n, out.data());
                }
                return own(std::move(out), {py::ssize_t(n)});
            },
            py::arg("points"), "f at (N, 3) points (mm) -> (N,) float32, NaN outside the domain.");
}

}  // namespace d2vr::python
