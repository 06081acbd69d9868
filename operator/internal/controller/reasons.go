package controller

import (
	corev1 "k8s.io/api/core/v1"
	"k8s.io/apimachinery/pkg/runtime"
	"k8s.io/client-go/tools/events"
)

// Reason is an event's reason: one of the constants below, so the events a user filters on
// (`kubectl get events --field-selector reason=StageFailed`) are a fixed, documented set.
type Reason string

// Events of a Scene.
const (
	ReasonStageStarted   Reason = "StageStarted"
	ReasonStageSucceeded Reason = "StageSucceeded"
	ReasonStageFailed    Reason = "StageFailed"
	ReasonStageTrouble   Reason = "StageTrouble" // a stage's pod is stuck: unschedulable, image, memory
	ReasonSceneReady     Reason = "Ready"
)

// Events of an XRSession.
const (
	ReasonSessionSceneReady Reason = "SceneReady"
	ReasonTokenCreated      Reason = "TokenCreated"
	ReasonPodTrouble        Reason = "PodTrouble" // an encoder or renderer pod is stuck
	ReasonEnded             Reason = "Ended"
	ReasonScaled            Reason = "Scaled"  // the autoscaler changed the number of renderers
	ReasonClaimed           Reason = "Claimed" // a warm renderer of the Scene's pool joined the session
	ReasonPhaseReady        Reason = "PhaseReady"
	ReasonPhaseIdle         Reason = "PhaseIdle"
	ReasonPhaseStarting     Reason = "PhaseStarting"
)

// phaseReason is the event a session's move into phase gives.
var phaseReason = map[string]Reason{"Ready": ReasonPhaseReady, "Idle": ReasonPhaseIdle, "Starting": ReasonPhaseStarting}

// emit records an event about obj (related: the Job or pod it concerns, or nil).
func emit(rec events.EventRecorder, obj, related runtime.Object, warning bool, reason Reason, action, note string,
	args ...any) {
	typ := corev1.EventTypeNormal
	if warning {
		typ = corev1.EventTypeWarning
	}
	rec.Eventf(obj, related, typ, string(reason), action, note, args...)
}
