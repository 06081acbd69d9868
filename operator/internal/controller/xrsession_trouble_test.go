package controller

import (
	"context"
	"fmt"
	"strings"
	"testing"
	"time"

	corev1 "k8s.io/api/core/v1"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"

	v1 "instantxr.dev/operator/api/v1alpha1"
	"instantxr.dev/operator/internal/objects"
)

// sessionPod makes a pod of a session's Deployment, as the ReplicaSet controller would, with a status.
func sessionPod(t *testing.T, x *v1.XRSession, component, name string, st corev1.PodStatus) *corev1.Pod {
	t.Helper()
	pod := &corev1.Pod{
		ObjectMeta: metav1.ObjectMeta{Namespace: x.Namespace, Name: name, Labels: map[string]string{
			objects.LabelSession: x.Name, objects.LabelComponent: component, objects.LabelManagedBy: objects.ManagedBy}},
		Spec: corev1.PodSpec{Containers: []corev1.Container{{Name: component, Image: "instantxr/" + component + ":dev"}}},
	}
	must(t, k8s.Create(context.Background(), pod))
	setPodStatus(t, pod, st)
	return pod
}

func TestASessionSaysWhyItsRenderersAreStuckAndHowToReachIt(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	probe.url = ""
	x := newSession(ns, "gpu", "room", 2)
	must(t, k8s.Create(context.Background(), x))
	s := waitSession(t, ns, "gpu", "its conditions", func(x *v1.XRSession) bool { return len(x.Status.Conditions) >= 5 })
	if c := condition(s.Status.Conditions, v1.RenderersReady); c.Status != metav1.ConditionUnknown {
		t.Errorf("before its scene is ready, RenderersReady is %+v: want Unknown", c)
	}
	readyScene(t, ns, "room")
	markReady(t, ns, "gpu-encoder")

	sessionPod(t, x, "renderer", "gpu-renderer-a", unschedulable("0/3 nodes are available: 3 Insufficient nvidia.com/gpu."))
	s = waitSession(t, ns, "gpu", "Starting: Unschedulable", func(x *v1.XRSession) bool {
		return x.Status.Phase == "Starting: Unschedulable"
	})
	c := condition(s.Status.Conditions, v1.RenderersReady)
	if c.Reason != "Unschedulable" || !strings.Contains(c.Message, "Insufficient nvidia.com/gpu") {
		t.Errorf("RenderersReady %+v", c)
	}
	if c := condition(s.Status.Conditions, v1.Ready); c.Reason != "Unschedulable" {
		t.Errorf("Ready %+v", c)
	}
	expectEvents(t, ns, "gpu", "PodTrouble")
	// trouble that lasts is written once: later passes change nothing (no status write, no event each time)
	rv, asked := s.ResourceVersion, probe.times(ns, "gpu")
	eventually(t, 10*time.Second, "more passes", func() error {
		if probe.times(ns, "gpu") < asked+5 {
			return fmt.Errorf("%d passes", probe.times(ns, "gpu")-asked)
		}
		return nil
	})
	if now := getSession(t, ns, "gpu"); now.ResourceVersion != rv {
		t.Errorf("the session was rewritten while nothing changed: %s -> %s", rv, now.ResourceVersion)
	}

	// The way in: no Ingress, so the port-forward command, and the URL it serves.
	r := condition(s.Status.Conditions, v1.Reachable)
	if s.Status.URL != "http://localhost:8080/" || r.Reason != "PortForward" ||
		!strings.Contains(r.Message, "kubectl -n "+ns+" port-forward svc/gpu-encoder 8080:8080") {
		t.Errorf("url %q, Reachable %+v", s.Status.URL, r)
	}

	// A renderer whose container keeps crashing.
	sessionPod(t, x, "renderer", "gpu-renderer-b", corev1.PodStatus{Phase: corev1.PodRunning,
		ContainerStatuses: []corev1.ContainerStatus{{Name: "renderer", RestartCount: 4,
			State: corev1.ContainerState{Waiting: &corev1.ContainerStateWaiting{Reason: "CrashLoopBackOff"}},
			LastTerminationState: corev1.ContainerState{Terminated: &corev1.ContainerStateTerminated{ExitCode: 1,
				Reason: "Error"}}}}})
	must(t, k8s.Delete(context.Background(), &corev1.Pod{ObjectMeta: metav1.ObjectMeta{Namespace: ns, Name: "gpu-renderer-a"}}))
	s = waitSession(t, ns, "gpu", "Starting: CrashLoopBackOff", func(x *v1.XRSession) bool {
		return x.Status.Phase == "Starting: CrashLoopBackOff"
	})
	if c := condition(s.Status.Conditions, v1.RenderersReady); !strings.Contains(c.Message, "restarted 4 times") {
		t.Errorf("RenderersReady %+v", c)
	}
}
