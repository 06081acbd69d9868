package controller

import (
	"net"
	"net/http"
	"net/http/httptest"
	"strconv"
	"strings"
	"testing"
	"time"

	corev1 "k8s.io/api/core/v1"
	"k8s.io/apimachinery/pkg/api/resource"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
)

func pod(name string, created time.Time, st corev1.PodStatus) corev1.Pod {
	return corev1.Pod{ObjectMeta: metav1.ObjectMeta{Name: name, CreationTimestamp: metav1.NewTime(created)},
		Spec: corev1.PodSpec{Containers: []corev1.Container{{Name: "train", Resources: corev1.ResourceRequirements{
			Limits: corev1.ResourceList{corev1.ResourceMemory: resource.MustParse("4Gi")}}}}}, Status: st}
}

func TestPodTroubleNamesWhatTheKubeletAndSchedulerSaid(t *testing.T) {
	t0 := time.Now()
	cases := []struct {
		name    string
		pods    []corev1.Pod
		reason  string
		pending bool
		inMsg   string
	}{
		{"nothing wrong", []corev1.Pod{pod("a", t0, running("train"))}, "", false, ""},
		{"no node has a GPU", []corev1.Pod{pod("a", t0, unschedulable("0/1 nodes: 1 Insufficient nvidia.com/gpu"))},
			"Unschedulable", true, "Insufficient nvidia.com/gpu"},
		{"bad image", []corev1.Pod{pod("a", t0, waiting("train", "ErrImagePull", "not found"))}, "ErrImagePull", true, "not found"},
		{"init container's image", []corev1.Pod{pod("a", t0, corev1.PodStatus{Phase: corev1.PodPending,
			InitContainerStatuses: []corev1.ContainerStatus{{Name: "align", State: corev1.ContainerState{
				Waiting: &corev1.ContainerStateWaiting{Reason: "ImagePullBackOff", Message: "back-off"}}}}})},
			"ImagePullBackOff", true, "container align"},
		{"a slow pull is no trouble", []corev1.Pod{pod("a", t0, waiting("train", "ContainerCreating", ""))}, "", false, ""},
		{"killed for memory, no retry yet", []corev1.Pod{pod("a", t0, oomKilled("train"))}, "OOMKilled", false, "(4Gi)"},
		{"killed once, running again", []corev1.Pod{pod("a", t0, corev1.PodStatus{Phase: corev1.PodRunning,
			ContainerStatuses: []corev1.ContainerStatus{{Name: "train", Ready: true, RestartCount: 1,
				State:                corev1.ContainerState{Running: &corev1.ContainerStateRunning{}},
				LastTerminationState: oomKilled("train").ContainerStatuses[0].State}}})}, "", false, ""},
		{"killed, restarting", []corev1.Pod{pod("a", t0, corev1.PodStatus{Phase: corev1.PodRunning,
			ContainerStatuses: []corev1.ContainerStatus{{Name: "train", RestartCount: 1,
				State:                corev1.ContainerState{Running: &corev1.ContainerStateRunning{}},
				LastTerminationState: oomKilled("train").ContainerStatuses[0].State}}})}, "OOMKilled", false, ""},
		{"killed, and its retry runs", []corev1.Pod{pod("a", t0, oomKilled("train")),
			pod("b", t0.Add(time.Second), running("train"))}, "", false, ""},
		{"the newest finished pod speaks", []corev1.Pod{pod("b", t0, oomKilled("train")),
			pod("a", t0.Add(time.Second), corev1.PodStatus{Phase: corev1.PodFailed})}, "", false, ""},
	}
	for _, c := range cases {
		got := podTrouble(c.pods)
		switch {
		case c.reason == "" && got != nil:
			t.Errorf("%s: trouble %+v, want none", c.name, got)
		case c.reason != "" && (got == nil || got.Reason != c.reason || got.Pending != c.pending ||
			!strings.Contains(got.Message, c.inMsg)):
			t.Errorf("%s: trouble %+v, want %s (pending %v) with %q", c.name, got, c.reason, c.pending, c.inMsg)
		}
	}
}

func TestProgressFromATrainPodIsBounded(t *testing.T) {
	for body, ok := range map[string]bool{
		`{"step": 10, "steps": 100, "val_psnr": 21.5, "seconds": 3, "seconds_left": 27}`:        true,
		`{"step": 10, "steps": 100, "val_psnr": null, "seconds": 3, "seconds_left": 27}`:        true,
		`{"step": -1, "steps": 100, "seconds": 3, "seconds_left": 27}`:                          false,
		`{"step": 10, "steps": 100, "val_psnr": 1e308, "seconds": 3, "seconds_left": 2}`:        false,
		`{"step": 10, "steps": 100, "seconds": 1e300, "seconds_left": 27}`:                      false,
		`{"step": 10, "steps": 100, "seconds": 3, "seconds_left": 27`:                           false,
		`{"step": 10, "steps": 100, "seconds": 3, "pad": "` + strings.Repeat("x", 10000) + `"}`: false, // past 4 KiB
		`"NaN"`: false,
	} {
		srv := httptest.NewServer(http.HandlerFunc(func(w http.ResponseWriter, r *http.Request) {
			if r.URL.Path != "/progress" {
				http.NotFound(w, r)
				return
			}
			_, _ = w.Write([]byte(body))
		}))
		host, port, _ := net.SplitHostPort(strings.TrimPrefix(srv.URL, "http://"))
		p := HTTPProgress{Port: mustAtoi(port)}
		_, err := p.Progress(t.Context(), &corev1.Pod{Status: corev1.PodStatus{PodIP: host}})
		if (err == nil) != ok {
			t.Errorf("%.80s: error %v, want ok %v", body, err, ok)
		}
		srv.Close()
	}
	if _, err := (HTTPProgress{}).Progress(t.Context(), &corev1.Pod{}); err == nil {
		t.Error("a pod without an IP has no progress to read")
	}
}

func mustAtoi(s string) int {
	n, err := strconv.Atoi(s)
	if err != nil {
		panic(err)
	}
	return n
}
