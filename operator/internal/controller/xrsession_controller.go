package controller

import (
	"context"
	"crypto/rand"
	"encoding/base64"
	"fmt"
	"time"

	appsv1 "k8s.io/api/apps/v1"
	corev1 "k8s.io/api/core/v1"
	networkingv1 "k8s.io/api/networking/v1"
	apierrors "k8s.io/apimachinery/pkg/api/errors"
	"k8s.io/apimachinery/pkg/api/meta"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
	"k8s.io/apimachinery/pkg/runtime"
	"k8s.io/apimachinery/pkg/types"
	"k8s.io/client-go/tools/events"
	ctrl "sigs.k8s.io/controller-runtime"
	"sigs.k8s.io/controller-runtime/pkg/client"
	"sigs.k8s.io/controller-runtime/pkg/controller/controllerutil"
	"sigs.k8s.io/controller-runtime/pkg/handler"
	logf "sigs.k8s.io/controller-runtime/pkg/log"
	"sigs.k8s.io/controller-runtime/pkg/reconcile"

	v1 "instantxr.dev/operator/api/v1alpha1"
	"instantxr.dev/operator/internal/objects"
)

const sceneRefIndex = ".spec.sceneRef"

// XRSessionReconciler runs a session: a token Secret, an encoder Deployment and Service (and Ingress), and a
// renderer Deployment of spec.renderers pods, scaled to zero while nobody watches.
type XRSessionReconciler struct {
	client.Client
	Scheme   *runtime.Scheme
	Recorder events.EventRecorder
	Config   objects.Config
	Probe    ActivityProbe
	Now      func() time.Time
	// PollInterval is how often a running session's encoder is asked who is watching.
	PollInterval time.Duration
}

// +kubebuilder:rbac:groups=instantxr.dev,resources=xrsessions,verbs=get;list;watch
// +kubebuilder:rbac:groups=instantxr.dev,resources=xrsessions/status,verbs=get;update;patch
// +kubebuilder:rbac:groups=instantxr.dev,resources=scenes,verbs=get;list;watch
// +kubebuilder:rbac:groups="",resources=configmaps,verbs=create;patch
// +kubebuilder:rbac:groups=apps,resources=deployments,verbs=get;list;watch;create;patch;delete
// +kubebuilder:rbac:groups="",resources=services,verbs=get;list;watch;create;patch;delete
// Secrets: no delete (the garbage collector removes a session's with it), and the cache holds only the
// operator's own (CacheOptions), so a cluster's other Secrets never sit in its memory.
// +kubebuilder:rbac:groups="",resources=secrets,verbs=get;list;watch;create;patch
// +kubebuilder:rbac:groups=networking.k8s.io,resources=ingresses,verbs=get;list;watch;create;patch;delete
// +kubebuilder:rbac:groups=networking.k8s.io,resources=networkpolicies,verbs=get;list;watch;create;patch
// +kubebuilder:rbac:groups=events.k8s.io,resources=events,verbs=create;patch

