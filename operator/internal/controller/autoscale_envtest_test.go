package controller

import (
	"context"
	"encoding/json"
	"net/http"
	"net/http/httptest"
	"strings"
	"testing"
	"time"

	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"

	v1 "instantxr.dev/operator/api/v1alpha1"
)

// fakeEncoder answers /healthz as a session's encoder would with renderers of a known speed: each frame
// takes workMs of render work, and the stream delivers what its running renderers can (at most fps).
func fakeEncoder(t *testing.T, ns, renderers string, workMs float64, fps int32) *httptest.Server {
	srv := httptest.NewServer(http.HandlerFunc(func(w http.ResponseWriter, r *http.Request) {
		d, err := deployment(t, ns, renderers)
		n := int32(0)
		if err == nil && d.Spec.Replicas != nil {
			n = *d.Spec.Replicas
		}
		_ = json.NewEncoder(w).Encode(map[string]any{"clients": 1, "renderers": n, "idle_seconds": 0,
			"delivered_fps": min(float64(fps), float64(n)*1000/workMs), "frame_work_ms": workMs})
	}))
	t.Cleanup(srv.Close)
	return srv
}

func TestAnAutoscaledSessionConvergesAndSaysWhenMaxIsTooSmall(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	readyScene(t, ns, "room")
	probe.url = fakeEncoder(t, ns, "auto-renderer", 250, 30).URL
	defer func() { probe.url = "" }()
	x := newSession(ns, "auto", "room", 1)
	x.Spec.Autoscale = &v1.Autoscale{MinRenderers: 1, MaxRenderers: 8, TargetFPS: 10}
	must(t, k8s.Create(context.Background(), x))
	markReady(t, ns, "auto-encoder")
	replicas(t, ns, "auto-renderer", 1)

	// 250 ms of work a frame: 10 fps needs 3 renderers (at 83% of what they can do)
	clock.Advance(ScaleUpAfter + time.Second)
	replicas(t, ns, "auto-renderer", 3)
	s := waitSession(t, ns, "auto", "3 renderers measured", func(x *v1.XRSession) bool {
		return x.Status.Renderers == 3 && x.Status.DeliveredFPS == 12
	})
	if c := condition(s.Status.Conditions, v1.ScalingLimited); c.Status != metav1.ConditionFalse ||
		s.Status.FrameWorkMs != 250 || s.Status.DeliveredFPS != 12 {
		t.Errorf("ScalingLimited %+v, work %v ms, %v fps", c, s.Status.FrameWorkMs, s.Status.DeliveredFPS)
	}
	expectEvents(t, ns, "auto", "Scaled")

	// Minutes later, still 3: the two it would take to give one back (8 fps) do not hold the target.
	asked := probe.times(ns, "auto")
	clock.Advance(5 * time.Minute)
	eventually(t, 10*time.Second, "a few more looks", func() error {
		if probe.times(ns, "auto") < asked+5 {
			return context.DeadlineExceeded
		}
		return nil
	})
	if d, _ := deployment(t, ns, "auto-renderer"); *d.Spec.Replicas != 3 {
		t.Errorf("%d renderers after 5 minutes at the same load: want 3", *d.Spec.Replicas)
	}

	// A maximum too small for the target: it runs the maximum and says so.
	s = getSession(t, ns, "auto")
	s.Spec.Autoscale.MaxRenderers = 2
	must(t, k8s.Update(context.Background(), s))
	replicas(t, ns, "auto-renderer", 2)
	s = waitSession(t, ns, "auto", "ScalingLimited", func(x *v1.XRSession) bool {
		return condition(x.Status.Conditions, v1.ScalingLimited).Status == metav1.ConditionTrue
	})
	if c := condition(s.Status.Conditions, v1.ScalingLimited); c.Reason != "MaxRenderers" ||
		!strings.Contains(c.Message, "needs 3 renderers") || !strings.Contains(c.Message, "maxRenderers 2 make at most 8.0 fps") {
		t.Errorf("ScalingLimited %+v", c)
	}
}

func getSession(t *testing.T, ns, name string) *v1.XRSession {
	return get(t, &v1.XRSession{}, ns, name)
}
