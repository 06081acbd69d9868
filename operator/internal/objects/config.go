// Package objects builds the Kubernetes objects a Scene and an XRSession become. Pure functions of the
// custom resource and the operator's configuration: the reconcilers decide when, this package says what.
package objects

import (
	"strings"

	corev1 "k8s.io/api/core/v1"
	"k8s.io/apimachinery/pkg/api/resource"
)

// Config is the operator's deployment-wide configuration (the Helm chart's values, as a file).
type Config struct {
	RendererImage string            `json:"rendererImage"`
	EncoderImage  string            `json:"encoderImage"`
	PullPolicy    corev1.PullPolicy `json:"imagePullPolicy,omitempty"`
	// RendererResources applies to renderer pods whose XRSession gives none (GPUs: nvidia.com/gpu limits).
	RendererResources corev1.ResourceRequirements `json:"rendererResources,omitempty"`
	// EncoderResources applies to every session's encoder: it paces the stream, so under CPU contention its
	// request is what keeps it answering (a starved encoder fails its probes and drops every viewer).
	EncoderResources corev1.ResourceRequirements `json:"encoderResources,omitempty"`
	// RendererDevice is passed to the renderer daemon: auto (CUDA if present), cuda or cpu.
	RendererDevice string              `json:"rendererDevice,omitempty"`
	NodeSelector   map[string]string   `json:"nodeSelector,omitempty"`
	Tolerations    []corev1.Toleration `json:"tolerations,omitempty"`
	IngressClass   string              `json:"ingressClassName,omitempty"`
	// IngressDomain names sessions' hosts when an XRSession's ingress gives none: NAME-NAMESPACE.DOMAIN.
	IngressDomain string `json:"ingressDomain,omitempty"`
	// StorageClassName is used for Scenes' volumes when a Scene names none ("" = the cluster's default).
	StorageClassName string `json:"storageClassName,omitempty"`
	// NetworkPolicies: each session gets policies letting its renderers talk only to its own encoder, and
	// each Scene's Jobs may reach only DNS and public addresses (private ones too with FetchAllowPrivate).
	NetworkPolicies bool `json:"networkPolicies,omitempty"`
	// FetchAllowPrivate lets Scenes' photo and asset URLs reach private addresses (an in-cluster object
	// store); loopback and link-local (cloud metadata) are refused whatever this says.
	FetchAllowPrivate bool `json:"fetchAllowPrivateNetworks,omitempty"`
	// ServiceAccount the workload pods run as ("" = their namespace's default; tokens are never mounted).
	ServiceAccount string `json:"workloadServiceAccount,omitempty"`
}

// Defaults fills what a config file left out.
func (c Config) Defaults() Config {
	if c.RendererImage == "" {
		c.RendererImage = "instantxr/renderer:dev"
	}
	if c.EncoderImage == "" {
		c.EncoderImage = "instantxr/encoder:dev"
	}
	if c.PullPolicy == "" {
		c.PullPolicy = corev1.PullIfNotPresent
	}
	if c.RendererDevice == "" {
		c.RendererDevice = "auto"
	}
	return c
}

const (
	// EncoderPort serves the session page, the client WebSocket and the renderers' WebSocket.
	EncoderPort = 8080
	// RendererPort serves a renderer's /healthz and /metrics.
	RendererPort = 8081
	// DataMount is where a Scene's volume is mounted in its Jobs and renderers.
	DataMount = "/data"
	uid       = 1000 // the images' non-root user
)

// Labels common to everything the operator makes.
const (
	LabelName      = "app.kubernetes.io/name"
	LabelComponent = "app.kubernetes.io/component"
	LabelManagedBy = "app.kubernetes.io/managed-by"
	LabelScene     = "instantxr.dev/scene"
	LabelSession   = "instantxr.dev/session"
	LabelStage     = "instantxr.dev/stage"
)

// ManagedBy marks what the operator made; ComponentSessionToken its session token Secrets (its cache holds
// no other Secrets).
const (
	ManagedBy             = "instantxr-operator"
	ComponentSessionToken = "session-token"
)

func labels(component string, extra map[string]string) map[string]string {
	l := map[string]string{LabelName: "instantxr", LabelComponent: component, LabelManagedBy: ManagedBy}
	for k, v := range extra {
		l[k] = v
	}
	return l
}

func ptr[T any](v T) *T { return &v }

// podSecurity: non-root, no privilege escalation, no capabilities, the runtime's default seccomp profile.
func podSecurity() *corev1.PodSecurityContext {
	return &corev1.PodSecurityContext{RunAsNonRoot: ptr(true), RunAsUser: ptr(int64(uid)), RunAsGroup: ptr(int64(uid)),
		FSGroup: ptr(int64(uid)), SeccompProfile: &corev1.SeccompProfile{Type: corev1.SeccompProfileTypeRuntimeDefault}}
}

func containerSecurity(readOnlyRoot bool) *corev1.SecurityContext {
	return &corev1.SecurityContext{AllowPrivilegeEscalation: ptr(false), ReadOnlyRootFilesystem: ptr(readOnlyRoot),
		Capabilities: &corev1.Capabilities{Drop: []corev1.Capability{"ALL"}}}
}

// name is prefix-suffix... as an object name of at most 63 characters (a DNS label): a long prefix is cut,
// never the suffixes (they carry the stage and its input hash).
func name(prefix string, suffixes ...string) string {
	tail := ""
	for _, p := range suffixes {
		tail += "-" + p
	}
	if max := 63 - len(tail); len(prefix) > max {
		prefix = strings.TrimRight(prefix[:max], "-.")
	}
	return prefix + tail
}

func mustQuantity(s string) resource.Quantity { return resource.MustParse(s) }
