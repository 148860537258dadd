//! The body model against its own definition and against the source model's skeleton.

use autocbct::body::joints::{KeypointSet, SMPL24};
use autocbct::body::model::BodyModel;
use autocbct::body::npz::{Npz, write_npz_f64};
use autocbct::body::prior::{ArmPlacement, LyingPrior, PoseChoice};
use autocbct::body::subset::VertexSubset;
use autocbct::body::{Body, BodyParams, PosedBody, RoiId, default_model_path};
use autocbct::util::rng::Rng;
use glam::DVec3;

fn default_body() -> Body {
    Body::load_default().expect("the shipped default model loads")
}

#[test]
fn zero_pose_and_shape_give_the_template() {
    let body = default_body();
    let m = &body.model;
    let mut out = PosedBody::for_model(m);
    m.forward(&BodyParams::default(), &mut out);
    for (a, b) in out.vertices.iter().zip(m.v_template()) {
        assert!((*a - *b).length() < 1e-9);
    }
    for (j, name) in SMPL24.iter().enumerate() {
        let expected = m.j_regressor().apply_row(j, m.v_template());
        assert!((out.joints[j] - expected).length() < 1e-9, "{name}");
    }
}

#[test]
fn bending_the_right_elbow_moves_only_the_right_forearm_and_hand() {
    let body = default_body();
    let m = &body.model;
    let mut rest = PosedBody::for_model(m);
    m.forward(&BodyParams::default(), &mut rest);
    let mut params = BodyParams::default();
    params.pose[19] = DVec3::new(0.0, 0.0, 1.2);
    let mut bent = PosedBody::for_model(m);
    m.forward(&params, &mut bent);
    let forearm_or_hand = [19usize, 21, 23];
    let mut moved = 0;
    for v in 0..m.vertex_count() {
        let d = (bent.vertices[v] - rest.vertices[v]).length();
        let in_forearm = m
            .skin_weights(v)
            .any(|(j, w)| forearm_or_hand.contains(&j) && w > 0.0);
        if in_forearm {
            moved += usize::from(d > 1e-6);
        } else {
            assert!(d < 1e-9, "vertex {v} outside the right forearm moved {d} m");
        }
    }
    assert!(moved > 500, "only {moved} forearm vertices moved");
}

#[test]
fn every_skin_weight_row_sums_to_one() {
    let mut npz = Npz::open(&default_model_path()).unwrap();
    let w = npz.array("weights").unwrap();
    for (i, row) in w.data.chunks_exact(24).enumerate() {
        let s: f64 = row.iter().sum();
        assert!((s - 1.0).abs() < 1e-5, "row {i} sums to {s}");
    }
}

fn official_shaped_file(
    dir: &std::path::Path,
    break_key: Option<(&str, Vec<usize>)>,
    drop: Option<&str>,
) -> std::path::PathBuf {
    let (v, f) = (6890, 13776);
    let mut rng = Rng::new(1);
    let mut rand =
        |n: usize, scale: f64| (0..n).map(|_| rng.normal() * scale).collect::<Vec<f64>>();
    let mut weights = vec![0.0; v * 24];
    let mut jreg = vec![0.0; 24 * v];
    for i in 0..v {
        weights[i * 24 + i % 24] = 1.0;
        jreg[(i % 24) * v + i] = 24.0 / v as f64;
    }
    let kintree: Vec<f64> = [
        4294967295.0,
        0.,
        0.,
        0.,
        1.,
        2.,
        3.,
        4.,
        5.,
        6.,
        7.,
        8.,
        9.,
        9.,
        9.,
        12.,
        13.,
        14.,
        16.,
        17.,
        18.,
        19.,
        20.,
        21.,
    ]
    .into_iter()
    .chain((0..24).map(f64::from))
    .collect();
    let faces: Vec<f64> = (0..f * 3).map(|i| ((i * 7919) % v) as f64).collect();
    let mut arrays = vec![
        ("v_template", vec![v, 3], rand(v * 3, 0.3)),
        ("shapedirs", vec![v, 3, 10], rand(v * 30, 0.01)),
        ("posedirs", vec![v, 3, 207], rand(v * 3 * 207, 0.001)),
        ("J_regressor", vec![24, v], jreg),
        ("weights", vec![v, 24], weights),
        ("kintree_table", vec![2, 24], kintree),
        ("f", vec![f, 3], faces),
    ];
    if let Some((key, shape)) = break_key {
        let a = arrays.iter_mut().find(|a| a.0 == key).unwrap();
        a.2 = vec![0.0; shape.iter().product()];
        a.1 = shape;
    }
    arrays.retain(|a| Some(a.0) != drop);
    let path = dir.join("SMPL_NEUTRAL.npz");
    write_npz_f64(&path, &arrays).unwrap();
    path
}

