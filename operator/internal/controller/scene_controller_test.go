package controller

import (
	"context"
	"fmt"
	"strings"
	"testing"
	"time"

	batchv1 "k8s.io/api/batch/v1"
	corev1 "k8s.io/api/core/v1"
	eventsv1 "k8s.io/api/events/v1"
	"k8s.io/apimachinery/pkg/api/meta"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
	"k8s.io/apimachinery/pkg/types"
	"sigs.k8s.io/controller-runtime/pkg/client"
	"sigs.k8s.io/controller-runtime/pkg/metrics"

	v1 "instantxr.dev/operator/api/v1alpha1"
	"instantxr.dev/operator/internal/objects"
)

const testSHA = "0123456789abcdef0123456789abcdef0123456789abcdef0123456789abcdef"

func newScene(ns, name string) *v1.Scene {
	steps := int64(2000)
	return &v1.Scene{
		ObjectMeta: metav1.ObjectMeta{Namespace: ns, Name: name},
		Spec: v1.SceneSpec{
			Photos:   v1.PhotoSource{URL: "https://photos.example/room.tar.gz", SHA256: testSHA},
			Training: v1.TrainingBudget{Steps: &steps},
		},
	}
}

// stageJob waits for the Job of a stage and returns it.
func stageJob(t *testing.T, ns, scene, stage string) *batchv1.Job {
	t.Helper()
	var job *batchv1.Job
	eventually(t, 10*time.Second, "the "+stage+" job", func() error {
		var list batchv1.JobList
		if err := k8s.List(context.Background(), &list, client.InNamespace(ns),
			client.MatchingLabels{"instantxr.dev/scene": scene, "instantxr.dev/stage": stage}); err != nil {
			return err
		}
		for i := range list.Items {
			if jobState(&list.Items[i]) == "" {
				job = &list.Items[i]
				return nil
			}
		}
		return fmt.Errorf("%d %s jobs, none running", len(list.Items), stage)
	})
	return job
}

// finishJob does what the Job controller and kubelet would: a pod that ran the job's container and ended with
// exit code `code` and termination message `msg`, then the Job's status.
func finishJob(t *testing.T, job *batchv1.Job, code int32, msg string) {
	t.Helper()
	ctx := context.Background()
	c := job.Spec.Template.Spec.Containers[0]
	pod := &corev1.Pod{
		ObjectMeta: metav1.ObjectMeta{Namespace: job.Namespace, Name: job.Name + "-pod", Labels: podLabels(job)},
		Spec: corev1.PodSpec{RestartPolicy: corev1.RestartPolicyNever,
			Containers: []corev1.Container{{Name: c.Name, Image: c.Image}}},
	}
	must(t, k8s.Create(ctx, pod))
	now := metav1.Now()
	pod.Status = corev1.PodStatus{Phase: map[bool]corev1.PodPhase{true: corev1.PodSucceeded, false: corev1.PodFailed}[code == 0],
		ContainerStatuses: []corev1.ContainerStatus{{Name: c.Name, Image: c.Image, ImageID: "sha256:" + testSHA,
			State: corev1.ContainerState{Terminated: &corev1.ContainerStateTerminated{ExitCode: code, Message: msg,
				StartedAt: now, FinishedAt: now, Reason: map[bool]string{true: "Completed", false: "Error"}[code == 0]}}}}}
	must(t, k8s.Status().Update(ctx, pod))

	start := metav1.NewTime(time.Now().Add(-time.Minute))
	job.Status.StartTime = &start
	if code == 0 {
		job.Status.Succeeded = 1
		job.Status.CompletionTime = &now
		job.Status.Conditions = []batchv1.JobCondition{
			{Type: batchv1.JobSuccessCriteriaMet, Status: corev1.ConditionTrue, LastTransitionTime: now},
			{Type: batchv1.JobComplete, Status: corev1.ConditionTrue, LastTransitionTime: now}}
	} else {
		job.Status.Failed = 3
		job.Status.Conditions = []batchv1.JobCondition{
			{Type: batchv1.JobFailureTarget, Status: corev1.ConditionTrue, Reason: "BackoffLimitExceeded",
				Message: "Job has reached the specified backoff limit", LastTransitionTime: now},
			{Type: batchv1.JobFailed, Status: corev1.ConditionTrue, Reason: "BackoffLimitExceeded",
				Message: "Job has reached the specified backoff limit", LastTransitionTime: now}}
	}
	must(t, k8s.Status().Update(ctx, job))
}

