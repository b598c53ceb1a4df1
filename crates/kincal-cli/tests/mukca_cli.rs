//! `kincal import mukca`, then `calibrate` and `validate --fit-stations` with defaults, on the
//! real Panda recordings in crates/kincal/tests/data/mukca (MIT licence, see its README).

mod support;

use std::path::PathBuf;
use support::{kincal, succeeds};

fn data() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../kincal/tests/data/mukca")
}

#[test]
fn import_calibrate_and_validate_socket_data_with_defaults() {
    let dir = std::env::temp_dir().join(format!("kincal-mukca-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = |name: &str| dir.join(name);
    let placement = |name: &str| data().join("panda_1").join(name);
    succeeds(
        kincal()
            .args(["import", "mukca"])
            .arg(placement("front"))
            .arg("--out")
            .arg(p("front.csv"))
            .arg("--fixture-out")
            .arg(p("sockets.toml")),
    );
    succeeds(
        kincal()
            .args(["import", "mukca"])
            .arg(placement("right"))
            .arg("--out")
            .arg(p("right.csv")),
    );
    let urdf = data().join("panda.urdf");
    let text = succeeds(
        kincal()
            .arg("calibrate")
            .arg("--model")
            .arg(&urdf)
            .args(["--tip-link", "ball_link", "--fixture"])
            .arg(p("sockets.toml"))
            .arg("--data")
            .arg(p("front.csv"))
            .arg("--out")
            .arg(p("panda-front.toml")),
    );
    assert!(text.contains("station front: 63 readings"), "{text}");
    assert!(text.contains("never seen: the world frame"), "{text}");
    let json = succeeds(
        kincal()
            .arg("validate")
            .arg("--model")
            .arg(p("panda-front.toml"))
            .arg("--reference")
            .arg(&urdf)
            .args(["--tip-link", "ball_link", "--fixture"])
            .arg(p("sockets.toml"))
            .arg("--data")
            .arg(p("right.csv"))
            .args(["--fit-stations", "--json"]),
    );
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let before = &v["sockets_before"][0];
    let after = &v["sockets_after"][0];
    assert_eq!(after["station"], "right");
    let c0 = before["consistency_mm"].as_f64().unwrap();
    let c1 = after["consistency_mm"].as_f64().unwrap();
    // The data set's README gives 8.990 mm for the nominal model on this placement.
    assert!((c0 - 8.990).abs() < 1e-3, "{c0}");
    assert!(c1 < 0.3 * c0, "{c1}");
    // Overwriting an input is refused.
    let out = kincal()
        .args(["import", "mukca"])
        .arg(placement("right"))
        .arg("--out")
        .arg(p("sockets.toml"))
        .arg("--fixture-out")
        .arg(p("sockets.toml"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    std::fs::remove_dir_all(&dir).ok();
}