#[test]
fn a_file_with_official_smpl_dimensions_loads_and_poses() {
    let dir = tempfile::tempdir().unwrap();
    let path = official_shaped_file(dir.path(), None, None);
    let body = Body::load(&path).expect("loads");
    assert_eq!(body.model.vertex_count(), 6890);
    assert!(body.model.has_pose_correctives());
    let mut params = BodyParams::default();
    params.pose[18] = DVec3::new(0.0, 0.5, 0.0);
    params.betas[0] = 1.0;
    let mut out = PosedBody::for_model(&body.model);
    body.model.forward(&params, &mut out);
    assert!(out.vertices.iter().all(|p| p.is_finite()));
    let kp = body.keypoints.keypoints(KeypointSet::Paper15, &out);
    assert!(kp.iter().all(|p| p.is_finite()));
    // With pose correctives, part of the mesh posed on its own is the full pass's, exactly.
    let mut subset = VertexSubset::new(&body.model, [10u32, 5000]);
    let got = subset.pose(&body.model, &params);
    assert_eq!(got.vertex(10), Some(out.vertices[10]));
    assert_eq!(got.vertex(5000), Some(out.vertices[5000]));
    assert_eq!(got.joint(18), Some(out.joints[18]));
}

#[test]
fn a_missing_key_or_wrong_shape_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = official_shaped_file(dir.path(), Some(("weights", vec![6890, 23])), None);
    let err = BodyModel::load(&path).unwrap_err().to_string();
    assert!(
        err.contains("'weights'")
            && err.contains("(V, 24) with V = 6890")
            && err.contains("(6890, 23)"),
        "{err}"
    );
    let path = official_shaped_file(dir.path(), None, Some("J_regressor"));
    let err = BodyModel::load(&path).unwrap_err().to_string();
    assert!(err.contains("missing key 'J_regressor'"), "{err}");
    let path = official_shaped_file(dir.path(), Some(("shapedirs", vec![6890, 3, 4])), None);
    let err = BodyModel::load(&path).unwrap_err().to_string();
    assert!(
        err.contains("'shapedirs'") && err.contains("(6890, 3, 4)"),
        "{err}"
    );
}

#[test]
fn regressed_joints_match_the_source_skeleton_on_held_out_shapes() {
    let body = default_body();
    let m = &body.model;
    let mut held =
        Npz::open(&autocbct::doctor::assets_dir().join("body/heldout_joints.npz")).unwrap();
    let betas = held.array("betas").unwrap();
    let joints = held.array("joints").unwrap();
    let n = betas.shape[0];
    assert_eq!(n, 50);
    let mut out = PosedBody::for_model(m);
    let mut per_joint = [0.0f64; 24];
    for s in 0..n {
        let mut p = BodyParams::default();
        p.betas.copy_from_slice(&betas.data[s * 10..s * 10 + 10]);
        m.forward(&p, &mut out);
        for (j, acc) in per_joint.iter_mut().enumerate() {
            let t = &joints.data[(s * 24 + j) * 3..(s * 24 + j) * 3 + 3];
            *acc += (out.joints[j] - DVec3::new(t[0], t[1], t[2])).length() * 1000.0 / n as f64;
        }
    }
    println!("held-out joint error (mm), {n} bodies:");
    for (j, e) in per_joint.iter().enumerate() {
        println!("  {:<16} {e:6.2}", SMPL24[j]);
    }
    let mean = per_joint.iter().sum::<f64>() / 24.0;
    println!("  {:<16} {mean:6.2}", "mean");
    assert!(mean < 2.0, "mean joint error {mean:.2} mm");
}

