package v1alpha1

import (
	corev1 "k8s.io/api/core/v1"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
)

// IngressSpec exposes the session's encoder outside the cluster (WebXR needs HTTPS beyond localhost).
type IngressSpec struct {
	// ClassName of the Ingress; empty: the operator's (the chart's ingress.className), else the cluster's
	// default class.
	// +optional
	ClassName *string `json:"className,omitempty"`
	// Host of the session's page; empty: NAME-NAMESPACE under the operator's ingress domain (the chart's
	// ingress.domain), and without one the session waits with a condition saying so.
	// +kubebuilder:validation:Pattern=`^[a-z0-9]([-a-z0-9.]*[a-z0-9])?$`
	// +optional
	Host string `json:"host,omitempty"`
	// TLSSecretName is the Secret with the TLS certificate for the host; empty: the ingress controller's
	// default certificate serves it (the page is always opened over https: WebXR needs it).
	// +optional
	TLSSecretName string `json:"tlsSecretName,omitempty"`
}

// Autoscale sizes a session's renderers to a frame rate, from what its encoder measures.
// +kubebuilder:validation:XValidation:rule="self.minRenderers <= self.maxRenderers",message="minRenderers must not exceed maxRenderers"
type Autoscale struct {
	// MinRenderers is the fewest renderer pods while a client watches; default 1.
	// +kubebuilder:validation:Minimum=1
	// +kubebuilder:validation:Maximum=64
	// +kubebuilder:default=1
	// +optional
	MinRenderers int32 `json:"minRenderers,omitempty"`
	// MaxRenderers is the most renderer pods the operator may run for the session.
	// +kubebuilder:validation:Minimum=1
	// +kubebuilder:validation:Maximum=64
	MaxRenderers int32 `json:"maxRenderers"`
	// TargetFPS is the frame rate to hold; default the session's fps.
	// +kubebuilder:validation:Minimum=1
	// +kubebuilder:validation:Maximum=120
	// +optional
	TargetFPS int32 `json:"targetFPS,omitempty"`
}

// XRSessionSpec is one live stream of a Scene.
type XRSessionSpec struct {
	// SceneRef names a Scene in the same namespace.
	// +kubebuilder:validation:MinLength=1
	SceneRef string `json:"sceneRef"`
	// Renderers is the number of renderer pods; changing it scales the session live. With autoscale the
	// operator chooses instead (status.renderers).
	// +kubebuilder:validation:Minimum=0
	// +kubebuilder:validation:Maximum=64
	// +kubebuilder:default=1
	// +optional
	Renderers int32 `json:"renderers,omitempty"`
	// Autoscale sizes the renderers to hold a frame rate, between a minimum and a maximum, from the
	// encoder's measure of each frame's render work. A field rather than a form of renderers: a CRD's
	// schema cannot type one field as a number or an object.
	// +optional
	Autoscale *Autoscale `json:"autoscale,omitempty"`
	// EyeWidth is the rendered width of one eye in pixels; the height follows the headset's aspect.
	// +kubebuilder:validation:Minimum=64
	// +kubebuilder:validation:Maximum=4096
	// +kubebuilder:default=640
	// +optional
	EyeWidth int32 `json:"eyeWidth,omitempty"`
	// FPS is the frame rate the encoder paces the stream at; default 30.
	// +kubebuilder:validation:Minimum=1
	// +kubebuilder:validation:Maximum=120
	// +kubebuilder:default=30
	// +optional
	FPS int32 `json:"fps,omitempty"`
	// Stereo renders one image per eye (default); false renders one, for a desktop viewer.
	// +kubebuilder:default=true
	// +optional
	Stereo *bool `json:"stereo,omitempty"`
	// Mode is how the renderers share the work. frames (default): whole frames alternate over renderers
	// (throughput); tiles: each frame is split among them (latency).
	// +kubebuilder:validation:Enum=frames;tiles
	// +kubebuilder:default=frames
	// +optional
	Mode string `json:"mode,omitempty"`
	// Foveation: fixed foveated rendering, a full-resolution inset about each lens centre and a coarser
	// surround (low: inset radius 0.45 of the eye's width, surround every 1.5 px; medium: 0.35, 2; high: 0.25, 3).
	// +kubebuilder:validation:Enum=off;low;medium;high
	// +kubebuilder:default=off
	// +optional
	Foveation string `json:"foveation,omitempty"`
	// DynamicResolution holds fps by coarsening the surround (the whole image with foveation off) while the
	// renderers fall behind, and refining it when they have time to spare.
	// +optional
	DynamicResolution bool `json:"dynamicResolution,omitempty"`
	// Reuse lets each renderer reuse what its last frame shows where it still holds (default true).
	// +kubebuilder:default=true
	// +optional
	Reuse *bool `json:"reuse,omitempty"`
	// IdleTimeout: with no client for this long the session does what onIdle says.
	// +kubebuilder:default="5m"
	// +optional
	IdleTimeout *metav1.Duration `json:"idleTimeout,omitempty"`
	// OnIdle: ScaleToZero stops the renderers until a client connects again; End ends the session.
	// +kubebuilder:validation:Enum=ScaleToZero;End
	// +kubebuilder:default=ScaleToZero
	// +optional
	OnIdle string `json:"onIdle,omitempty"`
	// Resources of each renderer pod (GPUs as nvidia.com/gpu limits); the chart's defaults apply when empty.
	// +optional
	Resources *corev1.ResourceRequirements `json:"resources,omitempty"`
	// Ingress exposes the session's page at an https host; without it the page is reached through
	// `kubectl port-forward` (status.url and the Ready condition say how).
	// +optional
	Ingress *IngressSpec `json:"ingress,omitempty"`
}

