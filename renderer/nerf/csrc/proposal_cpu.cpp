// Fused inference for the CPU with a proposal sampler (proposal.py): per ray, the proposal's density at `coarse`
// equal bins of the step coordinate, its weights, `fine` intervals drawn from them by inverse transform
// sampling, and the field over those, composited front to back until the ray is opaque. It mirrors
// proposal.render_infer (the same intervals, no jitter), tested against it; unlike it, a ray stops once opaque.
#include <torch/extension.h>

#include <vector>

#include "field_cpu.h"

namespace {

constexpr int kMaxCoarse = 1024, kMaxFine = 256;

struct Proposal {
  ixr::HashTable grid;
  ixr::Layer l0, l1;  // l0 ReLU l1 -> log-density
  ixr::Space space;
};

inline float proposal_density(const Proposal& p, const float* x) {
  float u[3], enc[ixr::kMaxWidth], h[ixr::kMaxWidth], out;
  p.space.unit(x, u);
  bool inside = true;
  for (int a = 0; a < 3; ++a) inside &= p.space.contract || (u[a] >= 0.0f && u[a] <= 1.0f);
  ixr::encode(p.grid, u, enc);
  ixr::dense(p.l0.wt, p.l0.b, enc, p.l0.n_in, p.l0.n_out, h, true);
  ixr::dense(p.l1.wt, p.l1.b, h, p.l1.n_in, 1, &out, false);
  return inside ? std::exp(std::min(out - 1.0f, 15.0f)) : 0.0f;
}

// w = T * alpha over intervals with edges t[0..k] and densities sigma[0..k-1] (proposal.weights_of).
inline void weights_of(const float* sigma, const float* t, int k, float* w) {
  float trans = 1.0f;
  for (int j = 0; j < k; ++j) {
    const float tau = std::min(std::max(sigma[j] * (t[j + 1] - t[j]), 0.0f), 30.0f);
    w[j] = trans * (1.0f - std::exp(-tau));
    trans *= std::exp(-tau);
  }
}

// n + 1 edges in the step coordinate from piecewise-constant weights w[0..k-1] over bins s[0..k], evenly
// spaced in the CDF (proposal.sample_edges without jitter).
inline void sample_edges(const float* s, const float* w, int k, int n, float* out) {
  double total = 0.0;
  for (int j = 0; j < k; ++j) total += w[j];
  const float floor = 1e-4f * std::max(static_cast<float>(total), 1e-4f);
  float cdf[kMaxCoarse + 1];
  double acc = 0.0;  // torch's CPU cumsum accumulates in double
  cdf[0] = 0.0f;
  for (int j = 0; j < k; ++j) cdf[j + 1] = static_cast<float>(acc += w[j] + floor);
  const float last = cdf[k];
  for (int j = 0; j <= k; ++j) cdf[j] /= last;
  int i = 1;
  for (int e = 0; e <= n; ++e) {
    const float u = static_cast<float>(e) / static_cast<float>(n);
    while (i < k && cdf[i] <= u) ++i;  // the first edge above u (searchsorted right), at most k
    const float c0 = cdf[i - 1], c1 = cdf[i];
    out[e] = s[i - 1] + (u - c0) / std::max(c1 - c0, 1e-12f) * (s[i] - s[i - 1]);
  }
}

}  // namespace