func (r *XRSessionReconciler) Reconcile(ctx context.Context, req ctrl.Request) (ctrl.Result, error) {
	var x v1.XRSession
	if err := r.Get(ctx, req.NamespacedName, &x); err != nil {
		if apierrors.IsNotFound(err) {
			forget(req.Namespace, req.Name)
		}
		return ctrl.Result{}, client.IgnoreNotFound(err)
	}
	if !x.DeletionTimestamp.IsZero() {
		forget(x.Namespace, x.Name)
		return ctrl.Result{}, nil // being deleted: its pods and services go with it
	}
	before := x.Status.DeepCopy()
	st, gen := &x.Status, x.Generation
	if st.Phase == v1.PhaseEnded {
		return ctrl.Result{}, nil // an ended session stays ended (delete it, or make a new one)
	}
	now := r.now()
	if x.Spec.Ingress != nil && objects.IngressHost(&x, r.Config) == "" {
		st.Phase = v1.PhaseStarting
		setCondition(&st.Conditions, gen, v1.Ready, false, "NoIngressHost", "spec.ingress gives no host and the "+
			"operator has no ingress domain to name one (the chart's ingress.domain): give spec.ingress.host")
		return r.finish(ctx, &x, before, ctrl.Result{}, nil)
	}

	var scene v1.Scene
	err := r.Get(ctx, types.NamespacedName{Namespace: x.Namespace, Name: x.Spec.SceneRef}, &scene)
	if err != nil && !apierrors.IsNotFound(err) {
		return ctrl.Result{}, err
	}
	if err != nil || !meta.IsStatusConditionTrue(scene.Status.Conditions, v1.Ready) {
		msg := fmt.Sprintf("scene %q is not Ready yet", x.Spec.SceneRef)
		if err != nil {
			msg = fmt.Sprintf("scene %q does not exist", x.Spec.SceneRef)
		}
		st.Phase = v1.PhaseWaitingForScene
		setCondition(&st.Conditions, gen, v1.SceneReady, false, "SceneNotReady", msg)
		setCondition(&st.Conditions, gen, v1.Ready, false, "WaitingForScene", msg)
		return r.finish(ctx, &x, before, ctrl.Result{}, nil) // the Scene's changes wake us
	}
	if setCondition(&st.Conditions, gen, v1.SceneReady, true, "SceneReady", "scene artifact "+scene.Status.Artifact) {
		r.event(&x, "SceneReady", "scene %s is ready: starting the session", scene.Name)
	}

	if err := r.ensureSecret(ctx, &x); err != nil {
		return ctrl.Result{}, err
	}
	for _, obj := range []client.Object{objects.ShapeConfigMap(&x), objects.EncoderDeployment(&x, r.Config),
		objects.EncoderService(&x)} {
		if err := apply(ctx, r.Client, r.Scheme, &x, obj); err != nil {
			return ctrl.Result{}, err
		}
	}
	if err := r.ensureIngress(ctx, &x); err != nil {
		return ctrl.Result{}, err
	}
	if r.Config.NetworkPolicies {
		for _, np := range objects.NetworkPolicies(&x) {
			if err := apply(ctx, r.Client, r.Scheme, &x, np); err != nil {
				return ctrl.Result{}, err
			}
		}
	}

	var enc appsv1.Deployment
	if err := r.Get(ctx, types.NamespacedName{Namespace: x.Namespace, Name: objects.EncoderName(&x)}, &enc); err != nil {
		return ctrl.Result{}, err
	}
	encReady := enc.Status.ReadyReplicas > 0
	setCondition(&st.Conditions, gen, v1.EncoderReady, encReady, map[bool]string{true: "Ready", false: "Starting"}[encReady],
		fmt.Sprintf("%d of 1 encoder pods ready", enc.Status.ReadyReplicas))

	// Who is watching: a client keeps the session warm; none for idleTimeout and the session idles.
	if st.LastActive == nil {
		st.LastActive = &metav1.Time{Time: now}
	}
	if encReady {
		if a, err := r.Probe.Activity(ctx, &x); err != nil {
			logf.FromContext(ctx).V(1).Info("encoder status unavailable", "error", err.Error())
		} else {
			st.Clients = a.Clients
			if a.Clients > 0 {
				st.LastActive = &metav1.Time{Time: now}
			}
		}
	}
	timeout := 5 * time.Minute
	if x.Spec.IdleTimeout != nil {
		timeout = x.Spec.IdleTimeout.Duration
	}
	idle := st.Clients == 0 && now.Sub(st.LastActive.Time) > timeout
	if idle && x.Spec.OnIdle == "End" {
		return r.end(ctx, &x, before, timeout)
	}
	replicas := x.Spec.Renderers
	if idle {
		replicas = 0
	}
	rd := objects.RendererDeployment(&x, &scene, objects.SceneDirOf(scene.Status.Artifact), replicas, r.Config)
	if err := apply(ctx, r.Client, r.Scheme, &x, rd); err != nil {
		return ctrl.Result{}, err
	}
	var ren appsv1.Deployment
	if err := r.Get(ctx, types.NamespacedName{Namespace: x.Namespace, Name: rd.Name}, &ren); err != nil {
		return ctrl.Result{}, err
	}
	st.ReadyRenderers = ren.Status.ReadyReplicas
	sessionRenderers.WithLabelValues(x.Namespace, x.Name, "wanted").Set(float64(replicas))
	sessionRenderers.WithLabelValues(x.Namespace, x.Name, "ready").Set(float64(ren.Status.ReadyReplicas))
	sessionClients.WithLabelValues(x.Namespace, x.Name).Set(float64(st.Clients))
	rendReady := ren.Status.ReadyReplicas >= replicas && replicas > 0
	setCondition(&st.Conditions, gen, v1.RenderersReady, rendReady || idle,
		map[bool]string{true: "Ready", false: "Starting"}[rendReady || idle],
		fmt.Sprintf("%d of %d renderer pods ready", ren.Status.ReadyReplicas, replicas))
	st.URL = objects.ServiceURL(&x, r.Config)
	st.TokenSecret = objects.TokenSecret(&x)
	phase := v1.PhaseStarting
	switch {
	case idle:
		phase = v1.PhaseIdle
		setCondition(&st.Conditions, gen, v1.Ready, true, "Idle",
			fmt.Sprintf("no client for %s: renderers scaled to zero until one connects", timeout))
	case encReady && rendReady:
		phase = v1.PhaseStreaming
		setCondition(&st.Conditions, gen, v1.Ready, true, "Streaming", "open "+st.URL+" with the token in "+st.TokenSecret)
	default:
		setCondition(&st.Conditions, gen, v1.Ready, false, "Starting", "waiting for the encoder and renderers")
	}
	if phase != st.Phase {
		r.event(&x, "Phase"+phase, "%s -> %s (%d of %d renderers ready)", st.Phase, phase, st.ReadyRenderers, replicas)
		st.Phase = phase
	}
	return r.finish(ctx, &x, before, ctrl.Result{RequeueAfter: r.poll()}, nil)
}

