//! What a new user reads and types: the calibration report with its figures, unit checks on a
//! fixture, the per-point 3-D position error of `validate`, the robot placement warning, and the
//! numbers of a written model TOML.

mod support;

use std::path::PathBuf;
use std::sync::OnceLock;

use serde_json::Value;
use support::{Scratch, ok, run, s, stderr, ur5};

const SCRATCH: Scratch = Scratch("kincal-newcomer");

/// A small plan on all nine pairings, simulated with seed 1 (the fit) and the same true robot
/// read again on another grid with other noise (the held-out data). Returns (data, held).
fn datasets() -> &'static (PathBuf, PathBuf) {
    static DATA: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    DATA.get_or_init(|| {
        let (plan, plan2) = (SCRATCH.path("plan.csv"), SCRATCH.path("plan2.csv"));
        let (data, held, truth) = (
            SCRATCH.path("data.csv"),
            SCRATCH.path("held.csv"),
            SCRATCH.path("truth.toml"),
        );
        for (p, lat, lon) in [
            (&plan, "20,70,3", "130,230,5"),
            (&plan2, "25,65,2", "140,220,3"),
        ] {
            ok(&[
                "plan",
                "--out",
                s(p),
                "--latitudes",
                lat,
                "--longitudes",
                lon,
            ]);
        }
        ok(&[
            "simulate",
            "--plan",
            s(&plan),
            "--out",
            s(&data),
            "--truth-out",
            s(&truth),
        ]);
        ok(&[
            "simulate",
            "--plan",
            s(&plan2),
            "--model",
            s(&truth),
            "--tolerance",
            "none",
            "--seed",
            "9",
            "--out",
            s(&held),
        ]);
        (data, held)
    })
}

#[test]
fn the_report_folder_holds_html_with_inline_figures_markdown_pngs_and_json() {
    let (data, held) = datasets();
    let rep = SCRATCH.path("report");
    ok(&[
        "calibrate",
        "--data",
        s(data),
        "--validate-data",
        s(held),
        "--out",
        s(&SCRATCH.path("cal.toml")),
        "--report",
        s(&rep),
    ]);
    let html = std::fs::read_to_string(rep.join("report.html")).unwrap();
    // One figure each: histogram, residuals against the joints, in reading order, the
    // predicted accuracy, the held-out histogram; inline, without their XML declarations.
    assert_eq!(html.matches("<svg").count(), 5, "inline figures");
    assert!(!html.contains("<?xml"));
    for section in [
        "USABLE",
        "Predicted end-point accuracy",
        "Residuals per pairing",
        "chuck 3 / sphere 3 / bar460",
        "Validation on held-out data",
        "beyond 4 x the fitted sigma",
    ] {
        assert!(html.contains(section), "report.html lacks {section:?}");
    }
    let md = std::fs::read_to_string(rep.join("report.md")).unwrap();
    for name in [
        "residual_histogram",
        "residual_vs_joints",
        "residual_vs_order",
        "predicted_accuracy",
        "validation_histogram",
    ] {
        assert!(md.contains(&format!("]({name}.png)")), "{name} not linked");
        let png = std::fs::read(rep.join(format!("{name}.png"))).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        assert!(rep.join(format!("{name}.svg")).is_file());
    }
    let j: Value =
        serde_json::from_str(&std::fs::read_to_string(rep.join("report.json")).unwrap()).unwrap();
    let p = &j["predicted_accuracy"];
    let (rms, p95, max) = (
        p["rms_mm"].as_f64().unwrap(),
        p["p95_mm"].as_f64().unwrap(),
        p["max_mm"].as_f64().unwrap(),
    );
    assert!(0.0 < rms && rms <= max && p95 <= max, "{p}");
    assert_eq!(p["configurations"], j["n_readings"]);
    // The held-out residuals with the calibrated model are near the noise (0.03 mm), far
    // below the design model's (mm).
    let v = &j["validation"]["comparison"];
    let before = v["before"][0]["rms"].as_f64().unwrap();
    let after = v["after"][0]["rms"].as_f64().unwrap();
    assert!(after < 0.1 && before > 10.0 * after, "{before} -> {after}");
}

