package controller

import (
	"fmt"
	"math"
	"time"

	v1 "instantxr.dev/operator/api/v1alpha1"
)

// The autoscaler's model: in frames mode renderers work on different frames at once, so N renderers whose
// frames each take W ms of render work hold at most N * 1000 / W fps. It asks for enough renderers to run
// them at UpUtilisation of that bound, and gives one back only when the rest would still run below
// DownUtilisation: the gap between the two is the hysteresis that keeps it from flapping.
const (
	UpUtilisation   = 0.85
	DownUtilisation = 0.70
	// ScaleUpAfter and ScaleDownAfter: how long since the last change before the next (the new renderers'
	// frames must show in the measure first); scaling down also needs the target held that long.
	ScaleUpAfter   = 10 * time.Second
	ScaleDownAfter = 30 * time.Second
)

// Load is what the encoder measured over its last few seconds.
type Load struct {
	DeliveredFPS float64
	FrameWorkMs  float64 // render time per frame, summed over its parts; 0: no frames yet
	Renderers    int32   // renderers connected to the encoder
}

// Decision is the autoscaler's answer: how many renderers, and why.
type Decision struct {
	Renderers int32
	Changed   bool
	Needed    int32 // what the target needs, before the maximum
	Reason    string
	// FewerSince is since when fewer renderers would have done (zero: not now); kept in status for the
	// next decision, so a moment of cheap frames gives nothing back.
	FewerSince time.Time
}

// renderersFor is how many renderers hold fps at utilisation, given W ms of work per frame.
func renderersFor(fps, workMs, utilisation float64) int32 {
	return int32(math.Ceil(fps * workMs / 1000 / utilisation))
}

// decide is the next renderer count for a session now running cur renderers (0: not started), changed last
// at lastScaled, with fewer renderers enough since fewerSince (zero: they were not).
func decide(a v1.Autoscale, fps int32, cur int32, load Load, lastScaled, fewerSince, now time.Time) Decision {
	target := float64(a.TargetFPS)
	if target == 0 {
		target = float64(fps)
	}
	lo, hi := max(a.MinRenderers, 1), a.MaxRenderers
	clamp := func(n int32) int32 { return min(max(n, lo), hi) }
	if cur == 0 {
		return Decision{Renderers: lo, Changed: true, Needed: lo, Reason: "starting at minRenderers"}
	}
	if cur < lo || cur > hi {
		return Decision{Renderers: clamp(cur), Changed: true, Needed: clamp(cur), Reason: "bounds changed"}
	}
	if load.FrameWorkMs <= 0 {
		return Decision{Renderers: cur, Needed: cur, Reason: "waiting for frames", FewerSince: fewerSince}
	}
	up := renderersFor(target, load.FrameWorkMs, UpUtilisation)
	down := renderersFor(target, load.FrameWorkMs, DownUtilisation)
	since := now.Sub(lastScaled)
	if load.Renderers < cur { // some never came (unschedulable, say): judge nothing on a partial measure, but
		// give back what the target does not need, once the last change has had its time
		why := fmt.Sprintf("%d of %d renderers running", load.Renderers, cur)
		if n := clamp(max(down, load.Renderers)); n < cur && since >= ScaleDownAfter {
			return Decision{Renderers: n, Changed: true, Needed: up, Reason: why + "; fewer will do"}
		}
		return Decision{Renderers: cur, Needed: cur, Reason: why + ": waiting for every renderer's frames"}
	}
	why := fmt.Sprintf("%.0f fps needs %d renderers at %.0f ms of work per frame (delivering %.1f fps with %d)",
		target, up, load.FrameWorkMs, load.DeliveredFPS, cur)
	if up > cur && cur < hi {
		if since < ScaleUpAfter {
			return Decision{Renderers: cur, Needed: up, Reason: why}
		}
		return Decision{Renderers: clamp(up), Changed: true, Needed: up, Reason: why}
	}
	if down >= cur || cur == lo || load.DeliveredFPS < 0.95*target {
		return Decision{Renderers: cur, Needed: up, Reason: why}
	}
	if fewerSince.IsZero() {
		fewerSince = now
	}
	if now.Sub(fewerSince) < ScaleDownAfter || since < ScaleDownAfter {
		return Decision{Renderers: cur, Needed: up, Reason: why, FewerSince: fewerSince}
	}
	return Decision{Renderers: clamp(max(down, cur-1)), Changed: true, Needed: up, Reason: why}
}
