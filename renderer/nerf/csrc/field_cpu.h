// The radiance field evaluated at one point, for the fused CPU kernels (render_cpu.cpp, proposal_cpu.cpp):
// hash encoding, density MLP, spherical harmonics, colour MLP. It mirrors RadianceField.forward.
#pragma once

#include <torch/extension.h>

#include <vector>

#include "kernels.h"

namespace ixr {

constexpr int kMaxWidth = 128;

// out = W^T in + b, optionally ReLU; wt is [n_in, n_out] (the transpose of torch's layout).
inline void dense(const float* __restrict wt, const float* __restrict b, const float* __restrict in, int n_in,
                  int n_out, float* __restrict out, bool relu) {
  for (int o = 0; o < n_out; ++o) out[o] = b[o];
  for (int i = 0; i < n_in; ++i) {
    const float v = in[i];
    const float* row = wt + static_cast<int64_t>(i) * n_out;
    for (int o = 0; o < n_out; ++o) out[o] += v * row[o];
  }
  if (relu)
    for (int o = 0; o < n_out; ++o) out[o] = std::max(out[o], 0.0f);
}

inline void sh16(const float* d, float* out) {
  const float x = d[0], y = d[1], z = d[2], xx = x * x, yy = y * y, zz = z * z;
  out[0] = 0.28209479177387814f;
  out[1] = -0.48860251190291987f * y;
  out[2] = 0.48860251190291987f * z;
  out[3] = -0.48860251190291987f * x;
  out[4] = 1.0925484305920792f * x * y;
  out[5] = -1.0925484305920792f * y * z;
  out[6] = 0.94617469575755997f * zz - 0.31539156525251999f;
  out[7] = -1.0925484305920792f * x * z;
  out[8] = 0.54627421529603959f * (xx - yy);
  out[9] = 0.59004358992664352f * y * (-3.0f * xx + yy);
  out[10] = 2.8906114426405538f * x * y * z;
  out[11] = 0.45704579946446572f * y * (1.0f - 5.0f * zz);
  out[12] = 0.3731763325901154f * z * (5.0f * zz - 3.0f);
  out[13] = 0.45704579946446572f * x * (1.0f - 5.0f * zz);
  out[14] = 1.4453057213202769f * z * (xx - yy);
  out[15] = 0.59004358992664352f * x * (-xx + 3.0f * yy);
}

struct HashTable {
  const float* table;
  const int64_t* res;
  const bool* dense;
  int64_t levels, features, table_size;
};

// The hash encoding of u in [0, 1]^3: levels * features values (HashGrid.forward).
inline void encode(const HashTable& g, const float* u, float* enc) {
  Corner cs[8];
  for (int64_t l = 0; l < g.levels; ++l) {
    corners(u, g.res[l], g.dense[l], g.table_size, l * g.table_size, cs);
    for (int64_t k = 0; k < g.features; ++k) {
      float acc = 0.0f;
      for (int c = 0; c < 8; ++c) acc += cs[c].weight * g.table[cs[c].index * g.features + k];
      enc[l * g.features + k] = acc;
    }
  }
}

struct Layer {
  const float* wt;
  const float* b;
  int n_in, n_out;
};

struct Field {
  HashTable grid;
  Space space;
  Layer d0, d1, c0, c1, c2;  // density: d0 ReLU d1; colour: c0 ReLU c1 ReLU c2
};

// sigma and rgb at world point p seen along unit direction d.
inline void eval_field(const Field& f, const float* p, const float* d, float& sigma, float* rgb) {
  float u[3];
  f.space.unit(p, u);
  bool inside = true;  // a contracted field has density everywhere, a bounded one in its box
  for (int a = 0; a < 3; ++a) inside &= f.space.contract || (u[a] >= 0.0f && u[a] <= 1.0f);
  float enc[kMaxWidth], h[kMaxWidth], geo[kMaxWidth], h2[kMaxWidth];
  encode(f.grid, u, enc);
  dense(f.d0.wt, f.d0.b, enc, f.d0.n_in, f.d0.n_out, h, true);
  dense(f.d1.wt, f.d1.b, h, f.d1.n_in, f.d1.n_out, geo, false);
  sigma = inside ? std::exp(std::min(geo[0] - 1.0f, 15.0f)) : 0.0f;
  const int n_geo = f.d1.n_out - 1;
  for (int i = 0; i < n_geo; ++i) h2[i] = geo[i + 1];
  sh16(d, h2 + n_geo);
  dense(f.c0.wt, f.c0.b, h2, f.c0.n_in, f.c0.n_out, h, true);
  dense(f.c1.wt, f.c1.b, h, f.c1.n_in, f.c1.n_out, h2, true);
  float logits[3];
  dense(f.c2.wt, f.c2.b, h2, f.c2.n_in, 3, logits, false);
  for (int c = 0; c < 3; ++c) rgb[c] = 1.0f / (1.0f + std::exp(-logits[c]));
}

inline Layer layer(const torch::Tensor& wt, const torch::Tensor& b) {
  TORCH_CHECK(wt.is_contiguous() && wt.dtype() == torch::kFloat32 && wt.dim() == 2, "weights: contiguous f32");
  TORCH_CHECK(wt.size(0) <= kMaxWidth && wt.size(1) <= kMaxWidth, "MLP wider than ", kMaxWidth);
  return {wt.data_ptr<float>(), b.data_ptr<float>(), static_cast<int>(wt.size(0)), static_cast<int>(wt.size(1))};
}

inline HashTable hash_table(const torch::Tensor& table, const torch::Tensor& res, const torch::Tensor& dense_levels,
                            int64_t table_size) {
  TORCH_CHECK(table.is_contiguous() && table.dtype() == torch::kFloat32, "table must be contiguous float32");
  TORCH_CHECK(res.numel() * table.size(1) <= kMaxWidth, "hash encoding wider than ", kMaxWidth);
  return {table.data_ptr<float>(), res.data_ptr<int64_t>(), dense_levels.data_ptr<bool>(), res.numel(),
          table.size(1), table_size};
}

// The field's tensors (table, levels, 10 MLP tensors: weight^T and bias of 5 layers) as a Field.
inline Field make_field(const torch::Tensor& table, const torch::Tensor& res, const torch::Tensor& dense_levels,
                        int64_t table_size, const std::vector<torch::Tensor>& mlp, const Space& space) {
  TORCH_CHECK(mlp.size() == 10, "mlp: weight^T and bias of 5 layers");
  Field f{hash_table(table, res, dense_levels, table_size), space,
          layer(mlp[0], mlp[1]), layer(mlp[2], mlp[3]), layer(mlp[4], mlp[5]), layer(mlp[6], mlp[7]),
          layer(mlp[8], mlp[9])};
  TORCH_CHECK(f.grid.levels * f.grid.features == f.d0.n_in && f.c0.n_in == f.d1.n_out - 1 + 16 && f.c2.n_out == 3,
              "MLP shapes do not match the field");
  return f;
}

// The box of aabb [2, 3] (contract: all space squeezed around it).
inline Space make_space(const torch::Tensor& aabb, bool contract) {
  auto box = aabb.to(torch::kFloat32).contiguous();
  const float* b = box.data_ptr<float>();
  return Space{{b[0], b[1], b[2]}, {b[3] - b[0], b[4] - b[1], b[5] - b[2]}, contract};
}

}  // namespace ixr
