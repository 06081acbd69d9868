package objects

import (
	"fmt"
	"strconv"

	appsv1 "k8s.io/api/apps/v1"
	corev1 "k8s.io/api/core/v1"
	networkingv1 "k8s.io/api/networking/v1"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
	"k8s.io/apimachinery/pkg/util/intstr"

	v1 "instantxr.dev/operator/api/v1alpha1"
)

// Names of a session's objects.
func EncoderName(x *v1.XRSession) string  { return name(x.Name, "encoder") }
func RendererName(x *v1.XRSession) string { return name(x.Name, "renderer") }
func TokenSecret(x *v1.XRSession) string  { return name(x.Name, "token") }
func ShapeConfig(x *v1.XRSession) string  { return name(x.Name, "shape") }

// What the encoder reads of its session's shape, from a mounted ConfigMap: it changes with spec.renderers,
// and a mounted file changes in the running pod (an argument would restart it, ending the session).
const (
	KeyRenderersExpected = "renderers-expected"
	shapeDir             = "/etc/instantxr/shape"
)

// ShapeConfigMap holds what the page says of the session ("N of M renderers joined").
func ShapeConfigMap(x *v1.XRSession, renderers int32) *corev1.ConfigMap {
	return &corev1.ConfigMap{
		ObjectMeta: metav1.ObjectMeta{Name: ShapeConfig(x), Namespace: x.Namespace,
			Labels: labels("encoder", map[string]string{LabelSession: x.Name})},
		Data: map[string]string{KeyRenderersExpected: strconv.Itoa(int(renderers))},
	}
}

// Keys of the token Secret.
const (
	KeyToken         = "token"          // opens the session page
	KeyRendererToken = "renderer-token" // lets a renderer join the encoder
	KeyURL           = "url"            // the page with its token
	// The environment variables the encoder and the renderers read their tokens from (encoder/protocol.py).
	EnvToken         = "INSTANTXR_TOKEN"
	EnvRendererToken = "INSTANTXR_RENDERER_TOKEN"
)

// IngressHost is the host a session's Ingress serves: its own, else NAME-NAMESPACE under the operator's
// domain; "" when it asks for an Ingress and neither is there.
func IngressHost(x *v1.XRSession, cfg Config) string {
	in := x.Spec.Ingress
	switch {
	case in == nil:
		return ""
	case in.Host != "":
		return in.Host
	case cfg.IngressDomain != "":
		return x.Name + "-" + x.Namespace + "." + cfg.IngressDomain
	}
	return ""
}

// LocalPort is where `kubectl port-forward` serves a session without an Ingress: localhost is a secure
// context, so the page may decode video and enter VR there (an http cluster address may not).
const LocalPort = 8080

// ServiceURL is how the session page is reached: the Ingress's host over https (the ingress controller
// terminates TLS: WebXR needs it), else localhost through `kubectl port-forward` (PortForward).
func ServiceURL(x *v1.XRSession, cfg Config) string {
	if x.Spec.Ingress != nil {
		return fmt.Sprintf("https://%s/", IngressHost(x, cfg))
	}
	return fmt.Sprintf("http://localhost:%d/", LocalPort)
}

// PortForward is the command that makes ServiceURL work for a session without an Ingress.
func PortForward(x *v1.XRSession) string {
	return fmt.Sprintf("kubectl -n %s port-forward svc/%s %d:%d", x.Namespace, EncoderName(x), LocalPort, EncoderPort)
}

// Secret holds the session's tokens, made once by the reconciler.
func Secret(x *v1.XRSession, token, rendererToken string, cfg Config) *corev1.Secret {
	return &corev1.Secret{
		ObjectMeta: metav1.ObjectMeta{Name: TokenSecret(x), Namespace: x.Namespace,
			Labels: labels(ComponentSessionToken, map[string]string{LabelSession: x.Name})},
		Type: corev1.SecretTypeOpaque,
		StringData: map[string]string{KeyToken: token, KeyRendererToken: rendererToken,
			KeyURL: ServiceURL(x, cfg) + "?token=" + token},
	}
}

