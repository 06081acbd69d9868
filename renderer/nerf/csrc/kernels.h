// Shared inline pieces of the CPU kernels: the hash grid's corner lookup and the
// occupancy-grid ray march. One definition each, used by encode, march and render.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace ixr {

constexpr uint64_t P1 = 2654435761ull, P2 = 805459861ull;

struct Corner {
  int64_t index;
  float weight;
};

// The 8 weighted corners of x's cell at one level (x in [0, 1]^3, clamped).
inline void corners(const float* x, int64_t res, bool dense, int64_t table_size, int64_t level_offset,
                    Corner* out) {
  int64_t cell[3];
  float frac[3];
  for (int d = 0; d < 3; ++d) {
    float p = std::min(std::max(x[d], 0.0f), 1.0f) * static_cast<float>(res);
    int64_t c = static_cast<int64_t>(std::floor(p));
    c = std::max<int64_t>(std::min<int64_t>(c, res - 1), 0);
    cell[d] = c;
    frac[d] = p - static_cast<float>(c);
  }
  const int64_t stride = res + 1;
  for (int c = 0; c < 8; ++c) {
    const int64_t ix = cell[0] + ((c >> 2) & 1), iy = cell[1] + ((c >> 1) & 1), iz = cell[2] + (c & 1);
    int64_t idx;
    if (dense) {
      idx = ix + stride * (iy + stride * iz);
    } else {
      idx = static_cast<int64_t>((static_cast<uint64_t>(ix) ^ (static_cast<uint64_t>(iy) * P1) ^
                                  (static_cast<uint64_t>(iz) * P2)) &
                                 static_cast<uint64_t>(table_size - 1));
    }
    const float wx = ((c >> 2) & 1) ? frac[0] : 1.0f - frac[0];
    const float wy = ((c >> 1) & 1) ? frac[1] : 1.0f - frac[1];
    const float wz = (c & 1) ? frac[2] : 1.0f - frac[2];
    out[c] = {idx + level_offset, wx * wy * wz};
  }
}

struct Grid {
  const bool* occ;
  int64_t res;
  float lo[3], size[3];
};

// Visits the occupied steps of one ray from step k (t_k = near + (k + off) * dt), at most
// max_samples of them, calling emit(k, t) for each; an empty cell is jumped over to the
// first step past its exit. emit returns false to stop early. Returns the step to resume from.
template <typename Emit>
int64_t march_ray(const Grid& g, const float* o, const float* d, float near, float far, float dt, float off,
                  int64_t k, int64_t max_samples, Emit emit) {
  int64_t taken = 0;
  while (taken < max_samples) {
    const float t = near + (static_cast<float>(k) + off) * dt;
    if (t >= far) return k;
    int64_t cell[3];
    bool inside = true;
    for (int a = 0; a < 3; ++a) {
      const float u = (o[a] + d[a] * t - g.lo[a]) / g.size[a];
      if (u < 0.0f || u > 1.0f) inside = false;
      cell[a] = std::min<int64_t>(std::max<int64_t>(static_cast<int64_t>(u * g.res), 0), g.res - 1);
    }
    if (inside && g.occ[(cell[0] * g.res + cell[1]) * g.res + cell[2]]) {
      ++taken;
      ++k;
      if (!emit(k - 1, t)) return k;
      continue;
    }
    float t_exit = far;
    for (int a = 0; a < 3; ++a) {
      if (std::fabs(d[a]) < 1e-12f) continue;
      const float face = g.lo[a] + g.size[a] * static_cast<float>(cell[a] + (d[a] > 0 ? 1 : 0)) / g.res;
      t_exit = std::min(t_exit, (face - o[a]) / d[a]);
    }
    const int64_t next = static_cast<int64_t>(std::ceil((t_exit - near) / dt - off));
    k = std::max(k + 1, next);
  }
  return k;
}

}  // namespace ixr
