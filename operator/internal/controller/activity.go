package controller

import (
	"context"
	"encoding/json"
	"fmt"
	"io"
	"math"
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
	c := p.Client
	if c == nil {
		c = &http.Client{Timeout: 3 * time.Second}
	}
	base := p.BaseURL
	if base == nil {
		base = ClusterURL
	}
	req, err := http.NewRequestWithContext(ctx, http.MethodGet, base(x)+"/healthz", nil)
	if err != nil {
		return Activity{}, err
	}
	resp, err := c.Do(req)
	if err != nil {
		return Activity{}, err
	}
	defer resp.Body.Close()
	if resp.StatusCode != http.StatusOK {
		return Activity{}, fmt.Errorf("encoder status: HTTP %d", resp.StatusCode)
	}
	var a Activity
	if err := json.NewDecoder(io.LimitReader(resp.Body, 1<<20)).Decode(&a); err != nil {
		return Activity{}, fmt.Errorf("encoder status: %w", err)
	}
	ok := func(v, hi float64) bool { return !math.IsNaN(v) && v >= 0 && v <= hi }
	if !ok(float64(a.Clients), 1e6) || !ok(float64(a.Renderers), 1e4) || !ok(a.DeliveredFPS, 1000) ||
		!ok(a.FrameWorkMs, 1e7) {
		return Activity{}, fmt.Errorf("encoder status out of bounds: %+v", a)
	}
	return a, nil
}
