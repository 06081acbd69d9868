package controller

import (
	"fmt"
	"sort"

	corev1 "k8s.io/api/core/v1"
)

// Trouble is why a workload's pod is not getting on, in the words the kubelet and scheduler used: its reason
// becomes the condition's (Unschedulable, ImagePullBackOff, CrashLoopBackOff, OOMKilled ...).
type Trouble struct {
	Reason  string
	Message string
	Pending bool // the pod never started (scheduling, image)
}

// waitingTrouble are the container waiting reasons that do not clear by themselves.
var waitingTrouble = map[string]bool{
	"ImagePullBackOff": true, "ErrImagePull": true, "InvalidImageName": true, "ErrImageNeverPull": true,
	"CreateContainerConfigError": true, "CreateContainerError": true, "CrashLoopBackOff": true,
	"RunContainerError": true,
}

// podTrouble is the trouble of the first live pod (by name) that has one. With none live (a Job between a
// failed pod and its retry), the newest finished pod's: an OOMKilled pod shows until its retry starts.
func podTrouble(pods []corev1.Pod) *Trouble {
	sorted := append([]corev1.Pod(nil), pods...)
	sort.Slice(sorted, func(i, j int) bool { return sorted[i].Name < sorted[j].Name })
	var newestDone *corev1.Pod
	live := false
	for i := range sorted {
		p := &sorted[i]
		if p.DeletionTimestamp != nil {
			continue
		}
		if p.Status.Phase == corev1.PodFailed || p.Status.Phase == corev1.PodSucceeded {
			if newestDone == nil || p.CreationTimestamp.After(newestDone.CreationTimestamp.Time) {
				newestDone = p
			}
			continue
		}
		live = true
		if t := troubleOf(p); t != nil {
			return t
		}
	}
	if !live && newestDone != nil {
		return troubleOf(newestDone)
	}
	return nil
}

func troubleOf(p *corev1.Pod) *Trouble {
	for _, c := range p.Status.Conditions {
		if c.Type == corev1.PodScheduled && c.Status == corev1.ConditionFalse && c.Reason == corev1.PodReasonUnschedulable {
			return &Trouble{Reason: "Unschedulable", Message: "pod " + p.Name + ": " + c.Message, Pending: true}
		}
	}
	statuses := append(append([]corev1.ContainerStatus(nil), p.Status.InitContainerStatuses...), p.Status.ContainerStatuses...)
	for _, cs := range statuses {
		if w := cs.State.Waiting; w != nil && waitingTrouble[w.Reason] {
			msg := fmt.Sprintf("pod %s, container %s: %s", p.Name, cs.Name, w.Message)
			if t := cs.LastTerminationState.Terminated; w.Reason == "CrashLoopBackOff" && t != nil {
				msg = fmt.Sprintf("pod %s, container %s restarted %d times, last %s (exit %d)", p.Name, cs.Name,
					cs.RestartCount, t.Reason, t.ExitCode)
			}
			return &Trouble{Reason: w.Reason, Message: msg, Pending: p.Status.Phase == corev1.PodPending &&
				w.Reason != "CrashLoopBackOff"}
		}
		last := cs.LastTerminationState.Terminated
		if cs.Ready && cs.State.Running != nil {
			last = nil // killed once, running again: past trouble, not this pod's now
		}
		for _, t := range []*corev1.ContainerStateTerminated{cs.State.Terminated, last} {
			if t != nil && t.Reason == "OOMKilled" {
				return &Trouble{Reason: "OOMKilled", Message: fmt.Sprintf("pod %s, container %s was killed for "+
					"using more memory than its limit%s", p.Name, cs.Name, memoryLimit(p, cs.Name))}
			}
		}
	}
	if p.Status.Phase == corev1.PodFailed && p.Status.Reason == "DeadlineExceeded" {
		return &Trouble{Reason: "DeadlineExceeded", Message: "pod " + p.Name + ": " + p.Status.Message}
	}
	return nil
}

func memoryLimit(p *corev1.Pod, container string) string {
	for _, c := range append(append([]corev1.Container(nil), p.Spec.InitContainers...), p.Spec.Containers...) {
		if q, ok := c.Resources.Limits[corev1.ResourceMemory]; ok && c.Name == container {
			return " (" + q.String() + ")"
		}
	}
	return ""
}
