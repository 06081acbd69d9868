package controller

import (
	"context"
	"encoding/json"
	"fmt"
	"io"
	"math"
	"net/http"
	"time"
)

// getJSON reads at most limit bytes of JSON from url into v, within timeout (the client's own, if given):
// how the operator asks its workloads how they are (encoders, train pods).
func getJSON(ctx context.Context, c *http.Client, timeout time.Duration, url string, limit int64, v any) error {
	if c == nil {
		c = direct(timeout)
	}
	req, err := http.NewRequestWithContext(ctx, http.MethodGet, url, nil)
	if err != nil {
		return err
	}
	resp, err := c.Do(req)
	if err != nil {
		return err
	}
	defer resp.Body.Close()
	if resp.StatusCode != http.StatusOK {
		return fmt.Errorf("HTTP %d", resp.StatusCode)
	}
	return json.NewDecoder(io.LimitReader(resp.Body, limit)).Decode(v)
}

// within says v is a number in [0, hi] (not NaN): what a workload reports is checked before it is kept.
func within(v, hi float64) bool { return !math.IsNaN(v) && v >= 0 && v <= hi }

// direct is a client for pod and Service addresses: no proxy (a pod IP is no proxy's business, and the
// tokens sent to warm renderers must not pass one), no redirects (a workload cannot send the operator
// anywhere else), and a deadline.
func direct(timeout time.Duration) *http.Client {
	return &http.Client{Timeout: timeout, Transport: directTransport,
		CheckRedirect: func(*http.Request, []*http.Request) error { return http.ErrUseLastResponse }}
}

var directTransport = &http.Transport{Proxy: nil, MaxIdleConnsPerHost: 1, IdleConnTimeout: 30 * time.Second}
