//! File formats: lossless round trips, atomic writes, and fuzzing every parser for panics (the
//! bad-input corpus is in `bad_inputs.rs`).

use std::path::{Path, PathBuf};

use kincal::io::{self, CsvOptions, FixtureFile, PoseMmDeg, WarningKind};
use kincal::measure::fixture::{BallBar, Fixture};
use kincal::measure::measurement::{Dataset, Observation, Reading};
use kincal::measure::residual::NoiseSigmas;
use kincal::model::{FreeSet, Joint, JointKind, Model, param_count};
use kincal::samples::{paper_fixture, puma560};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data")
}

fn bad(name: &str) -> PathBuf {
    data_dir().join("bad").join(name)
}

/// Set KINCAL_BLESS=1 to rewrite the checked-in files that mirror a writer's output.
fn blessing() -> bool {
    std::env::var_os("KINCAL_BLESS").is_some()
}

/// [`nasty_any`] within the magnitude every input file accepts ([`io::MAX_ABS_VALUE`]).
fn nasty_f64(rng: &mut ChaCha8Rng) -> f64 {
    loop {
        let v = nasty_any(rng);
        if v.abs() <= io::MAX_ABS_VALUE {
            return v;
        }
    }
}

/// [`nasty_f64`] within `[lo, hi]` in magnitude, either sign.
fn nasty_magnitude(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    loop {
        let v = nasty_any(rng);
        if (lo..=hi).contains(&v.abs()) {
            return v;
        }
    }
}

/// An f64 drawn to stress printing: ordinary values, extremes, subnormals, negative zero, and
/// arbitrary bit patterns.
fn nasty_any(rng: &mut ChaCha8Rng) -> f64 {
    match rng.random_range(0..8) {
        0 => rng.random_range(-1000.0..1000.0),
        1 => -0.0,
        2 => f64::MIN_POSITIVE / rng.random_range(1.0..1e10), // subnormal
        3 => 0.1 + 0.2,
        4 => rng.random_range(-1.0..1.0) * 1e300,
        5 => rng.random_range(-1.0..1.0) * 1e-200,
        _ => loop {
            let v = f64::from_bits(rng.random::<u64>());
            if v.is_finite() {
                break v;
            }
        },
    }
}

const NASTY_NAMES: &[&str] = &[
    "J",
    "wrist \"roll\"",
    "back\\slash",
    "tab\there",
    "new\nline",
    "çà軸",
    "'single'",
    "a,b",
    " spaced ",
];

fn random_model(rng: &mut ChaCha8Rng) -> Model {
    let n = rng.random_range(1..9);
    let joints: Vec<Joint> = (0..n)
        .map(|j| {
            let (a, b) = (nasty_f64(rng), nasty_f64(rng));
            let (mut lower, mut upper) = (a.min(b), a.max(b));
            if rng.random_bool(0.1) {
                lower = f64::NEG_INFINITY;
            }
            if rng.random_bool(0.1) {
                upper = f64::INFINITY;
            }
            Joint {
                name: format!("{}{j}", NASTY_NAMES[rng.random_range(0..NASTY_NAMES.len())]),
                kind: if rng.random_bool(0.3) {
                    JointKind::Prismatic
                } else {
                    JointKind::Revolute
                },
                lower,
                upper,
            }
        })
        .collect();
    // Values within the model's ranges (lengths and angles to 1e6, scales 1e-3 to 1e3).
    let mut params: Vec<f64> = (0..param_count(n))
        .map(|_| nasty_magnitude(rng, 0.0, 1e6))
        .collect();
    for j in 0..n {
        params[8 * j + 7] = nasty_magnitude(rng, 1e-3, 1e3);
    }
    let name = NASTY_NAMES[rng.random_range(0..NASTY_NAMES.len())];
    let mut m = Model::try_new(name, joints, params).expect("random model is valid");
    let mask: Vec<bool> = (0..m.n_params()).map(|_| rng.random_bool(0.3)).collect();
    m.set_free_set(FreeSet::from_free_mask(
        &mask.iter().map(|&f| !f).collect::<Vec<_>>(),
    ))
    .unwrap();
    m
}

