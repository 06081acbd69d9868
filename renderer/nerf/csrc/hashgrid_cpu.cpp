// Fused multiresolution hash encoding for the CPU (forward and backward), OpenMP.
//
// The same maths as HashGrid.forward in field.py (the reference it is tested
// against): per level, the 8 corners of the point's cell are indexed densely when
// the level's grid fits its table and by instant-ngp's spatial hash otherwise,
// and their features are blended trilinearly. Fusing it removes the [n, L, 8, 3]
// int64 temporaries that dominate the unfused version.
#include <torch/extension.h>

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace {

constexpr uint64_t P1 = 2654435761ull, P2 = 805459861ull;

struct Corner {
  int64_t index;
  float weight;
};

// The 8 weighted corners of x's cell at one level.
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

void check(const torch::Tensor& x, const torch::Tensor& table, const torch::Tensor& res,
           const torch::Tensor& dense) {
  TORCH_CHECK(x.device().is_cpu() && x.dtype() == torch::kFloat32 && x.is_contiguous() && x.dim() == 2 &&
                  x.size(1) == 3,
              "x must be a contiguous float32 CPU tensor [n, 3]");
  TORCH_CHECK(table.dtype() == torch::kFloat32 && table.is_contiguous() && table.dim() == 2,
              "table must be contiguous float32 [L*T, F]");
  TORCH_CHECK(res.dtype() == torch::kInt64 && dense.dtype() == torch::kBool && res.numel() == dense.numel(),
              "res (int64) and dense (bool) must have one entry per level");
}

}  // namespace

torch::Tensor hash_encode_forward(torch::Tensor x, torch::Tensor table, torch::Tensor res, torch::Tensor dense,
                                  int64_t table_size) {
  check(x, table, res, dense);
  const int64_t n = x.size(0), L = res.numel(), F = table.size(1);
  auto out = torch::empty({n, L * F}, x.options());
  const float* xp = x.data_ptr<float>();
  const float* tp = table.data_ptr<float>();
  const int64_t* rp = res.data_ptr<int64_t>();
  const bool* dp = dense.data_ptr<bool>();
  float* op = out.data_ptr<float>();
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < n; ++i) {
    Corner cs[8];
    for (int64_t l = 0; l < L; ++l) {
      corners(xp + 3 * i, rp[l], dp[l], table_size, l * table_size, cs);
      for (int64_t f = 0; f < F; ++f) {
        float acc = 0.0f;
        for (int c = 0; c < 8; ++c) acc += cs[c].weight * tp[cs[c].index * F + f];
        op[(i * L + l) * F + f] = acc;
      }
    }
  }
  return out;
}

// d(loss)/d(table). Threads own whole levels, whose table regions are disjoint: no atomics.
torch::Tensor hash_encode_backward(torch::Tensor grad_out, torch::Tensor x, torch::Tensor table,
                                   torch::Tensor res, torch::Tensor dense, int64_t table_size) {
  check(x, table, res, dense);
  grad_out = grad_out.contiguous().to(torch::kFloat32);
  const int64_t n = x.size(0), L = res.numel(), F = table.size(1);
  auto grad = torch::zeros_like(table);
  const float* xp = x.data_ptr<float>();
  const float* gp = grad_out.data_ptr<float>();
  const int64_t* rp = res.data_ptr<int64_t>();
  const bool* dp = dense.data_ptr<bool>();
  float* gt = grad.data_ptr<float>();
#pragma omp parallel for schedule(dynamic, 1)
  for (int64_t l = 0; l < L; ++l) {
    Corner cs[8];
    for (int64_t i = 0; i < n; ++i) {
      corners(xp + 3 * i, rp[l], dp[l], table_size, l * table_size, cs);
      for (int64_t f = 0; f < F; ++f) {
        const float g = gp[(i * L + l) * F + f];
        for (int c = 0; c < 8; ++c) gt[cs[c].index * F + f] += cs[c].weight * g;
      }
    }
  }
  return grad;
}

