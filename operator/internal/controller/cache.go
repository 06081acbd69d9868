package controller

import (
	corev1 "k8s.io/api/core/v1"
	"k8s.io/apimachinery/pkg/labels"
	"sigs.k8s.io/controller-runtime/pkg/cache"
	"sigs.k8s.io/controller-runtime/pkg/client"

	"instantxr.dev/operator/internal/objects"
)

// CacheOptions limits what the operator's informers hold: of Secrets, only the session token Secrets it made
// (by label). Without this, watching Secrets cached every Secret of the cluster in the operator's memory.
func CacheOptions() cache.Options {
	own := labels.SelectorFromSet(labels.Set{objects.LabelManagedBy: objects.ManagedBy,
		objects.LabelComponent: objects.ComponentSessionToken})
	return cache.Options{ByObject: map[client.Object]cache.ByObject{&corev1.Secret{}: {Label: own}}}
}