// podLabels are a Job pod's labels, as the Job controller sets them: the template's and the Job's name.
func podLabels(job *batchv1.Job) map[string]string {
	l := map[string]string{batchv1.JobNameLabel: job.Name}
	for k, v := range job.Spec.Template.Labels {
		l[k] = v
	}
	return l
}

func must(t *testing.T, err error) {
	t.Helper()
	if err != nil {
		t.Fatal(err)
	}
}

func getScene(t *testing.T, ns, name string) *v1.Scene { return get(t, &v1.Scene{}, ns, name) }

func waitScene(t *testing.T, ns, name, what string, ok func(*v1.Scene) bool) *v1.Scene {
	t.Helper()
	return waitFor(t, func() *v1.Scene { return &v1.Scene{} }, ns, name, what, ok)
}

func condition(s []metav1.Condition, typ string) metav1.Condition {
	if c := meta.FindStatusCondition(s, typ); c != nil {
		return *c
	}
	return metav1.Condition{}
}

func jobsOf(t *testing.T, ns, scene string) []batchv1.Job {
	var list batchv1.JobList
	must(t, k8s.List(context.Background(), &list, client.InNamespace(ns), client.MatchingLabels{"instantxr.dev/scene": scene}))
	return list.Items
}

func TestSceneRunsItsStagesInOrderAndReportsMetrics(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	must(t, k8s.Create(context.Background(), newScene(ns, "room")))

	fetch := stageJob(t, ns, "room", "fetch")
	var pvc corev1.PersistentVolumeClaim
	must(t, k8s.Get(context.Background(), types.NamespacedName{Namespace: ns, Name: "room-data"}, &pvc))
	if got := pvc.Spec.Resources.Requests.Storage().String(); got != "10Gi" {
		t.Errorf("volume size %s, want the default 10Gi", got)
	}
	args := strings.Join(fetch.Spec.Template.Spec.Containers[0].Args, " ")
	if !strings.Contains(args, "fetch https://photos.example/room.tar.gz --sha256 "+testSHA) {
		t.Errorf("fetch runs %q", args)
	}
	s := waitScene(t, ns, "room", "fetching", func(s *v1.Scene) bool { return s.Status.Phase == v1.PhaseFetching })
	if c := condition(s.Status.Conditions, v1.Ready); c.Status != metav1.ConditionFalse {
		t.Errorf("Ready while fetching: %+v", c)
	}
	if len(jobsOf(t, ns, "room")) != 1 {
		t.Fatal("a later stage started before fetch finished")
	}
	finishJob(t, fetch, 0, `{"photos": 24}`)

	recon := stageJob(t, ns, "room", "reconstruct")
	waitScene(t, ns, "room", "PhotosReady", func(s *v1.Scene) bool {
		return condition(s.Status.Conditions, v1.PhotosReady).Status == metav1.ConditionTrue &&
			s.Status.Phase == v1.PhaseReconstructing
	})
	finishJob(t, recon, 0, `{"registered": 23}`)

	train := stageJob(t, ns, "room", "train")
	if a := strings.Join(train.Spec.Template.Spec.Containers[0].Args, " "); !strings.Contains(a, "--steps 2000") {
		t.Errorf("train runs %q", a)
	}
	finishJob(t, train, 0, `{"steps": 2000, "val_psnr": 25.12, "train_seconds": 118.5}`)

	s = waitScene(t, ns, "room", "Ready", func(s *v1.Scene) bool { return s.Status.Phase == v1.PhaseReady })
	m := s.Status.Metrics
	if m == nil || m.RegisteredImages != 23 || m.PSNR != 25.12 || m.Steps != 2000 || m.TrainingSeconds != 118.5 {
		t.Errorf("metrics %+v", m)
	}
	if !strings.HasPrefix(s.Status.Artifact, "pvc://room-data/scene-") {
		t.Errorf("artifact %q", s.Status.Artifact)
	}
	for _, typ := range []string{v1.PhotosReady, v1.PosesReady, v1.Trained, v1.AssetsReady, v1.Ready} {
		if c := condition(s.Status.Conditions, typ); c.Status != metav1.ConditionTrue || c.ObservedGeneration != s.Generation {
			t.Errorf("condition %s: %+v", typ, c)
		}
	}
	if c := condition(s.Status.Conditions, v1.AssetsReady); c.Reason != "NoAssets" {
		t.Errorf("no assets: the stage should be skipped, got %+v", c)
	}
	if s.Status.ObservedGeneration != s.Generation {
		t.Errorf("observedGeneration %d of %d", s.Status.ObservedGeneration, s.Generation)
	}
	if n := len(jobsOf(t, ns, "room")); n != 3 {
		t.Errorf("%d jobs, want fetch, reconstruct and train", n)
	}
	expectEvents(t, ns, "room", "StageStarted", "StageSucceeded", "Ready")
	if n := counter(t, "instantxr_scene_stage_jobs_total", "train", "succeeded"); n < 1 {
		t.Errorf("metric: %v train jobs succeeded", n)
	}
}

