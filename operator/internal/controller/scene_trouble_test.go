package controller

import (
	"context"
	"strings"
	"testing"
	"time"

	batchv1 "k8s.io/api/batch/v1"
	corev1 "k8s.io/api/core/v1"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"

	v1 "instantxr.dev/operator/api/v1alpha1"
)

// A stage's pod trouble reaches the Scene through the operator's watch on its pods (nothing else wakes a
// Scene whose Job has not changed: without the watch these tests fail), so it shows as soon as the pod
// reports it; the tests wait with waitFor's budget, and never time it.

// jobPod makes a pod of job as the Job controller would, with status as the kubelet (or scheduler) reports it.
func jobPod(t *testing.T, job *batchv1.Job, name string, st corev1.PodStatus) *corev1.Pod {
	t.Helper()
	c := job.Spec.Template.Spec.Containers[0]
	pod := &corev1.Pod{
		ObjectMeta: metav1.ObjectMeta{Namespace: job.Namespace, Name: name, Labels: podLabels(job)},
		Spec: corev1.PodSpec{RestartPolicy: corev1.RestartPolicyNever,
			Containers: []corev1.Container{{Name: c.Name, Image: c.Image, Resources: c.Resources}}},
	}
	must(t, k8s.Create(context.Background(), pod))
	setPodStatus(t, pod, st)
	return pod
}

func setPodStatus(t *testing.T, pod *corev1.Pod, st corev1.PodStatus) {
	t.Helper()
	pod.Status = st
	must(t, k8s.Status().Update(context.Background(), pod))
}

func unschedulable(msg string) corev1.PodStatus {
	return corev1.PodStatus{Phase: corev1.PodPending, Conditions: []corev1.PodCondition{{Type: corev1.PodScheduled,
		Status: corev1.ConditionFalse, Reason: corev1.PodReasonUnschedulable, Message: msg}}}
}

func waiting(container, reason, msg string) corev1.PodStatus {
	return corev1.PodStatus{Phase: corev1.PodPending, ContainerStatuses: []corev1.ContainerStatus{{Name: container,
		State: corev1.ContainerState{Waiting: &corev1.ContainerStateWaiting{Reason: reason, Message: msg}}}}}
}

func running(container string) corev1.PodStatus {
	return corev1.PodStatus{Phase: corev1.PodRunning, PodIP: "10.0.0.7", ContainerStatuses: []corev1.ContainerStatus{
		{Name: container, Ready: true, State: corev1.ContainerState{Running: &corev1.ContainerStateRunning{}}}}}
}

func oomKilled(container string) corev1.PodStatus {
	now := metav1.Now()
	return corev1.PodStatus{Phase: corev1.PodFailed, ContainerStatuses: []corev1.ContainerStatus{{Name: container,
		State: corev1.ContainerState{Terminated: &corev1.ContainerStateTerminated{ExitCode: 137, Reason: "OOMKilled",
			StartedAt: now, FinishedAt: now}}}}}
}

// waitTrouble waits (a budget) for the Scene's phase, and checks the stage condition's reason
// and message.
func waitTrouble(t *testing.T, ns, name, cond, phase, reason, inMessage string) {
	t.Helper()
	s := waitFor(t, func() *v1.Scene { return &v1.Scene{} }, ns, name, "phase "+phase, func(s *v1.Scene) bool {
		return s.Status.Phase == phase
	})
	c := condition(s.Status.Conditions, cond)
	if c.Status != metav1.ConditionFalse || c.Reason != reason || !strings.Contains(c.Message, inMessage) {
		t.Errorf("phase %s: %s is %+v, want reason %s with %q", phase, cond, c, reason, inMessage)
	}
}

func TestAStuckStagePodSaysWhyWithinSeconds(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	must(t, k8s.Create(context.Background(), newScene(ns, "stuck")))
	job := stageJob(t, ns, "stuck", "fetch")
	c := job.Spec.Template.Spec.Containers[0].Name

	pod := jobPod(t, job, job.Name+"-a", unschedulable("0/1 nodes are available: 1 Insufficient nvidia.com/gpu."))
	waitTrouble(t, ns, "stuck", v1.PhotosReady, "Pending: Unschedulable", "Unschedulable", "Insufficient nvidia.com/gpu")
	expectEvents(t, ns, "stuck", "StageTrouble")

	setPodStatus(t, pod, waiting(c, "ImagePullBackOff", `Back-off pulling image "registry.example/instantxr/renderer:1"`))
	waitTrouble(t, ns, "stuck", v1.PhotosReady, "Pending: ImagePullBackOff", "ImagePullBackOff", "Back-off pulling image")

	setPodStatus(t, pod, running(c))
	waitTrouble(t, ns, "stuck", v1.PhotosReady, v1.PhaseFetching, "Running", "running")

	// OOMKilled: the Job will retry; until the retry's pod starts, the kill is what the Scene shows.
	setPodStatus(t, pod, oomKilled(c))
	waitTrouble(t, ns, "stuck", v1.PhotosReady, "Fetching: OOMKilled", "OOMKilled", "more memory than its limit")
	retry := jobPod(t, job, job.Name+"-b", running(c))
	waitTrouble(t, ns, "stuck", v1.PhotosReady, v1.PhaseFetching, "Running", "running")

	// The retry is killed too and the Job gives up: the failure says OOMKilled, not the Job's backoff.
	setPodStatus(t, retry, oomKilled(c))
	job = get(t, &batchv1.Job{}, ns, job.Name)
	now := metav1.Now()
	job.Status.StartTime, job.Status.Failed = &now, 2
	job.Status.Conditions = []batchv1.JobCondition{
		{Type: batchv1.JobFailureTarget, Status: corev1.ConditionTrue, Reason: "BackoffLimitExceeded", LastTransitionTime: now},
		{Type: batchv1.JobFailed, Status: corev1.ConditionTrue, Reason: "BackoffLimitExceeded", LastTransitionTime: now}}
	must(t, k8s.Status().Update(context.Background(), job))
	waitTrouble(t, ns, "stuck", v1.PhotosReady, v1.PhaseFailed, "OOMKilled", "more memory than its limit")
}

