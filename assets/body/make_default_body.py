"""Builds autocbct's default body model, an SMPL-format .npz, from the open Anny body model.

Anny (PyPI `anny` 0.6.2: Apache-2.0 code, CC0 MakeHuman/MPFB2 assets) is read without torch
through the NumPy backend of PyPI `body-models` 0.26.2. What this script writes:

- v_template (V,3), shapedirs (V,3,10): mean and PCA of sampled adult Anny bodies, scaled so that
  beta ~ N(0, I). V = the 13,718 surface vertices + 24 joint anchor vertices (see below).
- posedirs (V,3,207): zeros (Anny has no pose correctives).
- weights (V,24): Anny's 163 bone weights folded into SMPL's 24 parts.
- J_regressor (24,V): exact. MakeHuman places each joint at the centroid of a helper cube of
  vertices, so every joint is linear in the shape blend shapes. Instead of keeping the 5,440 helper
  vertices, the script appends one anchor vertex per SMPL joint (its bone head, computed by Anny
  from those cubes) to the PCA data; J_regressor is one-hot on the anchors. No face uses them.
- kintree_table (2,24) (SMPL parents; root parent 4294967295), f (F,3) uint32 triangles.
- kp15_regressor (15,V), coco17_regressor (17,V): keypoint regressors (keypoints = J . v) for the
  paper's 15 joints and COCO-17. COCO rows come from Anny's data/keypoints/coco.pth; the paper's
  limbs use the same rows, neck = mean of the shoulders, head top = the crown vertex.

Axes: Anny is Z-up facing -Y; the output is SMPL's convention, Y-up facing +Z, +X the body's left.
Units: metres.

It also writes heldout_joints.npz: 50 held-out bodies (betas fitted to their vertices by least
squares, and Anny's own skeleton joints), which the Rust tests use to check joint accuracy.

Usage: python make_default_body.py <unpacked anny package dir>/anny <output dir>
"""

import json
import sys
import time
from pathlib import Path

import numpy as np

SEED = 20261212
N_TRAIN = 300
N_HELDOUT = 50
N_BETAS = 10

SMPL_JOINTS = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_hand", "right_hand",
]
SMPL_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]

# SMPL joint -> the Anny bone whose head is that joint.
JOINT_BONE = {
    "pelvis": "root", "left_hip": "upperleg01.L", "right_hip": "upperleg01.R",
    "spine1": "spine04", "left_knee": "lowerleg01.L", "right_knee": "lowerleg01.R",
    "spine2": "spine03", "left_ankle": "foot.L", "right_ankle": "foot.R", "spine3": "spine01",
    "left_foot": "toe2-1.L", "right_foot": "toe2-1.R", "neck": "neck01",
    "left_collar": "clavicle.L", "right_collar": "clavicle.R", "head": "head",
    "left_shoulder": "upperarm01.L", "right_shoulder": "upperarm01.R",
    "left_elbow": "lowerarm01.L", "right_elbow": "lowerarm01.R", "left_wrist": "wrist.L",
    "right_wrist": "wrist.R", "left_hand": "finger3-1.L", "right_hand": "finger3-1.R",
}

# Anny bones that start an SMPL part; every other bone joins the part of its nearest listed
# ancestor (face bones -> head, toes -> foot, ...).
BONE_PART = {
    "root": "pelvis", "pelvis.L": "pelvis", "pelvis.R": "pelvis", "spine05": "pelvis",
    "upperleg01.L": "left_hip", "upperleg01.R": "right_hip",
    "lowerleg01.L": "left_knee", "lowerleg01.R": "right_knee",
    "foot.L": "left_ankle", "foot.R": "right_ankle",
    "toe1-1.L": "left_foot", "toe2-1.L": "left_foot", "toe3-1.L": "left_foot",
    "toe4-1.L": "left_foot", "toe5-1.L": "left_foot",
    "toe1-1.R": "right_foot", "toe2-1.R": "right_foot", "toe3-1.R": "right_foot",
    "toe4-1.R": "right_foot", "toe5-1.R": "right_foot",
    "spine04": "spine1", "spine03": "spine2", "spine01": "spine3",
    "neck01": "neck", "head": "head",
    "clavicle.L": "left_collar", "clavicle.R": "right_collar",
    "upperarm01.L": "left_shoulder", "upperarm01.R": "right_shoulder",
    "lowerarm01.L": "left_elbow", "lowerarm01.R": "right_elbow",
    "wrist.L": "left_wrist", "wrist.R": "right_wrist",
}
for side, smpl in (("L", "left_hand"), ("R", "right_hand")):
    for f in (2, 3, 4, 5):
        BONE_PART[f"finger{f}-1.{side}"] = smpl
    BONE_PART[f"finger1-2.{side}"] = smpl