#[test]
fn a_markdown_report_writes_its_figures_beside_it_and_an_html_one_only_itself() {
    let (data, _) = datasets();
    let sub = SCRATCH.path("md");
    std::fs::create_dir_all(&sub).unwrap();
    let md = sub.join("cal.md");
    ok(&[
        "calibrate",
        "--data",
        s(data),
        "--out",
        s(&sub.join("cal.toml")),
        "--report",
        s(&md),
    ]);
    let text = std::fs::read_to_string(&md).unwrap();
    assert!(text.contains("](cal_residual_histogram.png)"));
    assert!(sub.join("cal_residual_vs_joints.png").is_file());
    let html_dir = SCRATCH.path("html");
    std::fs::create_dir_all(&html_dir).unwrap();
    let html = html_dir.join("cal.html");
    ok(&[
        "calibrate",
        "--data",
        s(data),
        "--out",
        s(&html_dir.join("cal.toml")),
        "--report",
        s(&html),
    ]);
    let mut names: Vec<String> = std::fs::read_dir(&html_dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["cal.html", "cal.toml"]);
}

#[test]
fn a_bar_length_in_metres_is_refused_with_file_and_line() {
    let cell = SCRATCH.path("metres.toml");
    ok(&["fixture", "convert", "-o", s(&cell)]);
    let text = std::fs::read_to_string(&cell).unwrap();
    assert!(text.contains("reference_length_mm = 460.0"), "{text}");
    std::fs::write(
        &cell,
        text.replace("reference_length_mm = 460.0", "reference_length_mm = 0.46"),
    )
    .unwrap();
    let line = std::fs::read_to_string(&cell)
        .unwrap()
        .lines()
        .position(|l| l.contains("= 0.46"))
        .unwrap()
        + 1;
    let out = run(&["fixture", "show", "--fixture", s(&cell)]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("metres") && err.contains("460 mm") && err.contains(&format!(":{line}")),
        "{err}"
    );
    assert!(err.contains("metres.toml"), "{err}");
}

/// A one-joint arm whose forward kinematics the test computes itself: joint 1 turns about z,
/// the sphere sits 100 mm along the rotated x axis.
const ONE_JOINT_MODEL: &str = r#"name = "one"

[[link]]

[[joint]]
name = "J1"
kind = "revolute"
lower_deg = -180.0
upper_deg = 180.0

[[link]]
x_mm = 100.0
"#;

const ONE_SPHERE_FIXTURE: &str = r#"[[chuck]]
x_mm = 0.0
y_mm = 0.0
z_mm = 0.0

[[sphere]]
x_mm = 0.0
y_mm = 0.0
z_mm = 0.0

[[bar]]
name = "bar460"
reference_length_mm = 460.0
travel_mm = 4.0
"#;

