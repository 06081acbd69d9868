package controller

import (
	"bytes"
	"context"
	"encoding/json"
	"fmt"
	"net"
	"net/http"
	"strconv"
	"time"

	appsv1 "k8s.io/api/apps/v1"
	corev1 "k8s.io/api/core/v1"
	apierrors "k8s.io/apimachinery/pkg/api/errors"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
	"k8s.io/apimachinery/pkg/types"
	"sigs.k8s.io/controller-runtime/pkg/client"
	logf "sigs.k8s.io/controller-runtime/pkg/log"

	v1 "instantxr.dev/operator/api/v1alpha1"
	"instantxr.dev/operator/internal/objects"
)

// Assignment tells a claimed warm renderer which session's encoder to join, and with what token.
type Assignment struct {
	Encoder string `json:"encoder"`
	Token   string `json:"token"`
}

// Assigner hands a claimed warm renderer to its session.
type Assigner interface {
	Assign(ctx context.Context, pod *corev1.Pod, poolToken string, a Assignment) error
}

// HTTPAssigner posts the assignment to the pod's control port (the renderer's POST /assign).
type HTTPAssigner struct {
	Client *http.Client
	Port   int // objects.RendererPort unless set
}

func (h HTTPAssigner) Assign(ctx context.Context, pod *corev1.Pod, poolToken string, a Assignment) error {
	if pod.Status.PodIP == "" {
		return fmt.Errorf("pod %s has no IP", pod.Name)
	}
	c, port := h.Client, h.Port
	if c == nil {
		c = direct(3 * time.Second)
	}
	if port == 0 {
		port = objects.RendererPort
	}
	body, _ := json.Marshal(a)
	url := "http://" + net.JoinHostPort(pod.Status.PodIP, strconv.Itoa(port)) + "/assign"
	req, err := http.NewRequestWithContext(ctx, http.MethodPost, url, bytes.NewReader(body))
	if err != nil {
		return err
	}
	req.Header.Set("Authorization", "Bearer "+poolToken)
	req.Header.Set("Content-Type", "application/json")
	resp, err := c.Do(req)
	if err != nil {
		return err
	}
	defer resp.Body.Close()
	if resp.StatusCode != http.StatusOK { // the same assignment again is 200; 409: someone else's
		return fmt.Errorf("assign %s: HTTP %d", pod.Name, resp.StatusCode)
	}
	return nil
}

// ensurePool keeps the Scene's warm renderers: spec.warmRenderers of them while it is Ready, of its current
// artifact only; none otherwise.
func (r *SceneReconciler) ensurePool(ctx context.Context, s *v1.Scene) error {
	want := int32(0)
	if s.Status.Phase == v1.PhaseReady && s.Status.Artifact != "" {
		want = s.Spec.WarmRenderers
	}
	if want > 0 && r.Config.NetworkPolicies && r.Config.OperatorNamespace == "" {
		// its policy could not let this operator in to assign them: warm pods would load and be thrown away
		logf.FromContext(ctx).Info("no warm renderers: network policies are on and the operator's namespace is unknown")
		want = 0
	}
	var sets appsv1.ReplicaSetList
	if err := r.List(ctx, &sets, client.InNamespace(s.Namespace), client.MatchingLabels{objects.LabelPool: s.Name,
		objects.LabelComponent: objects.ComponentPool}); err != nil {
		return err
	}
	for i := range sets.Items { // another artifact's pool (retrained), or no pool wanted: its pods go with it
		if rs := &sets.Items[i]; want == 0 || rs.Name != objects.PoolName(s) {
			if err := r.Delete(ctx, rs, client.PropagationPolicy(metav1.DeletePropagationBackground)); client.IgnoreNotFound(err) != nil {
				return err
			}
		}
	}
	s.Status.WarmRenderers = 0
	if want == 0 {
		return nil
	}
	if err := r.ensurePoolToken(ctx, s); err != nil {
		return err
	}
	if r.Config.NetworkPolicies {
		if err := apply(ctx, r.Client, r.Scheme, s, objects.PoolNetworkPolicy(s, r.Config)); err != nil {
			return err
		}
	}
	if err := apply(ctx, r.Client, r.Scheme, s, objects.PoolReplicaSet(s, want, r.Config)); err != nil {
		return fmt.Errorf("warm renderers: %w", err)
	}
	var rs appsv1.ReplicaSet
	if err := r.Get(ctx, types.NamespacedName{Namespace: s.Namespace, Name: objects.PoolName(s)}, &rs); err != nil {
		return err
	}
	s.Status.WarmRenderers = rs.Status.ReadyReplicas
	return nil
}

func (r *SceneReconciler) ensurePoolToken(ctx context.Context, s *v1.Scene) error {
	var sec corev1.Secret
	err := r.Get(ctx, types.NamespacedName{Namespace: s.Namespace, Name: objects.PoolSecret(s)}, &sec)
	if !apierrors.IsNotFound(err) {
		return err
	}
	return create(ctx, r.Client, r.Scheme, s, objects.PoolTokenSecret(s, randomToken()))
}

// ClaimBudget bounds the time one reconcile spends claiming and assigning warm renderers.
const ClaimBudget = 10 * time.Second