func secretEnv(x *v1.XRSession, env, key string) corev1.EnvVar {
	return corev1.EnvVar{Name: env, ValueFrom: &corev1.EnvVarSource{SecretKeyRef: &corev1.SecretKeySelector{
		LocalObjectReference: corev1.LocalObjectReference{Name: TokenSecret(x)}, Key: key}}}
}

func httpProbe(path string, port int32, period, timeout, failures int32) *corev1.Probe {
	return &corev1.Probe{ProbeHandler: corev1.ProbeHandler{HTTPGet: &corev1.HTTPGetAction{
		Path: path, Port: intstr.FromInt32(port)}}, PeriodSeconds: period, TimeoutSeconds: timeout,
		FailureThreshold: failures}
}

// EncoderDeployment is the session server: the page, the client and renderer WebSockets, H.264.
func EncoderDeployment(x *v1.XRSession, cfg Config) *appsv1.Deployment {
	sel := map[string]string{LabelSession: x.Name, LabelComponent: "encoder"}
	// The tokens reach the encoder in its environment, never its arguments (which any process may read).
	args := []string{"--host", "0.0.0.0", "--port", strconv.Itoa(EncoderPort),
		"--eye-width", strconv.Itoa(int(x.Spec.EyeWidth)), "--fps", strconv.Itoa(int(x.Spec.FPS)),
		"--mode", x.Spec.Mode, "--renderers-expected-file", shapeDir + "/" + KeyRenderersExpected}
	if x.Spec.Stereo != nil && !*x.Spec.Stereo {
		args = append(args, "--mono")
	}
	if x.Spec.Foveation != "" && x.Spec.Foveation != "off" { // the default: no flag, so an upgrade restarts nothing
		args = append(args, "--foveation", x.Spec.Foveation)
	}
	if x.Spec.DynamicResolution {
		args = append(args, "--dynamic-resolution")
	}
	if x.Spec.Reuse != nil && !*x.Spec.Reuse {
		args = append(args, "--no-reuse")
	}
	// Readiness decides traffic and may be quick to fail; liveness restarts the pod (ending the session for
	// every viewer), so it waits out a busy node: 6 misses of 5 s each.
	w := cfg.workloads().Encoder
	// (every second, so a new session is Ready a second after its encoder listens; 10 misses to fall out)
	ready := httpProbe("/healthz", EncoderPort, 1, 3, 10)
	live := httpProbe("/healthz", EncoderPort, 10, 5, 6)
	c := corev1.Container{
		Name: "encoder", Image: cfg.EncoderImage, ImagePullPolicy: cfg.PullPolicy,
		Command: []string{"instantxr-encoder"}, Args: args,
		Env: []corev1.EnvVar{secretEnv(x, EnvToken, KeyToken), secretEnv(x, EnvRendererToken, KeyRendererToken),
			{Name: "HOME", Value: "/tmp"}},
		Ports:          []corev1.ContainerPort{{Name: "http", ContainerPort: EncoderPort}},
		ReadinessProbe: ready, LivenessProbe: live, Resources: w.Resources,
		VolumeMounts: []corev1.VolumeMount{{Name: "tmp", MountPath: "/tmp"},
			{Name: "shape", MountPath: shapeDir, ReadOnly: true}},
		SecurityContext: securityOf(cfg),
	}
	vols := []corev1.Volume{{Name: "tmp", VolumeSource: corev1.VolumeSource{EmptyDir: &corev1.EmptyDirVolumeSource{}}},
		{Name: "shape", VolumeSource: corev1.VolumeSource{ConfigMap: &corev1.ConfigMapVolumeSource{
			LocalObjectReference: corev1.LocalObjectReference{Name: ShapeConfig(x)}}}}}
	return &appsv1.Deployment{
		ObjectMeta: metav1.ObjectMeta{Name: EncoderName(x), Namespace: x.Namespace, Labels: labels("encoder", sel)},
		Spec: appsv1.DeploymentSpec{
			Replicas: ptr(int32(1)), // one encoder per session: it owns the stream's order
			Selector: &metav1.LabelSelector{MatchLabels: sel},
			Strategy: appsv1.DeploymentStrategy{Type: appsv1.RecreateDeploymentStrategyType},
			Template: corev1.PodTemplateSpec{ObjectMeta: podMeta(cfg, labels("encoder", sel)),
				Spec: podSpec(cfg, w, []corev1.Container{c}, vols)},
		},
	}
}

