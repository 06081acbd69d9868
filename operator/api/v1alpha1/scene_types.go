package v1alpha1

import (
	corev1 "k8s.io/api/core/v1"
	"k8s.io/apimachinery/pkg/api/resource"
	metav1 "k8s.io/apimachinery/pkg/apis/meta/v1"
)

// PhotoSource is where the photos come from: an archive to download or a folder on a volume, never both.
// +kubebuilder:validation:XValidation:rule="has(self.url) != has(self.pvc)",message="give exactly one of url or pvc"
// +kubebuilder:validation:XValidation:rule="!has(self.url) || has(self.sha256)",message="an archive url needs its sha256"
type PhotoSource struct {
	// URL of a .tar.gz, .tar or .zip archive of the photos (an images/ folder, optionally transforms.json).
	// +kubebuilder:validation:Pattern=`^https?://[^\s/$.?#][^\s]*$`
	// +kubebuilder:validation:MaxLength=2048
	// +optional
	URL string `json:"url,omitempty"`

	// SHA256 of the archive, hex; the download is refused if it differs.
	// +kubebuilder:validation:Pattern=`^[a-f0-9]{64}$`
	// +optional
	SHA256 string `json:"sha256,omitempty"`

	// PVC holding the photo folder already.
	// +optional
	PVC *PVCPath `json:"pvc,omitempty"`

	// HasPoses says the photo set carries its camera poses (transforms.json): structure from motion is skipped.
	// +optional
	HasPoses bool `json:"hasPoses,omitempty"`
}

// PVCPath is a folder on a PersistentVolumeClaim in the Scene's namespace.
type PVCPath struct {
	// +kubebuilder:validation:MinLength=1
	ClaimName string `json:"claimName"`
	// Path inside the volume.
	// +kubebuilder:validation:Pattern=`^[^.][^\s]*$`
	// +kubebuilder:validation:XValidation:rule="!self.contains('..')",message="path must stay inside the volume"
	// +optional
	Path string `json:"path,omitempty"`
}

// Asset is a glTF model placed in the scene.
type Asset struct {
	// Name identifies the asset (clients move it by this name).
	// +kubebuilder:validation:Pattern=`^[a-z0-9]([-a-z0-9]*[a-z0-9])?$`
	// +kubebuilder:validation:MaxLength=63
	Name string `json:"name"`
	// Source is an http(s) URL of a .glb or .gltf file, or a path inside the photo set (photos/...).
	// +kubebuilder:validation:MinLength=1
	// +kubebuilder:validation:MaxLength=2048
	Source string `json:"source"`
	// +optional
	Transform Transform `json:"transform,omitempty"`
}

// Transform places an asset in XR "local-floor" metres.
type Transform struct {
	// +kubebuilder:validation:MinItems=3
	// +kubebuilder:validation:MaxItems=3
	// +optional
	Translation []float64 `json:"translation,omitempty"`
	// Rotation quaternion x, y, z, w.
	// +kubebuilder:validation:MinItems=4
	// +kubebuilder:validation:MaxItems=4
	// +optional
	Rotation []float64 `json:"rotation,omitempty"`
	// +kubebuilder:validation:ExclusiveMinimum=true
	// +kubebuilder:validation:Minimum=0
	// +optional
	Scale *float64 `json:"scale,omitempty"`
}

// Alignment corrects where the scene stands in the headset's world (XR "local-floor" metres, floor at y = 0).
// It is applied to the trained artifact's scene.json: structure from motion and training do not rerun, and
// assets, placed in metres, keep their real size. Without it the scene stands as reconstruct found it.
// +kubebuilder:validation:XValidation:rule="!(has(self.cameraHeight) && has(self.metresPerUnit))",message="give cameraHeight or metresPerUnit, not both"
type Alignment struct {
	// CameraHeight is how high above the floor the photos were taken, in metres: the scale of a scene whose
	// floor reconstruct found (it assumes 1.5, a handheld capture).
	// +kubebuilder:validation:Minimum=0.05
	// +kubebuilder:validation:Maximum=1000
	// +optional
	CameraHeight *float64 `json:"cameraHeight,omitempty"`
	// MetresPerUnit sets the scene's scale directly, from a distance you know.
	// +kubebuilder:validation:Minimum=0.000001
	// +kubebuilder:validation:Maximum=1000000
	// +optional
	MetresPerUnit *float64 `json:"metresPerUnit,omitempty"`
	// Translation moves the XR origin to this point, in metres, in the frame reconstruct found.
	// +kubebuilder:validation:MinItems=3
	// +kubebuilder:validation:MaxItems=3
	// +kubebuilder:validation:items:Minimum=-10000
	// +kubebuilder:validation:items:Maximum=10000
	// +optional
	Translation []float64 `json:"translation,omitempty"`
	// Yaw turns the XR frame about the vertical, in degrees.
	// +kubebuilder:validation:Minimum=-360
	// +kubebuilder:validation:Maximum=360
	// +optional
	Yaw *float64 `json:"yaw,omitempty"`
}

// TrainingBudget bounds training; it stops at whichever limit comes first.
// +kubebuilder:validation:XValidation:rule="has(self.steps) || has(self.duration) || has(self.targetPSNR)",message="give at least one of steps, duration or targetPSNR"
type TrainingBudget struct {
	// +kubebuilder:validation:Minimum=1
	// +kubebuilder:validation:Maximum=10000000
	// +optional
	Steps *int64 `json:"steps,omitempty"`
	// Wall-clock budget, e.g. "10m".
	// +kubebuilder:validation:XValidation:rule="duration(self) > duration('0s')",message="duration must be positive"
	// +optional
	Duration *metav1.Duration `json:"duration,omitempty"`
	// Stop once held-out PSNR reaches this (dB).
	// +kubebuilder:validation:Minimum=1
	// +kubebuilder:validation:Maximum=80
	// +optional
	TargetPSNR *float64 `json:"targetPSNR,omitempty"`
}