// Condition types of an XRSession (besides Ready).
const (
	SceneReady     = "SceneReady"
	EncoderReady   = "EncoderReady"
	RenderersReady = "RenderersReady"
	Reachable      = "Reachable"
	// ScalingLimited: the autoscaler wants more renderers than maxRenderers allows.
	ScalingLimited = "ScalingLimited"
)

// XRSession phases.
const (
	PhaseWaitingForScene = "WaitingForScene"
	PhaseStarting        = "Starting"
	PhaseStreaming       = "Ready"
	PhaseIdle            = "Idle"
	PhaseEnded           = "Ended"
)

// XRSessionStatus is the session as it runs.
type XRSessionStatus struct {
	// Phase: WaitingForScene, Starting, Ready (streaming), Idle (renderers scaled to zero) or Ended.
	// +optional
	Phase string `json:"phase,omitempty"`
	// URL of the session page: the Ingress's https host, else http://localhost:8080/ as `kubectl port-forward`
	// serves it (the Reachable condition gives the command). The token that opens it is in the Secret named by
	// tokenSecret (its key "url" has both).
	// +optional
	URL string `json:"url,omitempty"`
	// TokenSecret names the Secret holding the session's tokens and its url.
	// +optional
	TokenSecret string `json:"tokenSecret,omitempty"`
	// Renderers is how many renderer pods the session wants now: spec.renderers, the autoscaler's choice,
	// or 0 while idle.
	// +optional
	Renderers int32 `json:"renderers,omitempty"`
	// DeliveredFPS is the frame rate the encoder last sent to its clients.
	// +optional
	DeliveredFPS float64 `json:"deliveredFPS,omitempty"`
	// FrameWorkMs is the renderers' time per frame, summed over its parts (eyes, tiles), as the encoder last
	// measured it: with N renderers the stream holds at most N * 1000 / frameWorkMs fps.
	// +optional
	FrameWorkMs float64 `json:"frameWorkMs,omitempty"`
	// LastScaled is when the autoscaler last changed the number of renderers.
	// +optional
	LastScaled *metav1.Time `json:"lastScaled,omitempty"`
	// FewerSince is since when fewer renderers would hold the target (the autoscaler gives one back once
	// that has lasted 30 s).
	// +optional
	FewerSince *metav1.Time `json:"fewerSince,omitempty"`
	// ReadyRenderers is how many renderer pods are Ready.
	// +optional
	ReadyRenderers int32 `json:"readyRenderers,omitempty"`
	// Clients watching, as the encoder last said.
	// +optional
	Clients int32 `json:"clients,omitempty"`
	// LastActive is when a client was last seen watching.
	// +optional
	LastActive *metav1.Time `json:"lastActive,omitempty"`
	// Conditions: SceneReady, EncoderReady, RenderersReady, Reachable, Ready and, with autoscale,
	// ScalingLimited.
	// +listType=map
	// +listMapKey=type
	// +optional
	Conditions []metav1.Condition `json:"conditions,omitempty"`
	// ObservedGeneration is the spec generation this status describes.
	// +optional
	ObservedGeneration int64 `json:"observedGeneration,omitempty"`
}

// XRSession streams a Ready Scene to headsets: an encoder pod and N renderer pods behind it.
// +kubebuilder:object:root=true
// +kubebuilder:subresource:status
// +kubebuilder:subresource:scale:specpath=.spec.renderers,statuspath=.status.readyRenderers
// +kubebuilder:resource:shortName=xrs,categories=instantxr
// +kubebuilder:printcolumn:name="Scene",type=string,JSONPath=`.spec.sceneRef`
// +kubebuilder:printcolumn:name="Phase",type=string,JSONPath=`.status.phase`
// +kubebuilder:printcolumn:name="Ready",type=string,JSONPath=`.status.conditions[?(@.type=="Ready")].status`
// +kubebuilder:printcolumn:name="Renderers",type=integer,JSONPath=`.status.readyRenderers`
// +kubebuilder:printcolumn:name="Wanted",type=integer,JSONPath=`.status.renderers`
// +kubebuilder:printcolumn:name="FPS",type=number,JSONPath=`.status.deliveredFPS`,priority=1
// +kubebuilder:printcolumn:name="Clients",type=integer,JSONPath=`.status.clients`,priority=1
// +kubebuilder:printcolumn:name="URL",type=string,JSONPath=`.status.url`
// +kubebuilder:printcolumn:name="Age",type=date,JSONPath=`.metadata.creationTimestamp`
type XRSession struct {
	metav1.TypeMeta   `json:",inline"`
	metav1.ObjectMeta `json:"metadata,omitempty"`

	// Spec is the stream asked for: the scene, the renderers, the picture and when to stop.
	Spec XRSessionSpec `json:"spec"`
	// Status is the session as it runs.
	Status XRSessionStatus `json:"status,omitempty"`
}

// XRSessionList is a list of XRSessions.
// +kubebuilder:object:root=true
type XRSessionList struct {
	metav1.TypeMeta `json:",inline"`
	metav1.ListMeta `json:"metadata,omitempty"`
	Items           []XRSession `json:"items"`
}

func init() {
	SchemeBuilder.Register(&XRSession{}, &XRSessionList{})
}