COCO17 = [
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle",
]
# The paper's 15 joints, in the order of its supplementary material.
PAPER15 = [
    "right_ankle", "right_knee", "right_hip", "left_hip", "left_knee", "left_ankle",
    "right_wrist", "right_elbow", "right_shoulder", "left_shoulder", "left_elbow", "left_wrist",
    "neck", "head_top", "nose",
]


def to_smpl_axes(p):
    """Anny (Z-up, facing -Y) -> SMPL (Y-up, facing +Z): (x, y, z) -> (x, z, -y)."""
    out = np.empty_like(p)
    out[..., 0] = p[..., 0]
    out[..., 1] = p[..., 2]
    out[..., 2] = -p[..., 1]
    return out


def sample_phenotypes(rng, n):
    """Adults: gender, muscle, weight, height, proportions ~ U[0,1]; age ~ U[0.5, 1]."""
    ph = rng.uniform(0.0, 1.0, size=(n, 6))
    ph[:, 1] = rng.uniform(0.5, 1.0, size=n)
    return ph


def bodies(model, phenotypes, bone_ids):
    """Vertices (N,13718,3) and the listed bone heads (N,24,3) at rest pose, SMPL axes."""
    rest = model.get_rest_pose(batch_dims=(len(phenotypes),))
    rest["shape"] = phenotypes.astype(np.float32)
    v = np.asarray(model.forward_vertices(**rest), dtype=np.float64)
    t = np.asarray(model.forward_skeleton(**rest), dtype=np.float64)
    j = t[:, bone_ids][:, :, :3, 3]  # index bones first: mixing a list with slices moves its axis
    return to_smpl_axes(v), to_smpl_axes(j)


