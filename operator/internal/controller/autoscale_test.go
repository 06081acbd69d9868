package controller

import (
	"testing"
	"time"

	v1 "instantxr.dev/operator/api/v1alpha1"
)

// stream is a session whose renderers each take workMs per frame: what its encoder would measure with n of
// them (frames mode: they work on different frames at once; the encoder paces at fps).
func stream(n int32, workMs float64, fps int32) Load {
	return Load{DeliveredFPS: min(float64(fps), float64(n)*1000/workMs), FrameWorkMs: workMs, Renderers: n}
}

// run polls the autoscaler every 5 s for d, the renderers' speed given by work(t); it returns the counts.
func run(a v1.Autoscale, fps int32, d time.Duration, work func(time.Duration) float64) []int32 {
	t0 := time.Unix(1e9, 0)
	var cur int32
	last, fewer := t0, time.Time{}
	var seen []int32
	for t := time.Duration(0); t <= d; t += 5 * time.Second {
		dec := decide(a, fps, cur, stream(cur, work(t), fps), last, fewer, t0.Add(t))
		if dec.Changed {
			cur, last = dec.Renderers, t0.Add(t)
		}
		fewer = dec.FewerSince
		seen = append(seen, cur)
	}
	return seen
}

func TestAutoscalerConvergesToTheRenderersThatHoldTheTarget(t *testing.T) {
	a := v1.Autoscale{MinRenderers: 1, MaxRenderers: 8, TargetFPS: 10}
	// 250 ms a frame: 3 renderers hold 12 fps (10 at 83% of their capacity); 2 hold only 8.
	seen := run(a, 30, 5*time.Minute, func(time.Duration) float64 { return 250 })
	if seen[0] != 1 || seen[len(seen)-1] != 3 {
		t.Fatalf("renderers over time %v: want 1 at first, then 3", seen)
	}
	changes := 0
	for i := 1; i < len(seen); i++ {
		if seen[i] != seen[i-1] {
			changes++
		}
	}
	if changes != 1 {
		t.Errorf("renderers over time %v: want one change (1 -> 3), no flapping", seen)
	}
}

func TestAutoscalerGivesBackRenderersOnlyWhenTheRestHoldTheTarget(t *testing.T) {
	a := v1.Autoscale{MinRenderers: 1, MaxRenderers: 8, TargetFPS: 10}
	// The scene gets cheaper after a minute (the viewer walked into a simple corner): 100 ms a frame.
	seen := run(a, 30, 4*time.Minute, func(t time.Duration) float64 {
		if t < time.Minute {
			return 250
		}
		return 100
	})
	if seen[11] != 3 || seen[len(seen)-1] != 2 {
		t.Fatalf("renderers over time %v: want 3 for the first minute, then 2 (10 fps at 50%% of capacity)", seen)
	}
	for i := 12; i < 18; i++ { // until ScaleDownAfter of cheap frames has passed, still 3
		if seen[i] != 3 {
			t.Errorf("renderers over time %v: gave one back %d s after the frames got cheaper", seen, i*5-60)
		}
	}
	// Near the boundary (work that wanders by 10% either side of 235 ms), no flapping.
	jitter := []float64{1.1, 0.9, 1.05, 0.95, 1.0}
	seen = run(a, 30, 10*time.Minute, func(t time.Duration) float64 { return 235 * jitter[int(t/(5*time.Second))%5] })
	changes := 0
	for i := 1; i < len(seen); i++ {
		if seen[i] != seen[i-1] {
			changes++
		}
	}
	if changes > 2 {
		t.Errorf("renderers over time %v: %d changes for a steady load", seen, changes)
	}
}

func TestAutoscalerStopsAtMaxAndSaysWhatTheTargetNeeds(t *testing.T) {
	a := v1.Autoscale{MinRenderers: 1, MaxRenderers: 2, TargetFPS: 10}
	t0 := time.Unix(1e9, 0)
	d := decide(a, 30, 2, stream(2, 250, 30), t0, time.Time{}, t0.Add(time.Minute))
	if d.Renderers != 2 || d.Changed || d.Needed != 3 {
		t.Errorf("max 2 at 250 ms a frame: %+v, want 2 renderers (3 needed)", d)
	}
	// renderers not all connected yet: no judgement on a partial measure
	d = decide(a, 30, 2, Load{DeliveredFPS: 2, FrameWorkMs: 250, Renderers: 1}, t0, time.Time{}, t0.Add(time.Minute))
	if d.Changed {
		t.Errorf("scaled on a measure missing a renderer: %+v", d)
	}
	// bounds moved under a running session
	d = decide(v1.Autoscale{MinRenderers: 4, MaxRenderers: 6}, 30, 2, stream(2, 100, 30), t0, time.Time{}, t0)
	if d.Renderers != 4 || !d.Changed {
		t.Errorf("minRenderers raised to 4: %+v", d)
	}
}

func TestAutoscalerGivesBackRenderersThatNeverCameWhenTheTargetNeedsFewer(t *testing.T) {
	a := v1.Autoscale{MinRenderers: 1, MaxRenderers: 8, TargetFPS: 10}
	t0 := time.Unix(1e9, 0)
	// 6 wanted, 2 never scheduled; frames got cheap (100 ms): 2 would do (at 50%), 4 are running
	partial := Load{DeliveredFPS: 10, FrameWorkMs: 100, Renderers: 4}
	if d := decide(a, 30, 6, partial, t0, time.Time{}, t0.Add(10*time.Second)); d.Changed {
		t.Errorf("changed %s after the last change: %+v", 10*time.Second, d)
	}
	if d := decide(a, 30, 6, partial, t0, time.Time{}, t0.Add(ScaleDownAfter)); !d.Changed || d.Renderers != 4 {
		t.Errorf("6 wanted, 4 running, 2 needed: %+v, want 4 (what runs; the rest after a full measure)", d)
	}
	// still needing all of them: it waits
	busy := Load{DeliveredFPS: 6, FrameWorkMs: 500, Renderers: 4}
	if d := decide(a, 30, 6, busy, t0, time.Time{}, t0.Add(time.Hour)); d.Changed {
		t.Errorf("gave back renderers the target needs: %+v", d)
	}
}
