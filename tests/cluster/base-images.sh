#!/usr/bin/env bash
# The images the test cluster itself needs, made here and never pulled: the pod sandbox (pause, compiled from
# the Kubernetes source), the cluster DNS (CoreDNS, compiled from tests/cluster/dns) and the Debian bookworm
# base the project's images stand on (debootstrap). Written as OCI archives into $IMAGES (default
# ~/.cache/instantxr/images), once per machine; later runs return at once.
set -euo pipefail
images=${IMAGES:-$HOME/.cache/instantxr/images}
mkdir -p "$images"
if [ ! -f "$images/pause.tar" ]; then
  src=$(cd "$(dirname "$0")/kube" && go list -m -f '{{.Dir}}' k8s.io/kubernetes)/build/pause/linux/pause.c
  gcc -Os -static -DVERSION=3.10 -o "$images/pause" "$src"
  c=$(buildah from scratch)
  buildah copy -q "$c" "$images/pause" /pause >/dev/null
  buildah config --entrypoint '["/pause"]' --user 65535:65535 "$c"
  buildah commit -q --rm "$c" registry.k8s.io/pause:3.10 >/dev/null
  buildah push -q registry.k8s.io/pause:3.10 "oci-archive:$images/pause.tar:registry.k8s.io/pause:3.10"
  rm "$images/pause"
fi
if [ ! -f "$images/coredns.tar" ]; then
  ref=localhost/instantxr/coredns:v1.14.7
  (cd "$(dirname "$0")/dns" && CGO_ENABLED=0 go build -trimpath -ldflags="-s -w" -o "$images/coredns" .)
  c=$(buildah from scratch)
  buildah copy -q "$c" "$images/coredns" /coredns >/dev/null
  buildah config --entrypoint '["/coredns"]' --user 65532:65532 "$c"
  buildah commit -q --rm "$c" "$ref" >/dev/null
  buildah push -q "$ref" "oci-archive:$images/coredns.tar:$ref"
  rm "$images/coredns"
fi
if [ ! -f "$images/base.tar" ]; then
  root="$images/rootfs-bookworm"
  [ -f "$root/etc/debian_version" ] || debootstrap --variant=minbase --include=ca-certificates bookworm "$root" \
    http://deb.debian.org/debian >"$images/debootstrap.log"
  c=$(buildah from scratch)
  buildah copy -q "$c" "$root/" / >/dev/null
  buildah commit -q --rm "$c" localhost/instantxr-base:bookworm >/dev/null
  buildah push -q localhost/instantxr-base:bookworm "oci-archive:$images/base.tar:localhost/instantxr-base:bookworm"
fi
ls "$images"/*.tar
