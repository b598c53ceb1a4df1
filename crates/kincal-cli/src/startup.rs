//! What runs before a command: the command line parsed cheaply, and the allocator's settings.

use std::ffi::OsString;

use clap::Parser;

use crate::{Cli, Command};

/// `kincal NAME ARGS...` parsed with only subcommand `NAME`'s arguments built; `None` on any
/// error, help or version request, which the whole command line then answers as clap words it.
fn parse_one<A: clap::Args + clap::FromArgMatches>(
    name: &'static str,
    args: &[OsString],
) -> Option<A> {
    let root = clap::Command::new("kincal").subcommand(A::augment_args(clap::Command::new(name)));
    let matches = root.try_get_matches_from(args).ok()?;
    A::from_arg_matches(matches.subcommand_matches(name)?).ok()
}

/// The subcommand parsed alone ([`parse_one`]) when it has no subcommands of its own: `None`
/// for the others, `Some(None)` where that parse declined.
fn parse_alone(args: &[OsString]) -> Option<Option<Command>> {
    Some(match args.get(1)?.to_str()? {
        "benchmark" => parse_one("benchmark", args).map(Command::Benchmark),
        "demo" => parse_one("demo", args).map(Command::Demo),
        "plan" => parse_one("plan", args).map(Command::Plan),
        "predict" => parse_one("predict", args).map(Command::Predict),
        "simulate" => parse_one("simulate", args).map(Command::Simulate),
        "calibrate" => parse_one("calibrate", args).map(Command::Calibrate),
        "validate" => parse_one("validate", args).map(Command::Validate),
        "identifiability" => parse_one("identifiability", args).map(Command::Identifiability),
        "compensate" => parse_one("compensate", args).map(Command::Compensate),
        _ => return None,
    })
}

/// The command line. clap builds every subcommand's arguments to parse any one of them (about
/// 0.4 ms, a tenth of a small calibration's run), so a subcommand without subcommands of its own
/// is parsed alone first; anything else, and every error, by the whole command line.
pub fn parse_from(args: Vec<OsString>) -> Cli {
    match parse_alone(&args) {
        Some(Some(command)) => Cli { command },
        _ => Cli::parse_from(args),
    }
}