// EncoderService fronts the encoder for clients (and the Ingress) and for the renderers.
func EncoderService(x *v1.XRSession) *corev1.Service {
	sel := map[string]string{LabelSession: x.Name, LabelComponent: "encoder"}
	return &corev1.Service{
		ObjectMeta: metav1.ObjectMeta{Name: EncoderName(x), Namespace: x.Namespace, Labels: labels("encoder", sel)},
		Spec: corev1.ServiceSpec{Selector: sel, Ports: []corev1.ServicePort{{Name: "http", Port: EncoderPort,
			TargetPort: intstr.FromString("http")}}},
	}
}

// RendererDeployment is N renderer daemons dialling the encoder, the Scene's volume mounted read-only.
func RendererDeployment(x *v1.XRSession, scene *v1.Scene, sceneDir string, replicas int32, cfg Config) *appsv1.Deployment {
	sel := map[string]string{LabelSession: x.Name, LabelComponent: "renderer"}
	w := cfg.workloads().Renderer
	if x.Spec.Resources != nil {
		w.Resources = *x.Spec.Resources
	}
	join := []string{"--encoder", fmt.Sprintf("ws://%s:%d/renderers", EncoderName(x), EncoderPort)}
	if ms, ok := testPattern(x); ok {
		join = append(join, "--synthetic", ms)
	}
	return &appsv1.Deployment{
		ObjectMeta: metav1.ObjectMeta{Name: RendererName(x), Namespace: x.Namespace, Labels: labels("renderer", sel)},
		Spec: appsv1.DeploymentSpec{
			Replicas: ptr(replicas),
			Selector: &metav1.LabelSelector{MatchLabels: sel},
			Template: rendererPod(scene, sceneDir, cfg, w, labels("renderer", sel), join,
				secretEnv(x, EnvRendererToken, KeyRendererToken)),
		},
	}
}

// AnnotationTestPattern makes a session's renderers draw a test pattern taking this many milliseconds an
// eye instead of rendering the scene: renderers of a known speed, for load tests and capacity planning
// (how many renderers a frame rate takes) without GPUs.
const AnnotationTestPattern = "instantxr.dev/test-pattern-ms"

func testPattern(x *v1.XRSession) (string, bool) {
	v, ok := x.Annotations[AnnotationTestPattern]
	if !ok {
		return "", false
	}
	ms, err := strconv.ParseFloat(v, 64)
	if err != nil || !(ms > 0 && ms <= 60000) {
		return "", false // the renderer would refuse it; render the scene instead
	}
	return strconv.FormatFloat(ms, 'f', -1, 64), true
}

// rendererPod is a renderer daemon's pod: the scene's volume read-only, health and metrics on RendererPort;
// join says whom it renders for (--encoder URL, or --pool) and env carries its token.
func rendererPod(scene *v1.Scene, sceneDir string, cfg Config, w Workload, own map[string]string, join []string,
	env corev1.EnvVar) corev1.PodTemplateSpec {
	args := append([]string{"renderer", sceneDir}, join...)
	c := corev1.Container{
		Name: "renderer", Image: cfg.RendererImage, ImagePullPolicy: cfg.PullPolicy,
		Command:        []string{"instantxr"},
		Args:           append(args, "--host", "0.0.0.0", "--port", strconv.Itoa(RendererPort), "--device", cfg.RendererDevice),
		Env:            []corev1.EnvVar{env, {Name: "HOME", Value: "/tmp"}},
		Ports:          []corev1.ContainerPort{{Name: "metrics", ContainerPort: RendererPort}},
		ReadinessProbe: httpProbe("/healthz", RendererPort, 5, 3, 3), Resources: w.Resources,
		VolumeMounts: []corev1.VolumeMount{{Name: "data", MountPath: DataMount, ReadOnly: true},
			{Name: "tmp", MountPath: "/tmp"}},
		SecurityContext: securityOf(cfg),
	}
	vols := []corev1.Volume{
		{Name: "data", VolumeSource: corev1.VolumeSource{PersistentVolumeClaim: &corev1.PersistentVolumeClaimVolumeSource{
			ClaimName: DataClaim(scene), ReadOnly: true}}},
		{Name: "tmp", VolumeSource: corev1.VolumeSource{EmptyDir: &corev1.EmptyDirVolumeSource{}}},
	}
	return corev1.PodTemplateSpec{ObjectMeta: podMeta(cfg, own), Spec: podSpec(cfg, w, []corev1.Container{c}, vols)}
}