// -> (rgb [n, 3] before the background, opacity [n], depth [n] along the ray given a hit, field samples [n])
std::vector<torch::Tensor> render_proposal(torch::Tensor rays_o, torch::Tensor rays_d, torch::Tensor near,
                                           torch::Tensor far, torch::Tensor aabb, bool contract, double dt,
                                           double grow_after, torch::Tensor p_table, torch::Tensor p_res,
                                           torch::Tensor p_dense, int64_t p_table_size,
                                           std::vector<torch::Tensor> p_mlp, int64_t coarse, int64_t fine,
                                           torch::Tensor table, torch::Tensor res, torch::Tensor dense_levels,
                                           int64_t table_size, std::vector<torch::Tensor> mlp,
                                           double min_transmittance) {
  TORCH_CHECK(rays_o.is_contiguous() && rays_d.is_contiguous() && rays_o.dtype() == torch::kFloat32,
              "rays must be contiguous float32 [n, 3]");
  TORCH_CHECK(p_mlp.size() == 4, "proposal mlp: weight^T and bias of 2 layers");
  TORCH_CHECK(coarse >= 1 && coarse <= kMaxCoarse && fine >= 1 && fine <= kMaxFine, "coarse in [1, ", kMaxCoarse,
              "], fine in [1, ", kMaxFine, "]");
  const ixr::Space space = ixr::make_space(aabb, contract);
  const ixr::Field f = ixr::make_field(table, res, dense_levels, table_size, mlp, space);
  const Proposal prop{ixr::hash_table(p_table, p_res, p_dense, p_table_size), ixr::layer(p_mlp[0], p_mlp[1]),
                      ixr::layer(p_mlp[2], p_mlp[3]), space};
  TORCH_CHECK(prop.grid.levels * prop.grid.features == prop.l0.n_in && prop.l1.n_in == prop.l0.n_out &&
                  prop.l1.n_out == 1, "proposal MLP shapes do not match its grid");
  const int64_t n = rays_o.size(0);
  auto rgb = torch::zeros({n, 3}, torch::kFloat32);
  auto opacity = torch::zeros({n}, torch::kFloat32);
  auto depth = torch::zeros({n}, torch::kFloat32);
  auto samples = torch::zeros({n}, torch::kInt64);
  auto nearc = near.contiguous(), farc = far.contiguous();
  const float *o = rays_o.data_ptr<float>(), *d = rays_d.data_ptr<float>();
  const float *np_ = nearc.data_ptr<float>(), *fp = farc.data_ptr<float>();
  float *rp = rgb.data_ptr<float>(), *op = opacity.data_ptr<float>(), *dp = depth.data_ptr<float>();
  int64_t* sp = samples.data_ptr<int64_t>();
  const int c = static_cast<int>(coarse), m = static_cast<int>(fine);
  const float t_min = static_cast<float>(min_transmittance);
#pragma omp parallel for schedule(dynamic, 64)
  for (int64_t i = 0; i < n; ++i) {
    const float *oi = o + 3 * i, *di = d + 3 * i, ni = np_[i];
    if (!(fp[i] > ni)) continue;  // misses the box: nothing sampled, the background shows
    float s_bins[kMaxCoarse + 1], t_bins[kMaxCoarse + 1], sigma[kMaxCoarse], w[kMaxCoarse];
    const double s_far = ixr::s_at(static_cast<double>(fp[i] - ni), dt, grow_after);
    for (int j = 0; j <= c; ++j) {
      const double s = s_far * (static_cast<double>(j) / c);
      s_bins[j] = static_cast<float>(s);
      t_bins[j] = ni + static_cast<float>(ixr::tau_at(s, dt, grow_after));
    }
    for (int j = 0; j < c; ++j) {
      const float t = 0.5f * (t_bins[j] + t_bins[j + 1]);
      const float p[3] = {oi[0] + di[0] * t, oi[1] + di[1] * t, oi[2] + di[2] * t};
      sigma[j] = proposal_density(prop, p);
    }
    weights_of(sigma, t_bins, c, w);
    float s_fine[kMaxFine + 1], t_edges[kMaxFine + 1];
    sample_edges(s_bins, w, c, m, s_fine);
    for (int e = 0; e <= m; ++e)
      t_edges[e] = ni + static_cast<float>(ixr::tau_at(static_cast<double>(s_fine[e]), dt, grow_after));
    float trans = 1.0f, col[3] = {0, 0, 0}, t_sum = 0.0f;
    int64_t count = 0;
    for (int e = 0; e < m && trans > t_min; ++e) {  // early ray termination
      const float t = 0.5f * (t_edges[e] + t_edges[e + 1]);
      const float p[3] = {oi[0] + di[0] * t, oi[1] + di[1] * t, oi[2] + di[2] * t};
      float s, rgb_s[3];
      ixr::eval_field(f, p, di, s, rgb_s);
      ++count;
      const float tau = std::min(std::max(s * (t_edges[e + 1] - t_edges[e]), 0.0f), 30.0f);
      const float wt = trans * (1.0f - std::exp(-tau));
      for (int k = 0; k < 3; ++k) col[k] += wt * rgb_s[k];
      t_sum += wt * t;
      trans *= std::exp(-tau);
    }
    const float a = 1.0f - trans;
    for (int k = 0; k < 3; ++k) rp[3 * i + k] = col[k];
    op[i] = a;
    dp[i] = t_sum / std::max(a, 1e-6f);
    sp[i] = count;
  }
  return {rgb, opacity, depth, samples};
}
