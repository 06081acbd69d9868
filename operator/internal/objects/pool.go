package objects

import (
	"path"
	"strings"

	appsv1 "k8s.io/api/apps/v1"
	corev1 "k8s.io/api/core/v1"
	networkingv1 "k8s.io/api/networking/v1"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
	"k8s.io/apimachinery/pkg/util/intstr"

	v1 "instantxr.dev/operator/api/v1alpha1"
)

// A Scene's warm renderers, after Agones' Fleet and GameServerAllocation: a ReplicaSet keeps
// spec.warmRenderers renderer pods of the Scene's artifact loaded and Ready, joined to no session. A new
// session claims Ready ones by relabelling them as its own (one optimistic-locked update per pod: two
// sessions can never claim the same one), which takes them out of the ReplicaSet, which makes new ones.
// The operator then tells each claimed pod its session (POST /assign). A claimed pod serves its session
// alone and is never returned: it holds that session's token.
const (
	LabelPool     = "instantxr.dev/pool"     // on a warm pod: the Scene it waits for
	LabelArtifact = "instantxr.dev/artifact" // the artifact folder it has loaded (scene-HASH)
	LabelPooled   = "instantxr.dev/pooled"   // on a claimed pod: "true"
	// AnnotationAssigned: the claimed pod was told its session (POST /assign answered).
	AnnotationAssigned = "instantxr.dev/assigned"
	ComponentPool      = "renderer-pool"
	KeyPoolToken       = "pool-token" // what POST /assign must carry; EnvPoolToken in the pods
	EnvPoolToken       = "INSTANTXR_POOL_TOKEN"
	// ComponentPoolToken marks the pool token Secrets (the operator's cache holds them, and session tokens).
	ComponentPoolToken = "pool-token"
)

// PoolName is the ReplicaSet of a Scene's warm renderers for one artifact (a retrained scene gets a new one).
func PoolName(s *v1.Scene) string { return name(s.Name, "pool", ArtifactID(s)) }

// PoolSecret names the Secret holding a Scene's pool token.
func PoolSecret(s *v1.Scene) string { return name(s.Name, "pool-token") }

// ArtifactID is the hash naming the Scene's artifact folder: what its warm renderers have loaded.
func ArtifactID(s *v1.Scene) string {
	return strings.TrimPrefix(path.Base(s.Status.Artifact), "scene-") // pvc://CLAIM/scene-HASH
}

// PoolSelector finds a Scene's warm pods of its current artifact.
func PoolSelector(s *v1.Scene) map[string]string {
	return map[string]string{LabelPool: s.Name, LabelArtifact: ArtifactID(s), LabelComponent: ComponentPool}
}

// PoolTokenSecret holds the token a Scene's warm renderers take assignments with, made once.
func PoolTokenSecret(s *v1.Scene, token string) *corev1.Secret {
	return &corev1.Secret{
		ObjectMeta: metav1.ObjectMeta{Name: PoolSecret(s), Namespace: s.Namespace,
			Labels: labels(ComponentPoolToken, map[string]string{LabelPool: s.Name})},
		Type:       corev1.SecretTypeOpaque,
		StringData: map[string]string{KeyPoolToken: token},
	}
}

// PoolReplicaSet keeps replicas warm renderers of the Scene's artifact.
func PoolReplicaSet(s *v1.Scene, replicas int32, cfg Config) *appsv1.ReplicaSet {
	sel := PoolSelector(s)
	env := corev1.EnvVar{Name: EnvPoolToken, ValueFrom: &corev1.EnvVarSource{SecretKeyRef: &corev1.SecretKeySelector{
		LocalObjectReference: corev1.LocalObjectReference{Name: PoolSecret(s)}, Key: KeyPoolToken}}}
	own := labels(ComponentPool, sel)
	return &appsv1.ReplicaSet{
		ObjectMeta: metav1.ObjectMeta{Name: PoolName(s), Namespace: s.Namespace, Labels: own},
		Spec: appsv1.ReplicaSetSpec{
			Replicas: ptr(replicas),
			Selector: &metav1.LabelSelector{MatchLabels: sel},
			Template: rendererPod(s, SceneDirOf(s.Status.Artifact), cfg, cfg.workloads().Renderer, own,
				[]string{"--pool", "--assignment-file", "/tmp/assignment.json"}, env), // /tmp: the pod's emptyDir
		},
	}
}

// PoolNetworkPolicy: a warm pod takes traffic only from the operator (its assignment) and reaches only DNS;
// once claimed it wears its session's labels, and its session's policy applies instead.
func PoolNetworkPolicy(s *v1.Scene, cfg Config) *networkingv1.NetworkPolicy {
	tcp, udp := corev1.ProtocolTCP, corev1.ProtocolUDP
	return &networkingv1.NetworkPolicy{
		ObjectMeta: metav1.ObjectMeta{Name: name(s.Name, "pool"), Namespace: s.Namespace,
			Labels: labels("pool-network", map[string]string{LabelPool: s.Name})},
		Spec: networkingv1.NetworkPolicySpec{
			PodSelector: metav1.LabelSelector{MatchLabels: map[string]string{LabelPool: s.Name,
				LabelComponent: ComponentPool}},
			PolicyTypes: []networkingv1.PolicyType{networkingv1.PolicyTypeIngress, networkingv1.PolicyTypeEgress},
			Ingress:     operatorIngress(cfg, RendererPort),
			Egress: []networkingv1.NetworkPolicyEgressRule{{Ports: []networkingv1.NetworkPolicyPort{
				{Protocol: &udp, Port: ptr(intstr.FromInt32(53))}, {Protocol: &tcp, Port: ptr(intstr.FromInt32(53))}}}},
		},
	}
}

// Claim is what a warm pod's labels and owner become when a session takes it.
func Claim(pod *corev1.Pod, x *v1.XRSession, owner metav1.OwnerReference) {
	delete(pod.Labels, LabelPool)
	pod.Labels[LabelSession], pod.Labels[LabelComponent], pod.Labels[LabelPooled] = x.Name, "renderer", "true"
	pod.OwnerReferences = []metav1.OwnerReference{owner}
}
