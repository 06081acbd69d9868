#!/usr/bin/env bash
# Build the project's images with buildah (no Docker engine needed) on the locally made base, and write each as
# an OCI archive into $IMAGES for the test cluster to import: docker.io/instantxr/NAME:$TAG.
#   images/build.sh operator encoder renderer
# RUN steps that download (apt, pip) trust this machine's CA bundle through a build-time mount only.
set -euo pipefail
cd "$(dirname "$0")/.."
images=${IMAGES:-$HOME/.cache/instantxr/images}
tag=${TAG:-dev}
base=localhost/instantxr-base:bookworm
buildah images -q "$base" >/dev/null 2>&1 || buildah pull -q "oci-archive:$images/base.tar" >/dev/null
common=(--network host --layers -v /etc/ssl/certs/ca-certificates.crt:/etc/ssl/certs/ca-certificates.crt:ro)
for name in "$@"; do
  ref=docker.io/instantxr/$name:$tag
  old=$(buildah images -q "$ref" 2>/dev/null || true)
  case $name in
    operator)
      # the build stage's Go: this machine's toolchain on the base image
      buildah images -q localhost/instantxr-go:1.26 >/dev/null 2>&1 || {
        c=$(buildah from "$base"); buildah copy -q "$c" "$(go env GOROOT)" /usr/local/go >/dev/null
        buildah commit -q --rm "$c" localhost/instantxr-go:1.26 >/dev/null; }
      buildah bud -q "${common[@]}" -v "$(go env GOMODCACHE)":/go/pkg/mod:ro -f images/operator/Dockerfile \
        --build-arg GO_IMAGE=localhost/instantxr-go:1.26 -t "$ref" . >/dev/null ;;
    encoder|renderer)
      buildah bud -q "${common[@]}" -f "images/$name/Dockerfile" --build-arg BASE="$base" -t "$ref" . >/dev/null ;;
    *) echo "images: no image called $name" >&2; exit 2 ;;
  esac
  # the replaced image's own top layers (the cached layers under it stay for the next build)
  new=$(buildah images -q "$ref")
  [ -n "$old" ] && [ "$old" != "$new" ] && buildah rmi "$old" >/dev/null 2>&1 || true
  if [ -f "$images/$name.tar" ] && [ "$(cat "$images/$name.id" 2>/dev/null)" = "$new" ]; then
    echo "images: $ref unchanged ($images/$name.tar)"; continue
  fi
  rm -f "$images/$name.tar"
  buildah push -q "$ref" "oci-archive:$images/$name.tar:$ref"
  echo "$new" >"$images/$name.id"
  echo "images: $ref -> $images/$name.tar"
done
