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
    m_refine.clear();
    m_blocks_refined = m_pixels_refined = 0;
    std::fill(m_refined.begin(), m_refined.end(), 0);
    if (threshold < 0) return {};
    const float* c = img.rgba.data();
    std::vector<unsigned char> cast(m_w * m_h, 0);  // the pixels to cast now
    for (std::size_t b = 0; b < m_by; ++b)
        for (std::size_t a = 0; a < m_bx; ++a) {
            const std::size_t corner[4] = {std::size_t(m_ys[b]) * m_w + m_xs[a], std::size_t(m_ys[b]) * m_w + m_xs[a + 1],
                                           std::size_t(m_ys[b + 1]) * m_w + m_xs[a],
                                           std::size_t(m_ys[b + 1]) * m_w + m_xs[a + 1]};
            bool refine = false;
            for (int ch = 0; ch < 4 && !refine; ++ch) {
                float lo = c[4 * corner[0] + ch], hi = lo;
                for (int k = 1; k < 4; ++k) {
                    lo = std::min(lo, c[4 * corner[k] + ch]);
                    hi = std::max(hi, c[4 * corner[k] + ch]);
                }
                refine = !(double(hi) - double(lo) <= threshold);  // NaN refines
            }
            if (!refine) continue;
            m_refined[b * m_bx + a] = 1;
            ++m_blocks_refined;
            for (std::size_t y = m_ys[b]; y < y_end(b); ++y)
                for (std::size_t x = m_xs[a]; x < x_end(a); ++x) {
                    const bool on_lattice = (x == m_xs[a] || x == m_xs[a + 1]) && (y == m_ys[b] || y == m_ys[b + 1]);
                    if (!on_lattice) cast[y * m_w + x] = 1, ++m_pixels_refined;
                }
        }
    return tiles_of(cast.data(), ts);
}

std::vector<TileRect> PixelLattice::tiles_of(const unsigned char* cast, std::size_t ts) {
    // One tile per ts x ts square of the image holding such pixels: its rays stay as coherent as a
    // full render's (a list in block order scatters them over the image: 20-30 % slower per ray).
    m_refine.clear();
    std::vector<TileRect> tiles;
    for (std::size_t y0 = 0; y0 < m_h; y0 += ts)
        for (std::size_t x0 = 0; x0 < m_w; x0 += ts) {
            const std::size_t first = m_refine.size();
            for (std::size_t y = y0; y < std::min(m_h, y0 + ts); ++y)
                for (std::size_t x = x0; x < std::min(m_w, x0 + ts); ++x)
                    if (cast[y * m_w + x]) m_refine.push_back(std::uint32_t(y * m_w + x));
            if (m_refine.size() > first) tiles.push_back({first, 0, m_refine.size() - first, 1, m_w, nullptr});
        }
    for (TileRect& t : tiles) t.list = m_refine.data();
    return tiles;
}

std::vector<TileRect> PixelLattice::rest_tiles(std::size_t ts) {
    std::vector<unsigned char> cast(m_w * m_h, 1);
    for (std::size_t y : m_ys)
        for (std::size_t x : m_xs) cast[y * m_w + x] = 0;
    std::fill(m_refined.begin(), m_refined.end(), 1);
    m_blocks_refined = blocks();
    m_pixels_refined = m_w * m_h - lattice_pixels();
    return tiles_of(cast.data(), ts);
}

void PixelLattice::mark_lattice(unsigned char* mask, unsigned char v) const {
    for (std::size_t y : m_ys)
        for (std::size_t x : m_xs) mask[y * m_w + x] = v;
}

std::vector<TileRect> PixelLattice::mask_tiles(const unsigned char* mask, std::size_t ts) {
    return tiles_of(mask, ts);
}

void PixelLattice::corner_minimum(const float* value, float* out) const {
    for (std::size_t b = 0; b < m_by; ++b)
        for (std::size_t a = 0; a < m_bx; ++a) {
            const std::size_t xa = m_xs[a], xb = m_xs[a + 1], ya = m_ys[b], yb = m_ys[b + 1];
            const float m = std::min(std::min(value[ya * m_w + xa], value[ya * m_w + xb]),
                                     std::min(value[yb * m_w + xa], value[yb * m_w + xb]));
            for (std::size_t y = ya; y < y_end(b); ++y)
                for (std::size_t x = xa; x < x_end(a); ++x)
                    if (!((x == xa || x == xb) && (y == ya || y == yb))) out[y * m_w + x] = m;
        }
}

void PixelLattice::interpolate(RenderImage& img) const {
    constexpr float kInf = std::numeric_limits<float>::infinity();
    float* c = img.rgba.data();
    float* d = img.depth.empty() ? nullptr : img.depth.data();
    for (std::size_t b = 0; b < m_by; ++b)
        for (std::size_t a = 0; a < m_bx; ++a) {
            if (m_refined[b * m_bx + a]) continue;
            const std::size_t xa = m_xs[a], xb = m_xs[a + 1], ya = m_ys[b], yb = m_ys[b + 1];
            const std::size_t p00 = ya * m_w + xa, p10 = ya * m_w + xb, p01 = yb * m_w + xa, p11 = yb * m_w + xb;
            for (std::size_t y = ya; y < y_end(b); ++y) {
                const float fy = yb > ya ? float(y - ya) / float(yb - ya) : 0.0f;
                for (std::size_t x = xa; x < x_end(a); ++x) {
                    if ((x == xa || x == xb) && (y == ya || y == yb)) continue;  // a corner: cast
                    const float fx = xb > xa ? float(x - xa) / float(xb - xa) : 0.0f;
                    const float w[4] = {(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy};
                    const std::size_t q[4] = {p00, p10, p01, p11};
                    const std::size_t p = y * m_w + x;
                    for (int ch = 0; ch < 4; ++ch) {
                        float v = 0.0f;
                        for (int k = 0; k < 4; ++k) v += w[k] * c[4 * q[k] + ch];
                        c[4 * p + ch] = v;
                    }
                    if (d) {  // over the corners that hit (iso); +inf where none did
                        float v = 0.0f, ws = 0.0f;
                        for (int k = 0; k < 4; ++k)
                            if (std::isfinite(d[q[k]]) && w[k] > 0) v += w[k] * d[q[k]], ws += w[k];
                        d[p] = ws > 0 ? v / ws : kInf;
                    }
                }
            }
        }
}

}  // namespace d2vr::detail
