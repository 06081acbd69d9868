# The renderer: NeRF + glTF rendering (torch, moderngl on EGL), and the stage Jobs' commands (fetch,
# reconstruct with pycolmap, train, asset sync). CUDA comes with torch's own wheels; on a GPU node the NVIDIA
# container runtime adds the driver. Non-root; writes only to $HOME=/tmp and the scene volume.
#   buildah bud -f images/renderer/Dockerfile --build-arg BASE=... -t instantxr/renderer:dev .
ARG BASE=docker.io/library/debian:bookworm-slim
FROM ${BASE}
RUN apt-get update && apt-get install -y --no-install-recommends python3 python3-venv python3-dev g++ \
      libegl1 libgl1-mesa-dri libegl-mesa0 libgl1 ca-certificates \
    && rm -rf /var/lib/apt/lists/*
RUN python3 -m venv /opt/instantxr
COPY images/renderer/requirements.txt /tmp/requirements.txt
RUN /opt/instantxr/bin/pip install -q --no-cache-dir -r /tmp/requirements.txt
COPY pyproject.toml /src/
COPY renderer /src/renderer
COPY encoder /src/encoder
RUN /opt/instantxr/bin/pip install -q --no-deps /src && rm -rf /src
# The fused CPU kernels, compiled once here for a baseline the nodes share (AVX2), not in every pod; pods load
# the module as it is (the root filesystem is read-only for them). torch.compile's cache is warmed here too and
# copied into a pod's own cache (/tmp) before its first compile (INSTANTXR_COMPILE_CACHE_SEED).
ENV PATH=/opt/instantxr/bin:$PATH TORCH_EXTENSIONS_DIR=/opt/instantxr/torch-extensions INSTANTXR_MARCH=x86-64-v3 \
    PYTHONDONTWRITEBYTECODE=1
# chmod only what the build wrote: a chmod of the whole venv would copy every file into a new layer (the image
# was 14 GB with it, twice its content).
RUN TORCHINDUCTOR_CACHE_DIR=/opt/instantxr/compile-cache python -m instantxr.renderer.nerf.build \
    && chmod -R a+rX /opt/instantxr/torch-extensions /opt/instantxr/compile-cache
ENV HOME=/tmp TORCHINDUCTOR_CACHE_DIR=/tmp/inductor INSTANTXR_COMPILE_CACHE_SEED=/opt/instantxr/compile-cache \
    INSTANTXR_KERNELS=/opt/instantxr/torch-extensions/instantxr_cpu/instantxr_cpu.so
USER 1000:1000
EXPOSE 8081
ENTRYPOINT ["instantxr"]
CMD ["--help"]
