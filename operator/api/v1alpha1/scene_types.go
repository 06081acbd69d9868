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

	// PVC holding the photo folder already (a folder of images, optionally with transforms.json).
	// +optional
	PVC *PVCPath `json:"pvc,omitempty"`

	// HasPoses says the photo set carries its camera poses (transforms.json): structure from motion is skipped.
	// +optional
	HasPoses bool `json:"hasPoses,omitempty"`
}

// PVCPath is a folder on a PersistentVolumeClaim in the Scene's namespace.
type PVCPath struct {
	// ClaimName is the PersistentVolumeClaim, in the Scene's namespace; it is mounted read-only.
	// +kubebuilder:validation:MinLength=1
	ClaimName string `json:"claimName"`
	// Path of the folder inside the volume; empty: the volume's root.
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
	// Transform places the model in the scene; empty: at the XR origin, unrotated, at its own size.
	// +optional
	Transform Transform `json:"transform,omitempty"`
}

// Transform places an asset in XR "local-floor" metres.
type Transform struct {
	// Translation x, y, z in metres (y up, the floor at y = 0); default 0, 0, 0.
	// +kubebuilder:validation:MinItems=3
	// +kubebuilder:validation:MaxItems=3
	// +optional
	Translation []float64 `json:"translation,omitempty"`
	// Rotation quaternion x, y, z, w (normalised when applied); default 0, 0, 0, 1.
	// +kubebuilder:validation:MinItems=4
	// +kubebuilder:validation:MaxItems=4
	// +optional
	Rotation []float64 `json:"rotation,omitempty"`
	// Scale multiplies the model's own size (glTF metres); default 1.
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
	// Steps is the most optimiser steps to take (each a batch of rays).
	// +kubebuilder:validation:Minimum=1
	// +kubebuilder:validation:Maximum=10000000
	// +optional
	Steps *int64 `json:"steps,omitempty"`
	// Duration is the wall-clock budget of the optimisation, e.g. "10m" (loading and saving not counted).
	// +kubebuilder:validation:XValidation:rule="duration(self) > duration('0s')",message="duration must be positive"
	// +optional
	Duration *metav1.Duration `json:"duration,omitempty"`
	// TargetPSNR stops training once the held-out photos' PSNR reaches this, in dB.
	// +kubebuilder:validation:Minimum=1
	// +kubebuilder:validation:Maximum=80
	// +optional
	TargetPSNR *float64 `json:"targetPSNR,omitempty"`
	// Sampler is where a ray's samples go: "grid", the occupancy grid (the default: what a ray crosses of
	// occupied space), or "proposal", a small density network's 16 per ray (sharper on real photos, see the
	// README's make bench-proposal; instantxr export's ONNX does not take it).
	// +kubebuilder:validation:Enum=grid;proposal
	// +optional
	Sampler string `json:"sampler,omitempty"`
	// Deadline bounds the train stage's Job (its activeDeadlineSeconds), loading and saving included: past it
	// the pod is stopped and the Scene fails with DeadlineExceeded. Default: duration plus 30 minutes, else
	// 24 hours. Changing it does not retrain a trained scene.
	// +kubebuilder:validation:XValidation:rule="duration(self) >= duration('1m')",message="deadline must be at least 1m"
	// +optional
	Deadline *metav1.Duration `json:"deadline,omitempty"`
}

// StorageSpec is the volume the scene's artifacts (photos, poses, weights) live on.
type StorageSpec struct {
	// Size of the volume (photos, poses, weights, assets); default 10Gi.
	// +kubebuilder:default="10Gi"
	// +optional
	Size resource.Quantity `json:"size,omitempty"`
	// StorageClassName of the volume; empty: the operator's (the chart's storageClassName), else the
	// cluster's default.
	// +optional
	StorageClassName *string `json:"storageClassName,omitempty"`
	// AccessMode of the volume: ReadWriteOnce (default) keeps renderers on one node; ReadWriteMany lets them
	// spread.
	// +kubebuilder:validation:Enum=ReadWriteOnce;ReadWriteMany;ReadWriteOncePod
	// +kubebuilder:default=ReadWriteOnce
	// +optional
	AccessMode corev1.PersistentVolumeAccessMode `json:"accessMode,omitempty"`
}

// SceneSpec is what to build.
type SceneSpec struct {
	// Photos of the place: an archive URL or a folder on a volume.
	Photos PhotoSource `json:"photos"`
	// Assets are the glTF models standing in the scene, at most 64, each with a unique name.
	// +kubebuilder:validation:MaxItems=64
	// +listType=map
	// +listMapKey=name
	// +optional
	Assets []Asset `json:"assets,omitempty"`
	// Alignment corrects the scene's scale, origin and heading in the headset's world.
	// +optional
	Alignment *Alignment `json:"alignment,omitempty"`
	// Training bounds the NeRF's training; default 10 minutes.
	// +kubebuilder:default={duration:"10m"}
	// +optional
	Training TrainingBudget `json:"training,omitempty"`
	// Resources of the reconstruct and train containers (GPUs as nvidia.com/gpu limits); empty: none requested.
	// +optional
	Resources corev1.ResourceRequirements `json:"resources,omitempty"`
	// WarmRenderers is how many renderer pods to keep loaded and Ready for this Scene once it is Ready: a new
	// XRSession takes them (each serves one session, and is replaced) instead of waiting for cold ones.
	// Default 0. They hold the renderer resources of the operator's configuration: a session that asks
	// for its own resources starts its own renderers.
	// +kubebuilder:validation:Minimum=0
	// +kubebuilder:validation:Maximum=16
	// +optional
	WarmRenderers int32 `json:"warmRenderers,omitempty"`
	// Storage is the Scene's volume.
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
	// RegisteredImages is how many photos structure from motion placed (or that carried their own poses).
	// +optional
	RegisteredImages int32 `json:"registeredImages,omitempty"`
	// PSNR of the held-out photos rendered by the trained scene, in dB.
	// +optional
	PSNR float64 `json:"psnr,omitempty"`
	// TrainingSeconds is how long the optimisation ran.
	// +optional
	TrainingSeconds float64 `json:"trainingSeconds,omitempty"`
	// Steps is how many optimiser steps it took.
	// +optional
	Steps int64 `json:"steps,omitempty"`
}