func TestPosesGivenSkipReconstructionAndSpecChangesRerunOnlyWhatTheyReach(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	sc := newScene(ns, "posed")
	sc.Spec.Photos.HasPoses = true
	must(t, k8s.Create(context.Background(), sc))
	finishJob(t, stageJob(t, ns, "posed", "fetch"), 0, `{}`)
	train := stageJob(t, ns, "posed", "train")
	if ic := train.Spec.Template.Spec.InitContainers; len(ic) != 1 || ic[0].Args[0] != "reconstruct" {
		t.Errorf("the train job should import the given poses first: %+v", ic)
	}
	s := waitScene(t, ns, "posed", "PosesReady by the photos", func(s *v1.Scene) bool {
		return condition(s.Status.Conditions, v1.PosesReady).Reason == "PosesGiven"
	})
	finishJob(t, train, 0, `{"steps": 2000, "val_psnr": 24.0, "train_seconds": 60, "registered": 24}`)
	s = waitScene(t, ns, "posed", "Ready", func(s *v1.Scene) bool { return s.Status.Phase == v1.PhaseReady })
	if s.Status.Metrics.RegisteredImages != 24 {
		t.Errorf("the posed photos' count comes from training when SfM is skipped: %+v", s.Status.Metrics)
	}
	firstArtifact := s.Status.Artifact
	for _, j := range jobsOf(t, ns, "posed") {
		if j.Labels["instantxr.dev/stage"] == "reconstruct" {
			t.Fatal("SfM ran although the photos carry poses")
		}
	}

	// A new training budget: only training reruns (fetch is not repeated), into a new artifact folder.
	steps := int64(4000)
	s.Spec.Training.Steps = &steps
	must(t, k8s.Update(context.Background(), s))
	train2 := stageJob(t, ns, "posed", "train")
	waitScene(t, ns, "posed", "not Ready while retraining", func(s *v1.Scene) bool {
		return condition(s.Status.Conditions, v1.Ready).Status == metav1.ConditionFalse && s.Status.Phase == v1.PhaseTraining
	})
	finishJob(t, train2, 0, `{"steps": 4000, "val_psnr": 26.0, "train_seconds": 120}`)
	s = waitScene(t, ns, "posed", "Ready again", func(s *v1.Scene) bool {
		return s.Status.Phase == v1.PhaseReady && s.Status.ObservedGeneration == s.Generation
	})
	if s.Status.Artifact == firstArtifact || s.Status.Metrics.PSNR != 26.0 {
		t.Errorf("retrained artifact %q (was %q), metrics %+v", s.Status.Artifact, firstArtifact, s.Status.Metrics)
	}
	count := map[string]int{}
	for _, j := range jobsOf(t, ns, "posed") {
		count[j.Labels["instantxr.dev/stage"]]++
	}
	if count["fetch"] != 1 || count["train"] != 2 {
		t.Errorf("jobs per stage %v: fetch once, train twice", count)
	}

	// An asset added: only the assets stage runs; training is not repeated.
	s.Spec.Assets = []v1.Asset{{Name: "cube", Source: "https://assets.example/cube.glb",
		Transform: v1.Transform{Translation: []float64{0, 0.74, 0}}}}
	must(t, k8s.Update(context.Background(), s))
	assets := stageJob(t, ns, "posed", "assets")
	if a := strings.Join(assets.Spec.Template.Spec.Containers[0].Args, " "); !strings.Contains(a, `"name":"cube"`) {
		t.Errorf("assets runs %q", a)
	}
	finishJob(t, assets, 0, `{}`)
	s = waitScene(t, ns, "posed", "Ready with the asset", func(s *v1.Scene) bool {
		return s.Status.Phase == v1.PhaseReady && s.Status.ObservedGeneration == s.Generation
	})
	count = map[string]int{}
	for _, j := range jobsOf(t, ns, "posed") {
		count[j.Labels["instantxr.dev/stage"]]++
	}
	if count["fetch"] != 1 || count["train"] != 2 || count["assets"] != 1 {
		t.Errorf("jobs per stage %v", count)
	}

	// The alignment corrected (the capture was held higher than assumed): only placing reruns, its align step
	// rewriting the artifact's scene.json before the assets are placed; then removed, it runs once more with
	// no correction, so the artifact stands as reconstruct found it again.
	height := 1.7
	s.Spec.Alignment = &v1.Alignment{CameraHeight: &height, Translation: []float64{0, 0.05, 0}}
	must(t, k8s.Update(context.Background(), s))
	place := stageJob(t, ns, "posed", "assets")
	inits := place.Spec.Template.Spec.InitContainers
	want := "align " + objects.SceneDirOf(s.Status.Artifact) + " --camera-height 1.7 --translation 0 0.05 0"
	if len(inits) != 1 || strings.Join(inits[0].Args, " ") != want {
		t.Errorf("placing runs %+v first, want %q", inits, want)
	}
	finishJob(t, place, 0, `{}`)
	s = waitScene(t, ns, "posed", "Ready aligned", func(s *v1.Scene) bool {
		return s.Status.Phase == v1.PhaseReady && s.Status.ObservedGeneration == s.Generation
	})
	s.Spec.Alignment, s.Spec.Assets = nil, nil
	must(t, k8s.Update(context.Background(), s))
	place = stageJob(t, ns, "posed", "assets")
	if a := strings.Join(place.Spec.Template.Spec.InitContainers[0].Args, " "); strings.Contains(a, "--") {
		t.Errorf("removing the alignment runs %q: it should reset it", a)
	}
	if a := strings.Join(place.Spec.Template.Spec.Containers[0].Args, " "); !strings.Contains(a, "--spec []") {
		t.Errorf("removing the assets runs %q: they should go from the artifact too", a)
	}
	finishJob(t, place, 0, `{}`)
	waitScene(t, ns, "posed", "Ready as found", func(s *v1.Scene) bool {
		return s.Status.Phase == v1.PhaseReady && s.Status.ObservedGeneration == s.Generation
	})
	count = map[string]int{}
	for _, j := range jobsOf(t, ns, "posed") {
		count[j.Labels["instantxr.dev/stage"]]++
	}
	if count["fetch"] != 1 || count["train"] != 2 || count["assets"] != 3 {
		t.Errorf("jobs per stage %v: an alignment reruns placing only", count)
	}
}