// NetworkPolicies fence a session: its renderers take traffic only from its encoder (and the operator, on
// their control port) and reach only that encoder's port (and DNS); the encoder takes traffic only on its
// client port.
func NetworkPolicies(x *v1.XRSession, cfg Config) []*networkingv1.NetworkPolicy {
	enc := map[string]string{LabelSession: x.Name, LabelComponent: "encoder"}
	ren := map[string]string{LabelSession: x.Name, LabelComponent: "renderer"}
	port := func(n int32, proto corev1.Protocol) networkingv1.NetworkPolicyPort {
		return networkingv1.NetworkPolicyPort{Protocol: ptr(proto), Port: ptr(intstr.FromInt32(n))}
	}
	fromEncoder := []networkingv1.NetworkPolicyPeer{{PodSelector: &metav1.LabelSelector{MatchLabels: enc}}}
	meta := func(n string) metav1.ObjectMeta {
		return metav1.ObjectMeta{Name: n, Namespace: x.Namespace, Labels: labels("session-network", map[string]string{LabelSession: x.Name})}
	}
	return []*networkingv1.NetworkPolicy{
		{ObjectMeta: meta(RendererName(x)), Spec: networkingv1.NetworkPolicySpec{
			PodSelector: metav1.LabelSelector{MatchLabels: ren},
			PolicyTypes: []networkingv1.PolicyType{networkingv1.PolicyTypeIngress, networkingv1.PolicyTypeEgress},
			// the operator hands a claimed warm renderer its session on its control port
			Ingress: append([]networkingv1.NetworkPolicyIngressRule{{From: fromEncoder}},
				operatorIngress(cfg, RendererPort)...),
			Egress: []networkingv1.NetworkPolicyEgressRule{
				{To: fromEncoder, Ports: []networkingv1.NetworkPolicyPort{port(EncoderPort, corev1.ProtocolTCP)}},
				{Ports: []networkingv1.NetworkPolicyPort{port(53, corev1.ProtocolUDP), port(53, corev1.ProtocolTCP)}},
			},
		}},
		{ObjectMeta: meta(EncoderName(x)), Spec: networkingv1.NetworkPolicySpec{
			PodSelector: metav1.LabelSelector{MatchLabels: enc},
			PolicyTypes: []networkingv1.PolicyType{networkingv1.PolicyTypeIngress},
			Ingress: []networkingv1.NetworkPolicyIngressRule{{
				Ports: []networkingv1.NetworkPolicyPort{port(EncoderPort, corev1.ProtocolTCP)}}},
		}},
	}
}

// Ingress exposes the encoder's port at the session's host.
func Ingress(x *v1.XRSession, cfg Config) *networkingv1.Ingress {
	in, host := x.Spec.Ingress, IngressHost(x, cfg)
	class := in.ClassName
	if class == nil && cfg.IngressClass != "" {
		class = ptr(cfg.IngressClass)
	}
	prefix := networkingv1.PathTypePrefix
	ing := &networkingv1.Ingress{
		ObjectMeta: metav1.ObjectMeta{Name: EncoderName(x), Namespace: x.Namespace,
			Labels: labels("encoder", map[string]string{LabelSession: x.Name})},
		Spec: networkingv1.IngressSpec{IngressClassName: class, Rules: []networkingv1.IngressRule{{Host: host,
			IngressRuleValue: networkingv1.IngressRuleValue{HTTP: &networkingv1.HTTPIngressRuleValue{
				Paths: []networkingv1.HTTPIngressPath{{Path: "/", PathType: &prefix, Backend: networkingv1.IngressBackend{
					Service: &networkingv1.IngressServiceBackend{Name: EncoderName(x),
						Port: networkingv1.ServiceBackendPort{Number: EncoderPort}}}}}}}}}},
	}
	if in.TLSSecretName != "" {
		ing.Spec.TLS = []networkingv1.IngressTLS{{Hosts: []string{host}, SecretName: in.TLSSecretName}}
	}
	return ing
}