/// Bit for bit, except that -0 is written (and so read back) as 0: files never show `-0`.
fn assert_same_bits(a: &[f64], b: &[f64], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: length");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        if *x == 0.0 {
            assert_eq!(y.to_bits(), 0.0f64.to_bits(), "{what}[{i}]: {x:?} vs {y:?}");
        } else {
            assert_eq!(x.to_bits(), y.to_bits(), "{what}[{i}]: {x:?} vs {y:?}");
        }
    }
}

fn assert_models_identical(a: &Model, b: &Model) {
    assert_eq!(a, b);
    assert_same_bits(a.params(), b.params(), "params");
    let limits =
        |m: &Model| -> Vec<f64> { m.joints().iter().flat_map(|j| [j.lower, j.upper]).collect() };
    assert_same_bits(&limits(a), &limits(b), "limits");
}

#[test]
fn model_toml_round_trips_random_models_bit_for_bit() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for case in 0..300 {
        let m = random_model(&mut rng);
        let text = io::model_to_toml(&m);
        let back = io::parse_model(&text, Path::new("random.toml"))
            .unwrap_or_else(|e| panic!("case {case}: {e}\n{text}"));
        assert_models_identical(&m, &back);
        // Writing again gives the same text.
        assert_eq!(io::model_to_toml(&back), text, "case {case}");
    }
}

#[test]
fn puma_model_file_is_the_writer_output_and_loads() {
    let path = data_dir().join("puma560.toml");
    let mut m = puma560();
    m.set_fixed(m.find_param("L1.z").unwrap(), true);
    m.set_fixed(m.find_param("J6.scale").unwrap(), true);
    if blessing() {
        std::fs::write(&path, io::model_to_toml(&m)).unwrap();
    }
    let loaded = io::load_model(&path).unwrap();
    assert_models_identical(&m, &loaded);
    assert_eq!(
        std::fs::read_to_string(&path).unwrap(),
        io::model_to_toml(&m)
    );
}

#[test]
fn model_toml_accepts_a_hand_written_file_with_defaults() {
    let text = r#"
name = "two-link"
fixed = ["L1.x"]
[[link]]
[[joint]]
kind = "revolute"
lower_deg = -90
upper_deg = 0x5A   # 90
[[link]]
x_mm = 300
fixed = ["y_mm"]
[[joint]]
name = "slide"
kind = "prismatic"
lower_mm = 0
upper_mm = 1_000.5
offset_mm = 12.5
fixed = ["offset_mm", "scale"]
[[link]]
z_mm = -5e1
"#;
    let m = io::parse_model(text, Path::new("hand.toml")).unwrap();
    assert_eq!(m.name(), "two-link");
    assert_eq!(m.n_joints(), 2);
    assert_eq!(m.joints()[0].name, "J1");
    assert_eq!(m.joints()[0].upper, 90.0);
    assert_eq!(m.joints()[1].kind, JointKind::Prismatic);
    assert_eq!(m.joints()[1].upper, 1000.5);
    let p = |name: &str| m.params()[m.find_param(name).unwrap()];
    let f = |name: &str| m.free_set().is_fixed(m.find_param(name).unwrap());
    assert_eq!(p("L2.x"), 300.0);
    assert_eq!(p("L3.z"), -50.0);
    assert_eq!(p("J1.scale"), 1.0);
    assert_eq!(p("J2.offset"), 12.5);
    assert!(f("L1.x") && f("L2.y") && f("J2.offset") && f("J2.scale"));
    assert_eq!(m.free_set().n_fixed(), 4);
}

