# The chart's values for the end-to-end run on the test cluster: images imported into containerd (never
# pulled), CPU renderers (no GPU here), requests small enough for a 2-core node. The photos and the cube are
# served from inside the cluster (a ClusterIP: a private address), as an in-cluster object store would be.
image: {tag: dev, pullPolicy: Never}
workloadImages:
  encoder: {tag: dev}
  renderer: {tag: dev}
  pullPolicy: Never
renderer:
  device: cpu
  resources:
    limits: null
    requests: {cpu: 100m, memory: 1Gi}
fetch: {allowPrivateNetworks: true}
