//! Mimic joints on the chain: a telescoping construction-robot column (a prismatic master, two
//! prismatic mimics with multipliers 0.8 and 0.6 and non-zero offsets) and a boom with a
//! levelling revolute mimic (multiplier -1, offset 0.1 rad). Imported, checked against an
//! independent URDF forward kinematics (`common::urdf_fk`), calibrated from simulated readings,
//! exported and patched, round-tripped through the model TOML. The stages and the levelling axis
//! carry small as-built tilts (a few mrad): exactly collinear stages would make the nominal a
//! special point where fewer parameters are identifiable than on the real robot.

mod common;

use std::path::Path;

use common::urdf_fk::{is_driven, reference_fk, reference_path};
use common::{fk, pose_gap, random_q_inset};
use kincal::cell::simulate::{ToleranceModel, perturb};
use kincal::io::urdf::{ImportOptions, UrdfError, UrdfImport, parse_urdf};
use kincal::io::urdf_export::{ExportOptions, urdf_string};
use kincal::io::urdf_patch::patch_urdf;
use kincal::io::{model_to_toml, parse_model};
use kincal::model::kinematics::{
    Chain, DEG, Workspace, forward_kinematics, joint_jacobian, orientation_param_jacobian,
    point_param_jacobian, point_param_row, rotation_vector,
};
use kincal::model::mimic::expand_readings;
use kincal::model::{JointKind, JointParam, Model, ParamKind};
use kincal::solve::identifiability::{self, IdentifiabilityOptions};
use kincal::solve::lm::{CalibrationOptions, calibrate};
use kincal::{Dataset, Fixture, NoiseSigmas, Observation, Problem, Reading};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A telescoping column on a slewing base, a boom with a levelled wrist, and a tool.
const COLUMN_URDF: &str = include_str!("data/urdf/column_mimic.urdf");

fn import(text: &str) -> UrdfImport {
    parse_urdf(
        text,
        "column.urdf",
        &ImportOptions::between("base_link", "tool0"),
    )
    .unwrap()
}

fn scale(model: &Model, j: usize) -> f64 {
    model.param(ParamKind::Joint {
        joint: j,
        which: JointParam::Scale,
    })
}

/// URDF positions (rad, m) of the actuated joints at readings `q`: `scale * q`, the true joint
/// value less the encoder offset the export folds into the origin (a reader applying the side
/// file's scales).
fn urdf_positions(model: &Model, q: &[f64]) -> Vec<f64> {
    model
        .actuated()
        .iter()
        .zip(q)
        .map(|(&j, &qi)| {
            let v = scale(model, j) * qi;
            match model.joints()[j].kind {
                JointKind::Revolute => v * DEG,
                JointKind::Prismatic => v / 1000.0,
            }
        })
        .collect()
}

/// Largest position (mm) and rotation (rad) gap between `model` and the URDF `text` (read by the
/// reference FK) over 300 random readings.
fn gap_to_urdf(model: &Model, text: &str, seed: u64) -> (f64, f64) {
    let path = reference_path(text, "base_link", "tool0");
    let driven = (0..path.len()).filter(|&k| is_driven(&path, k)).count();
    assert_eq!(driven, model.n_readings(), "driven joints of the URDF");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut dp, mut dr) = (0.0f64, 0.0f64);
    for _ in 0..300 {
        let q = random_q_inset(model, &mut rng, 0.0);
        let (p, r) = pose_gap(
            &fk(model, &q),
            &reference_fk(&path, &urdf_positions(model, &q)),
        );
        dp = dp.max(p);
        dr = dr.max(r);
    }
    (dp, dr)
}