fn random_fixture_file(rng: &mut ChaCha8Rng) -> FixtureFile {
    let pts = |rng: &mut ChaCha8Rng| -> Vec<Vector3<f64>> {
        (0..rng.random_range(0..5))
            .map(|_| Vector3::new(nasty_f64(rng), nasty_f64(rng), nasty_f64(rng)))
            .collect()
    };
    let chucks_mm = pts(rng);
    let spheres_mm = pts(rng);
    let bars = (0..rng.random_range(0..4))
        .map(|k| BallBar {
            name: format!("bar{k}"),
            // At least 10 mm: a shorter bar is refused as metres.
            reference_length_mm: rng.random_range(10.0..1000.0),
            travel_mm: rng.random_range(1e-3..100.0),
        })
        .collect();
    let sigma = |rng: &mut ChaCha8Rng| nasty_magnitude(rng, 1e-6, 1e3).abs();
    FixtureFile {
        fixture: Fixture {
            chucks_mm,
            spheres_mm,
            bars,
        },
        sigmas: NoiseSigmas {
            ballbar_mm: sigma(rng),
            position_mm: sigma(rng),
            pose_position_mm: sigma(rng),
            pose_orientation_deg: sigma(rng),
            socket_mm: sigma(rng),
        },
        root_in_world: rng.random_bool(0.5).then(|| PoseMmDeg {
            x_mm: nasty_f64(rng),
            y_mm: nasty_f64(rng),
            z_mm: nasty_f64(rng),
            alpha_deg: nasty_f64(rng),
            beta_deg: nasty_f64(rng),
            gamma_deg: -0.0,
        }),
        stations: Default::default(),
    }
}

fn fixture_bits(f: &FixtureFile) -> Vec<f64> {
    let mut v: Vec<f64> = f
        .fixture
        .chucks_mm
        .iter()
        .chain(&f.fixture.spheres_mm)
        .flat_map(|p| p.iter().copied().collect::<Vec<_>>())
        .collect();
    for b in &f.fixture.bars {
        v.extend([b.reference_length_mm, b.travel_mm]);
    }
    let s = &f.sigmas;
    v.extend([
        s.ballbar_mm,
        s.position_mm,
        s.pose_position_mm,
        s.pose_orientation_deg,
    ]);
    if let Some(r) = &f.root_in_world {
        v.extend(r.to_array());
    }
    v
}

#[test]
fn fixture_toml_round_trips_bit_for_bit() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for case in 0..300 {
        let f = random_fixture_file(&mut rng);
        let text = io::fixture_to_toml(&f);
        let back = io::parse_fixture(&text, Path::new("f.toml"))
            .unwrap_or_else(|e| panic!("case {case}: {e}\n{text}"));
        assert_eq!(back, f, "case {case}");
        assert_same_bits(&fixture_bits(&f), &fixture_bits(&back), "fixture");
    }
}

#[test]
fn paper_fixture_file_is_the_writer_output_and_loads() {
    let path = data_dir().join("paper_fixture.toml");
    let file = FixtureFile {
        fixture: paper_fixture(),
        sigmas: NoiseSigmas::default(),
        root_in_world: None,
        stations: Default::default(),
    };
    if blessing() {
        std::fs::write(&path, io::fixture_to_toml(&file)).unwrap();
    }
    assert_eq!(io::load_fixture(&path).unwrap(), file);
}

#[test]
fn fixture_toml_defaults_missing_sigmas() {
    let text = "[[chuck]]\nx_mm = 1\ny_mm = 2\nz_mm = 3\n[sigma]\nballbar_mm = 0.05\n";
    let f = io::parse_fixture(text, Path::new("f.toml")).unwrap();
    assert_eq!(f.fixture.chucks_mm, vec![Vector3::new(1.0, 2.0, 3.0)]);
    assert_eq!(f.sigmas.ballbar_mm, 0.05);
    assert_eq!(f.sigmas.position_mm, NoiseSigmas::default().position_mm);
    assert_eq!(f.root_in_world, None);
}

