// Fused inference for the CPU: each ray is marched through the occupancy grid, the
// field (hash encoding, density MLP, spherical harmonics, colour MLP) is evaluated
// sample by sample, and the ray is composited front to back until it is opaque.
// No intermediate tensors: the MLP weights stay in cache and every ray stops at its
// own surface. It mirrors RadianceField.forward and render_infer, tested against them.
#include <torch/extension.h>

#include <vector>

#include "field_cpu.h"

// -> (rgb [n, 3] over bg, opacity [n], depth [n] along the ray given a hit, samples [n])
std::vector<torch::Tensor> render_rays(torch::Tensor rays_o, torch::Tensor rays_d, torch::Tensor near,
                                       torch::Tensor far, torch::Tensor occupied, torch::Tensor aabb,
                                       bool contract, double dt, double grow_after, torch::Tensor table, torch::Tensor res, torch::Tensor dense_levels,
                                       int64_t table_size, std::vector<torch::Tensor> mlp, torch::Tensor bg,
                                       double min_transmittance) {
  TORCH_CHECK(rays_o.is_contiguous() && rays_d.is_contiguous() && rays_o.dtype() == torch::kFloat32,
              "rays must be contiguous float32 [n, 3]");
  const int64_t n = rays_o.size(0);
  const int64_t gres = static_cast<int64_t>(std::llround(std::cbrt(static_cast<double>(occupied.numel()))));
  const ixr::Space space = ixr::make_space(aabb, contract);
  auto occ = occupied.contiguous();
  TORCH_CHECK(!contract || gres % 4 == 0, "a contracted grid needs a multiple of 4 cells per side");
  ixr::Grid g{occ.data_ptr<bool>(), gres, space, static_cast<float>(grow_after)};
  const ixr::Field f = ixr::make_field(table, res, dense_levels, table_size, mlp, space);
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
      ixr::eval_field(f, p, di, sigma, c);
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