#[test]
fn targets_are_found_and_sit_where_anatomy_says() {
    let body = default_body();
    let mut out = PosedBody::for_model(&body.model);
    body.model.forward(&BodyParams::default(), &mut out);
    let j = |name: &str| out.joints[autocbct::body::joints::smpl_index(name).unwrap()];
    for id in RoiId::ALL {
        assert!(body.rois.locate(id, &out).is_some(), "{id:?} missing");
    }
    let at = |id| body.rois.locate(id, &out).unwrap().position;
    let rw = at(RoiId::RadialArteryRight);
    let d_wrist = (rw - j("right_wrist")).length();
    assert!(
        d_wrist > 0.01 && d_wrist < 0.05,
        "right radial artery {d_wrist:.3} m from the wrist joint"
    );
    assert!(rw.x < 0.0 && at(RoiId::RadialArteryLeft).x > 0.0, "sides");
    let head_top = at(RoiId::HeadTop);
    assert!(
        head_top.y > j("head").y + 0.08,
        "head top above the head joint"
    );
    let hc = at(RoiId::HeadCenter);
    assert!(
        (hc - j("head")).length() < 0.08,
        "head centre near the head joint"
    );
    let chest = at(RoiId::Chest);
    assert!(chest.x.abs() < 0.03 && chest.y > at(RoiId::Abdomen).y);
    let fa = at(RoiId::FemoralArteryRight);
    assert!(fa.x < 0.0 && fa.y < j("right_hip").y && fa.z > j("right_hip").z - 0.05);
    // Targets follow the body: translate it and they move the same.
    let params = BodyParams {
        translation: DVec3::new(0.3, -0.2, 1.0),
        ..Default::default()
    };
    body.model.forward(&params, &mut out);
    let moved = body
        .rois
        .locate(RoiId::RadialArteryRight, &out)
        .unwrap()
        .position;
    assert!((moved - rw - params.translation).length() < 1e-9);
}

#[test]
fn the_lying_prior_gives_supine_bodies_in_the_requested_placements() {
    let body = default_body();
    let prior = LyingPrior::default();
    let mut out = PosedBody::for_model(&body.model);
    for (arms, head_first) in [
        (ArmPlacement::AtSides, true),
        (ArmPlacement::OnArmBoards, true),
        (ArmPlacement::OverHead, false),
    ] {
        let mut rng = Rng::new(3);
        let choice = PoseChoice {
            head_first,
            arms,
            head_turn_rad: 0.5,
            knee_bend_rad: 0.2,
        };
        let s = prior.pose(&body.model, [0.0; 10], choice, &mut rng);
        body.model.forward(&s.params, &mut out);
        let zs: Vec<f64> = out.vertices.iter().map(|v| v.z).collect();
        let thickness = zs.iter().cloned().fold(f64::MIN, f64::max)
            - zs.iter().cloned().fold(f64::MAX, f64::min);
        assert!(
            thickness < 0.5,
            "{arms:?}: lying body is {thickness:.2} m thick"
        );
        let head = out.joints[15];
        let pelvis = out.joints[0];
        assert_eq!(
            head.y > pelvis.y,
            head_first,
            "{arms:?}: head first = {head_first}"
        );
        let (lw, rw) = (out.joints[20], out.joints[21]);
        let spread = (lw.x - rw.x).abs();
        match arms {
            ArmPlacement::AtSides => assert!(spread < 0.75, "wrists {spread:.2} m apart"),
            ArmPlacement::OnArmBoards => assert!(spread > 1.1, "wrists {spread:.2} m apart"),
            ArmPlacement::OverHead => assert!(
                (lw.y - pelvis.y).abs() > (head.y - pelvis.y).abs(),
                "wrists beyond the head"
            ),
        }
    }
}
