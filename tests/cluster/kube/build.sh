#!/usr/bin/env bash
# Build kube-apiserver, kube-controller-manager, kube-scheduler, kubelet, kube-proxy and kubectl v1.37.2 from source
# into $KUBE_BIN (default ~/.cache/instantxr/kube-v1.37.2), once per machine: a cold build takes about
# 9 minutes and 3.2 GB of memory on 2 cores; later runs find the binaries and return at once.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
out=${KUBE_BIN:-$HOME/.cache/instantxr/kube-v1.37.2}
bins=(kube-apiserver kube-controller-manager kube-scheduler kubelet kubectl kube-proxy)
missing=()
for b in "${bins[@]}"; do
  [ -x "$out/$b" ] && "$out/$b" --version 2>/dev/null | grep -q "v1.37.2" || missing+=("$b")
done
[ ${#missing[@]} -eq 0 ] && exit 0
mkdir -p "$out"
cd "$here"
echo "kube: building ${missing[*]} into $out (cold: about 9 minutes)" >&2
pkgs=()
for b in "${missing[@]}"; do pkgs+=("k8s.io/kubernetes/cmd/$b"); done
# -mod=mod: go.sum is filled from the proxy on the first build (the module has no Go files of its own)
# the version is stamped as the release build does (components compare versions: kubelet and apiserver skew)
v=k8s.io/component-base/version
ldflags="-s -w -X $v.gitVersion=v1.37.2 -X $v.gitMajor=1 -X $v.gitMinor=37 -X $v.gitTreeState=clean"
ldflags+=" -X k8s.io/client-go/pkg/version.gitVersion=v1.37.2 -X k8s.io/client-go/pkg/version.gitMajor=1"
ldflags+=" -X k8s.io/client-go/pkg/version.gitMinor=37"
CGO_ENABLED=0 GOFLAGS=-mod=mod go build -trimpath -ldflags="$ldflags" -o "$out/" "${pkgs[@]}"
"$out/kube-apiserver" --version >&2