func TestAFailedStageSaysWhyAndNewInputsRecover(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	must(t, k8s.Create(context.Background(), newScene(ns, "bad")))
	finishJob(t, stageJob(t, ns, "bad", "fetch"), 0, `{}`)
	finishJob(t, stageJob(t, ns, "bad", "reconstruct"), 1,
		"reconstruct: only 3 of 24 photos registered (need half): the photos do not overlap enough")
	s := waitScene(t, ns, "bad", "Failed", func(s *v1.Scene) bool { return s.Status.Phase == v1.PhaseFailed })
	f := condition(s.Status.Conditions, v1.Failed)
	if f.Status != metav1.ConditionTrue || f.Reason != "ReconstructFailed" || !strings.Contains(f.Message, "do not overlap") {
		t.Errorf("Failed condition %+v", f)
	}
	if c := condition(s.Status.Conditions, v1.Ready); c.Status != metav1.ConditionFalse {
		t.Errorf("Ready %+v", c)
	}
	expectEvents(t, ns, "bad", "StageFailed")
	time.Sleep(300 * time.Millisecond)
	if n := len(jobsOf(t, ns, "bad")); n != 2 {
		t.Errorf("%d jobs after the failure: nothing later may start", n)
	}

	// A failure without a message of its own falls back to the Job's reason.
	must(t, k8s.Create(context.Background(), newScene(ns, "silent")))
	finishJob(t, stageJob(t, ns, "silent", "fetch"), 2, "")
	s = waitScene(t, ns, "silent", "Failed", func(s *v1.Scene) bool { return s.Status.Phase == v1.PhaseFailed })
	if f := condition(s.Status.Conditions, v1.Failed); !strings.Contains(f.Message, "BackoffLimitExceeded") {
		t.Errorf("Failed condition %+v", f)
	}

	// New photos: the pipeline starts again from fetch, the failure is gone.
	s = getScene(t, ns, "bad")
	s.Spec.Photos.SHA256 = strings.Repeat("b", 64)
	must(t, k8s.Update(context.Background(), s))
	stageJob(t, ns, "bad", "fetch")
	waitScene(t, ns, "bad", "fetching again", func(s *v1.Scene) bool {
		return s.Status.Phase == v1.PhaseFetching && meta.FindStatusCondition(s.Status.Conditions, v1.Failed) == nil
	})
}

