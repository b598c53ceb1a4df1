//! Links the `kincal` binary as a position-dependent executable on Linux: a position-independent
//! one is relocated by the dynamic loader at every start (about 6300 relocations of its tables,
//! 40 pages copied on write), 0.2 to 0.4 ms of a short calibration's run.

fn main() {
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux") {
        println!("cargo:rustc-link-arg-bins=-no-pie");
    }
}
