// The Python module of the fused CPU kernels.
#include <torch/extension.h>

#include <vector>

torch::Tensor hash_encode_forward(torch::Tensor x, torch::Tensor table, torch::Tensor res, torch::Tensor dense,
                                  int64_t table_size);
torch::Tensor hash_encode_backward(torch::Tensor grad_out, torch::Tensor x, torch::Tensor table,
                                   torch::Tensor res, torch::Tensor dense, int64_t table_size);
std::vector<torch::Tensor> march(torch::Tensor rays_o, torch::Tensor rays_d, torch::Tensor near,
                                 torch::Tensor far, torch::Tensor occupied, torch::Tensor aabb, bool contract,
                                 double dt, double grow_after, torch::Tensor offset, torch::Tensor k_start,
                                 int64_t max_samples);
std::vector<torch::Tensor> render_rays(torch::Tensor rays_o, torch::Tensor rays_d, torch::Tensor near,
                                       torch::Tensor far, torch::Tensor occupied, torch::Tensor aabb,
                                       bool contract, double dt, double grow_after, torch::Tensor table, torch::Tensor res, torch::Tensor dense_levels,
                                       int64_t table_size, std::vector<torch::Tensor> mlp, torch::Tensor bg,
                                       double min_transmittance);
std::vector<torch::Tensor> render_proposal(torch::Tensor rays_o, torch::Tensor rays_d, torch::Tensor near,
                                           torch::Tensor far, torch::Tensor aabb, bool contract, double dt,
                                           double grow_after, torch::Tensor p_table, torch::Tensor p_res,
                                           torch::Tensor p_dense, int64_t p_table_size,
                                           std::vector<torch::Tensor> p_mlp, int64_t coarse, int64_t fine,
                                           torch::Tensor table, torch::Tensor res, torch::Tensor dense_levels,
                                           int64_t table_size, std::vector<torch::Tensor> mlp,
                                           double min_transmittance);
std::vector<torch::Tensor> warp(torch::Tensor o, torch::Tensor d, torch::Tensor z_new, torch::Tensor w2c,
                                torch::Tensor c2w, torch::Tensor fwd, std::vector<double> cam, torch::Tensor depth,
                                torch::Tensor reusable, torch::Tensor edge, torch::Tensor rgb, torch::Tensor age,
                                torch::Tensor coarse, torch::Tensor about, double tolerance, double min_depth,
                                int64_t refresh, bool cubic);

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("hash_forward", &hash_encode_forward, "hash encoding forward (CPU)");
  m.def("hash_backward", &hash_encode_backward, "hash encoding backward (CPU)");
  m.def("march", &march, "occupancy-grid ray marching (CPU)");
  m.def("render_rays", &render_rays, "fused march + field + compositing, inference (CPU)");
  m.def("render_proposal", &render_proposal, "fused proposal sampling + field + compositing, inference (CPU)");
  m.def("warp", &warp, "frame-to-frame reuse's reprojection (CPU)");
}