func TestDeletingASceneDeletesItsJobsAndVolume(t *testing.T) {
	needEnvtest(t)
	ns := namespace(t)
	must(t, k8s.Create(context.Background(), newScene(ns, "gone")))
	job := stageJob(t, ns, "gone", "fetch")
	if ref := metav1.GetControllerOf(job); ref == nil || ref.Kind != "Scene" || ref.Name != "gone" {
		t.Fatalf("the job's controller reference %+v", ref)
	}
	must(t, k8s.Delete(context.Background(), getScene(t, ns, "gone"), client.PropagationPolicy(metav1.DeletePropagationBackground)))
	eventually(t, 30*time.Second, "the garbage collector removing the scene's jobs and volume", func() error {
		var pvcs corev1.PersistentVolumeClaimList
		must(t, k8s.List(context.Background(), &pvcs, client.InNamespace(ns)))
		if n := len(jobsOf(t, ns, "gone")); n > 0 || len(pvcs.Items) > 0 {
			return fmt.Errorf("%d jobs and %d volumes left", n, len(pvcs.Items))
		}
		return nil
	})
}

// expectEvents waits for events of these reasons about the object.
func expectEvents(t *testing.T, ns, name string, reasons ...string) {
	t.Helper()
	eventually(t, 10*time.Second, "events", func() error {
		var list eventsv1.EventList
		if err := k8s.List(context.Background(), &list, client.InNamespace(ns)); err != nil {
			return err
		}
		seen := map[string]bool{}
		for _, e := range list.Items {
			if e.Regarding.Name == name {
				seen[e.Reason] = true
			}
		}
		for _, r := range reasons {
			if !seen[r] {
				return fmt.Errorf("no %s event (saw %v)", r, seen)
			}
		}
		return nil
	})
}

func counter(t *testing.T, name, stage, result string) float64 {
	t.Helper()
	families, err := metrics.Registry.Gather()
	must(t, err)
	for _, f := range families {
		for _, m := range f.GetMetric() {
			l := map[string]string{}
			for _, p := range m.GetLabel() {
				l[p.GetName()] = p.GetValue()
			}
			if f.GetName() == name && l["stage"] == stage && l["result"] == result {
				return m.GetCounter().GetValue()
			}
		}
	}
	return 0
}
