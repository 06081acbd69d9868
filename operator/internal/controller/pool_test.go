package controller

import (
	"context"
	"fmt"
	"strings"
	"sync"
	"testing"
	"time"

	appsv1 "k8s.io/api/apps/v1"
	corev1 "k8s.io/api/core/v1"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
	"sigs.k8s.io/controller-runtime/pkg/client"

	v1 "instantxr.dev/operator/api/v1alpha1"
	"instantxr.dev/operator/internal/objects"
)

// warmScene is a Ready Scene with n warm renderers, their pods made and Ready as the ReplicaSet controller
// and kubelet would (neither runs here).
func warmScene(t *testing.T, ns, name string, n int32) *v1.Scene {
	t.Helper()
	s := readyScene(t, ns, name)
	s.Spec.WarmRenderers = n
	must(t, k8s.Update(context.Background(), s))
	var rs appsv1.ReplicaSet
	eventually(t, 10*time.Second, "the pool's ReplicaSet", func() error {
		return k8s.Get(context.Background(), client.ObjectKey{Namespace: ns, Name: objects.PoolName(s)}, &rs)
	})
	if *rs.Spec.Replicas != n || !strings.Contains(strings.Join(rs.Spec.Template.Spec.Containers[0].Args, " "), "--pool") {
		t.Fatalf("pool: %d replicas, %v", *rs.Spec.Replicas, rs.Spec.Template.Spec.Containers[0].Args)
	}
	for i := int32(0); i < n; i++ {
		warmPod(t, &rs, fmt.Sprintf("%s-%d", rs.Name, i))
	}
	rs.Status = appsv1.ReplicaSetStatus{Replicas: n, ReadyReplicas: n, AvailableReplicas: n, ObservedGeneration: rs.Generation}
	must(t, k8s.Status().Update(context.Background(), &rs))
	return waitScene(t, ns, name, "warm renderers Ready", func(s *v1.Scene) bool { return s.Status.WarmRenderers == n })
}

func warmPod(t *testing.T, rs *appsv1.ReplicaSet, name string) *corev1.Pod {
	t.Helper()
	labels := map[string]string{}
	for k, v := range rs.Spec.Template.Labels {
		labels[k] = v
	}
	pod := &corev1.Pod{
		ObjectMeta: metav1.ObjectMeta{Namespace: rs.Namespace, Name: name, Labels: labels,
			OwnerReferences: []metav1.OwnerReference{*metav1.NewControllerRef(rs, appsv1.SchemeGroupVersion.WithKind("ReplicaSet"))}},
		Spec: rs.Spec.Template.Spec,
	}
	must(t, k8s.Create(context.Background(), pod))
	pod.Status = corev1.PodStatus{Phase: corev1.PodRunning, PodIP: "10.0.0.9",
		Conditions: []corev1.PodCondition{{Type: corev1.PodReady, Status: corev1.ConditionTrue}}}
	must(t, k8s.Status().Update(context.Background(), pod))
	return pod
}

func podsOf(t *testing.T, ns string, sel map[string]string) []corev1.Pod {
	var list corev1.PodList
	must(t, k8s.List(context.Background(), &list, client.InNamespace(ns), client.MatchingLabels(sel)))
	return list.Items
}

