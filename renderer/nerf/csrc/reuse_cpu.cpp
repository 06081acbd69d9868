// Frame-to-frame reuse's reprojection for the CPU, OpenMP: renderer/reuse.py's warp (its torch version is the
// reference and the fallback) in two passes over the new pixels instead of some hundred tensor operations.
// The arithmetic mirrors the torch version's, precision for precision, so the two agree.
#include <torch/extension.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

namespace {

constexpr double ON_SAMPLE = 0.9;  // reuse.ON_SAMPLE

struct Camera {  // the old tile's projection: pixel centres at integers
  double fx, fy, cx, cy;
  int64_t h, w;
};

struct Point {
  double u, v, z;
};

inline Point project(const double* w2c, const Camera& k, const double* x) {
  double c[3];
  for (int r = 0; r < 3; ++r) c[r] = w2c[4 * r] * x[0] + w2c[4 * r + 1] * x[1] + w2c[4 * r + 2] * x[2] + w2c[4 * r + 3];
  const double z = -c[2], zs = z > 1e-9 ? z : 1e-9;
  return {k.fx * c[0] / zs + k.cx, -k.fy * c[1] / zs + k.cy, z};
}

// reuse.seen_empty for one ray: a + b t in the old camera (single precision), m samples uniform in disparity
// from min_depth to z (inf: to infinity), each inside the old tile and each stretch in front of the old surfaces
// about its ends; stops at the first that fails.
inline bool seen_empty(const float* a, const float* b, double z, const float* about, const Camera& k, int64_t m,
                       double min_depth, double tolerance) {
  const float fx = static_cast<float>(k.fx), fy = static_cast<float>(k.fy);
  const float cx = static_cast<float>(k.cx), cy = static_cast<float>(k.cy);
  const double inv_near = 1.0 / min_depth, inv_end = 1.0 / z;
  float prev_near = 0.0f, prev_z = 0.0f;
  for (int64_t s = 0; s < m; ++s) {
    const double frac = static_cast<double>(s) / static_cast<double>(m - 1);
    const double t = 1.0 / std::max(inv_near + frac * (inv_end - inv_near), 1e-8);
    const float tf = static_cast<float>(t);
    const float c0 = a[0] + b[0] * tf, c1 = a[1] + b[1] * tf, c2 = a[2] + b[2] * tf;
    const float depth = -c2, zs = depth > 1e-9f ? depth : 1e-9f;
    float u = fx * c0 / zs + cx, v = -fy * c1 / zs + cy;
    if (!(u >= -0.5f && u <= k.w - 0.5f && v >= -0.5f && v <= k.h - 0.5f && depth > 0)) return false;
    u = std::min(std::max(u, 0.0f), static_cast<float>(k.w - 1));
    v = std::min(std::max(v, 0.0f), static_cast<float>(k.h - 1));
    const float u0 = std::min(std::floor(u + 1e-6f), static_cast<float>(k.w - 1));
    const float v0 = std::min(std::floor(v + 1e-6f), static_cast<float>(k.h - 1));
    const int64_t which = (u - u0 > 1e-6f ? 1 : 0) + (v - v0 > 1e-6f ? 2 : 0);
    const float nearest = about[(which * k.h + static_cast<int64_t>(v0)) * k.w + static_cast<int64_t>(u0)];
    if (s > 0) {
      const double slack = t >= z * (1.0 - tolerance) ? tolerance : 0.0;
      if (!(static_cast<double>(std::min(prev_near, nearest)) >= static_cast<double>(std::max(prev_z, depth)) *
                                                                     (1.0 - slack)))
        return false;
    }
    prev_near = nearest;
    prev_z = depth;
  }
  return true;
}

inline void catmull_rom(double t, float* w) {
  const double t2 = t * t, t3 = t2 * t;
  w[0] = static_cast<float>(-0.5 * t3 + t2 - 0.5 * t);
  w[1] = static_cast<float>(1.5 * t3 - 2.5 * t2 + 1);
  w[2] = static_cast<float>(-1.5 * t3 + 2 * t2 + 0.5 * t);
  w[3] = static_cast<float>(0.5 * t3 - 0.5 * t2);
}

}  // namespace

