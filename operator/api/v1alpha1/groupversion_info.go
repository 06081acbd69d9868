// Package v1alpha1 is the InstantXR API: a Scene (photos and glTF assets in, a trained scene artifact out)
// and an XRSession (a live stream of a Ready Scene to headsets).
//
// +kubebuilder:object:generate=true
// +groupName=instantxr.dev
package v1alpha1

import (
	"k8s.io/apimachinery/pkg/runtime/schema"
	"sigs.k8s.io/controller-runtime/pkg/scheme"
)

var (
	// GroupVersion is the group and version of these objects.
	GroupVersion = schema.GroupVersion{Group: "instantxr.dev", Version: "v1alpha1"}

	// SchemeBuilder registers the types with a scheme.
	SchemeBuilder = &scheme.Builder{GroupVersion: GroupVersion}

	// AddToScheme adds the types in this group-version to the given scheme.
	AddToScheme = SchemeBuilder.AddToScheme
)