/// A mixed data set over the PUMA and paper fixture, values within limits and travel.
fn random_dataset(rng: &mut ChaCha8Rng, model: &Model, fixture: &Fixture, n: usize) -> Dataset {
    let mut d = Dataset::new(model.n_joints());
    d.extra_names = vec!["shell".into(), "note, with \"quotes\"".into()];
    for i in 0..n {
        let q: Vec<f64> = model
            .joints()
            .iter()
            .map(|j| rng.random_range(j.lower..j.upper))
            .collect();
        let observation = match rng.random_range(0..3) {
            0 => {
                let bar = rng.random_range(0..fixture.bars.len());
                let b = &fixture.bars[bar];
                Observation::BallBar {
                    chuck: rng.random_range(0..fixture.chucks_mm.len()),
                    sphere: rng.random_range(0..fixture.spheres_mm.len()),
                    bar,
                    length_mm: rng.random_range(b.min_length_mm()..b.max_length_mm()),
                }
            }
            1 => Observation::Position {
                sphere: rng.random_range(0..fixture.spheres_mm.len()),
                position_mm: Vector3::new(
                    rng.random_range(-900.0..900.0),
                    rng.random_range(-900.0..900.0),
                    nasty_f64(rng).clamp(-900.0, 900.0),
                ),
            },
            _ => Observation::Pose {
                position_mm: Vector3::new(300.0, -0.0, rng.random_range(0.0..900.0)),
                rotation_vector_deg: Vector3::new(
                    rng.random_range(-180.0..180.0),
                    1e-300,
                    rng.random_range(-180.0..180.0),
                ),
            },
        };
        let extra = [
            format!("{}", 460 + 150 * (i % 2)),
            ["", " padded ", "line\nbreak", "#hash", "a,\"b\""][i % 5].to_string(),
        ];
        d.push_with_extra(
            &q,
            Reading {
                pose_id: i as u64 / 2,
                observation,
            },
            &extra,
        );
    }
    d
}

fn dataset_bits(d: &Dataset) -> Vec<f64> {
    let mut v = Vec::new();
    for i in 0..d.len() {
        v.extend_from_slice(d.q(i));
        match d.reading(i).observation {
            Observation::BallBar { length_mm, .. } => v.push(length_mm),
            Observation::Position { position_mm, .. } => v.extend(position_mm.iter()),
            Observation::Pose {
                position_mm,
                rotation_vector_deg,
            } => {
                v.extend(position_mm.iter());
                v.extend(rotation_vector_deg.iter());
            }
            Observation::Distance {
                length_mm,
                sigma_mm,
                ..
            } => v.extend([length_mm, sigma_mm]),
            Observation::Socket { .. } => {}
            Observation::Prior { value, sigma, .. } => v.extend([value, sigma]),
        }
    }
    v
}

#[test]
fn csv_round_trips_mixed_data_bit_for_bit() {
    let model = puma560();
    let fixture = paper_fixture();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for case in 0..40 {
        let d = random_dataset(&mut rng, &model, &fixture, 1 + case * 5);
        let text = io::write_dataset(&d, &model, &fixture).unwrap();
        let back = io::parse_dataset(
            &text,
            Path::new("rt.csv"),
            &model,
            &fixture,
            &CsvOptions::default(),
        )
        .unwrap_or_else(|e| panic!("case {case}: {e}\n{text}"));
        // Pose ids repeat in pairs, so the same pairing can repeat: only duplicates may warn.
        assert!(
            back.warnings
                .iter()
                .all(|w| w.kind == WarningKind::Duplicate),
            "{:?}",
            back.warnings
        );
        assert_eq!(back.value, d, "case {case}");
        assert_same_bits(&dataset_bits(&d), &dataset_bits(&back.value), "data");
    }
}