// pooledRenderers are the warm renderers this session has claimed, still alive.
func (r *XRSessionReconciler) pooledRenderers(ctx context.Context, x *v1.XRSession) ([]corev1.Pod, error) {
	var pods corev1.PodList
	if err := r.List(ctx, &pods, client.InNamespace(x.Namespace), client.MatchingLabels{
		objects.LabelSession: x.Name, objects.LabelPooled: "true"}); err != nil {
		return nil, err
	}
	var live []corev1.Pod
	for _, p := range pods.Items {
		if p.DeletionTimestamp == nil && p.Status.Phase != corev1.PodFailed && p.Status.Phase != corev1.PodSucceeded {
			live = append(live, p)
		}
	}
	return live, nil
}

// claimWarm takes up to n Ready warm renderers of the scene for the session and assigns them to it.
func (r *XRSessionReconciler) claimWarm(ctx context.Context, x *v1.XRSession, scene *v1.Scene, n int) ([]corev1.Pod, error) {
	if n <= 0 || scene.Spec.WarmRenderers == 0 || x.Spec.Resources != nil || r.Assigner == nil {
		return nil, nil // a session with its own resources starts its own renderers
	}
	var pods corev1.PodList
	if err := r.List(ctx, &pods, client.InNamespace(x.Namespace), client.MatchingLabels(objects.PoolSelector(scene))); err != nil {
		return nil, err
	}
	ctx, cancel := context.WithTimeout(ctx, ClaimBudget) // slow pods do not hold the reconciler's workers
	defer cancel()
	owner := *metav1.NewControllerRef(x, v1.GroupVersion.WithKind("XRSession"))
	var claimed []corev1.Pod
	for i := range pods.Items {
		pod := &pods.Items[i]
		if len(claimed) == n || ctx.Err() != nil {
			break
		}
		if pod.DeletionTimestamp != nil || !podReady(pod) {
			continue
		}
		patch := client.MergeFromWithOptions(pod.DeepCopy(), client.MergeFromWithOptimisticLock{})
		objects.Claim(pod, x, owner)
		if err := r.Patch(ctx, pod, patch); err != nil {
			if apierrors.IsConflict(err) || apierrors.IsNotFound(err) {
				continue // another session took it first
			}
			return claimed, err
		}
		if r.assign(ctx, x, scene, pod) {
			r.event(x, ReasonClaimed, "warm renderer %s of scene %s joins the session", pod.Name, scene.Name)
			claimed = append(claimed, *pod)
		}
	}
	return claimed, nil
}

// assign tells a claimed warm renderer its session, and marks it told; one that cannot be told is deleted
// (the session's Deployment makes up for it). A claim whose assignment was never marked (the operator
// stopped in between) is told again on the next pass: the renderer answers a repeat as already done.
func (r *XRSessionReconciler) assign(ctx context.Context, x *v1.XRSession, scene *v1.Scene, pod *corev1.Pod) bool {
	if r.Assigner == nil {
		return false
	}
	poolToken, rendererToken, err := r.tokens(ctx, x, scene)
	if err == nil {
		a := Assignment{Encoder: fmt.Sprintf("ws://%s:%d/renderers", objects.EncoderName(x), objects.EncoderPort),
			Token: rendererToken}
		err = r.Assigner.Assign(ctx, pod, poolToken, a)
	}
	if err == nil {
		patch := client.MergeFrom(pod.DeepCopy())
		metav1.SetMetaDataAnnotation(&pod.ObjectMeta, objects.AnnotationAssigned, "true")
		err = r.Patch(ctx, pod, patch)
	}
	if err != nil {
		emit(r.Recorder, x, nil, true, ReasonPodTrouble, "Assign", "warm renderer %s: %v; replaced", pod.Name, err)
		_ = r.Delete(ctx, pod)
		return false
	}
	return true
}

func (r *XRSessionReconciler) tokens(ctx context.Context, x *v1.XRSession, scene *v1.Scene) (string, string, error) {
	var pool, sess corev1.Secret
	if err := r.Get(ctx, types.NamespacedName{Namespace: x.Namespace, Name: objects.PoolSecret(scene)}, &pool); err != nil {
		return "", "", err
	}
	if err := r.Get(ctx, types.NamespacedName{Namespace: x.Namespace, Name: objects.TokenSecret(x)}, &sess); err != nil {
		return "", "", err
	}
	return string(pool.Data[objects.KeyPoolToken]), string(sess.Data[objects.KeyRendererToken]), nil
}

// releasePooled deletes claimed renderers past keep (all of them with keep 0: idle, or ended); they never
// go back to the pool.
func (r *XRSessionReconciler) releasePooled(ctx context.Context, pooled []corev1.Pod, keep int) ([]corev1.Pod, error) {
	for i := keep; i < len(pooled); i++ {
		if err := r.Delete(ctx, &pooled[i]); client.IgnoreNotFound(err) != nil {
			return pooled, err
		}
	}
	return pooled[:min(keep, len(pooled))], nil
}

func podReady(p *corev1.Pod) bool {
	for _, c := range p.Status.Conditions {
		if c.Type == corev1.PodReady {
			return c.Status == corev1.ConditionTrue
		}
	}
	return false
}

func countReady(pods []corev1.Pod) int32 {
	n := int32(0)
	for i := range pods {
		if podReady(&pods[i]) {
			n++
		}
	}
	return n
}
