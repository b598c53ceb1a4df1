//! Links the `kincal` binary as a position-dependent executable on Linux with glibc: a
//! position-independent one is relocated by the dynamic loader at every start (about 6300
//! relocations of its tables, 40 pages copied on write), 0.2 to 0.4 ms of a short calibration's
//! run. (Other targets, musl's static executables among them, keep their default.)

fn main() {
    let var = |name: &str| std::env::var(name).unwrap_or_default();
    if var("CARGO_CFG_TARGET_OS") == "linux" && var("CARGO_CFG_TARGET_ENV") == "gnu" {
        println!("cargo:rustc-link-arg-bins=-no-pie");
    }
}
