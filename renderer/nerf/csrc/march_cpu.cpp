// Ray marching through the occupancy grid for the CPU, OpenMP.
//
// Samples sit on fixed steps along each ray, t_k = near + tau(k + offset) (space.py's
// step rule), so a ray's samples do not move when it is marched in rounds. An empty
// cell is not stepped through: the ray jumps to the first step past the cell's exit.
// Two passes over the rays (count, then fill) give packed output sorted by ray.
#include <torch/extension.h>

#include <vector>

#include "kernels.h"

using ixr::Grid;
using ixr::march_ray;

// -> (ray_idx [m] int64, k [m] int64: each sample's step, k_next [n] int64)
std::vector<torch::Tensor> march(torch::Tensor rays_o, torch::Tensor rays_d, torch::Tensor near,
                                 torch::Tensor far, torch::Tensor occupied, torch::Tensor aabb, bool contract,
                                 double dt, double grow_after, torch::Tensor offset, torch::Tensor k_start,
                                 int64_t max_samples) {
  TORCH_CHECK(rays_o.is_contiguous() && rays_d.is_contiguous() && rays_o.dtype() == torch::kFloat32,
              "rays must be contiguous float32 [n, 3]");
  TORCH_CHECK(occupied.dtype() == torch::kBool && occupied.is_contiguous(), "occupied must be contiguous bool");
  const int64_t n = rays_o.size(0);
  const int64_t res = static_cast<int64_t>(std::llround(std::cbrt(static_cast<double>(occupied.numel()))));
  TORCH_CHECK(res * res * res == occupied.numel(), "occupied must hold res^3 cells");
  auto box = aabb.to(torch::kFloat32).contiguous();
  const float* b = box.data_ptr<float>();
  TORCH_CHECK(!contract || res % 4 == 0, "a contracted grid needs a multiple of 4 cells per side");
  Grid g{occupied.data_ptr<bool>(), res,
         {{b[0], b[1], b[2]}, {b[3] - b[0], b[4] - b[1], b[5] - b[2]}, contract}, static_cast<float>(grow_after)};
  const float* o = rays_o.data_ptr<float>();
  const float* d = rays_d.data_ptr<float>();
  auto nearc = near.contiguous(), farc = far.contiguous(), offc = offset.contiguous();
  auto k0 = k_start.contiguous();
  const float* np_ = nearc.data_ptr<float>();
  const float* fp = farc.data_ptr<float>();
  const float* op = offc.data_ptr<float>();
  const int64_t* kp = k0.data_ptr<int64_t>();
  const float step = static_cast<float>(dt);

  auto counts = torch::zeros({n}, torch::kInt64);
  auto k_next = torch::empty({n}, torch::kInt64);
  int64_t* cp = counts.data_ptr<int64_t>();
  int64_t* kn = k_next.data_ptr<int64_t>();
#pragma omp parallel for schedule(dynamic, 256)
  for (int64_t i = 0; i < n; ++i) {
    int64_t c = 0;
    kn[i] = march_ray(g, o + 3 * i, d + 3 * i, np_[i], fp[i], step, op[i], kp[i], max_samples,
                      [&](int64_t, float) { ++c; return true; });
    cp[i] = c;
  }
  auto starts = torch::cumsum(counts, 0) - counts;
  const int64_t m = n ? (starts[n - 1].item<int64_t>() + cp[n - 1]) : 0;
  auto ray_idx = torch::empty({m}, torch::kInt64);
  auto steps = torch::empty({m}, torch::kInt64);
  int64_t* rp = ray_idx.data_ptr<int64_t>();
  int64_t* tp = steps.data_ptr<int64_t>();
  const int64_t* sp = starts.data_ptr<int64_t>();
#pragma omp parallel for schedule(dynamic, 256)
  for (int64_t i = 0; i < n; ++i) {
    int64_t j = sp[i];
    march_ray(g, o + 3 * i, d + 3 * i, np_[i], fp[i], step, op[i], kp[i], max_samples, [&](int64_t k, float) {
      rp[j] = i;
      tp[j] = k;
      ++j;
      return true;
    });
  }
  return {ray_idx, steps, k_next};
}
