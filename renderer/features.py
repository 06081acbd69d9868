"""SIFT features and matched photo pairs in a COLMAP database (pycolmap): what SfM maps and what triangulating
given poses needs. Small sets match every pair; large unordered sets match each photo with its look-alikes
(retrieval); a video's stills match their neighbours in time."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .artifact import ArtifactError

EXHAUSTIVE_MAX = 150  # above this many photos, exhaustive matching (quadratic) gives way to retrieval
RETRIEVED = 30  # retrieval matches each photo with this many look-alikes (make bench-sfm: room-200)
TRAIN_DESCRIPTORS = 100_000  # the visual words are learned from this many of the set's descriptors


def extract(groups: list[list[str]], images: Path, db: Path, max_features: int, log) -> None:
    """SIFT features of every photo (names under `images`), one camera per group, a few photos at a time so
    the user sees i/N."""
    import pycolmap

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "SIMPLE_RADIAL"  # focal from COLMAP's default guess, refined by mapping: never forced
    extract = pycolmap.FeatureExtractionOptions()
    extract.sift.max_num_features = max_features
    n = sum(len(g) for g in groups)
    chunk, done = max(8, n // 10), 0  # about ten progress lines (each call has a start-up cost)
    for names in groups:
        reader.existing_camera_id = -1  # the group's first chunk makes its camera, later chunks share it
        for i in range(0, len(names), chunk):
            pycolmap.extract_features(db, images, image_names=names[i : i + chunk], reader_options=reader,
                                      camera_mode=pycolmap.CameraMode.SINGLE, extraction_options=extract,
                                      device=pycolmap.Device.auto)
            if reader.existing_camera_id == -1:
                with pycolmap.Database.open(db) as database:
                    reader.existing_camera_id = database.read_image_with_name(names[0]).camera_id
            done += len(names[i : i + chunk])
            log(f"features: {done}/{n} photos")


def match(db: Path, n: int, ordered: bool, how: str, log) -> None:
    """Pairs to match: every pair of a small set; a video's stills with their neighbours in time; a large
    unordered set (or `how`) each photo with the photos that look most like it (retrieval)."""
    import pycolmap

    how = how if how != "auto" else "sequential" if ordered else "exhaustive" if n <= EXHAUSTIVE_MAX else "retrieval"
    if how == "retrieval" and n <= 2:
        how = "exhaustive"  # nothing to choose among
    if how == "exhaustive":
        log(f"matching: every pair of {n} photos ({n * (n - 1) // 2} pairs)")
        pycolmap.match_exhaustive(db, device=pycolmap.Device.auto)
    elif how == "sequential":
        pairing = pycolmap.SequentialPairingOptions()
        pairing.overlap, pairing.quadratic_overlap = 20, True
        why = ": a video's stills" if ordered else ""
        log(f"matching: {n} photos, each with its 20 neighbours in name order (sequential{why})")
        pycolmap.match_sequential(db, pairing_options=pairing, device=pycolmap.Device.auto)
    else:
        pairing = pycolmap.VocabTreePairingOptions()
        pairing.vocab_tree_path = str(visual_index(db, db.with_name("visual-index.bin"), log))
        pairing.num_images = min(RETRIEVED, n - 1)
        log(f"matching: {n} photos, each with the {pairing.num_images} that look most like it (retrieval)")
        pycolmap.match_vocabtree(db, pairing_options=pairing, device=pycolmap.Device.auto)
    with pycolmap.Database.open(db) as database:
        geometries = database.read_two_view_geometries()[1]
    usable = sum(len(g.inlier_matches) >= 15 for g in geometries)
    log(f"matching: {len(geometries)} pairs matched, {usable} with 15 or more inlier matches")


def visual_index(db: Path, path: Path, log) -> Path:
    """A vocabulary of visual words learned from this set's own descriptors (COLMAP's vocab_tree_builder,
    through pycolmap's VisualIndex). COLMAP's pretrained trees are downloads, which nothing here makes at run
    time; a set's own words serve retrieval within that set (a sample of each photo's descriptors, about 40
    per word, as faiss's k-means wants)."""
    import pycolmap

    rng = np.random.default_rng(0)
    parts, kind = [], None
    with pycolmap.Database.open(db) as database:
        images = database.read_all_images()
        per = max(1, TRAIN_DESCRIPTORS // max(len(images), 1))
        for img in images:  # sampled as read: a large set's descriptors are never all held at once
            d = database.read_descriptors(img.image_id)
            kind = d.type
            parts.append(d.to_float().data[rng.permutation(len(d.data))[:per]])
    if sum(len(q) for q in parts) < 64:
        raise ArtifactError(f"{sum(len(q) for q in parts)} SIFT features in the whole set: too few to retrieve "
                            "photos by (the photos need texture)")
    sample = np.concatenate(parts)
    words = int(np.clip(2 ** np.floor(np.log2(len(sample) / 40)), 64, 4096))
    t0 = time.perf_counter()
    index = pycolmap.VisualIndex.create(128, 64)
    build = pycolmap.VisualIndex.BuildOptions()
    build.num_visual_words, build.num_iterations, build.num_rounds = words, 20, 1
    index.build(build, pycolmap.FeatureDescriptorsFloat(kind, sample.astype(np.float32)))
    index.write(str(path))
    log(f"retrieval: {words} visual words from {len(sample)} descriptors in {time.perf_counter() - t0:.1f}s")
    return path


def why_not_registered(db: Path, names: list[str]) -> list[str]:
    """For each photo left out: its features and how many photos it was matched with (the usual reasons)."""
    import pycolmap

    database = pycolmap.Database.open(db)
    try:
        ids = {img.name: img.image_id for img in database.read_all_images()}
        partners: dict[int, int] = {}
        for pair_id, geometry in zip(*database.read_two_view_geometries(), strict=True):
            if len(geometry.inlier_matches) < 15:  # below the mappers' min_num_matches: not a usable match
                continue
            a, b = pycolmap.pair_id_to_image_pair(pair_id)
            partners[a] = partners.get(a, 0) + 1
            partners[b] = partners.get(b, 0) + 1
        return [f"{n} ({database.num_keypoints_for_image(ids[n])} features, matched with "
                f"{partners.get(ids[n], 0)} photos)" for n in names if n in ids]
    finally:
        database.close()