#[test]
fn the_column_imports_with_its_mimic_relations_and_the_urdf_fk() {
    let model = import(COLUMN_URDF).model;
    assert_eq!(model.n_joints(), 7);
    assert_eq!(model.n_readings(), 4);
    let names: Vec<&str> = model.reading_joints().map(|j| j.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "slew_joint",
            "column_prismatic_joint",
            "boom_joint",
            "wrist_joint"
        ]
    );
    // Units: mm per mm and mm for the column, deg per deg and deg for the levelling joint.
    let middle = model.mimic(2).unwrap();
    assert_eq!((middle.master, middle.multiplier), (1, 0.8));
    assert!((middle.offset - 50.0).abs() < 1e-12);
    let top = model.mimic(3).unwrap();
    assert_eq!((top.master, top.multiplier), (1, 0.6));
    assert!((top.offset + 20.0).abs() < 1e-12);
    let level = model.mimic(5).unwrap();
    assert_eq!((level.master, level.multiplier), (4, -1.0));
    assert!((level.offset - 0.1 / DEG).abs() < 1e-12);
    assert!(model.mimic(0).is_none() && model.mimic(1).is_none());
    // Every joint's reading: the column's mimics follow its travel.
    let full = expand_readings(&model, &[10.0, 300.0, 20.0, -5.0]);
    let want = [10.0, 300.0, 290.0, 160.0, 20.0, -20.0 + 0.1 / DEG, -5.0];
    for (a, b) in full.iter().zip(want) {
        assert!((a - b).abs() < 1e-12, "{full:?}");
    }
    let (dp, dr) = gap_to_urdf(&model, COLUMN_URDF, 1);
    eprintln!("imported column vs the URDF's own FK: {dp:.3e} mm, {dr:.3e} rad");
    assert!(dp < 1e-9 && dr < 1e-12, "{dp} mm {dr} rad");
}

/// The imported column with every parameter perturbed, the scales and offsets included.
fn perturbed(seed: u64) -> Model {
    let design = import(COLUMN_URDF).model;
    let tol = ToleranceModel {
        scale: 2e-3,
        ..ToleranceModel::default()
    };
    perturb(&design, &tol, seed)
}

/// Central differences over every chart coordinate (what the parameter Jacobians differentiate
/// by), step scaled to the parameter's size.
fn numeric_param_columns(model: &Model, q: &[f64], p_e: &Vector3<f64>) -> Vec<[f64; 6]> {
    let p0 = model.params().to_vec();
    let r0 = fk(model, q).rotation;
    (0..p0.len())
        .map(|i| {
            let h = 1e-5 * p0[i].abs().max(1.0);
            let eval = |sign: f64| {
                let mut p = p0.clone();
                let mut step = vec![0.0; p0.len()];
                step[i] = sign * h;
                kincal::model::chart::retract(model, &mut p, &step);
                let chain = Chain::with_params(model, &p);
                let mut ws = Workspace::new(&chain);
                let pose = forward_kinematics(&chain, &mut ws, q);
                let dr = rotation_vector(&(pose.rotation * r0.transpose()));
                let x = pose.transform_point(p_e);
                [x.x, x.y, x.z, dr.x, dr.y, dr.z]
            };
            let (plus, minus) = (eval(1.0), eval(-1.0));
            std::array::from_fn(|k| (plus[k] - minus[k]) / (2.0 * h))
        })
        .collect()
}

#[test]
fn parameter_and_joint_jacobians_match_central_differences_through_the_mimics() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for trial in 0..6 {
        let model = perturbed(100 + trial);
        let q = random_q_inset(&model, &mut rng, 0.0);
        let p_e = Vector3::new(30.0, -40.0, 100.0);
        let chain = Chain::new(&model);
        let mut ws = Workspace::new(&chain);
        let pose = forward_kinematics(&chain, &mut ws, &q);
        let p_w = pose.transform_point(&p_e);
        let np = model.n_params();
        let (mut jx, mut jy, mut jz) = (vec![0.0; np], vec![0.0; np], vec![0.0; np]);
        point_param_jacobian(&chain, &ws, &p_w, [&mut jx, &mut jy, &mut jz]);
        let (mut ox, mut oy, mut oz) = (vec![0.0; np], vec![0.0; np], vec![0.0; np]);
        orientation_param_jacobian(&chain, &ws, [&mut ox, &mut oy, &mut oz]);
        let dir = Vector3::new(0.3, -0.5, 0.8).normalize();
        let mut row = vec![0.0; np];
        point_param_row(&chain, &ws, &p_w, &dir, &mut row);
        let num = numeric_param_columns(&model, &q, &p_e);
        let mut master_scale_column = 0.0f64;
        for i in 0..np {
            let name = model.param_name(i);
            let analytic = [jx[i], jy[i], jz[i], ox[i], oy[i], oz[i]];
            for k in 0..6 {
                let size = if k < 3 { p_w.norm() } else { 1.0 };
                let err = (analytic[k] - num[i][k]).abs() / size.max(1.0);
                assert!(
                    err < 1e-7,
                    "{name}[{k}]: {} vs {} ({err:e})",
                    analytic[k],
                    num[i][k]
                );
            }
            let projected = dir.dot(&Vector3::new(num[i][0], num[i][1], num[i][2]));
            assert!((row[i] - projected).abs() / p_w.norm() < 1e-7, "row {name}");
            if name == "J5.scale" {
                master_scale_column = Vector3::new(jx[i], jy[i], jz[i]).norm();
            }
        }
        // The boom's scale moves the levelled wrist too: its column is not the boom's alone.
        assert!(
            master_scale_column > 1.0,
            "J5.scale column {master_scale_column}"
        );

        let jac = joint_jacobian(&chain, &ws, &p_w);
        assert_eq!(jac.len(), model.n_readings());
        for (k, column) in jac.iter().enumerate() {
            let h = 1e-6;
            let eval = |dq: f64| {
                let mut qq = q.clone();
                qq[k] += dq;
                let pose = fk(&model, &qq);
                (pose.transform_point(&p_e), pose.rotation)
            };
            let ((pp, rp), (pm, rm)) = (eval(h), eval(-h));
            let dp = (pp - pm) / (2.0 * h);
            let dr = rotation_vector(&(rp * rm.transpose())) / (2.0 * h);
            for a in 0..3 {
                assert!(
                    (column[a] - dp[a]).abs() / p_w.norm() < 1e-7,
                    "dq{k}: {column:?} vs {dp:?}"
                );
                assert!((column[3 + a] - dr[a]).abs() < 1e-7, "dq{k} angular");
            }
        }
    }
}

