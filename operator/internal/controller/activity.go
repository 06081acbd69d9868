package controller

import (
	"context"
	"fmt"
	"net/http"
	"time"

	v1 "instantxr.dev/operator/api/v1alpha1"
	"instantxr.dev/operator/internal/objects"
)

// Activity is what a session's encoder says of its viewers and its pace (its GET /healthz: counts and
// rates only, no token needed).
type Activity struct {
	Clients      int32   `json:"clients"`
	Renderers    int32   `json:"renderers"`
	IdleSeconds  float64 `json:"idle_seconds"`
	DeliveredFPS float64 `json:"delivered_fps"`
	FrameWorkMs  float64 `json:"frame_work_ms"`
}

// ActivityProbe asks a session's encoder who is watching.
type ActivityProbe interface {
	Activity(ctx context.Context, x *v1.XRSession) (Activity, error)
}

// HTTPProbe reads the encoder's /healthz over HTTP; BaseURL maps a session to its encoder (in-cluster DNS
// by default).
type HTTPProbe struct {
	Client  *http.Client
	BaseURL func(x *v1.XRSession) string
}

// ClusterURL is the encoder Service's in-cluster address.
func ClusterURL(x *v1.XRSession) string {
	return fmt.Sprintf("http://%s.%s.svc:%d", objects.EncoderName(x), x.Namespace, objects.EncoderPort)
}

func (p HTTPProbe) Activity(ctx context.Context, x *v1.XRSession) (Activity, error) {
	base := p.BaseURL
	if base == nil {
		base = ClusterURL
	}
	var a Activity
	if err := getJSON(ctx, p.Client, 3*time.Second, base(x)+"/healthz", 1<<20, &a); err != nil {
		return Activity{}, fmt.Errorf("encoder status: %w", err)
	}
	if !within(float64(a.Clients), 1e6) || !within(float64(a.Renderers), 1e4) || !within(a.DeliveredFPS, 1000) ||
		!within(a.FrameWorkMs, 1e7) {
		return Activity{}, fmt.Errorf("encoder status out of bounds: %+v", a)
	}
	return a, nil
}
