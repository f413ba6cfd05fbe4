// SPDX-License-Identifier: GPL-3.0-or-later
// Blender-compatible cameras. The view plane is Blender's (BKE_camera_params_compute_viewplane):
//   fit      = AUTO ? (W >= H ? HORIZONTAL : VERTICAL) : the chosen fit
//   viewfac  = fit == HORIZONTAL ? W : H                       (pixels of the fitted dimension)
//   sensor   = sensor_fit == VERTICAL ? sensor_height : sensor_width   (AUTO uses the width!)
//   pixsize  = (perspective ? sensor / lens : ortho_scale) / viewfac    (per unit depth for persp.)
//   shift    = (shift_x, shift_y) * viewfac pixels
// A view-plane point of image pixel position (px from the left, py from the BOTTOM) is
//   X = (px - W/2 + shift_px_x) * pixsize,  Y = (py - H/2 + shift_px_y) * pixsize;
// perspective rays go from the camera through (X, Y, -1) in camera space, orthographic rays start
// at (X, Y, 0) and go along -Z. Our image rows run top-down: py = H - y.
#include "camera_ray.hpp"

#include <d2vr/camera.hpp>
#include <d2vr/error.hpp>

#include <glm/geometric.hpp>
#include <glm/vec3.hpp>

#include <algorithm>
#include <cmath>

