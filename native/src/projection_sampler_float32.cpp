// SPDX-License-Identifier: GPL-3.0-or-later
// The D2VR sampler (projection_sampler.hpp) for float32 tables: a file of its own so that
// native/CMakeLists.txt can give it its own code-generation options.
#include "projection_sampler.hpp"

#include <atomic>

namespace d2vr::sampler {

template void values<float>(Interpolation, const Geometry1&, const std::vector<ViewMatrix>&, const std::vector<float>&,
                          const float*, std::size_t, float*, bool, bool);
template void gradients<float>(Interpolation, const Geometry1&, const std::vector<ViewMatrix>&,
                             const std::vector<float>&, const float*, std::size_t, float*);

std::size_t values_sided(const Geometry1& g, const std::vector<ViewMatrix>& mats, const std::vector<float>& weights,
                  const float* p, std::size_t n, const float* rest, const std::vector<std::size_t>& ends,
                  const ValueClasses& classes, float* out) {
    const std::size_t R = 2 * ends.size();
    std::atomic<std::size_t> terms{0};
    auto run = [&](std::size_t begin, std::size_t end) {
        std::size_t t = 0;
        for (std::size_t c = begin; c < end; c += kChunk) {
            const std::size_t m = std::min(kChunk, end - c);
            const float* cp = p + 3 * c;
            std::uint64_t key[kChunk];
            z_order(cp, m, key);
            alignas(64) float sp[3 * kChunk], so[kChunk];
            alignas(64) float sr[2 * kMaxViewStages * kChunk];
            for (std::size_t k = 0; k < m; ++k) {
                const std::size_t src = static_cast<std::uint32_t>(key[k]);
                for (int a = 0; a < 3; ++a) sp[3 * k + a] = cp[3 * src + a];
                for (std::size_t r = 0; r < R; ++r) sr[R * k + r] = rest[R * (c + src) + r];
            }
#if defined(D2VR_WINDOW_LOOKUP)
            t += window_values_sided(g, mats, weights, sp, m, sr, ends, classes, so);
#else
            // Never called: ProjectionField::view_stages is empty without the window loop.
            accumulate_chunk_shared_rows<Interpolation::linear, float>(g, mats, weights, sp, m, so);
            t += m * mats.size();
#endif
            for (std::size_t k = 0; k < m; ++k) out[c + static_cast<std::uint32_t>(key[k])] = so[k];
        }
        terms += t;
    };
    over_chunks(n, run);
    return terms.load();
}

}  // namespace d2vr::sampler