func TestANewSessionTakesWarmRenderersAndTheyAreNeverShared(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	probe.url = ""
	scene := warmScene(t, ns, "room", 2)
	warm := podsOf(t, ns, objects.PoolSelector(scene))

	must(t, k8s.Create(context.Background(), newSession(ns, "fast", "room", 2)))
	markReady(t, ns, "fast-encoder")
	x := waitSession(t, ns, "fast", "Ready on warm renderers", func(x *v1.XRSession) bool {
		return x.Status.Phase == v1.PhaseStreaming && x.Status.ReadyRenderers == 2
	})
	if c := condition(x.Status.Conditions, v1.RenderersReady); !strings.Contains(c.Message, "2 of them warm") {
		t.Errorf("RenderersReady %+v", c)
	}
	if d, _ := deployment(t, ns, "fast-renderer"); *d.Spec.Replicas != 0 {
		t.Errorf("the session started %d cold renderers beside 2 warm ones", *d.Spec.Replicas)
	}
	var sec corev1.Secret
	must(t, k8s.Get(context.Background(), client.ObjectKey{Namespace: ns, Name: "fast-token"}, &sec))
	for _, p := range warm {
		var cur corev1.Pod
		must(t, k8s.Get(context.Background(), client.ObjectKey{Namespace: ns, Name: p.Name}, &cur))
		owner := metav1.GetControllerOf(&cur)
		if cur.Labels[objects.LabelSession] != "fast" || cur.Labels[objects.LabelPool] != "" || owner == nil ||
			owner.Name != "fast" || owner.Kind != "XRSession" {
			t.Errorf("warm pod %s after the claim: labels %v, owner %+v", p.Name, cur.Labels, owner)
		}
		got := assigner.of(ns, p.Name)
		if len(got) != 1 || got[0].a.Encoder != "ws://fast-encoder:8080/renderers" ||
			got[0].a.Token != string(sec.Data[objects.KeyRendererToken]) || len(got[0].poolToken) < 30 {
			t.Errorf("warm pod %s was assigned %+v", p.Name, got)
		}
	}
	expectEvents(t, ns, "fast", "Claimed")

	// Two sessions at once, one warm renderer: exactly one of them gets it, the other starts a cold one.
	rs := &appsv1.ReplicaSet{}
	must(t, k8s.Get(context.Background(), client.ObjectKey{Namespace: ns, Name: objects.PoolName(scene)}, rs))
	last := warmPod(t, rs, rs.Name+"-x")
	var wg sync.WaitGroup
	for _, n := range []string{"a", "b"} {
		wg.Add(1)
		go func() { defer wg.Done(); must(t, k8s.Create(context.Background(), newSession(ns, n, "room", 1))) }()
	}
	wg.Wait()
	eventually(t, 15*time.Second, "both sessions with one renderer each", func() error {
		total := int32(0)
		for _, n := range []string{"a", "b"} {
			d, err := deployment(t, ns, n+"-renderer")
			if err != nil {
				return err
			}
			total += *d.Spec.Replicas
		}
		var cur corev1.Pod
		must(t, k8s.Get(context.Background(), client.ObjectKey{Namespace: ns, Name: last.Name}, &cur))
		if s := cur.Labels[objects.LabelSession]; (s != "a" && s != "b") || total != 1 {
			return fmt.Errorf("warm pod's session %q, cold renderers %d", s, total)
		}
		return nil
	})
	if got := assigner.of(ns, last.Name); len(got) != 1 {
		t.Errorf("the last warm renderer was assigned %d times: %+v", len(got), got)
	}
}

func TestAWarmRendererThatRefusesItsAssignmentIsReplacedByAColdOne(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	probe.url = ""
	scene := warmScene(t, ns, "room", 1)
	bad := podsOf(t, ns, objects.PoolSelector(scene))[0].Name
	assigner.mu.Lock()
	assigner.fail = map[string]bool{ns + "/" + bad: true}
	assigner.mu.Unlock()
	must(t, k8s.Create(context.Background(), newSession(ns, "s", "room", 1)))
	replicas(t, ns, "s-renderer", 1)
	eventually(t, 10*time.Second, "the refusing pod deleted", func() error {
		var p corev1.Pod
		if err := k8s.Get(context.Background(), client.ObjectKey{Namespace: ns, Name: bad}, &p); err == nil {
			return fmt.Errorf("pod %s still there: %v", bad, p.Labels)
		}
		return nil
	})
}

func TestAClaimNeverAssignedIsAssignedOnTheNextPass(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	probe.url = ""
	scene := warmScene(t, ns, "room", 1)
	warm := podsOf(t, ns, objects.PoolSelector(scene))[0].Name
	x := newSession(ns, "s", "room", 1)
	x.Spec.Resources = &corev1.ResourceRequirements{} // its own resources: it takes no warm renderer itself
	must(t, k8s.Create(context.Background(), x))
	replicas(t, ns, "s-renderer", 1)
	x = getSession(t, ns, "s")
	// what an operator that stopped between a claim and its assignment leaves: claimed, not told
	rs := &appsv1.ReplicaSet{}
	must(t, k8s.Get(context.Background(), client.ObjectKey{Namespace: ns, Name: objects.PoolName(scene)}, rs))
	pod := warmPod(t, rs, "claimed-untold")
	patch := client.MergeFrom(pod.DeepCopy())
	objects.Claim(pod, x, *metav1.NewControllerRef(x, v1.GroupVersion.WithKind("XRSession")))
	must(t, k8s.Patch(context.Background(), pod, patch))
	eventually(t, 10*time.Second, "the claim told its session", func() error {
		var cur corev1.Pod
		must(t, k8s.Get(context.Background(), client.ObjectKey{Namespace: ns, Name: pod.Name}, &cur))
		if len(assigner.of(ns, pod.Name)) != 1 || cur.Annotations[objects.AnnotationAssigned] != "true" {
			return fmt.Errorf("assigned %d times, annotations %v", len(assigner.of(ns, pod.Name)), cur.Annotations)
		}
		return nil
	})
	replicas(t, ns, "s-renderer", 0) // the told claim is its renderer now
	if got := assigner.of(ns, warm); len(got) != 0 {
		t.Errorf("a second warm renderer was taken for a session that had its one: %+v", got)
	}
}
