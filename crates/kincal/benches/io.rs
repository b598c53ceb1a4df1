//! Reading speed of the measurement CSV (MB/s; a ball-bar row is about 80 bytes), on a rayon
//! pool of 1 and 2 threads (with 2, files of 1 MB or more are parsed in blocks on the pool:
//! `CsvOptions::parallel`).
//!
//! `cargo bench -p kincal --bench io`. The data are those of `kincal simulate --random N`: the
//! PUMA 560 with the default manufacturing errors and noise (encoder readings quantised to
//! 1/200 deg), written by `io::write_dataset`.

use std::hint::black_box;
use std::path::{Path, PathBuf};

use divan::counter::BytesCount;
use kincal::cell::simulate::{NoiseModel, perturb, random_ballbar_dataset};
use kincal::io::{self, CsvOptions};
use kincal::paper::paper_tolerances;
use kincal::samples::{paper_fixture, puma560};

fn main() {
    divan::main();
}

const SIZES: [usize; 2] = [8000, 100_000];
const THREADS: [usize; 2] = [1, 2];

/// Blocks in parallel from two threads on.
fn options(threads: usize) -> CsvOptions {
    CsvOptions {
        parallel: threads > 1,
        ..CsvOptions::default()
    }
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
}

fn csv_text(n: usize) -> String {
    let fixture = paper_fixture();
    let truth = perturb(&puma560(), &paper_tolerances(), 1);
    let data = random_ballbar_dataset(&truth, &fixture, 0, n, &NoiseModel::default(), 1).unwrap();
    io::write_dataset(&data, &puma560(), &fixture).unwrap()
}

/// Parsing text already in memory.
#[divan::bench(consts = THREADS, args = SIZES, sample_count = 10)]
fn parse_dataset<const THREADS: usize>(bencher: divan::Bencher, n: usize) {
    let text = csv_text(n);
    let (model, fixture) = (puma560(), paper_fixture());
    let pool = pool(THREADS);
    bencher
        .counter(BytesCount::new(text.len()))
        .bench_local(|| {
            let d = pool.install(|| {
                io::parse_dataset(
                    black_box(&text),
                    Path::new("bench.csv"),
                    &model,
                    &fixture,
                    &options(THREADS),
                )
                .unwrap()
            });
            black_box(d.value.len())
        });
}

/// Reading a file (from the page cache), as `kincal calibrate --data` does.
#[divan::bench(consts = THREADS, args = SIZES, sample_count = 10)]
fn load_dataset<const THREADS: usize>(bencher: divan::Bencher, n: usize) {
    let text = csv_text(n);
    let path: PathBuf =
        std::env::temp_dir().join(format!("kincal-bench-io-{}-{n}.csv", std::process::id()));
    std::fs::write(&path, &text).unwrap();
    let (model, fixture) = (puma560(), paper_fixture());
    let pool = pool(THREADS);
    bencher
        .counter(BytesCount::new(text.len()))
        .bench_local(|| {
            let d = pool
                .install(|| io::load_dataset(&path, &model, &fixture, &options(THREADS)))
                .unwrap();
            black_box(d.value.len())
        });
    let _ = std::fs::remove_file(&path);
}