namespace d2vr {

namespace {

// Vector algebra in glm (double); the public API keeps std::array. glm's dot, cross and length
// evaluate in the same order as the hand-written helpers they replace (results unchanged).
using Vec3 = glm::dvec3;
Vec3 vec(const std::array<double, 3>& a) { return {a[0], a[1], a[2]}; }
std::array<double, 3> arr(const Vec3& v) { return {v.x, v.y, v.z}; }

// Normalised local axis `c` (0 = X, 1 = Y, 2 = Z) of the camera -> world matrix (a column).
// (a * (1 / n), not glm::normalize's inversesqrt: the same rounding as before.)
Vec3 axis(const Camera& cam, int c) {
    const auto& m = cam.matrix_world;
    const Vec3 a{m[0 * 4 + c], m[1 * 4 + c], m[2 * 4 + c]};
    const double n = glm::length(a);
    return n > 0 ? a * (1.0 / n) : a;
}

}  // namespace

void Camera::validate() const {
    if (resolution_x == 0 || resolution_y == 0 || resolution_x > 65536 || resolution_y > 65536)
        throw_error<InvalidArgument>("Camera.validate: resolution out of range; expected 1..65536 "
                                     "pixels each, got ", resolution_x, " x ", resolution_y);
    if (type == CameraType::perspective) {
        if (!(lens_mm > 0) || !std::isfinite(lens_mm))
            throw_error<InvalidArgument>("Camera.validate: lens_mm must be positive and finite; got ", lens_mm);
        const double sensor = sensor_fit == SensorFit::vertical ? sensor_height_mm : sensor_width_mm;
        if (!(sensor > 0) || !std::isfinite(sensor))
            throw_error<InvalidArgument>("Camera.validate: sensor size must be positive and finite; got ",
                                         sensor, " mm (", sensor_fit == SensorFit::vertical ? "height" : "width", ")");
    } else if (!(ortho_scale > 0) || !std::isfinite(ortho_scale)) {
        throw_error<InvalidArgument>("Camera.validate: ortho_scale must be positive and finite; got ", ortho_scale);
    }
    if (!std::isfinite(shift_x) || !std::isfinite(shift_y))
        throw_error<InvalidArgument>("Camera.validate: shift must be finite; got (", shift_x, ", ", shift_y, ")");
    if (!(clip_start_mm >= 0) || !(clip_end_mm > clip_start_mm))
        throw_error<InvalidArgument>("Camera.validate: clip range invalid; expected 0 <= clip_start < "
                                     "clip_end, got [", clip_start_mm, ", ", clip_end_mm, "]");
    for (double v : matrix_world)
        if (!std::isfinite(v))
            throw_error<InvalidArgument>("Camera.validate: matrix_world has a non-finite entry; got ", v);
    const Vec3 x = axis(*this, 0), y = axis(*this, 1), z = axis(*this, 2);
    const double det = glm::dot(glm::cross(x, y), z);
    if (!(std::abs(det) > 0.5))
        throw_error<InvalidArgument>("Camera.validate: matrix_world rotation is degenerate; expected "
                                     "independent axes, got normalised-axes determinant ", det);
}

Camera::ViewPlane Camera::view_plane() const {
    const double w = double(resolution_x), h = double(resolution_y);
    SensorFit fit = sensor_fit;
    if (fit == SensorFit::automatic) fit = w >= h ? SensorFit::horizontal : SensorFit::vertical;
    const double viewfac = fit == SensorFit::horizontal ? w : h;
    const double sensor = sensor_fit == SensorFit::vertical ? sensor_height_mm : sensor_width_mm;
    ViewPlane vp;
    vp.pixel_size = (type == CameraType::perspective ? sensor / lens_mm : ortho_scale) / viewfac;
    vp.shift_px_x = shift_x * viewfac;
    vp.shift_px_y = shift_y * viewfac;
    return vp;
}

std::array<double, 3> Camera::location() const {
    return {matrix_world[3], matrix_world[7], matrix_world[11]};
}

std::array<double, 3> Camera::forward() const { return arr(axis(*this, 2) * -1.0); }

std::array<double, 16> Camera::view_matrix() const {
    // Rows of R^T are the normalised axes; the translation is -R^T location.
    const Vec3 loc = vec(location());
    std::array<double, 16> v{0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1};
    for (int r = 0; r < 3; ++r) {
        const Vec3 a = axis(*this, r);
        for (int c = 0; c < 3; ++c) v[4 * r + c] = a[c];
        v[4 * r + 3] = -glm::dot(a, loc);
    }
    return v;
}

std::array<double, 16> Camera::projection_matrix() const {
    // The view plane of ray_at: a pixel (x, y) is X = (x - W/2 + shift_px_x) * pixel_size at unit
    // depth (perspective) or absolute (orthographic), Y likewise from the bottom, so the image
    // spans [left, right] x [bottom, top] below; glFrustum / glOrtho of those bounds.
    const ViewPlane vp = view_plane();
    const double w = double(resolution_x), h = double(resolution_y);
    const double left = (-0.5 * w + vp.shift_px_x) * vp.pixel_size, right = (0.5 * w + vp.shift_px_x) * vp.pixel_size;
    const double bottom = (-0.5 * h + vp.shift_px_y) * vp.pixel_size, top = (0.5 * h + vp.shift_px_y) * vp.pixel_size;
    const double n = clip_start_mm, f = clip_end_mm;
    std::array<double, 16> p{};
    p[0] = 2.0 / (right - left);
    p[5] = 2.0 / (top - bottom);
    if (type == CameraType::perspective) {
        // glFrustum with the planes at unit depth (near-plane bounds divided by n).
        p[2] = (right + left) / (right - left);
        p[6] = (top + bottom) / (top - bottom);
        p[10] = -(f + n) / (f - n);
        p[11] = -2.0 * f * n / (f - n);
        p[14] = -1.0;
    } else {
        p[3] = -(right + left) / (right - left);
        p[7] = -(top + bottom) / (top - bottom);
        p[10] = -2.0 / (f - n);
        p[11] = -(f + n) / (f - n);
        p[15] = 1.0;
    }
    return p;
}

namespace detail {

CameraFrame camera_frame(const Camera& cam) {
    CameraFrame c;
    c.perspective = cam.type == CameraType::perspective;
    const Vec3 loc = vec(cam.location());
    for (int k = 0; k < 3; ++k) {
        const Vec3 a = axis(cam, k);
        double* dst = k == 0 ? c.ax : (k == 1 ? c.ay : c.az);
        for (int r = 0; r < 3; ++r) dst[r] = a[r];
        c.loc[k] = loc[k];
    }
    const Camera::ViewPlane vp = cam.view_plane();
    c.pixel_size = vp.pixel_size;
    c.shift_px_x = vp.shift_px_x;
    c.shift_px_y = vp.shift_px_y;
    c.clip_start = cam.clip_start_mm;
    c.clip_end = cam.clip_end_mm;
    c.width = double(cam.resolution_x);
    c.height = double(cam.resolution_y);
    return c;
}

}  // namespace detail

Ray Camera::ray_at(double x_px, double y_px) const {
    const detail::FrameRay f = detail::camera_ray_at(detail::camera_frame(*this), x_px, y_px);
    Ray r;
    r.o = {f.o[0], f.o[1], f.o[2]};
    r.d = {f.d[0], f.d[1], f.d[2]};
    r.t_min = f.t_min;
    r.t_max = f.t_max;
    return r;
}

ImagePoint Camera::project(const std::array<double, 3>& p_world) const {
    const ViewPlane vp = view_plane();
    const double w = double(resolution_x), h = double(resolution_y);
    const Vec3 rel = vec(p_world) - vec(location());
    const double xc = glm::dot(rel, axis(*this, 0)), yc = glm::dot(rel, axis(*this, 1)),
                 zc = glm::dot(rel, axis(*this, 2));
    ImagePoint ip;
    ip.depth_mm = -zc;
    ip.in_front = ip.depth_mm > 0;
    double X = xc, Y = yc;
    if (type == CameraType::perspective) {
        if (!ip.in_front) return ip;
        X = xc / ip.depth_mm;
        Y = yc / ip.depth_mm;
    }
    ip.x = X / vp.pixel_size + 0.5 * w - vp.shift_px_x;
    const double py = Y / vp.pixel_size + 0.5 * h - vp.shift_px_y;  // from the bottom
    ip.y = h - py;
    return ip;
}

Camera Camera::look_at(const std::array<double, 3>& eye, const std::array<double, 3>& target,
                       const std::array<double, 3>& up, CameraType type) {
    Vec3 back = vec(eye) - vec(target);  // local +Z points away from the target
    const double nb = glm::length(back);
    if (!(nb > 0))
        throw_error<InvalidArgument>("Camera.look_at: eye and target coincide; expected distinct points, "
                                     "got distance ", nb);
    back = back * (1.0 / nb);
    Vec3 x = glm::cross(vec(up), back);
    double nx = glm::length(x);
    if (nx < 1e-9) {  // looking along `up`: pick any perpendicular
        x = glm::cross(std::abs(back[0]) < 0.9 ? Vec3{1, 0, 0} : Vec3{0, 1, 0}, back);
        nx = glm::length(x);
    }
    x = x * (1.0 / nx);
    const Vec3 y = glm::cross(back, x);
    Camera c;
    c.type = type;
    c.matrix_world = {x[0], y[0], back[0], eye[0],  //
                      x[1], y[1], back[1], eye[1],  //
                      x[2], y[2], back[2], eye[2],  //
                      0, 0, 0, 1};
    return c;
}

Camera Camera::frame_box(const Aabb& box, double azimuth_rad, double elevation_rad,
                         std::size_t resolution_x, std::size_t resolution_y, CameraType type,
                         double lens_mm, double margin) {
    if (!(margin >= 1.0) || !std::isfinite(margin))
        throw_error<InvalidArgument>("Camera.frame_box: margin must be finite and >= 1; got ", margin);
    if (!std::isfinite(azimuth_rad) || !std::isfinite(elevation_rad))
        throw_error<InvalidArgument>("Camera.frame_box: azimuth_rad and elevation_rad must be finite; got ",
                                     azimuth_rad, ", ", elevation_rad);
    for (int a = 0; a < 3; ++a)
        if (!std::isfinite(box.lo[a]) || !std::isfinite(box.hi[a]) || !(box.lo[a] <= box.hi[a]))
            throw_error<InvalidArgument>("Camera.frame_box: box axis ", a, " is [", box.lo[a], ", ", box.hi[a],
                                         "]; expected finite lo <= hi (mm)");
    const auto sz = box.size();
    const Vec3 centre{0.5 * (box.lo[0] + box.hi[0]), 0.5 * (box.lo[1] + box.hi[1]), 0.5 * (box.lo[2] + box.hi[2])};
    const double radius = 0.5 * std::hypot(sz[0], sz[1], sz[2]);
    // Any size works down to where the box's size is lost in its coordinates' rounding: below
    // ~1e-9 of |centre| the camera could not resolve it (and a point box has nothing to frame).
    const double scale = std::max({std::abs(centre[0]), std::abs(centre[1]), std::abs(centre[2]), 1e-300});
    if (!(radius > 1e-9 * scale) || !std::isfinite(radius))
        throw_error<InvalidArgument>("Camera.frame_box: box is degenerate; expected a size > 1e-9 of its distance "
                                     "from the origin (",
                                     scale, " mm) and finite, got diagonal ", 2 * radius, " mm");
    const Vec3 dir{std::cos(elevation_rad) * std::cos(azimuth_rad), std::cos(elevation_rad) * std::sin(azimuth_rad),
                   std::sin(elevation_rad)};
    const double w = double(resolution_x), h = double(resolution_y);
    const double aspect_small = std::min(w, h) / std::max(w, h);  // smaller / fitted dimension
    Camera c;
    if (type == CameraType::perspective) {
        // AUTO fit: the larger dimension spans the 36 mm sensor width; the smaller one spans
        // 36 * aspect_small. The bounding sphere fits when its tangent cone's half-angle is within
        // the smaller half field of view: distance = R / sin(half_fov).
        const double half_fov = std::atan(0.5 * 36.0 * aspect_small / lens_mm);
        const double dist = margin * radius / std::sin(half_fov);
        c = look_at(arr(centre + dist * dir), arr(centre), {0, 0, 1}, type);
        c.lens_mm = lens_mm;
        // Near plane well in front of the box at any scale (a fixed floor would cut small boxes).
        c.clip_start_mm = 0.01 * (dist - radius);
        c.clip_end_mm = dist + 2 * radius;
    } else {
        const double dist = 2.0 * radius + 1.0;
        c = look_at(arr(centre + dist * dir), arr(centre), {0, 0, 1}, type);
        c.ortho_scale = 2.0 * margin * radius / aspect_small;
        c.clip_start_mm = 0.0;
        c.clip_end_mm = dist + 2 * radius;
    }
    c.resolution_x = resolution_x;
    c.resolution_y = resolution_y;
    c.validate();
    return c;
}

}  // namespace d2vr