// TrainingProgress is what a running train pod last said (the operator reads it every ~10 s).
type TrainingProgress struct {
	// Step is the optimiser step reached.
	Step int64 `json:"step"`
	// Steps is the step budget; 0 when training is bounded by time or quality only.
	// +optional
	Steps int64 `json:"steps,omitempty"`
	// PSNR of the held-out photos at the last validation, in dB; 0 before the first.
	// +optional
	PSNR float64 `json:"psnr,omitempty"`
	// ElapsedSeconds of optimisation so far.
	// +optional
	ElapsedSeconds int64 `json:"elapsedSeconds,omitempty"`
	// SecondsLeft is the estimate until the first budget (steps or duration) runs out; a target PSNR may end
	// it sooner.
	// +optional
	SecondsLeft int64 `json:"secondsLeft,omitempty"`
	// Updated is when the operator read this.
	Updated metav1.Time `json:"updated"`
}

// StageStatus records a stage's last run: the hash of its inputs names its output folder, so a stage whose
// inputs did not change is never run again.
type StageStatus struct {
	// Name of the stage: fetch, reconstruct, train or assets.
	Name string `json:"name"`
	// InputHash is the sha256 of the stage's inputs and every earlier stage's.
	InputHash string `json:"inputHash"`
	// Job that ran (or runs) it.
	// +optional
	Job string `json:"job,omitempty"`
	// Done: the stage finished for these inputs.
	// +optional
	Done bool `json:"done,omitempty"`
	// Skipped: nothing to do for these inputs (poses given, no assets).
	// +optional
	Skipped bool `json:"skipped,omitempty"`
}

// SceneStatus is what has been built.
type SceneStatus struct {
	// Phase is the stage running (Fetching, Reconstructing, Training, PlacingAssets), Ready or Failed; a
	// stage's pod in trouble shows as "Pending: Unschedulable", "Training: OOMKilled" and so on.
	// +optional
	Phase string `json:"phase,omitempty"`
	// Conditions: PhotosReady, PosesReady, Trained, AssetsReady, Ready and (while it holds) Failed.
	// +listType=map
	// +listMapKey=type
	// +optional
	Conditions []metav1.Condition `json:"conditions,omitempty"`
	// ObservedGeneration is the spec generation this status describes.
	// +optional
	ObservedGeneration int64 `json:"observedGeneration,omitempty"`
	// Metrics are what the last training reported.
	// +optional
	Metrics *SceneMetrics `json:"metrics,omitempty"`
	// Progress of the training running now; cleared when it ends.
	// +optional
	Progress *TrainingProgress `json:"progress,omitempty"`
	// Job is the Job running now, if any.
	// +optional
	Job string `json:"job,omitempty"`
	// WarmRenderers is how many warm renderers are Ready for a session to take.
	// +optional
	WarmRenderers int32 `json:"warmRenderers,omitempty"`
	// Artifact is where the trained scene is: pvc://CLAIM/PATH.
	// +optional
	Artifact string `json:"artifact,omitempty"`
	// Stages are the stages' last runs, by name.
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
// +kubebuilder:printcolumn:name="Warm",type=integer,JSONPath=`.status.warmRenderers`,priority=1
// +kubebuilder:printcolumn:name="Step",type=integer,JSONPath=`.status.progress.step`,priority=1
// +kubebuilder:printcolumn:name="Val-PSNR",type=number,JSONPath=`.status.progress.psnr`,format=float,priority=1
// +kubebuilder:printcolumn:name="Left-s",type=integer,JSONPath=`.status.progress.secondsLeft`,priority=1
// +kubebuilder:printcolumn:name="Job",type=string,JSONPath=`.status.job`,priority=1
// +kubebuilder:printcolumn:name="Images",type=integer,JSONPath=`.status.metrics.registeredImages`,priority=1
// +kubebuilder:printcolumn:name="Artifact",type=string,JSONPath=`.status.artifact`,priority=1
// +kubebuilder:printcolumn:name="Age",type=date,JSONPath=`.metadata.creationTimestamp`
type Scene struct {
	metav1.TypeMeta   `json:",inline"`
	metav1.ObjectMeta `json:"metadata,omitempty"`

	// Spec is what to build: photos, assets, alignment and the training budget.
	Spec SceneSpec `json:"spec"`
	// Status is what has been built, and what is running now.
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
