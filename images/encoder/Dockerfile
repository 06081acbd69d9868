# The encoder: the session server (client and renderer WebSockets, scheduling, H.264) and the web client's
# static files. No torch. Non-root, read-only root filesystem friendly (writes only to $HOME=/tmp).
#   buildah bud -f images/encoder/Dockerfile --build-arg BASE=... -t instantxr/encoder:dev .
ARG BASE=docker.io/library/debian:bookworm-slim
FROM ${BASE}
RUN apt-get update && apt-get install -y --no-install-recommends python3 python3-venv \
    && rm -rf /var/lib/apt/lists/*
RUN python3 -m venv /opt/instantxr
COPY images/encoder/requirements.txt /tmp/requirements.txt
RUN --mount=type=cache,target=/root/.cache/pip /opt/instantxr/bin/pip install -q -r /tmp/requirements.txt
# The encoder package alone (its own program: it never imports the renderer), and its launcher.
COPY encoder /opt/instantxr/lib/python3.11/site-packages/instantxr/encoder
COPY images/encoder/instantxr-encoder /opt/instantxr/bin/
COPY web/index.html /opt/instantxr/web/
COPY web/src /opt/instantxr/web/src
COPY web/node_modules/three/build/three.module.js web/node_modules/three/build/three.core.js \
     /opt/instantxr/web/node_modules/three/build/
ENV PATH=/opt/instantxr/bin:$PATH INSTANTXR_WEB=/opt/instantxr/web HOME=/tmp PYTHONDONTWRITEBYTECODE=1
USER 1000:1000
EXPOSE 8080
ENTRYPOINT ["instantxr-encoder"]
CMD ["--help"]
