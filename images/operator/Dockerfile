# The operator: a static Go binary on an empty image, run as a non-root user.
#   buildah bud -f images/operator/Dockerfile --build-arg GO_IMAGE=... -t instantxr/operator:dev .
# GO_IMAGE is any image with Go 1.26 at /usr/local/go (the test cluster makes one from this machine's Go).
ARG GO_IMAGE=docker.io/library/golang:1.26-bookworm
FROM ${GO_IMAGE} AS build
ENV PATH=/usr/local/go/bin:$PATH CGO_ENABLED=0 GOFLAGS=-trimpath GOMODCACHE=/go/pkg/mod GOCACHE=/root/.cache/go-build
WORKDIR /src
COPY operator/go.mod operator/go.sum ./
RUN --mount=type=cache,target=/go/pkg/mod go mod download
COPY operator/ ./
RUN --mount=type=cache,target=/go/pkg/mod --mount=type=cache,target=/root/.cache/go-build \
    go build -ldflags="-s -w" -o /out/instantxr-operator ./cmd

FROM scratch
COPY --from=build /out/instantxr-operator /instantxr-operator
USER 65532:65532
ENTRYPOINT ["/instantxr-operator"]