#[test]
fn the_model_toml_round_trips_the_mimic_relations_bit_for_bit() {
    let mut model = perturbed(7);
    model.set_fixed(model.find_param("J3.scale").unwrap(), true);
    let text = model_to_toml(&model);
    assert!(
        text.contains("mimic_joint = \"column_prismatic_joint\""),
        "{text}"
    );
    assert!(text.contains("mimic_offset_mm = 50"), "{text}");
    assert!(text.contains("mimic_offset_deg = "), "{text}");
    let back = parse_model(&text, Path::new("column.toml")).unwrap();
    assert_eq!(back, model);
    for (a, b) in back.params().iter().zip(model.params()) {
        assert_eq!(a.to_bits(), b.to_bits());
    }
    for j in 0..model.n_joints() {
        assert_eq!(back.mimic(j), model.mimic(j));
        if let (Some(a), Some(b)) = (back.mimic(j), model.mimic(j)) {
            assert_eq!(a.multiplier.to_bits(), b.multiplier.to_bits());
            assert_eq!(a.offset.to_bits(), b.offset.to_bits());
        }
    }
    assert_eq!(model_to_toml(&back), text);

    // A master that is not a joint, or a mimic itself, is an error naming the line and key.
    let bad = text.replacen(
        "mimic_joint = \"column_prismatic_joint\"",
        "mimic_joint = \"no_such_joint\"",
        1,
    );
    let e = parse_model(&bad, Path::new("column.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("column.toml:") && e.contains("mimic_joint"),
        "{e}"
    );
    assert!(e.contains("no_such_joint"), "{e}");
    let chained = text.replacen(
        "mimic_joint = \"column_prismatic_joint\"",
        "mimic_joint = \"column_top_joint\"",
        1,
    );
    let e = parse_model(&chained, Path::new("column.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("itself a mimic joint"), "{e}");
}

/// Pose readings of `truth` at random readings, with Gaussian noise `sigma_mm` per position
/// axis and `sigma_deg` per rotation-vector axis (Box-Muller on a seeded ChaCha).
fn pose_readings(truth: &Model, n: usize, sigma: (f64, f64), seed: u64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut gauss = move || {
        let (u, v): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random_range(0.0..1.0));
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    let mut draw = ChaCha8Rng::seed_from_u64(seed + 1);
    let mut data = Dataset::new(truth.n_readings());
    for i in 0..n {
        let q = random_q_inset(truth, &mut draw, 0.0);
        let pose = fk(truth, &q);
        let noise_p = Vector3::new(gauss(), gauss(), gauss()) * sigma.0;
        let noise_r = Vector3::new(gauss(), gauss(), gauss()) * sigma.1;
        data.push(
            &q,
            Reading {
                pose_id: i as u64,
                observation: Observation::Pose {
                    position_mm: pose.translation_mm + noise_p,
                    rotation_vector_deg: rotation_vector(&pose.rotation) / DEG + noise_r,
                },
            },
        );
    }
    data
}

/// Calibrates `design` on `data` with the identifiability analysis's held set: the model and
/// the rank. The solve is restarted once from its solution: from the design values the first
/// Levenberg-Marquardt run on this robot stops early (about 1e-3 mm from the minimum, its final
/// cost not that of the model rebuilt from its parameters), a restart converges.
fn fit(design: &Model, data: &Dataset, sigmas: NoiseSigmas) -> (Model, usize) {
    let once = |start: &Model| {
        let fixture = Fixture {
            chucks_mm: vec![],
            spheres_mm: vec![],
            bars: vec![],
        };
        let problem = Problem::new(start, &fixture, data, sigmas);
        let ident = identifiability::analyze(
            &problem,
            &problem.initial_params(),
            &IdentifiabilityOptions::default(),
        )
        .unwrap();
        let options = CalibrationOptions {
            free: Some(ident.free_set()),
            ..CalibrationOptions::default()
        };
        let summary = calibrate(&problem, &options).unwrap();
        eprintln!(
            "fit: {:?} after {} iterations, cost {:e} -> {:e}, rank {} of {}",
            summary.termination,
            summary.iterations,
            summary.initial_cost,
            summary.final_cost,
            summary.rank,
            summary.kind_max_identifiable,
        );
        assert!(summary.usable, "{}", summary.usable_reason);
        (start.with_params(&summary.params).unwrap(), ident.rank)
    };
    let (first, _) = once(design);
    once(&first)
}

/// RMS and largest held-out end-point position error (mm) of `fitted` against `truth`.
fn held_out(truth: &Model, fitted: &Model) -> (f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let (mut sum, mut max) = (0.0, 0.0f64);
    for _ in 0..500 {
        let q = random_q_inset(truth, &mut rng, 0.0);
        let e = (fk(truth, &q).translation_mm - fk(fitted, &q).translation_mm).norm();
        sum += e * e;
        max = max.max(e);
    }
    ((sum / 500.0).sqrt(), max)
}

#[test]
fn a_perturbed_column_is_recovered_to_its_noise_floor_and_exported_exactly() {
    let design = import(COLUMN_URDF).model;
    let truth = perturbed(21);
    let (before, _) = held_out(&truth, &design);
    assert!(before > 1.0, "the design is {before} mm from the truth");

    // Noise-free: the truth's end-point exactly.
    let exact = pose_readings(&truth, 150, (0.0, 0.0), 3);
    let (fitted, rank) = fit(&design, &exact, NoiseSigmas::default());
    let (rms0, max0) = held_out(&truth, &fitted);
    assert!(max0 < 1e-6, "noise-free recovery {max0} mm");

    // With noise: the error follows the noise floor sigma * sqrt(rank / readings).
    let sigma = (0.01, 0.01);
    let n = 400;
    let noisy = pose_readings(&truth, n, sigma, 5);
    let (cal, rank_noisy) = fit(&design, &noisy, NoiseSigmas::default());
    assert_eq!(rank, rank_noisy);
    let (rms, max) = held_out(&truth, &cal);
    let floor = sigma.0 * (rank as f64 / n as f64).sqrt() * 3f64.sqrt();
    eprintln!(
        "column calibration: rank {rank} of {} parameters; design {before:.3} mm rms; \
         noise-free {rms0:.2e} rms / {max0:.2e} max mm; noisy ({n} poses, sigma {} mm / {} deg) \
         {rms:.4} rms / {max:.4} max mm vs noise floor sigma*sqrt(3 rank/n) = {floor:.4} mm",
        design.n_params(),
        sigma.0,
        sigma.1
    );
    assert!(rms < 2.0 * floor, "held-out {rms} mm vs floor {floor} mm");

    // The export: its URDF FK (the side file's scales applied, the mimics as the URDF says) is
    // the calibrated model's.
    let exported = urdf_string(&cal, &ExportOptions::default()).unwrap();
    assert_eq!(exported.matches("<mimic ").count(), 3, "{exported}");
    let path = reference_path(&exported, "link_0", "tool");
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut gap = (0.0f64, 0.0f64);
    for _ in 0..300 {
        let q = random_q_inset(&cal, &mut rng, 0.0);
        let (p, r) = pose_gap(
            &fk(&cal, &q),
            &reference_fk(&path, &urdf_positions(&cal, &q)),
        );
        gap = (gap.0.max(p), gap.1.max(r));
    }
    eprintln!(
        "exported calibrated column vs its model: {:.3e} mm, {:.3e} rad",
        gap.0, gap.1
    );
    assert!(gap.0 < 1e-9 && gap.1 < 1e-12, "{gap:?}");
    // Read back by kincal: the same robot, the mimic scales now inside the multipliers.
    let back = parse_urdf(
        &exported,
        "exported.urdf",
        &ImportOptions::between("link_0", "tool"),
    )
    .unwrap()
    .model;
    assert_eq!(back.n_readings(), 4);
    let mut with_scales = back.clone();
    for (&j, s) in cal
        .actuated()
        .iter()
        .zip(cal.actuated().iter().map(|&j| scale(&cal, j)))
    {
        with_scales.set_param(
            ParamKind::Joint {
                joint: j,
                which: JointParam::Scale,
            },
            s,
        );
    }
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for _ in 0..100 {
        let q = random_q_inset(&cal, &mut rng, 0.0);
        let (p, _) = pose_gap(&fk(&cal, &q), &fk(&with_scales, &q));
        assert!(p < 1e-9, "read back {p} mm");
    }

    // The imported design exported: the original URDF's FK.
    let design_out = urdf_string(&design, &ExportOptions::default()).unwrap();
    let path_out = reference_path(&design_out, "link_0", "tool");
    let path_in = reference_path(COLUMN_URDF, "base_link", "tool0");
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let mut worst = 0.0f64;
    for _ in 0..300 {
        let q = random_q_inset(&design, &mut rng, 0.0);
        let u = urdf_positions(&design, &q);
        let (p, _) = pose_gap(&reference_fk(&path_out, &u), &reference_fk(&path_in, &u));
        worst = worst.max(p);
    }
    eprintln!(
        "exported design URDF vs the original URDF (both by the reference FK): {worst:.3e} mm"
    );
    assert!(worst < 1e-9, "{worst} mm");

    // Patch-export: the source URDF with the calibrated origins and mimics.
    let patched = patch_urdf(
        COLUMN_URDF,
        "column.urdf",
        &ImportOptions::between("base_link", "tool0"),
        &cal,
    )
    .unwrap();
    let (dp, dr) = gap_to_urdf(&cal, &patched.text, 11);
    eprintln!("patched source URDF vs the calibrated model: {dp:.3e} mm, {dr:.3e} rad");
    assert!(dp < 1e-9 && dr < 1e-12, "{dp} mm {dr} rad");
    assert!(
        patched.changed_joints.contains(&"level_joint".to_string()),
        "{:?}",
        patched.changed_joints
    );
    // Patching with the imported model gives the file back.
    let same = patch_urdf(
        COLUMN_URDF,
        "column.urdf",
        &ImportOptions::between("base_link", "tool0"),
        &design,
    )
    .unwrap();
    assert_eq!(same.text, COLUMN_URDF);
}

#[test]
fn planar_floating_and_bad_mimic_joints_are_clear_errors() {
    let options = ImportOptions::between("base_link", "tool0");
    let err = |text: &str| parse_urdf(text, "column.urdf", &options).unwrap_err();
    let line_of = |needle: &str| {
        COLUMN_URDF
            .lines()
            .position(|l| l.contains(needle))
            .unwrap()
            + 1
    };
    for kind in ["planar", "floating"] {
        let text = COLUMN_URDF.replace(
            "<joint name=\"wrist_joint\" type=\"revolute\">",
            &format!("<joint name=\"wrist_joint\" type=\"{kind}\">"),
        );
        let e = err(&text);
        assert!(matches!(e, UrdfError::UnsupportedJoint { .. }), "{e:?}");
        let line = line_of("<joint name=\"wrist_joint\"");
        let message = e.to_string();
        assert!(
            message.starts_with(&format!(
                "column.urdf:{line}: joint \"wrist_joint\" has type \"{kind}\""
            )),
            "{message}"
        );
    }
    // A mimic of a mimic, of a missing joint, of itself.
    let line = line_of("mimic joint=\"column_prismatic_joint\" multiplier=\"0.6\"");
    for (master, why) in [
        ("column_middle_joint", "itself a mimic joint"),
        ("no_such_joint", "no joint of that name"),
        ("column_top_joint", "cannot mimic itself"),
    ] {
        let text = COLUMN_URDF.replace(
            "<mimic joint=\"column_prismatic_joint\" multiplier=\"0.6\"",
            &format!("<mimic joint=\"{master}\" multiplier=\"0.6\""),
        );
        let message = err(&text).to_string();
        assert!(
            message.starts_with(&format!(
                "column.urdf:{line}: joint \"column_top_joint\" mimics joint \"{master}\""
            )) && message.contains(why),
            "{message}"
        );
    }
    // A zero multiplier.
    let text = COLUMN_URDF.replace("multiplier=\"0.6\"", "multiplier=\"0\"");
    let message = err(&text).to_string();
    assert!(
        message.contains("column_top_joint") && message.contains("multiplier"),
        "{message}"
    );
}
