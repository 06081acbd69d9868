// Package objects builds the Kubernetes objects a Scene and an XRSession become. Pure functions of the
// custom resource and the operator's configuration: the reconcilers decide when, this package says what.
package objects

import (
	"fmt"
	"maps"
	"reflect"
	"slices"
	"strings"

	corev1 "k8s.io/api/core/v1"
	"k8s.io/apimachinery/pkg/api/resource"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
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
	// OperatorNamespace is where the operator runs (read from its pod when not given): Scenes' network policies
	// let only the operator's pods there read a train pod's progress.
	OperatorNamespace string `json:"operatorNamespace,omitempty"`
	// ServiceAccount the workload pods run as ("" = their namespace's default; tokens are never mounted).
	ServiceAccount string `json:"workloadServiceAccount,omitempty"`

	// What every workload pod (stage Jobs, encoders, renderers) gets. Pull secrets are looked up in the pod's
	// own namespace, so each namespace with Scenes or XRSessions needs its copy.
	ImagePullSecrets []corev1.LocalObjectReference `json:"imagePullSecrets,omitempty"`
	PodAnnotations   map[string]string             `json:"podAnnotations,omitempty"`
	// PodLabels are added to the pods' own; the operator's keys (app.kubernetes.io/*, instantxr.dev/*: its
	// selectors and NetworkPolicies find pods by them) are refused by Validate and never overridden.
	PodLabels map[string]string `json:"podLabels,omitempty"`
	// PodSecurityContext and SecurityContext (every container's), when given, replace the restrictive
	// defaults (podSecurity, containerSecurity) whole: a cluster's policy may need its own uid or profile.
	PodSecurityContext *corev1.PodSecurityContext `json:"podSecurityContext,omitempty"`
	SecurityContext    *corev1.SecurityContext    `json:"securityContext,omitempty"`
	// Workloads: resources and placement per kind of pod. What a kind leaves empty comes from the flat keys
	// above (rendererResources, encoderResources, nodeSelector, tolerations), which keep their meaning.
	Workloads Workloads `json:"workloads,omitempty"`
}

// Workloads is the configuration of each kind of workload pod.
type Workloads struct {
	Encoder  Workload `json:"encoder,omitempty"`
	Renderer Workload `json:"renderer,omitempty"`
	// Jobs are the Scenes' stage Jobs. Their resources apply to the fetch and assets stages and to the init
	// steps (import-poses, align); reconstruct and train take the Scene's spec.resources.
	Jobs Workload `json:"jobs,omitempty"`
}

// Workload is where one kind of pod runs and what its containers get.
type Workload struct {
	// Resources: a renderer's XRSession may give its own.
	Resources    corev1.ResourceRequirements `json:"resources,omitempty"`
	NodeSelector map[string]string           `json:"nodeSelector,omitempty"`
	Tolerations  []corev1.Toleration         `json:"tolerations,omitempty"`
}

// or fills what w leaves empty: the flat keys' resources, node selector and tolerations.
func (w Workload) or(res corev1.ResourceRequirements, c Config) Workload {
	if len(w.Resources.Limits) == 0 && len(w.Resources.Requests) == 0 && len(w.Resources.Claims) == 0 {
		w.Resources = res
	}
	if len(w.NodeSelector) == 0 {
		w.NodeSelector = c.NodeSelector
	}
	if len(w.Tolerations) == 0 {
		w.Tolerations = c.Tolerations
	}
	return w
}

// workloads is Workloads with the flat keys filled in (they applied to every kind of pod, and still do
// where a kind says nothing).
func (c Config) workloads() Workloads {
	return Workloads{Encoder: c.Workloads.Encoder.or(c.EncoderResources, c),
		Renderer: c.Workloads.Renderer.or(c.RendererResources, c),
		Jobs:     c.Workloads.Jobs.or(corev1.ResourceRequirements{}, c)}
}

// reservedLabel: a key of the operator's own labels, which the configuration may not set.
func reservedLabel(k string) bool {
	return strings.HasPrefix(k, "app.kubernetes.io/") || strings.HasPrefix(k, "instantxr.dev/")
}

// Validate refuses what the file's types allow but the operator cannot honour.
func (c Config) Validate() error {
	var bad []string
	for k := range c.PodLabels {
		if reservedLabel(k) {
			bad = append(bad, k)
		}
	}
	if len(bad) > 0 {
		slices.Sort(bad)
		return fmt.Errorf("podLabels: %s: app.kubernetes.io/* and instantxr.dev/* are the operator's own labels",
			strings.Join(bad, ", "))
	}
	return nil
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
	c.Workloads = c.workloads() // so that --check-config shows what each kind of pod gets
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

// podMeta is a workload pod template's metadata: the configuration's labels under the operator's own (which
// always win) and its annotations.
func podMeta(cfg Config, own map[string]string) metav1.ObjectMeta {
	l := map[string]string{}
	for k, v := range cfg.PodLabels {
		if !reservedLabel(k) {
			l[k] = v
		}
	}
	maps.Copy(l, own)
	return metav1.ObjectMeta{Labels: l, Annotations: maps.Clone(cfg.PodAnnotations)}
}

// podSpec is what every workload pod shares: pull secrets, security, its service account without a token,
// and where its kind runs.
func podSpec(cfg Config, w Workload, containers []corev1.Container, vols []corev1.Volume) corev1.PodSpec {
	sec := podSecurity()
	if given(cfg.PodSecurityContext) {
		sec = cfg.PodSecurityContext.DeepCopy() // a copy: every object owns its own
	}
	return corev1.PodSpec{
		Containers: containers, Volumes: vols, SecurityContext: sec, ImagePullSecrets: slices.Clone(cfg.ImagePullSecrets),
		ServiceAccountName: cfg.ServiceAccount, AutomountServiceAccountToken: ptr(false),
		NodeSelector: w.NodeSelector, Tolerations: w.Tolerations,
	}
}

// securityOf is a workload container's security context: the configuration's, else the restrictive default.
func securityOf(cfg Config) *corev1.SecurityContext {
	if given(cfg.SecurityContext) {
		return cfg.SecurityContext.DeepCopy()
	}
	return containerSecurity(true)
}

// given: set and not empty (an empty context in a file is no reason to drop the defaults' restrictions).
func given[T any](p *T) bool {
	var zero T
	return p != nil && !reflect.DeepEqual(*p, zero)
}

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