#[test]
fn csv_single_kind_files_have_no_kind_column() {
    let model = puma560();
    let fixture = paper_fixture();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let d = random_dataset(&mut rng, &model, &fixture, 60);
    let ballbar = d.filter(|_, r| matches!(r.observation, Observation::BallBar { .. }));
    let text = io::write_dataset(&ballbar, &model, &fixture).unwrap();
    let header = text.lines().next().unwrap();
    assert!(
        header.starts_with(
            "pose,chuck,sphere,bar,q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,length_mm,shell,"
        ),
        "{header}"
    );
    let back = io::parse_dataset(
        &text,
        Path::new("b.csv"),
        &model,
        &fixture,
        &Default::default(),
    )
    .unwrap();
    assert_eq!(back.value, ballbar);
}

#[test]
fn csv_good_file_and_its_crlf_and_bom_twins_load_the_same() {
    let model = puma560();
    let fixture = paper_fixture();
    let load = |name: &str| {
        io::load_dataset(&bad(name), &model, &fixture, &CsvOptions::default())
            .unwrap_or_else(|e| panic!("{name}: {e}"))
    };
    let good = io::load_dataset(
        &data_dir().join("good.csv"),
        &model,
        &fixture,
        &CsvOptions::default(),
    )
    .unwrap();
    assert!(good.warnings.is_empty(), "{:?}", good.warnings);
    assert_eq!(good.value.len(), 5);
    assert_eq!(good.value.extra_names, vec!["latitude_deg".to_string()]);
    for twin in ["crlf.csv", "bom.csv", "bom_crlf.csv"] {
        let t = load(twin);
        assert_eq!(t.value, good.value, "{twin}");
        assert!(t.warnings.is_empty(), "{twin}: {:?}", t.warnings);
    }
    // The written form of the good file reads back identically.
    let text = io::write_dataset(&good.value, &model, &fixture).unwrap();
    let again = io::parse_dataset(
        &text,
        Path::new("w.csv"),
        &model,
        &fixture,
        &Default::default(),
    )
    .unwrap();
    assert_eq!(again.value, good.value);
}

#[test]
fn csv_mixed_kinds_file_loads_each_kind() {
    let got = io::load_dataset(
        &data_dir().join("mixed.csv"),
        &puma560(),
        &paper_fixture(),
        &CsvOptions::default(),
    )
    .unwrap();
    let kinds: Vec<_> = got.value.readings().iter().map(|r| r.observation).collect();
    assert!(matches!(
        kinds[0],
        Observation::BallBar {
            chuck: 0,
            sphere: 2,
            bar: 1,
            ..
        }
    ));
    assert!(matches!(kinds[1], Observation::Position { sphere: 1, .. }));
    assert!(matches!(kinds[2], Observation::Pose { .. }));
    assert_eq!(got.value.reading(2).pose_id, 7);
    if let Observation::Pose {
        rotation_vector_deg,
        ..
    } = kinds[2]
    {
        assert_eq!(rotation_vector_deg, Vector3::new(10.0, -20.0, 30.5));
    }
}

#[test]
fn toml_crlf_and_bom_files_load() {
    let lf = std::fs::read_to_string(data_dir().join("puma560.toml")).unwrap();
    let twin = io::load_model(&bad("model_crlf_bom.toml")).unwrap();
    let plain = io::parse_model(&lf, Path::new("puma560.toml")).unwrap();
    assert_models_identical(&twin, &plain);
    let f = io::load_fixture(&bad("fixture_crlf_bom.toml")).unwrap();
    assert_eq!(f.fixture, paper_fixture());
}

