// Frame-to-frame reuse's free-space test for the CPU, OpenMP: renderer/reuse.py's seen_empty, one pass over
// each ray's samples that stops at the first that fails (the torch version computes every sample of every ray).
// The arithmetic mirrors the torch version's, precision for precision, so the two agree.
#include <torch/extension.h>

#include <algorithm>
#include <cmath>

// a [3]: the new eye in the old camera; b [n, 3]: the rays' directions there; z [n] float64: each ray's end
// (inf: none); about [4, oh, ow]: the nearest old depth about each cell (reuse._nearest_about).
// cam: fl_x, fl_y, cx', cy' (the old tile's pixel centres at integers). -> [n] bool
torch::Tensor seen_empty(torch::Tensor a, torch::Tensor b, torch::Tensor z, torch::Tensor about,
                         std::vector<double> cam, int64_t m, double min_depth, double tolerance) {
  TORCH_CHECK(a.dtype() == torch::kFloat32 && b.dtype() == torch::kFloat32 && about.dtype() == torch::kFloat32,
              "a, b and about must be float32");
  TORCH_CHECK(z.dtype() == torch::kFloat64 && cam.size() == 4 && m >= 2, "z float64, 4 camera values, m >= 2");
  TORCH_CHECK(about.dim() == 3 && about.size(0) == 4, "about must be [4, oh, ow]");
  auto ac = a.contiguous(), bc = b.contiguous(), zc = z.contiguous(), nc = about.contiguous();
  const int64_t n = bc.size(0), oh = nc.size(1), ow = nc.size(2);
  const float* ap = ac.data_ptr<float>();
  const float* bp = bc.data_ptr<float>();
  const double* zp = zc.data_ptr<double>();
  const float* near = nc.data_ptr<float>();
  const float fx = static_cast<float>(cam[0]), fy = static_cast<float>(cam[1]);
  const float cx = static_cast<float>(cam[2]), cy = static_cast<float>(cam[3]);
  auto out = torch::zeros({n}, torch::kBool);
  bool* op = out.data_ptr<bool>();
#pragma omp parallel for schedule(dynamic, 256)
  for (int64_t i = 0; i < n; ++i) {
    const double zi = zp[i];
    const double inv_near = 1.0 / min_depth, inv_end = 1.0 / zi;  // 1 / inf = 0: to infinity
    float prev_near = 0.0f, prev_z = 0.0f;
    bool ok = true;
    for (int64_t k = 0; k < m && ok; ++k) {
      const double s = static_cast<double>(k) / static_cast<double>(m - 1);
      const double t = 1.0 / std::max(inv_near + s * (inv_end - inv_near), 1e-8);
      const float tf = static_cast<float>(t);
      const float c0 = ap[0] + bp[3 * i] * tf, c1 = ap[1] + bp[3 * i + 1] * tf, c2 = ap[2] + bp[3 * i + 2] * tf;
      const float depth = -c2, zs = depth > 1e-9f ? depth : 1e-9f;
      float u = fx * c0 / zs + cx, v = -fy * c1 / zs + cy;
      if (!(u >= -0.5f && u <= ow - 0.5f && v >= -0.5f && v <= oh - 0.5f && depth > 0)) {
        ok = false;
        break;
      }
      u = std::min(std::max(u, 0.0f), static_cast<float>(ow - 1));
      v = std::min(std::max(v, 0.0f), static_cast<float>(oh - 1));
      const float u0 = std::min(std::floor(u + 1e-6f), static_cast<float>(ow - 1));
      const float v0 = std::min(std::floor(v + 1e-6f), static_cast<float>(oh - 1));
      const int64_t which = (u - u0 > 1e-6f ? 1 : 0) + (v - v0 > 1e-6f ? 2 : 0);
      const float nearest = near[(which * oh + static_cast<int64_t>(v0)) * ow + static_cast<int64_t>(u0)];
      if (k > 0) {  // the stretch from the last sample: in front of every old surface about either end
        const double slack = t >= zi * (1.0 - tolerance) ? tolerance : 0.0;
        const double front = static_cast<double>(std::max(prev_z, depth)) * (1.0 - slack);
        ok = static_cast<double>(std::min(prev_near, nearest)) >= front;
      }
      prev_near = nearest;
      prev_z = depth;
    }
    op[i] = ok;
  }
  return out;
}