// StorageSpec is the volume the scene's artifacts (photos, poses, weights) live on.
type StorageSpec struct {
	// +kubebuilder:default="10Gi"
	// +optional
	Size resource.Quantity `json:"size,omitempty"`
	// +optional
	StorageClassName *string `json:"storageClassName,omitempty"`
	// ReadWriteOnce keeps renderers on one node; ReadWriteMany lets them spread.
	// +kubebuilder:validation:Enum=ReadWriteOnce;ReadWriteMany;ReadWriteOncePod
	// +kubebuilder:default=ReadWriteOnce
	// +optional
	AccessMode corev1.PersistentVolumeAccessMode `json:"accessMode,omitempty"`
}

// SceneSpec is what to build.
type SceneSpec struct {
	Photos PhotoSource `json:"photos"`
	// +kubebuilder:validation:MaxItems=64
	// +listType=map
	// +listMapKey=name
	// +optional
	Assets []Asset `json:"assets,omitempty"`
	// +optional
	Alignment *Alignment `json:"alignment,omitempty"`
	// +kubebuilder:default={duration:"10m"}
	// +optional
	Training TrainingBudget `json:"training,omitempty"`
	// Resources of the reconstruct and train containers; GPUs as nvidia.com/gpu limits.
	// +optional
	Resources corev1.ResourceRequirements `json:"resources,omitempty"`
	// +kubebuilder:default={}
	// +optional
	Storage StorageSpec `json:"storage,omitempty"`
}

// Condition types of a Scene.
const (
	PhotosReady = "PhotosReady"
	PosesReady  = "PosesReady"
	Trained     = "Trained"
	AssetsReady = "AssetsReady"
	Ready       = "Ready"
	Failed      = "Failed"
)

// Scene phases.
const (
	PhasePending        = "Pending"
	PhaseFetching       = "Fetching"
	PhaseReconstructing = "Reconstructing"
	PhaseTraining       = "Training"
	PhasePlacingAssets  = "PlacingAssets"
	PhaseReady          = "Ready"
	PhaseFailed         = "Failed"
)

// SceneMetrics are what training reported.
type SceneMetrics struct {
	// +optional
	RegisteredImages int32 `json:"registeredImages,omitempty"`
	// +optional
	PSNR float64 `json:"psnr,omitempty"`
	// +optional
	TrainingSeconds float64 `json:"trainingSeconds,omitempty"`
	// +optional
	Steps int64 `json:"steps,omitempty"`
}

// StageStatus records a stage's last run: the hash of its inputs names its output folder, so a stage whose
// inputs did not change is never run again.
type StageStatus struct {
	Name      string `json:"name"`
	InputHash string `json:"inputHash"`
	// +optional
	Job string `json:"job,omitempty"`
	// +optional
	Done bool `json:"done,omitempty"`
	// +optional
	Skipped bool `json:"skipped,omitempty"`
}

// SceneStatus is what has been built.
type SceneStatus struct {
	// +optional
	Phase string `json:"phase,omitempty"`
	// +listType=map
	// +listMapKey=type
	// +optional
	Conditions []metav1.Condition `json:"conditions,omitempty"`
	// +optional
	ObservedGeneration int64 `json:"observedGeneration,omitempty"`
	// +optional
	Metrics *SceneMetrics `json:"metrics,omitempty"`
	// Artifact is where the trained scene is: pvc://CLAIM/PATH.
	// +optional
	Artifact string `json:"artifact,omitempty"`
	// +listType=map
	// +listMapKey=name
	// +optional
	Stages []StageStatus `json:"stages,omitempty"`
}

// Scene is a place made walkable: photos (and glTF assets) in, a trained NeRF scene artifact out.
// +kubebuilder:object:root=true
// +kubebuilder:subresource:status
// +kubebuilder:resource:shortName=scn,categories=instantxr
// +kubebuilder:printcolumn:name="Phase",type=string,JSONPath=`.status.phase`
// +kubebuilder:printcolumn:name="Ready",type=string,JSONPath=`.status.conditions[?(@.type=="Ready")].status`
// +kubebuilder:printcolumn:name="PSNR",type=number,JSONPath=`.status.metrics.psnr`,format=float
// +kubebuilder:printcolumn:name="Images",type=integer,JSONPath=`.status.metrics.registeredImages`,priority=1
// +kubebuilder:printcolumn:name="Artifact",type=string,JSONPath=`.status.artifact`,priority=1
// +kubebuilder:printcolumn:name="Age",type=date,JSONPath=`.metadata.creationTimestamp`
type Scene struct {
	metav1.TypeMeta   `json:",inline"`
	metav1.ObjectMeta `json:"metadata,omitempty"`

	Spec   SceneSpec   `json:"spec"`
	Status SceneStatus `json:"status,omitempty"`
}

// SceneList is a list of Scenes.
// +kubebuilder:object:root=true
type SceneList struct {
	metav1.TypeMeta `json:",inline"`
	metav1.ListMeta `json:"metadata,omitempty"`
	Items           []Scene `json:"items"`
}

func init() {
	SchemeBuilder.Register(&Scene{}, &SceneList{})
}
