// Fused inference for the CPU: each ray is marched through the occupancy grid, the
// field (hash encoding, density MLP, spherical harmonics, colour MLP) is evaluated
// sample by sample, and the ray is composited front to back until it is opaque.
// No intermediate tensors: the MLP weights stay in cache and every ray stops at its
// own surface. It mirrors RadianceField.forward and render_infer, tested against them.
#include <torch/extension.h>

#include <vector>

#include "kernels.h"

namespace {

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

struct Layer {
  const float* wt;
  const float* b;
  int n_in, n_out;
};

struct Field {
  const float* table;
  const int64_t* res;
  const bool* dense;
  int64_t levels, features, table_size;
  ixr::Space space;
  Layer d0, d1, c0, c1, c2;  // density: d0 ReLU d1; colour: c0 ReLU c1 ReLU c2
};

// sigma and rgb at world point p seen along unit direction d.
inline void eval_field(const Field& f, const float* p, const float* d, float& sigma, float* rgb) {
  float u[3];
  f.space.unit(p, u);
  bool inside = true;  // a contracted field has density everywhere, a bounded one in its box
  for (int a = 0; a < 3; ++a) inside &= f.space.contract || (u[a] >= 0.0f && u[a] <= 1.0f);
  float enc[kMaxWidth], h[kMaxWidth], geo[kMaxWidth], h2[kMaxWidth];
  ixr::Corner cs[8];
  for (int64_t l = 0; l < f.levels; ++l) {
    ixr::corners(u, f.res[l], f.dense[l], f.table_size, l * f.table_size, cs);
    for (int64_t k = 0; k < f.features; ++k) {
      float acc = 0.0f;
      for (int c = 0; c < 8; ++c) acc += cs[c].weight * f.table[cs[c].index * f.features + k];
      enc[l * f.features + k] = acc;
    }
  }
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

Layer layer(const torch::Tensor& wt, const torch::Tensor& b) {
  TORCH_CHECK(wt.is_contiguous() && wt.dtype() == torch::kFloat32 && wt.dim() == 2, "weights: contiguous f32");
  TORCH_CHECK(wt.size(0) <= kMaxWidth && wt.size(1) <= kMaxWidth, "MLP wider than ", kMaxWidth);
  return {wt.data_ptr<float>(), b.data_ptr<float>(), static_cast<int>(wt.size(0)), static_cast<int>(wt.size(1))};
}

}  // namespace

// -> (rgb [n, 3] over bg, opacity [n], depth [n] along the ray given a hit, samples [n])
std::vector<torch::Tensor> render_rays(torch::Tensor rays_o, torch::Tensor rays_d, torch::Tensor near,
                                       torch::Tensor far, torch::Tensor occupied, torch::Tensor aabb,
                                       bool contract, double dt, double grow_after, torch::Tensor table, torch::Tensor res, torch::Tensor dense_levels,
                                       int64_t table_size, std::vector<torch::Tensor> mlp, torch::Tensor bg,
                                       double min_transmittance) {
  TORCH_CHECK(mlp.size() == 10, "mlp: weight^T and bias of 5 layers");
  TORCH_CHECK(rays_o.is_contiguous() && rays_d.is_contiguous() && rays_o.dtype() == torch::kFloat32,
              "rays must be contiguous float32 [n, 3]");
  TORCH_CHECK(table.is_contiguous() && table.dtype() == torch::kFloat32, "table must be contiguous float32");
  const int64_t n = rays_o.size(0);
  const int64_t gres = static_cast<int64_t>(std::llround(std::cbrt(static_cast<double>(occupied.numel()))));
  auto box = aabb.to(torch::kFloat32).contiguous();
  const float* b = box.data_ptr<float>();
  const ixr::Space space{{b[0], b[1], b[2]}, {b[3] - b[0], b[4] - b[1], b[5] - b[2]}, contract};
  auto occ = occupied.contiguous();
  TORCH_CHECK(!contract || gres % 4 == 0, "a contracted grid needs a multiple of 4 cells per side");
  ixr::Grid g{occ.data_ptr<bool>(), gres, space, static_cast<float>(grow_after)};
  Field f{table.data_ptr<float>(), res.data_ptr<int64_t>(), dense_levels.data_ptr<bool>(), res.numel(),
          table.size(1), table_size, space,
          layer(mlp[0], mlp[1]), layer(mlp[2], mlp[3]), layer(mlp[4], mlp[5]), layer(mlp[6], mlp[7]),
          layer(mlp[8], mlp[9])};
  TORCH_CHECK(f.levels * f.features == f.d0.n_in && f.c0.n_in == f.d1.n_out - 1 + 16 && f.c2.n_out == 3,
              "MLP shapes do not match the field");
  auto bgc = bg.to(torch::kFloat32).contiguous();
  const float* bgp = bgc.data_ptr<float>();
  auto rgb = torch::empty({n, 3}, torch::kFloat32);
  auto opacity = torch::empty({n}, torch::kFloat32);
  auto depth = torch::empty({n}, torch::kFloat32);
  auto samples = torch::empty({n}, torch::kInt64);
  const float* o = rays_o.data_ptr<float>();
  const float* d = rays_d.data_ptr<float>();
  auto nearc = near.contiguous(), farc = far.contiguous();
  const float* np_ = nearc.data_ptr<float>();
  const float* fp = farc.data_ptr<float>();
  float* rp = rgb.data_ptr<float>();
  float* op = opacity.data_ptr<float>();
  float* dp = depth.data_ptr<float>();
  int64_t* sp = samples.data_ptr<int64_t>();
  const float step = static_cast<float>(dt), t_min = static_cast<float>(min_transmittance);
  const float grow = static_cast<float>(grow_after);
#pragma omp parallel for schedule(dynamic, 64)
  for (int64_t i = 0; i < n; ++i) {
    const float* oi = o + 3 * i;
    const float* di = d + 3 * i;
    const float ni = np_[i], fi = std::max(fp[i], ni);
    float trans = 1.0f, col[3] = {0, 0, 0}, t_sum = 0.0f;
    int64_t count = 0;
    ixr::march_ray(g, oi, di, ni, fi, step, 0.5f, 0, INT64_MAX, [&](int64_t k, float t) {
      // Sample k + 1/2 stands for the interval between steps k and k + 1.
      const float kf = static_cast<float>(k);
      const float t0 = std::max(ni + ixr::tau_at(kf, step, grow), ni);
      const float t1 = std::min(ni + ixr::tau_at(kf + 1.0f, step, grow), fi);
      float p[3] = {oi[0] + di[0] * t, oi[1] + di[1] * t, oi[2] + di[2] * t};
      float sigma, c[3];
      eval_field(f, p, di, sigma, c);
      ++count;
      const float tau = std::min(std::max(sigma * (t1 - t0), 0.0f), 30.0f);
      const float w = trans * (1.0f - std::exp(-tau));
      for (int k = 0; k < 3; ++k) col[k] += w * c[k];
      t_sum += w * t;
      trans *= std::exp(-tau);
      return trans > t_min;  // early ray termination
    });
    const float a = 1.0f - trans;
    for (int k = 0; k < 3; ++k) rp[3 * i + k] = col[k] + trans * bgp[k];
    op[i] = a;
    dp[i] = std::min(std::max(t_sum / std::max(a, 1e-6f), ni), fi);
    sp[i] = count;
  }
  return {rgb, opacity, depth, samples};
}