def main():
    anny_dir, out_dir = Path(sys.argv[1]), Path(sys.argv[2])
    out_dir.mkdir(parents=True, exist_ok=True)
    from body_models.anny.numpy import ANNY
    from body_models.anny import _io
    import ptloader

    t0 = time.time()
    model = ANNY(model_path=str(anny_dir))
    assets = model._assets
    labels = list(assets.bone_labels)
    parents = list(assets.kinematic_tree.parents)
    print(f"loaded Anny in {time.time() - t0:.1f} s: {assets.template_vertices.shape[0]} vertices, {len(labels)} bones")

    bone_ids = [labels.index(JOINT_BONE[j]) for j in SMPL_JOINTS]
    rng = np.random.default_rng(SEED)
    train_ph = sample_phenotypes(rng, N_TRAIN)
    held_ph = sample_phenotypes(rng, N_HELDOUT)
    v_train, j_train = bodies(model, train_ph, bone_ids)
    v_held, j_held = bodies(model, held_ph, bone_ids)
    n_surface = v_train.shape[1]

    # PCA over surface vertices plus the joint anchors.
    x_train = np.concatenate([v_train, j_train], axis=1).reshape(N_TRAIN, -1)
    mean = x_train.mean(axis=0)
    u, s, vt = np.linalg.svd(x_train - mean, full_matrices=False)
    explained = (s[:N_BETAS] ** 2).sum() / (s ** 2).sum()
    scale = s[:N_BETAS] / np.sqrt(N_TRAIN - 1)
    dirs = (vt[:N_BETAS] * scale[:, None]).T  # (3V', B)
    n_all = n_surface + len(SMPL_JOINTS)
    v_template = mean.reshape(n_all, 3)
    shapedirs = dirs.reshape(n_all, 3, N_BETAS)
    print(f"PCA: {N_BETAS} directions explain {100 * explained:.3f} % of the shape variance")

    # Held-out check: fit betas to the held-out surfaces, compare regressed joints to Anny's.
    a = shapedirs[:n_surface].reshape(-1, N_BETAS)
    held_betas = np.linalg.lstsq(a, (v_held - v_template[None, :n_surface]).reshape(N_HELDOUT, -1).T, rcond=None)[0].T
    v_fit = v_template[None] + np.einsum("vcb,nb->nvc", shapedirs, held_betas)
    surf_err = np.linalg.norm(v_fit[:, :n_surface] - v_held, axis=-1)
    joint_err = np.linalg.norm(v_fit[:, n_surface:] - j_held, axis=-1)
    print(f"held-out surface error: mean {1000 * surf_err.mean():.2f} mm, max {1000 * surf_err.max():.1f} mm")
    print(f"held-out joint error: mean {1000 * joint_err.mean():.2f} mm, max {1000 * joint_err.max():.1f} mm")

    # Skin weights folded into SMPL parts.
    part_of_bone = []
    for b in range(len(labels)):
        k = b
        while labels[k] not in BONE_PART:
            k = parents[k]
        part_of_bone.append(SMPL_JOINTS.index(BONE_PART[labels[k]]))
    lbs = np.asarray(assets.lbs_weights, dtype=np.float64)
    weights = np.zeros((n_all, 24))
    for b, p in enumerate(part_of_bone):
        weights[:n_surface, p] += lbs[:, b]
    weights[:n_surface] /= weights[:n_surface].sum(axis=1, keepdims=True)
    for j in range(24):
        weights[n_surface + j, j] = 1.0

    j_regressor = np.zeros((24, n_all))
    for j in range(24):
        j_regressor[j, n_surface + j] = 1.0

    # Keypoint regressors. Map coco.pth's 19,158-vertex rows onto the surface vertices.
    raw = _io._load_data_numpy(anny_dir, _io.get_cache_dir() / "anny" / "preprocessed",
                               rig="default", eyes=True, tongue=True)
    faces, _ = _io._edit_mesh_faces(raw["faces"], raw["face_uvs"])
    used = np.unique(faces.reshape(-1))
    assert len(used) == n_surface, (len(used), n_surface)
    coco_raw = ptloader.load(str(anny_dir / "data" / "keypoints" / "coco.pth"))
    coco = np.zeros((17, n_all))
    for i, name in enumerate(COCO17):
        row = np.asarray(coco_raw[name], dtype=np.float64)
        lost = np.abs(row).sum() - np.abs(row[used]).sum()
        assert lost < 1e-6, f"{name}: regressor weight on removed vertices {lost}"
        coco[i, :n_surface] = row[used]
    head_part = SMPL_JOINTS.index("head")
    head_verts = np.nonzero(weights[:n_surface, head_part] > 0.5)[0]
    crown = head_verts[np.argmax(v_template[head_verts, 1])]
    kp15 = np.zeros((15, n_all))
    for i, name in enumerate(PAPER15):
        if name in COCO17:
            kp15[i] = coco[COCO17.index(name)]
        elif name == "neck":
            kp15[i] = 0.5 * (coco[COCO17.index("left_shoulder")] + coco[COCO17.index("right_shoulder")])
        elif name == "head_top":
            kp15[i, crown] = 1.0

    tri = np.asarray(assets.triangles, dtype=np.uint32)
    kintree = np.zeros((2, 24), dtype=np.int64)
    kintree[0] = [p if p >= 0 else 4294967295 for p in SMPL_PARENTS]
    kintree[1] = np.arange(24)

    f32 = np.float32
    np.savez_compressed(
        out_dir / "anny_smpl.npz",
        v_template=v_template.astype(f32),
        shapedirs=shapedirs.astype(f32),
        posedirs=np.zeros((n_all, 3, 207), dtype=f32),
        J_regressor=j_regressor.astype(f32),
        weights=weights.astype(f32),
        kintree_table=kintree,
        f=tri,
        kp15_regressor=kp15.astype(f32),
        coco17_regressor=coco.astype(f32),
    )
    np.savez_compressed(
        out_dir / "heldout_joints.npz",
        betas=held_betas.astype(np.float64),
        joints=j_held.astype(np.float64),
    )
    per_joint = {name: round(float(1000 * joint_err[:, i].mean()), 3) for i, name in enumerate(SMPL_JOINTS)}
    sidecar = {
        "name": "anny-smpl24",
        "format": "SMPL-format npz (v_template, shapedirs, posedirs, J_regressor, weights, kintree_table, f) plus kp15_regressor and coco17_regressor",
        "source": "Anny body model, PyPI anny==0.6.2 (NAVER LABS Europe), read with PyPI body-models==0.26.2 (NumPy backend)",
        "licence": "CC0-1.0 (MakeHuman/MPFB2 assets in Anny); conversion script Apache-2.0; see NOTICE",
        "script": "assets/body/make_default_body.py",
        "seed": SEED,
        "vertices": int(n_all),
        "surface_vertices": int(n_surface),
        "joint_anchor_vertices": "the last 24 vertices, one per SMPL joint, used by no face",
        "faces": int(len(tri)),
        "betas": N_BETAS,
        "pca_training_bodies": N_TRAIN,
        "pca_explained_variance": round(float(explained), 6),
        "heldout_bodies": N_HELDOUT,
        "heldout_surface_error_mm": {"mean": round(float(1000 * surf_err.mean()), 3), "max": round(float(1000 * surf_err.max()), 3)},
        "heldout_joint_error_mm": {"mean": round(float(1000 * joint_err.mean()), 3), "max": round(float(1000 * joint_err.max()), 3), "per_joint": per_joint},
        "axis_convention": "SMPL: +Y up (head), +Z forward (face), +X the body's left; metres",
        "rest_pose": "Anny/MakeHuman A-pose",
        "joint_names": SMPL_JOINTS,
        "kp15_names": PAPER15,
        "coco17_names": COCO17,
        "phenotype_sampling": "gender, muscle, weight, height, proportions ~ U[0,1]; age ~ U[0.5,1] (adults)",
    }
    (out_dir / "anny_smpl.json").write_text(json.dumps(sidecar, indent=2) + "\n")
    print(json.dumps(sidecar["heldout_joint_error_mm"], indent=1))


if __name__ == "__main__":
    main()