/// glibc's allocator gives blocks of 128 kB and more back to the system when they are freed
/// (and the heap's top past 128 kB), so the next such block is fresh memory, faulted in a 4 kB
/// page at a time (2 to 3 us a page on this project's VMs). The passes, the reader and the
/// predictions free and take such blocks over and over: keep them for reuse (blocks up to
/// 32 MB, glibc's largest setting; above it the data set's own vectors, made once). At 8000
/// readings on 2 threads, 0.8 ms of 15; the peak at 10^6 readings 7 MB higher (159 MB).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
pub fn keep_freed_memory() {
    unsafe extern "C" {
        fn mallopt(param: i32, value: i32) -> i32;
    }
    // <malloc.h>'s parameter numbers.
    const M_TRIM_THRESHOLD: i32 = -1;
    const M_TOP_PAD: i32 = -2;
    const M_MMAP_THRESHOLD: i32 = -3;
    // SAFETY: mallopt only sets the allocator's parameters (under its lock).
    unsafe {
        mallopt(M_MMAP_THRESHOLD, 32 << 20);
        mallopt(M_TRIM_THRESHOLD, 128 << 20);
        mallopt(M_TOP_PAD, 16 << 20);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
pub fn keep_freed_memory() {}

/// Pool threads whose heaps take huge pages: each heap so advised holds a 2 MB page from the
/// start (taken while the command line is parsed), so a many-core machine's further threads
/// (each with a smaller share of the work) keep 4 kB pages.
const HUGE_PAGE_HEAPS: usize = 16;

/// [`huge_pages_for_heap`] on the global pool's first [`HUGE_PAGE_HEAPS`] threads, not waited
/// for: they do it while the caller goes on.
pub fn huge_pages_for_pool_heaps() {
    rayon::spawn_broadcast(|worker| {
        if worker.index() < HUGE_PAGE_HEAPS {
            huge_pages_for_heap();
        }
    });
}

/// Lets the calling thread's glibc heap take its fresh memory in 2 MB pages (the kernel's
/// transparent huge pages, here only for memory advised so): one fault and one clearing per
/// 2 MB instead of 512 faults of 2 to 3 us. A calibration's first touches of its data set and
/// buffers were most of its page faults (10^5 readings: 4380 of them, 12 ms of 180 on one
/// thread). Call it on each worker before the work, after [`keep_freed_memory`] (so that the
/// heap, not a mapping apart, serves blocks up to 32 MB): glibc gives each thread a heap of its
/// own, a 64 MB-aligned reservation of 64 MB. The heap is first made usable over 30 MB (a block
/// taken and given back; kept, as freed memory is) and advised whole; its first 2 MB, already
/// touched in 4 kB pages, is left to a block never used, so the work's memory starts beyond
/// it. Advice only: if the heap is not where this expects, nothing changes but the speed.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn huge_pages_for_heap() {
    unsafe extern "C" {
        fn madvise(addr: *mut core::ffi::c_void, len: usize, advice: i32) -> i32;
    }
    const MADV_HUGEPAGE: i32 = 14;
    // glibc's HEAP_MAX_SIZE on 64-bit systems, and the x86-64 huge page.
    const HEAP: usize = 64 << 20;
    const HUGE: usize = 2 << 20;
    // Under the 32 MB beyond which blocks are mapped apart (`keep_freed_memory`).
    // (black_box: an allocation never used may be left out.)
    let grow = std::hint::black_box(Vec::<u8>::with_capacity(30 << 20));
    let start = grow.as_ptr() as usize;
    let heap = start & !(HEAP - 1);
    // SAFETY: advice on the address range only; no memory is read, written or unmapped.
    unsafe {
        madvise(heap as *mut _, HEAP, MADV_HUGEPAGE);
    }
    drop(grow);
    let first_huge_page = Vec::<u8>::with_capacity((heap + HUGE).saturating_sub(start + 64));
    std::mem::forget(std::hint::black_box(first_huge_page));
    // The next 2 MB page is faulted in and cleared now, beside the other threads' and the
    // command line's parsing, not in the middle of the work.
    let mut first_use = Vec::<u8>::with_capacity(4096);
    first_use.push(1);
    std::hint::black_box(&first_use);
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn huge_pages_for_heap() {}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// Kilobytes of 2 MB pages in the mapping of this process that holds `address`.
    fn huge_kb_at(address: usize) -> Option<u64> {
        let smaps = std::fs::read_to_string("/proc/self/smaps").ok()?;
        let mut inside = false;
        for line in smaps.lines() {
            let range = line
                .split_whitespace()
                .next()
                .and_then(|r| r.split_once('-'));
            if let Some((a, b)) = range
                && let (Ok(a), Ok(b)) = (usize::from_str_radix(a, 16), usize::from_str_radix(b, 16))
            {
                inside = (a..b).contains(&address);
            } else if inside && let Some(kb) = line.strip_prefix("AnonHugePages:") {
                return kb.trim().trim_end_matches("kB").trim().parse().ok();
            }
        }
        None
    }

    #[test]
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fn a_heap_advised_for_huge_pages_takes_them() {
        // Only where the kernel gives huge pages to memory advised so.
        let mode = std::fs::read_to_string("/sys/kernel/mm/transparent_hugepage/enabled");
        if !mode.is_ok_and(|m| m.contains("[madvise]") || m.contains("[always]")) {
            return;
        }
        // As `main` sets it first: blocks under 32 MB from the heap, not mapped apart.
        keep_freed_memory();
        // A thread of its own: a heap of its own, untouched but for its start.
        let huge_kb = std::thread::spawn(|| {
            huge_pages_for_heap();
            let mut block = vec![0u8; 8 << 20];
            for k in (0..block.len()).step_by(4096) {
                block[k] = 1;
            }
            let at = std::hint::black_box(&block).as_ptr() as usize + (4 << 20);
            huge_kb_at(at)
        })
        .join()
        .unwrap();
        let kb = huge_kb.expect("the block's mapping in /proc/self/smaps");
        assert!(kb >= 4096, "{kb} kB in 2 MB pages");
    }

    fn line(words: &[&str]) -> Vec<OsString> {
        words.iter().map(Into::into).collect()
    }

    /// What a parse gave, by subcommand name.
    fn name_of(command: &Command) -> &'static str {
        match command {
            Command::Benchmark(_) => "benchmark",
            Command::Demo(_) => "demo",
            Command::Model(_) => "model",
            Command::Fixture(_) => "fixture",
            Command::Plan(_) => "plan",
            Command::Predict(_) => "predict",
            Command::Import(_) => "import",
            Command::Simulate(_) => "simulate",
            Command::Calibrate(_) => "calibrate",
            Command::Validate(_) => "validate",
            Command::Identifiability(_) => "identifiability",
            Command::Compensate(_) => "compensate",
        }
    }

    #[test]
    fn exactly_the_leaf_subcommands_are_parsed_alone() {
        for sub in Cli::command().get_subcommands() {
            let name = sub.get_name();
            let leaf = sub.get_subcommands().next().is_none();
            // Handled alone or not; an unknown option is declined, for the whole line to word.
            let alone = parse_alone(&line(&["kincal", name, "--no-such-option"]));
            assert_eq!(alone.is_some(), leaf, "{name}");
            assert!(alone.flatten().is_none(), "{name}");
        }
    }

    #[test]
    fn a_subcommand_parsed_alone_is_the_one_the_whole_line_gives() {
        for words in [
            &[
                "kincal",
                "calibrate",
                "--data",
                "d.csv",
                "--out",
                "o.toml",
                "--json",
            ][..],
            &["kincal", "validate", "--model", "m.toml", "--data", "d.csv"],
            &["kincal", "identifiability", "--data", "d.csv", "--json"],
            &["kincal", "simulate", "--random", "10", "--out", "d.csv"],
            &["kincal", "plan", "--out", "p.csv"],
            &["kincal", "demo"],
            &["kincal", "benchmark", "--readings", "100"],
        ] {
            let args = line(words);
            let alone = parse_alone(&args).flatten().expect("parsed alone");
            let whole = Cli::try_parse_from(&args).expect("parsed whole").command;
            assert_eq!(name_of(&alone), name_of(&whole), "{words:?}");
        }
    }
}
