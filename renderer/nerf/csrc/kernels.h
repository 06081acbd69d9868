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

// Where the field lives (space.py): its box, or (contract) all space squeezed into [-2, 2]^3 around it.
struct Space {
  float lo[3], size[3];  // the box
  bool contract;

  // World point -> [0, 1]^3 (the box, or the contracted cube with the box in its middle half).
  inline void unit(const float* p, float* u) const {
    if (!contract) {
      for (int a = 0; a < 3; ++a) u[a] = (p[a] - lo[a]) / size[a];
      return;
    }
    float n[3], m = 0.0f;
    for (int a = 0; a < 3; ++a) {
      n[a] = 2.0f * (p[a] - lo[a]) / size[a] - 1.0f;
      m = std::max(m, std::fabs(n[a]));
    }
    const float k = m > 1.0f ? (2.0f - 1.0f / m) / m : 1.0f;
    for (int a = 0; a < 3; ++a) u[a] = (n[a] * k + 2.0f) * 0.25f;
  }
};

// The step rule (space.py): distance past the near plane of step coordinate s, uniform steps of dt up to
// s = grow_after, then growing by 1/grow_after per step; and its inverse. grow_after = inf: uniform.
// In float for the march, in double for the proposal sampler's step coordinates (proposal.py).
template <typename T>
inline T tau_at(T s, T dt, T grow_after) {
  if (s <= grow_after) return s * dt;
  return grow_after * dt * std::exp(s / grow_after - T(1));
}
template <typename T>
inline T s_at(T tau, T dt, T grow_after) {
  const T knee = grow_after * dt;
  if (tau <= knee) return tau / dt;
  return grow_after * (T(1) + std::log(tau / knee));
}

struct Grid {
  const bool* occ;
  int64_t res;
  Space space;
  float grow_after;
};

// Visits the occupied steps of one ray from step k (t_k = near + tau_at(k + off)), at most max_samples of
// them, calling emit(k, t) for each. An empty cell of the box is jumped over to the first step past its exit;
// in the contracted shell, where cells are not boxes along the ray, the ray goes step by step. emit returns
// false to stop early. Returns the step to resume from.
template <typename Emit>
int64_t march_ray(const Grid& g, const float* o, const float* d, float near, float far, float dt, float off,
                  int64_t k, int64_t max_samples, Emit emit) {
  int64_t taken = 0;
  const Space& sp = g.space;
  // The cells of the box, as a box grid: the box itself, or the middle half of the contracted cube.
  float glo[3], gsize[3];
  for (int a = 0; a < 3; ++a) {
    glo[a] = sp.contract ? sp.lo[a] - 0.5f * sp.size[a] : sp.lo[a];
    gsize[a] = sp.contract ? 2.0f * sp.size[a] : sp.size[a];
  }
  while (taken < max_samples) {
    const float t = near + tau_at(static_cast<float>(k) + off, dt, g.grow_after);
    if (t >= far) return k;
    float p[3], u[3];
    for (int a = 0; a < 3; ++a) p[a] = o[a] + d[a] * t;
    sp.unit(p, u);
    int64_t cell[3];
    bool inside = true, in_box = true;
    for (int a = 0; a < 3; ++a) {
      if (u[a] < 0.0f || u[a] > 1.0f) inside = false;
      if (u[a] < 0.25f || u[a] >= 0.75f) in_box = false;  // u = 0.75 is the shell's first cell
      cell[a] = std::min<int64_t>(std::max<int64_t>(static_cast<int64_t>(u[a] * g.res), 0), g.res - 1);
    }
    if (inside && g.occ[(cell[0] * g.res + cell[1]) * g.res + cell[2]]) {
      ++taken;
      ++k;
      if (!emit(k - 1, t)) return k;
      continue;
    }
    if (sp.contract && !in_box) {
      ++k;
      continue;
    }
    float t_exit = far;
    for (int a = 0; a < 3; ++a) {
      if (std::fabs(d[a]) < 1e-12f) continue;
      const float face = glo[a] + gsize[a] * static_cast<float>(cell[a] + (d[a] > 0 ? 1 : 0)) / g.res;
      t_exit = std::min(t_exit, (face - o[a]) / d[a]);
    }
    const int64_t next = static_cast<int64_t>(std::ceil(s_at(t_exit - near, dt, g.grow_after) - off));
    k = std::max(k + 1, next);
  }
  return k;
}

}  // namespace ixr