// o [3], d [n, 3], z_new [n] float64: the new rays and their splatted depth; w2c, c2w [4, 4] float64: the old
// pose; fwd [3]: the new camera's axis; cam: the old fx, fy, cx', cy'; depth [oh, ow], reusable, edge
// (reuse.discontinuous), rgb [oh, ow, 3] float, age int16, coarse (bool, or empty: none), about [4, oh, ow].
// -> rgb [n, 3], depth [n], ok [n], age [n] int64, coarse [n]: reuse._warp_rays's outputs (only ok rows meant).
std::vector<torch::Tensor> warp(torch::Tensor o, torch::Tensor d, torch::Tensor z_new, torch::Tensor w2c,
                                torch::Tensor c2w, torch::Tensor fwd, std::vector<double> cam, torch::Tensor depth,
                                torch::Tensor reusable, torch::Tensor edge, torch::Tensor rgb, torch::Tensor age,
                                torch::Tensor coarse, torch::Tensor about, double tolerance, double min_depth,
                                int64_t refresh, bool cubic) {
  TORCH_CHECK(o.dtype() == torch::kFloat64 && d.dtype() == torch::kFloat64 && z_new.dtype() == torch::kFloat64 &&
                  w2c.dtype() == torch::kFloat64 && c2w.dtype() == torch::kFloat64 && fwd.dtype() == torch::kFloat64,
              "poses and rays must be float64");
  TORCH_CHECK(depth.dtype() == torch::kFloat32 && rgb.dtype() == torch::kFloat32 && about.dtype() == torch::kFloat32 &&
                  reusable.dtype() == torch::kBool && edge.dtype() == torch::kBool && age.dtype() == torch::kInt16,
              "the old frame: float32 depth, rgb, about; bool reusable, edge; int16 age");
  TORCH_CHECK(depth.dim() == 2 && cam.size() == 4 && about.size(0) == 4, "depth [oh, ow], 4 camera values");
  const int64_t n = d.size(0), oh = depth.size(0), ow = depth.size(1), npx = oh * ow;
  TORCH_CHECK(rgb.numel() == 3 * npx && reusable.numel() == npx && edge.numel() == npx && age.numel() == npx &&
                  about.numel() == 4 * npx && (coarse.numel() == 0 || coarse.numel() == npx),
              "the old frame's planes must all be [oh, ow]");
  auto oc = o.contiguous(), dc = d.contiguous(), zc = z_new.contiguous(), wc = w2c.contiguous(), cc = c2w.contiguous();
  auto fc = fwd.contiguous(), dep = depth.contiguous(), reu = reusable.contiguous(), edg = edge.contiguous();
  auto col = rgb.contiguous(), ag = age.contiguous(), co = coarse.contiguous(), ab = about.contiguous();
  const double *op = oc.data_ptr<double>(), *dp = dc.data_ptr<double>(), *zp = zc.data_ptr<double>();
  const double *W = wc.data_ptr<double>(), *C = cc.data_ptr<double>(), *F = fc.data_ptr<double>();
  const float *odep = dep.data_ptr<float>(), *orgb = col.data_ptr<float>(), *nearest = ab.data_ptr<float>();
  const bool *oreu = reu.data_ptr<bool>(), *oedge = edg.data_ptr<bool>();
  const bool* ocoarse = co.numel() ? co.data_ptr<bool>() : nullptr;
  const int16_t* oage = ag.data_ptr<int16_t>();
  const Camera k{cam[0], cam[1], cam[2], cam[3], oh, ow};
  const double inf = std::numeric_limits<double>::infinity();

  auto out_rgb = torch::zeros({n, 3}, torch::kFloat32);
  auto out_depth = torch::full({n}, inf, torch::kFloat32);
  auto out_ok = torch::zeros({n}, torch::kBool);
  auto out_age = torch::zeros({n}, torch::kInt64);
  auto out_coarse = torch::zeros({n}, torch::kBool);
  auto span = torch::full({n}, -1.0, torch::kFloat64);  // a candidate's reach in the old image, pixels
  float* rp = out_rgb.data_ptr<float>();
  float* dpo = out_depth.data_ptr<float>();
  bool* okp = out_ok.data_ptr<bool>();
  int64_t* agep = out_age.data_ptr<int64_t>();
  bool* cop = out_coarse.data_ptr<bool>();
  double* sp = span.data_ptr<double>();
  std::vector<double> us(n), vs(n);

  // Pass 1: the depth test (the module's steps 1-2): candidates and how far each must be checked.
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < n; ++i) {
    const double* di = dp + 3 * i;
    const double zi = zp[i];
    const bool hit = std::isfinite(zi);
    const double t = hit ? zi : 1e8;  // a surface at its depth, or empty space as a point at infinity
    const double x[3] = {op[0] + di[0] * t, op[1] + di[1] * t, op[2] + di[2] * t};
    const Point p = project(W, k, x);
    us[i] = p.u;
    vs[i] = p.v;
    if (!(p.u >= 0 && p.u <= ow - 1 && p.v >= 0 && p.v <= oh - 1 && p.z > 0)) continue;
    const double u0f = std::floor(p.u), v0f = std::floor(p.v), fu = p.u - u0f, fv = p.v - v0f;
    const int64_t u0 = std::min<int64_t>(std::max<int64_t>(static_cast<int64_t>(u0f), 0), ow - 1);
    const int64_t v0 = std::min<int64_t>(std::max<int64_t>(static_cast<int64_t>(v0f), 0), oh - 1);
    const int64_t u1 = std::min<int64_t>(u0 + 1, ow - 1), v1 = std::min<int64_t>(v0 + 1, oh - 1);
    const int64_t idx[4] = {v0 * ow + u0, v0 * ow + u1, v1 * ow + u0, v1 * ow + u1};
    const double wts[4] = {(1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv};
    bool ok = true, all_finite = true, all_empty = true;
    double inv_sum = 0.0;
    for (int c = 0; c < 4; ++c) {
      const double cd = static_cast<double>(odep[idx[c]]);
      const bool finite = std::isfinite(cd), counts = wts[c] > 1e-6;
      inv_sum += (finite ? 1 / cd : 0.0) * wts[c];
      const bool own = std::abs(cd - p.z) <= tolerance * p.z && wts[c] >= ON_SAMPLE;
      const bool corner_ok = oreu[idx[c]] && (!oedge[idx[c]] || own || !hit);
      if (counts) {
        ok = ok && corner_ok;
        all_finite = all_finite && finite;
        all_empty = all_empty && !finite;
      }
    }
    const bool surface = all_finite && std::abs(1 / p.z - inv_sum) <= tolerance / p.z;
    if (!(ok && (hit ? surface : all_empty))) continue;
    const double near[3] = {op[0] + di[0] * min_depth, op[1] + di[1] * min_depth, op[2] + di[2] * min_depth};
    const Point a = project(W, k, near), b = project(W, k, x);
    const double s = std::hypot(a.u - b.u, a.v - b.v);
    sp[i] = std::isnan(s) ? 63.0 : std::min(s, 63.0);
  }
  double reach = -1.0;
  for (int64_t i = 0; i < n; ++i) reach = std::max(reach, sp[i]);
  if (reach < 0) return {out_rgb, out_depth, out_ok, out_age, out_coarse};
  const int64_t m = static_cast<int64_t>(std::ceil(reach)) + 2;  // one m for all, as the torch version has it
  const float a[3] = {static_cast<float>(W[0] * op[0] + W[1] * op[1] + W[2] * op[2] + W[3]),
                      static_cast<float>(W[4] * op[0] + W[5] * op[1] + W[6] * op[2] + W[7]),
                      static_cast<float>(W[8] * op[0] + W[9] * op[1] + W[10] * op[2] + W[11])};

  // Pass 2: the free-space test (step 3), the age limit, and the colour and depth of what is vouched for.
#pragma omp parallel for schedule(dynamic, 256)
  for (int64_t i = 0; i < n; ++i) {
    if (sp[i] < 0) continue;
    const double* di = dp + 3 * i;
    const float b[3] = {static_cast<float>(W[0] * di[0] + W[1] * di[1] + W[2] * di[2]),
                        static_cast<float>(W[4] * di[0] + W[5] * di[1] + W[6] * di[2]),
                        static_cast<float>(W[8] * di[0] + W[9] * di[1] + W[10] * di[2])};
    if (!seen_empty(a, b, zp[i], nearest, k, m, min_depth, tolerance)) continue;
    const double u = us[i], v = vs[i], u0f = std::floor(u), v0f = std::floor(v), fu = u - u0f, fv = v - v0f;
    const int64_t u0 = std::min<int64_t>(std::max<int64_t>(static_cast<int64_t>(u0f), 0), ow - 1);
    const int64_t v0 = std::min<int64_t>(std::max<int64_t>(static_cast<int64_t>(v0f), 0), oh - 1);
    const int64_t u1 = std::min<int64_t>(u0 + 1, ow - 1), v1 = std::min<int64_t>(v0 + 1, oh - 1);
    const int64_t idx[4] = {v0 * ow + u0, v0 * ow + u1, v1 * ow + u0, v1 * ow + u1};
    const double wts[4] = {(1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv};
    int64_t age_i = 0;
    bool coarse_i = false;
    double inv_sum = 0.0;
    for (int c = 0; c < 4; ++c) {
      age_i = std::max<int64_t>(age_i, oage[idx[c]]);
      coarse_i = coarse_i || (ocoarse && ocoarse[idx[c]] && wts[c] > 1e-6);
      const double cd = static_cast<double>(odep[idx[c]]);
      inv_sum += (std::isfinite(cd) ? 1 / cd : 0.0) * wts[c];
    }
    age_i += 1;
    if (age_i >= 2 * refresh) continue;
    okp[i] = true;
    agep[i] = age_i;
    cop[i] = coarse_i;
    float* out = rp + 3 * i;
    if (cubic) {  // reuse.resample: the clamped Catmull-Rom cubic
      float wu[4], wv[4];
      catmull_rom(fu, wu);
      catmull_rom(fv, wv);
      const int64_t cu = static_cast<int64_t>(u0f), cv = static_cast<int64_t>(v0f);
      for (int x = 0; x < 3; ++x) {
        float acc = 0.0f, lo = std::numeric_limits<float>::infinity(), hi = -lo;
        for (int r = 0; r < 4; ++r) {
          const int64_t row = std::min<int64_t>(std::max<int64_t>(cv + r - 1, 0), oh - 1);
          float line = 0.0f;
          for (int c = 0; c < 4; ++c) {
            const int64_t cl = std::min<int64_t>(std::max<int64_t>(cu + c - 1, 0), ow - 1);
            line += wu[c] * orgb[3 * (row * ow + cl) + x];
          }
          acc += wv[r] * line;
        }
        for (int c = 0; c < 4; ++c) {
          if (wts[c] > 1e-6) {
            lo = std::min(lo, orgb[3 * idx[c] + x]);
            hi = std::max(hi, orgb[3 * idx[c] + x]);
          }
        }
        out[x] = std::min(std::max(acc, lo), hi);
      }
    } else {
      for (int x = 0; x < 3; ++x) {
        float acc = 0.0f;
        for (int c = 0; c < 4; ++c) acc += orgb[3 * idx[c] + x] * static_cast<float>(wts[c]);
        out[x] = acc;
      }
    }
    if (!std::isfinite(zp[i])) continue;  // empty space keeps depth inf
    // The old surface between the corners carried over to the new pose (reuse._warp_rays).
    const double d_old = 1 / std::max(inv_sum, 1e-12);
    const double xc[3] = {(u - k.cx) / k.fx * d_old, -(v - k.cy) / k.fy * d_old, -d_old};
    double along = 0.0;
    for (int r = 0; r < 3; ++r) {
      const double xw = C[4 * r] * xc[0] + C[4 * r + 1] * xc[1] + C[4 * r + 2] * xc[2] + C[4 * r + 3];
      along += (xw - op[r]) * F[r];
    }
    dpo[i] = static_cast<float>(-along);
  }
  return {out_rgb, out_depth, out_ok, out_age, out_coarse};
}
