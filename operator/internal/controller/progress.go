package controller

import (
	"context"
	"fmt"
	"net"
	"net/http"
	"strconv"
	"time"

	corev1 "k8s.io/api/core/v1"

	"instantxr.dev/operator/internal/objects"
)

// Progress is what a train pod serves at GET /progress (instantxr train --progress-port).
type Progress struct {
	Step        int64    `json:"step"`
	Steps       int64    `json:"steps"`
	PSNR        *float64 `json:"val_psnr"` // null before the first validation
	Seconds     float64  `json:"seconds"`
	SecondsLeft float64  `json:"seconds_left"`
}

// ProgressReader asks a running train pod how far it is. The operator reads (pull, at its own pace, about
// every 10 s) rather than letting train pods write to the API server: they keep no API credentials at all,
// and a pod that lies can only misreport its own Scene's progress, in bounds checked here.
type ProgressReader interface {
	Progress(ctx context.Context, pod *corev1.Pod) (Progress, error)
}

// HTTPProgress reads the pod's progress endpoint at its IP (Port: objects.ProgressPort unless set).
type HTTPProgress struct {
	Client *http.Client
	Port   int
}

func (p HTTPProgress) Progress(ctx context.Context, pod *corev1.Pod) (Progress, error) {
	if pod.Status.PodIP == "" {
		return Progress{}, fmt.Errorf("pod %s has no IP yet", pod.Name)
	}
	port := p.Port
	if port == 0 {
		port = objects.ProgressPort
	}
	var pr Progress
	url := "http://" + net.JoinHostPort(pod.Status.PodIP, strconv.Itoa(port)) + "/progress"
	if err := getJSON(ctx, p.Client, 2*time.Second, url, 4096, &pr); err != nil {
		return Progress{}, fmt.Errorf("progress: %w", err)
	}
	return checkProgress(pr)
}

// checkProgress refuses a progress report out of bounds (negative, not finite, absurd).
func checkProgress(pr Progress) (Progress, error) {
	const maxSteps, maxSeconds = 1e9, 1e8
	if !within(float64(pr.Step), maxSteps) || !within(float64(pr.Steps), maxSteps) || !within(pr.Seconds, maxSeconds) ||
		!within(pr.SecondsLeft, maxSeconds) || (pr.PSNR != nil && !within(*pr.PSNR, 200)) {
		return Progress{}, fmt.Errorf("progress out of bounds: %+v", pr)
	}
	return pr, nil
}
