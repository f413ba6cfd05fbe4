// SPDX-License-Identifier: GPL-3.0-or-later
// PixelLattice: which pixels a pixel-stride render casts, refines and interpolates
// (pixel_lattice.hpp).
#include "pixel_lattice.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace d2vr::detail {

namespace {

std::vector<std::uint32_t> lattice_coords(std::size_t n, std::size_t s) {
    std::vector<std::uint32_t> c;
    c.reserve(n / s + 2);
    for (std::size_t x = 0; x < n; x += s) c.push_back(std::uint32_t(x));
    if (c.empty() || c.back() + 1 != n) c.push_back(std::uint32_t(n > 0 ? n - 1 : 0));
    return c;
}

}  // namespace

std::size_t PixelLattice::points_along(std::size_t n, std::size_t s) { return lattice_coords(n, s).size(); }

PixelLattice::PixelLattice(std::size_t width, std::size_t height, std::size_t stride)
    : m_w(width), m_h(height), m_xs(lattice_coords(width, stride)), m_ys(lattice_coords(height, stride)) {
    // A one-pixel-wide image has one lattice column and no block between two: give it one block
    // of zero width (its pixels then interpolate along the other axis only).
    m_nx = m_xs.size();
    m_ny = m_ys.size();
    m_bx = std::max<std::size_t>(m_xs.size() - 1, 1);
    m_by = std::max<std::size_t>(m_ys.size() - 1, 1);
    if (m_xs.size() == 1) m_xs.assign(2, 0u);
    if (m_ys.size() == 1) m_ys.assign(2, 0u);
    m_refined.assign(m_bx * m_by, 0);
}

std::vector<TileRect> PixelLattice::lattice_tiles(std::size_t ts) {
    // Distinct lattice coordinates only (a one-pixel axis repeats its coordinate).
    const std::size_t nx = m_nx, ny = m_ny;
    std::vector<TileRect> tiles;
    m_lattice.clear();
    m_lattice.reserve(nx * ny);
    for (std::size_t j0 = 0; j0 < ny; j0 += ts)
        for (std::size_t i0 = 0; i0 < nx; i0 += ts) {
            const std::size_t w = std::min(ts, nx - i0), h = std::min(ts, ny - j0);
            const std::size_t first = m_lattice.size();
            for (std::size_t j = 0; j < h; ++j)
                for (std::size_t i = 0; i < w; ++i)
                    m_lattice.push_back(std::uint32_t(std::size_t(m_ys[j0 + j]) * m_w + m_xs[i0 + i]));
            tiles.push_back({first, 0, w, h, m_w, nullptr});
        }
    for (TileRect& t : tiles) t.list = m_lattice.data();
    return tiles;
}

std::vector<TileRect> PixelLattice::refine_tiles(const RenderImage& img, double threshold, std::size_t ts) {
    m_blocks_refined = m_pixels_refined = 0;
    std::fill(m_refined.begin(), m_refined.end(), 0);
    if (threshold < 0) return {};
    const float* c = img.rgba.data();
    std::vector<unsigned char> cast(m_w * m_h, 0);  // the pixels to cast now
    for (std::size_t b = 0; b < m_by; ++b)
        for (std::size_t a = 0; a < m_bx; ++a) {
            const Block k = block(a, b);
            bool refine = false;
            for (int ch = 0; ch < 4 && !refine; ++ch) {
                float lo = c[4 * k.corner(0, m_w) + ch], hi = lo;
                for (int q = 1; q < 4; ++q) {
                    lo = std::min(lo, c[4 * k.corner(q, m_w) + ch]);
                    hi = std::max(hi, c[4 * k.corner(q, m_w) + ch]);
                }
                refine = !(double(hi) - double(lo) <= threshold);  // NaN refines
            }
            if (!refine) continue;
            m_refined[b * m_bx + a] = 1;
            ++m_blocks_refined;
            each_owned_pixel(k, [&](std::size_t x, std::size_t y) {
                cast[y * m_w + x] = 1;
                ++m_pixels_refined;
            });
        }
    return m_tiles.of(cast.data(), m_w, m_h, ts);
}

std::vector<TileRect> PixelTiles::of(const unsigned char* mask, std::size_t w, std::size_t h, std::size_t ts) {
    m_list.clear();
    std::vector<TileRect> tiles;
    for (std::size_t y0 = 0; y0 < h; y0 += ts)
        for (std::size_t x0 = 0; x0 < w; x0 += ts) {
            const std::size_t first = m_list.size();
            for (std::size_t y = y0; y < std::min(h, y0 + ts); ++y)
                for (std::size_t x = x0; x < std::min(w, x0 + ts); ++x)
                    if (mask[y * w + x]) m_list.push_back(std::uint32_t(y * w + x));
            if (m_list.size() > first) tiles.push_back({first, 0, m_list.size() - first, 1, w, nullptr});
        }
    for (TileRect& t : tiles) t.list = m_list.data();
    return tiles;
}

std::vector<TileRect> PixelLattice::rest_tiles(std::size_t ts) {
    std::vector<unsigned char> cast(m_w * m_h, 1);
    mark_lattice(cast.data(), 0);
    return m_tiles.of(cast.data(), m_w, m_h, ts);
}

void PixelLattice::mark_lattice(unsigned char* mask, unsigned char v) const {
    for (std::size_t y : m_ys)
        for (std::size_t x : m_xs) mask[y * m_w + x] = v;
}

void PixelLattice::corner_minimum(const float* value, float* out) const {
    for (std::size_t b = 0; b < m_by; ++b)
        for (std::size_t a = 0; a < m_bx; ++a) {
            const Block k = block(a, b);
            const float m = std::min(std::min(value[k.corner(0, m_w)], value[k.corner(1, m_w)]),
                                     std::min(value[k.corner(2, m_w)], value[k.corner(3, m_w)]));
            each_owned_pixel(k, [&](std::size_t x, std::size_t y) { out[y * m_w + x] = m; });
        }
}

void PixelLattice::interpolate(RenderImage& img) const {
    constexpr float kInf = std::numeric_limits<float>::infinity();
    float* c = img.rgba.data();
    float* d = img.depth.empty() ? nullptr : img.depth.data();
    for (std::size_t b = 0; b < m_by; ++b)
        for (std::size_t a = 0; a < m_bx; ++a) {
            if (m_refined[b * m_bx + a]) continue;
            const Block k = block(a, b);
            const std::size_t q[4] = {k.corner(0, m_w), k.corner(1, m_w), k.corner(2, m_w), k.corner(3, m_w)};
            each_owned_pixel(k, [&](std::size_t x, std::size_t y) {
                const float fx = k.xb > k.xa ? float(x - k.xa) / float(k.xb - k.xa) : 0.0f;
                const float fy = k.yb > k.ya ? float(y - k.ya) / float(k.yb - k.ya) : 0.0f;
                const float w[4] = {(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy};
                const std::size_t p = y * m_w + x;
                for (int ch = 0; ch < 4; ++ch) {
                    float v = 0.0f;
                    for (int n = 0; n < 4; ++n) v += w[n] * c[4 * q[n] + ch];
                    c[4 * p + ch] = v;
                }
                if (d) {  // over the corners that hit (iso); +inf where none did
                    float v = 0.0f, ws = 0.0f;
                    for (int n = 0; n < 4; ++n)
                        if (std::isfinite(d[q[n]]) && w[n] > 0) v += w[n] * d[q[n]], ws += w[n];
                    d[p] = ws > 0 ? v / ws : kInf;
                }
            });
        }
}

}  // namespace d2vr::detail
