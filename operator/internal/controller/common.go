// Package controller holds the reconcilers: they compare what a Scene or XRSession asks for with what
// exists, make one step of progress, and write what they saw into status. What the objects look like is
// internal/objects' business.
package controller

import (
	"context"

	"k8s.io/apimachinery/pkg/api/equality"
	apierrors "k8s.io/apimachinery/pkg/api/errors"
	"k8s.io/apimachinery/pkg/api/meta"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
	"k8s.io/apimachinery/pkg/runtime"
	"k8s.io/apimachinery/pkg/types"
	ctrl "sigs.k8s.io/controller-runtime"
	"sigs.k8s.io/controller-runtime/pkg/client"
	"sigs.k8s.io/controller-runtime/pkg/client/apiutil"
	"sigs.k8s.io/controller-runtime/pkg/controller"
	"sigs.k8s.io/controller-runtime/pkg/controller/controllerutil"
	"sigs.k8s.io/controller-runtime/pkg/handler"
	"sigs.k8s.io/controller-runtime/pkg/reconcile"
)

// FieldOwner is the operator's name in server-side apply.
const FieldOwner = client.FieldOwner("instantxr-operator")

// apply makes obj exist as built (server-side apply, owned by `owner`): fields it leaves out keep the API
// server's defaults, so applying the same object again changes nothing and wakes nobody.
func apply(ctx context.Context, c client.Client, scheme *runtime.Scheme, owner, obj client.Object) error {
	gvk, err := apiutil.GVKForObject(obj, scheme)
	if err != nil {
		return err
	}
	obj.GetObjectKind().SetGroupVersionKind(gvk)
	if err := controllerutil.SetControllerReference(owner, obj, scheme); err != nil {
		return err
	}
	return c.Patch(ctx, obj, client.Apply, FieldOwner, client.ForceOwnership) //nolint:staticcheck // typed objects
}

// create makes obj, owned by owner, unless it exists already: for what is made once and then kept (tokens,
// Jobs), where apply would rewrite it.
func create(ctx context.Context, c client.Client, scheme *runtime.Scheme, owner, obj client.Object) error {
	if err := controllerutil.SetControllerReference(owner, obj, scheme); err != nil {
		return err
	}
	return client.IgnoreAlreadyExists(c.Create(ctx, obj))
}

// setCondition sets a condition, with the observed generation; it reports whether anything changed.
func setCondition(conds *[]metav1.Condition, gen int64, typ string, ok bool, reason, msg string) bool {
	status := metav1.ConditionFalse
	if ok {
		status = metav1.ConditionTrue
	}
	return meta.SetStatusCondition(conds, metav1.Condition{Type: typ, Status: status, Reason: reason, Message: msg,
		ObservedGeneration: gen})
}

// setUnknown sets a condition Unknown: not yet known (a stage waiting for an earlier one).
func setUnknown(conds *[]metav1.Condition, gen int64, typ, reason, msg string) bool {
	return meta.SetStatusCondition(conds, metav1.Condition{Type: typ, Status: metav1.ConditionUnknown, Reason: reason,
		Message: msg, ObservedGeneration: gen})
}

// initConditions adds each missing condition type as Unknown: an object's conditions are all there from its
// first reconcile, and none claims False before anything was looked at.
func initConditions(conds *[]metav1.Condition, gen int64, types ...string) {
	for _, t := range types {
		if meta.FindStatusCondition(*conds, t) == nil {
			setUnknown(conds, gen, t, "Reconciling", "not yet known")
		}
	}
}

// byLabel maps an object to the custom resource named by its label (in its namespace), for watches on
// pods, which carry no owner reference to it.
func byLabel(label string) handler.MapFunc {
	return func(_ context.Context, o client.Object) []reconcile.Request {
		name := o.GetLabels()[label]
		if name == "" {
			return nil
		}
		return []reconcile.Request{{NamespacedName: types.NamespacedName{Namespace: o.GetNamespace(), Name: name}}}
	}
}

// controllerOptions: a couple of objects at once; failures are retried by the default per-item exponential
// backoff (5 ms doubling to 1000 s).
func controllerOptions() controller.Options {
	return controller.Options{MaxConcurrentReconciles: 2}
}

// writeStatus writes obj's status if it differs from before (a conflict: look again), then hands back the
// reconcile's own result.
func writeStatus(ctx context.Context, c client.Client, obj client.Object, before, after any, res ctrl.Result,
	err error) (ctrl.Result, error) {
	if !equality.Semantic.DeepEqual(before, after) {
		if uerr := c.Status().Update(ctx, obj); uerr != nil {
			if apierrors.IsConflict(uerr) {
				return ctrl.Result{Requeue: true}, nil
			}
			return ctrl.Result{}, uerr
		}
	}
	return res, err // an error is retried by controller-runtime with exponential backoff
}
