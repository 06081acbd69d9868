// Fused multiresolution hash encoding for the CPU (forward and backward), OpenMP.
//
// The same maths as HashGrid.forward in field.py (the reference it is tested
// against): per level, the 8 corners of the point's cell are indexed densely when
// the level's grid fits its table and by instant-ngp's spatial hash otherwise,
// and their features are blended trilinearly. Fusing it removes the [n, L, 8, 3]
// int64 temporaries that dominate the unfused version.
#include <torch/extension.h>

#include "kernels.h"

namespace {

using ixr::Corner;
using ixr::corners;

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
  // Level-major: one level's table (256 KB at 2^15 entries) stays in L2 while every
  // point reads it; point-major order thrashed all 16 tables (measured 1.5x slower).
#pragma omp parallel
  for (int64_t l = 0; l < L; ++l) {
#pragma omp for schedule(static) nowait
    for (int64_t i = 0; i < n; ++i) {
      Corner cs[8];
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