/// Fuzzing: no parser may panic on any input, only return errors.
mod fuzz {
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, TestRunner};

    fn good_inputs() -> Vec<(&'static str, Vec<u8>)> {
        let read = |p: PathBuf| std::fs::read(p).unwrap();
        vec![
            ("csv", read(data_dir().join("good.csv"))),
            ("csv", read(data_dir().join("mixed.csv"))),
            ("model", read(data_dir().join("puma560.toml"))),
            ("fixture", read(data_dir().join("paper_fixture.toml"))),
        ]
    }

    use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};

    /// Inputs that each parser accepted (csv, model, fixture), to see how deep the fuzzing gets.
    static ACCEPTED: [AtomicUsize; 3] = [const { AtomicUsize::new(0) }; 3];

    /// Runs every parser that accepts `bytes`' kind (`any`: all of them).
    fn feed(kind: &str, bytes: &[u8]) {
        let path = Path::new("fuzz");
        let Ok(text) = io::decode_text(bytes, path) else {
            return;
        };
        if kind == "csv" || kind == "any" {
            let got = io::parse_dataset(
                &text,
                path,
                &puma560(),
                &paper_fixture(),
                &CsvOptions::default(),
            );
            if got.is_ok() {
                ACCEPTED[0].fetch_add(1, Relaxed);
            }
        }
        // Whatever loads must save and load back to the same value.
        if (kind == "model" || kind == "any")
            && let Ok(m) = io::parse_model(&text, path)
        {
            let again = io::parse_model(&io::model_to_toml(&m), path).unwrap();
            assert_models_identical(&m, &again);
            ACCEPTED[1].fetch_add(1, Relaxed);
        }
        if (kind == "fixture" || kind == "any")
            && let Ok(f) = io::parse_fixture(&text, path)
        {
            let again = io::parse_fixture(&io::fixture_to_toml(&f), path).unwrap();
            assert_eq!(again, f);
            ACCEPTED[2].fetch_add(1, Relaxed);
        }
    }

    /// One edit: (position fraction, operation, byte).
    fn edits() -> impl Strategy<Value = Vec<(f64, u8, u8)>> {
        proptest::collection::vec((0.0..1.0f64, 0u8..4, any::<u8>()), 1..5)
    }

    /// Bytes that the formats give meaning to, so that mutations hit the parsers' paths.
    const SPECIAL: &[u8] = b",\n\r\"#=[].-+e0123456789 _\t'";

    fn mutate(base: &[u8], edits: &[(f64, u8, u8)]) -> Vec<u8> {
        let mut b = base.to_vec();
        for &(at, op, byte) in edits {
            let i = ((at * b.len() as f64) as usize).min(b.len());
            let special = SPECIAL[byte as usize % SPECIAL.len()];
            match op {
                0 if i < b.len() => {
                    b.remove(i);
                }
                1 => b.insert(i, special),
                2 if i < b.len() => b[i] = byte,
                _ if i < b.len() => b[i] = special,
                _ => b.push(byte),
            }
        }
        b
    }

    fn run(cases: u32) -> u32 {
        let config = Config {
            cases,
            failure_persistence: None,
            ..Config::default()
        };
        let inputs = good_inputs();
        let mut tried = 0;
        TestRunner::new(config.clone())
            .run(&proptest::collection::vec(any::<u8>(), 0..600), |bytes| {
                feed("any", &bytes);
                Ok(())
            })
            .unwrap();
        tried += cases;
        for (kind, base) in &inputs {
            TestRunner::new(config.clone())
                .run(&edits(), |e| {
                    feed(kind, &mutate(base, &e));
                    Ok(())
                })
                .unwrap();
            tried += cases;
        }
        tried
    }

    #[test]
    fn parsers_never_panic() {
        assert_eq!(run(2000), 2000 * 5);
    }

    /// The long run: `cargo test -p kincal --test io -- --ignored fuzz`.
    #[test]
    #[ignore]
    fn parsers_never_panic_long() {
        let cases = std::env::var("KINCAL_FUZZ_CASES")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(200_000);
        let tried = run(cases);
        let accepted: Vec<usize> = ACCEPTED.iter().map(|a| a.load(Relaxed)).collect();
        eprintln!(
            "fuzz: {tried} inputs tried; accepted as csv {}, model {}, fixture {}",
            accepted[0], accepted[1], accepted[2]
        );
    }
}