// end removes the session's pods and services; the XRSession stays, Ended, until deleted.
func (r *XRSessionReconciler) end(ctx context.Context, x *v1.XRSession, before *v1.XRSessionStatus,
	timeout time.Duration) (ctrl.Result, error) {
	ns := x.Namespace
	for _, obj := range []client.Object{
		&appsv1.Deployment{ObjectMeta: metav1.ObjectMeta{Namespace: ns, Name: objects.RendererName(x)}},
		&appsv1.Deployment{ObjectMeta: metav1.ObjectMeta{Namespace: ns, Name: objects.EncoderName(x)}},
		&corev1.Service{ObjectMeta: metav1.ObjectMeta{Namespace: ns, Name: objects.EncoderName(x)}},
		&networkingv1.Ingress{ObjectMeta: metav1.ObjectMeta{Namespace: ns, Name: objects.EncoderName(x)}},
	} {
		if err := r.Delete(ctx, obj, client.PropagationPolicy(metav1.DeletePropagationBackground)); client.IgnoreNotFound(err) != nil {
			return ctrl.Result{}, err
		}
	}
	forget(x.Namespace, x.Name)
	st := &x.Status
	st.Phase, st.ReadyRenderers, st.URL = v1.PhaseEnded, 0, ""
	msg := fmt.Sprintf("no client for %s: the session ended", timeout)
	setCondition(&st.Conditions, x.Generation, v1.Ready, false, "Ended", msg)
	r.event(x, "Ended", "%s", msg)
	return r.finish(ctx, x, before, ctrl.Result{}, nil)
}