func TestAStageRunPastItsDeadlineSaysSo(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	s := newScene(ns, "slow")
	s.Spec.Training.Deadline = &metav1.Duration{Duration: 3 * time.Minute}
	must(t, k8s.Create(context.Background(), s))
	finishJob(t, stageJob(t, ns, "slow", "fetch"), 0, `{}`)
	finishJob(t, stageJob(t, ns, "slow", "reconstruct"), 0, `{"registered": 24}`)
	job := stageJob(t, ns, "slow", "train")
	if d := job.Spec.ActiveDeadlineSeconds; d == nil || *d != 180 {
		t.Fatalf("train job's activeDeadlineSeconds %v, want 180 (spec.training.deadline)", d)
	}
	now := metav1.Now()
	job.Status.StartTime = &now
	job.Status.Conditions = []batchv1.JobCondition{
		{Type: batchv1.JobFailureTarget, Status: corev1.ConditionTrue, Reason: "DeadlineExceeded", LastTransitionTime: now},
		{Type: batchv1.JobFailed, Status: corev1.ConditionTrue, Reason: "DeadlineExceeded",
			Message: "Job was active longer than specified deadline", LastTransitionTime: now}}
	must(t, k8s.Status().Update(context.Background(), job))
	waitTrouble(t, ns, "slow", v1.Trained, v1.PhaseFailed, "DeadlineExceeded", "deadline of 3m0s")
}

func TestTrainingProgressShowsInStatusWhileItRuns(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	must(t, k8s.Create(context.Background(), newScene(ns, "live")))
	s := waitScene(t, ns, "live", "conditions", func(s *v1.Scene) bool { return len(s.Status.Conditions) >= 5 })
	if c := condition(s.Status.Conditions, v1.Trained); c.Status != metav1.ConditionUnknown {
		t.Errorf("before training, Trained is %+v: want Unknown", c)
	}
	finishJob(t, stageJob(t, ns, "live", "fetch"), 0, `{}`)
	finishJob(t, stageJob(t, ns, "live", "reconstruct"), 0, `{"registered": 24}`)
	job := stageJob(t, ns, "live", "train")
	psnr := 21.337
	progress.set(ns, job.Name+"-a", Progress{Step: 500, Steps: 2000, PSNR: &psnr, Seconds: 30, SecondsLeft: 90})
	jobPod(t, job, job.Name+"-a", running(job.Spec.Template.Spec.Containers[0].Name))
	s = waitScene(t, ns, "live", "progress", func(s *v1.Scene) bool {
		return s.Status.Progress != nil && s.Status.Progress.Step == 500
	})
	p := s.Status.Progress
	if p.Steps != 2000 || p.PSNR != 21.34 || p.ElapsedSeconds != 30 || p.SecondsLeft != 90 || s.Status.Job != job.Name {
		t.Errorf("progress %+v, job %q: want 500 of 2000 steps, 21.34 dB, 30 s in, 90 s left, job %s", p, s.Status.Job, job.Name)
	}
	// read again on the reconciler's own rhythm (no event needed)
	progress.set(ns, job.Name+"-a", Progress{Step: 1500, Steps: 2000, PSNR: &psnr, Seconds: 90, SecondsLeft: 30})
	waitScene(t, ns, "live", "progress moves on", func(s *v1.Scene) bool {
		return s.Status.Progress != nil && s.Status.Progress.Step == 1500
	})
	finishJob(t, job, 0, `{"steps": 2000, "val_psnr": 24.1, "train_seconds": 120}`)
	waitScene(t, ns, "live", "progress cleared once trained", func(s *v1.Scene) bool {
		return condition(s.Status.Conditions, v1.Trained).Status == metav1.ConditionTrue && s.Status.Progress == nil
	})
}
