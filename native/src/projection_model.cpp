// SPDX-License-Identifier: GPL-3.0-or-later
#include <d2vr/error.hpp>
#include <d2vr/projection_model.hpp>

namespace d2vr {

void validate_affine(const std::vector<ViewMatrix>& matrices, const char* where) {
    for (std::size_t i = 0; i < matrices.size(); ++i) {
        const ViewMatrix& m = matrices[i];
        if (!is_affine(m))
            throw_error<GeometryError>(where, ": view ", i, " has the w row (", m[8], ", ", m[9], ", ", m[10], ", ",
                                       m[11], ") (matrix entries 8-11); expected (0, 0, 0, 1) for a parallel-beam "
                                       "set (affine: w = 1 everywhere). Projective (cone-beam) views are not "
                                       "supported yet");
    }
}

}  // namespace d2vr