func (r *XRSessionReconciler) ensureSecret(ctx context.Context, x *v1.XRSession) error {
	var s corev1.Secret
	err := r.Get(ctx, types.NamespacedName{Namespace: x.Namespace, Name: objects.TokenSecret(x)}, &s)
	if err == nil || !apierrors.IsNotFound(err) {
		return err
	}
	sec := objects.Secret(x, randomToken(), randomToken(), r.Config)
	if err := controllerutil.SetControllerReference(x, sec, r.Scheme); err != nil {
		return err
	}
	if err := r.Create(ctx, sec); err != nil && !apierrors.IsAlreadyExists(err) {
		return err
	}
	r.event(x, "TokenCreated", "session token in secret %s", sec.Name)
	return nil
}

func (r *XRSessionReconciler) ensureIngress(ctx context.Context, x *v1.XRSession) error {
	if x.Spec.Ingress != nil {
		return apply(ctx, r.Client, r.Scheme, x, objects.Ingress(x, r.Config))
	}
	ing := &networkingv1.Ingress{ObjectMeta: metav1.ObjectMeta{Namespace: x.Namespace, Name: objects.EncoderName(x)}}
	return client.IgnoreNotFound(r.Delete(ctx, ing))
}

func (r *XRSessionReconciler) finish(ctx context.Context, x *v1.XRSession, before *v1.XRSessionStatus,
	res ctrl.Result, err error) (ctrl.Result, error) {
	x.Status.ObservedGeneration = x.Generation
	return writeStatus(ctx, r.Client, x, before, &x.Status, res, err)
}

func (r *XRSessionReconciler) event(x *v1.XRSession, reason, note string, args ...any) {
	r.Recorder.Eventf(x, nil, corev1.EventTypeNormal, reason, "Reconcile", note, args...)
}

func (r *XRSessionReconciler) now() time.Time {
	if r.Now != nil {
		return r.Now()
	}
	return time.Now()
}

func (r *XRSessionReconciler) poll() time.Duration {
	if r.PollInterval > 0 {
		return r.PollInterval
	}
	return 15 * time.Second
}

// forget drops an ended or deleted session's series.
func forget(ns, name string) {
	sessionRenderers.DeletePartialMatch(map[string]string{"namespace": ns, "session": name})
	sessionClients.DeleteLabelValues(ns, name)
}

func randomToken() string {
	b := make([]byte, 24)
	_, _ = rand.Read(b) // crypto/rand never fails on Linux
	return base64.RawURLEncoding.EncodeToString(b)
}

// SetupWithManager watches sessions, what they own, and the Scenes they reference.
func (r *XRSessionReconciler) SetupWithManager(mgr ctrl.Manager) error {
	if err := mgr.GetFieldIndexer().IndexField(context.Background(), &v1.XRSession{}, sceneRefIndex,
		func(o client.Object) []string { return []string{o.(*v1.XRSession).Spec.SceneRef} }); err != nil {
		return err
	}
	sessionsOf := func(ctx context.Context, o client.Object) []reconcile.Request {
		var list v1.XRSessionList
		if err := r.List(ctx, &list, client.InNamespace(o.GetNamespace()),
			client.MatchingFields{sceneRefIndex: o.GetName()}); err != nil {
			return nil
		}
		out := make([]reconcile.Request, 0, len(list.Items))
		for _, x := range list.Items {
			out = append(out, reconcile.Request{NamespacedName: types.NamespacedName{Namespace: x.Namespace, Name: x.Name}})
		}
		return out
	}
	return ctrl.NewControllerManagedBy(mgr).
		For(&v1.XRSession{}).
		Owns(&appsv1.Deployment{}).
		Owns(&corev1.Service{}).
		Owns(&corev1.Secret{}).
		Owns(&networkingv1.Ingress{}).
		Owns(&networkingv1.NetworkPolicy{}).
		Watches(&v1.Scene{}, handler.EnqueueRequestsFromMapFunc(sessionsOf)).
		Named("xrsession").
		WithOptions(controllerOptions()).
		Complete(r)
}