#[test]
fn validate_reports_the_error_per_point_in_3d() {
    let (model, fixture, data) = (
        SCRATCH.path("one.toml"),
        SCRATCH.path("one-fx.toml"),
        SCRATCH.path("one.csv"),
    );
    std::fs::write(&model, ONE_JOINT_MODEL).unwrap();
    std::fs::write(&fixture, ONE_SPHERE_FIXTURE).unwrap();
    // Measured = the sphere's true position + a known error vector per reading.
    let mut csv = String::from("pose,sphere,q1_deg,x_mm,y_mm,z_mm\n");
    let mut distances = Vec::new();
    for k in 0..11 {
        let q = -150.0 + 30.0 * k as f64;
        let e = [0.3 * k as f64, -0.4 * k as f64, 0.1 * (k % 3) as f64];
        let (sn, cs) = q.to_radians().sin_cos();
        csv.push_str(&format!(
            "{k},1,{q},{},{},{}\n",
            100.0 * cs + e[0],
            100.0 * sn + e[1],
            e[2]
        ));
        distances.push((e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt());
    }
    std::fs::write(&data, csv).unwrap();
    let out = ok(&[
        "validate",
        "--model",
        s(&model),
        "--fixture",
        s(&fixture),
        "--data",
        s(&data),
        "--json",
    ]);
    let j: Value = serde_json::from_slice(&out.stdout).unwrap();
    let p = &j["point_after"][0];
    assert_eq!(p["kind"], "position");
    assert_eq!(
        p["points"], 11,
        "one distance per reading, not per coordinate"
    );
    assert_eq!(
        j["after"][0]["count"], 33,
        "the per-coordinate table counts 3 per reading"
    );
    let rms = (distances.iter().map(|d| d * d).sum::<f64>() / 11.0).sqrt();
    let mean = distances.iter().sum::<f64>() / 11.0;
    let mut sorted = distances.clone();
    sorted.sort_by(f64::total_cmp);
    // Nearest rank: p50 of 11 is the 6th, p95 the 11th.
    for (key, want) in [
        ("rms_mm", rms),
        ("mean_mm", mean),
        ("max_mm", sorted[10]),
        ("p50_mm", sorted[5]),
        ("p95_mm", sorted[10]),
    ] {
        let got = p[key].as_f64().unwrap();
        assert!((got - want).abs() < 1e-9, "{key}: {got} vs {want}");
    }
    let table = String::from_utf8(
        ok(&[
            "validate",
            "--model",
            s(&model),
            "--fixture",
            s(&fixture),
            "--data",
            s(&data),
        ])
        .stdout,
    )
    .unwrap();
    assert!(
        table.contains("per measured point: the 3-D distance"),
        "{table}"
    );
}

#[test]
fn a_robot_standing_on_the_fixture_is_warned_about_and_a_placed_one_is_not() {
    let urdf = ur5();
    let sim = |fixture: &str, name: &str| {
        ok(&[
            "simulate",
            "--model",
            s(&urdf),
            "--tip-link",
            "tool0",
            "--fixture",
            fixture,
            "--random",
            "3",
            "--out",
            s(&SCRATCH.path(name)),
        ])
    };
    // Without [root_in_world] the UR5's base sits at the world origin: on chuck 1.
    let err = stderr(&sim("paper", "ur5-on-chuck.csv"));
    assert!(
        err.contains("stands inside the fixture") && err.contains("from chuck 1"),
        "{err}"
    );
    let cell = SCRATCH.path("placed.toml");
    ok(&["fixture", "convert", "-o", s(&cell)]);
    let text = std::fs::read_to_string(&cell).unwrap();
    assert!(
        text.contains("# [root_in_world]"),
        "convert says how to place a URDF robot"
    );
    std::fs::write(
        &cell,
        format!("{text}\n[root_in_world]\nx_mm = -800.0\nz_mm = -200.0\n"),
    )
    .unwrap();
    let err = stderr(&sim(s(&cell), "ur5-placed.csv"));
    assert!(!err.contains("inside the fixture"), "{err}");
    // The built-in PUMA stands 800 mm behind chuck 1: no warning.
    let out = ok(&[
        "simulate",
        "--random",
        "3",
        "--out",
        s(&SCRATCH.path("puma.csv")),
    ]);
    assert!(!stderr(&out).contains("inside the fixture"));
    // A kincal model places its base with its first link: a [root_in_world] is refused, not
    // silently ignored.
    let out = run(&[
        "simulate",
        "--fixture",
        s(&cell),
        "--random",
        "3",
        "--out",
        s(&SCRATCH.path("puma-root.csv")),
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("[root_in_world]"), "{}", stderr(&out));
}

/// Every number of a TOML text, as written.
fn number_tokens(text: &str) -> Vec<String> {
    text.lines()
        .filter(|l| !l.trim_start().starts_with('#'))
        .filter_map(|l| l.split_once(" = "))
        .map(|(_, v)| v.split('#').next().unwrap().trim().to_string())
        .filter(|v| v.parse::<f64>().is_ok())
        .collect()
}

#[test]
fn a_model_toml_writes_shortest_round_trip_numbers_and_never_minus_zero() {
    let src = SCRATCH.path("odd.toml");
    let odd = ONE_JOINT_MODEL
        .replace(
            "[[link]]\n\n[[joint]]",
            "[[link]]\nalpha_deg = -0.0\ny_mm = 0.30000000000000004\nz_mm = 1e-7\n\n[[joint]]",
        )
        .replace("x_mm = 100.0", "x_mm = -572.3000000000001\nbeta_deg = -0.0");
    std::fs::write(&src, &odd).unwrap();
    let out = SCRATCH.path("odd-out.toml");
    ok(&["model", "convert", s(&src), "-o", s(&out)]);
    let text = std::fs::read_to_string(&out).unwrap();
    let tokens = number_tokens(&text);
    assert!(tokens.len() >= 12, "{text}");
    for t in &tokens {
        let v: f64 = t.parse().unwrap();
        assert!(!t.starts_with("-0") || v != 0.0, "{t} in\n{text}");
        assert!(v != 0.0 || v.is_sign_positive(), "{t}");
        // Shortest round trip: Rust's `{:?}` of the value is exactly what was written.
        assert_eq!(&format!("{v:?}"), t, "not the shortest text of {v}");
    }
    for want in ["0.30000000000000004", "1e-7", "-572.3000000000001"] {
        assert!(tokens.iter().any(|t| t == want), "{want} lost in\n{text}");
    }
    // And a calibrated model as `calibrate` writes it.
    let (data, _) = datasets();
    let cal = SCRATCH.path("cal-numbers.toml");
    ok(&["calibrate", "--data", s(data), "--out", s(&cal)]);
    for t in number_tokens(&std::fs::read_to_string(&cal).unwrap()) {
        let v: f64 = t.parse().unwrap();
        assert_eq!(format!("{v:?}"), t);
        assert!(!(v == 0.0 && t.starts_with('-')), "{t}");
    }
}

/// Two chucks leave the world's rotation about their line unseen: `identifiability` and
/// `calibrate` count the same rank, the verdict says why and how to accept the result.
#[test]
fn two_chucks_give_the_same_rank_in_identifiability_and_calibrate_and_say_why() {
    let dir = SCRATCH.path("two-chucks");
    std::fs::create_dir_all(&dir).unwrap();
    let p = |n: &str| dir.join(n);
    let paper = String::from_utf8(ok(&["fixture", "show", "--fixture", "paper"]).stdout).unwrap();
    // Chuck 3 left out: chucks 1 and 2 only.
    let start = paper.find("[[chuck]] # world frame\nid = 3").unwrap();
    let end = start + paper[start..].find("\n\n").unwrap() + 2;
    let two = format!("{}{}", &paper[..start], &paper[end..]);
    assert_eq!(two.matches("[[chuck]]").count(), 2);
    std::fs::write(p("two.toml"), two).unwrap();
    let fx = p("two.toml");
    // The paper's shells: enough to determine the robot but for the unseen rotation.
    ok(&["plan", "--fixture", s(&fx), "--out", s(&p("plan.csv"))]);
    ok(&[
        "simulate",
        "--fixture",
        s(&fx),
        "--plan",
        s(&p("plan.csv")),
        "--out",
        s(&p("data.csv")),
    ]);
    let ident = support::json(&ok(&[
        "identifiability",
        "--fixture",
        s(&fx),
        "--data",
        s(&p("data.csv")),
        "--json",
    ]));
    let out = run(&[
        "calibrate",
        "--fixture",
        s(&fx),
        "--data",
        s(&p("data.csv")),
        "--out",
        s(&p("cal.toml")),
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let cal = support::json(&out);
    let rank = ident["analysis"]["rank"].as_u64().unwrap();
    assert_eq!(rank, 35, "{ident}");
    assert_eq!(cal["identifiability"]["rank"].as_u64(), Some(rank));
    assert_eq!(cal["summary"]["rank_all_unknowns"].as_u64(), Some(rank));
    let reason = cal["summary"]["usable_reason"].as_str().unwrap();
    assert!(reason.contains("only 35 of the 36"), "{reason}");
    assert!(
        reason.contains("chucks are collinear (chucks 1, 2)"),
        "{reason}"
    );
    assert!(reason.contains("--allow-partial"), "{reason}");
    let partial = support::json(&ok(&[
        "calibrate",
        "--fixture",
        s(&fx),
        "--data",
        s(&p("data.csv")),
        "--out",
        s(&p("cal.toml")),
        "--json",
        "--allow-partial",
    ]));
    assert_eq!(partial["summary"]["usable"], Value::Bool(true), "{partial}");
}
