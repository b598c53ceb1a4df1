//! Writing outputs: atomic replacement, staged files that appear only once committed, and the
//! refusal to write over an input.

use kincal::io::{self, IoErrorKind};

#[test]
fn write_atomic_replaces_whole_files_and_leaves_no_temporaries() {
    let dir = std::env::temp_dir().join(format!("kincal-io-atomic-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("out.toml");
    io::write_atomic(&path, b"first").unwrap();
    io::write_atomic(&path, b"second, longer").unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"second, longer");
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("out.toml")]);
    // A missing directory is an error that names the file, and creates nothing.
    let err = io::write_atomic(&dir.join("nope/out.toml"), b"x").unwrap_err();
    assert_eq!(err.kind, IoErrorKind::Io);
    assert!(err.to_string().contains("nope/out.toml"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn staged_files_appear_only_when_committed() {
    let dir = std::env::temp_dir().join(format!("kincal-io-staged-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (a, b) = (dir.join("a.toml"), dir.join("b.toml"));
    std::fs::write(&a, "old a").unwrap();
    let names = || {
        let mut n: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        n.sort();
        n
    };
    // Staged: both written and flushed under hidden names, the targets untouched.
    let staged = io::stage_all(&[(&a, b"new a"), (&b, b"new b")]).unwrap();
    assert_eq!(std::fs::read(&a).unwrap(), b"old a");
    assert!(!b.exists());
    assert_eq!(names().len(), 3, "{:?}", names());
    // Dropped: the temporaries go, the targets stay as they were.
    drop(staged);
    assert_eq!(names(), ["a.toml"]);
    assert_eq!(std::fs::read(&a).unwrap(), b"old a");
    // Committed: both in place, nothing else left.
    io::stage_all(&[(&a, b"new a"), (&b, b"new b")])
        .unwrap()
        .commit()
        .unwrap();
    assert_eq!(names(), ["a.toml", "b.toml"]);
    assert_eq!(std::fs::read(&a).unwrap(), b"new a");
    assert_eq!(std::fs::read(&b).unwrap(), b"new b");
    // A path given twice is refused before anything is written.
    let err = io::stage_all(&[(&a, b"x"), (&dir.join("./a.toml"), b"y")]).unwrap_err();
    assert_eq!(err.kind, IoErrorKind::Invalid);
    assert_eq!(std::fs::read(&a).unwrap(), b"new a");
    assert_eq!(names(), ["a.toml", "b.toml"]);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn ensure_not_input_sees_through_other_spellings_of_a_path() {
    let dir = std::env::temp_dir().join(format!("kincal-io-inputs-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("sub")).unwrap();
    let input = dir.join("data.csv");
    std::fs::write(&input, "x").unwrap();
    let other_spelling = dir.join("sub/../data.csv");
    let err = io::ensure_not_input(&other_spelling, &[&input]).unwrap_err();
    assert_eq!(err.kind, IoErrorKind::WouldOverwriteInput);
    assert!(err.to_string().contains("refusing to overwrite"), "{err}");
    #[cfg(unix)]
    {
        let link = dir.join("link.csv");
        std::os::unix::fs::symlink(&input, &link).unwrap();
        assert!(io::ensure_not_input(&link, &[&input]).is_err());
    }
    // A new file, or another existing file, is fine.
    assert!(io::ensure_not_input(&dir.join("new.csv"), &[&input]).is_ok());
    assert!(io::ensure_not_input(&dir.join("sub/../new.csv"), &[&input]).is_ok());
    std::fs::write(dir.join("other.csv"), "y").unwrap();
    assert!(io::ensure_not_input(&dir.join("other.csv"), &[&input]).is_ok());
    std::fs::remove_dir_all(&dir).unwrap();
}
