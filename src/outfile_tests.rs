use super::*;
use std::os::unix::fs::FileTypeExt;

fn dir() -> tempfile::TempDir {
    tempfile::tempdir().expect("a temporary folder")
}

fn hidden_files(d: &Path) -> Vec<String> {
    std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect()
}

#[test]
fn partial_path_keeps_folder_and_extension() {
    let p = partial_path(Path::new("/tmp/x/out.deid.mp4"));
    assert_eq!(p.parent(), Some(Path::new("/tmp/x")));
    let name = p.file_name().unwrap().to_string_lossy().into_owned();
    assert!(
        name.starts_with(".out.deid.partial-") && name.ends_with(".mp4"),
        "{name}"
    );
    assert!(partial_path(Path::new("noext"))
        .to_string_lossy()
        .starts_with(".noext.partial-"));
}

#[test]
fn a_regular_file_is_written_under_a_temporary_name_and_renamed() {
    let d = dir();
    let path = d.path().join("out.json");
    std::fs::write(&path, b"old").unwrap();
    let out = OutFile::begin(&path, &[]).unwrap();
    assert!(!out.is_direct());
    assert_ne!(out.path(), path.as_path());
    std::fs::write(out.path(), b"new").unwrap();
    assert_eq!(
        std::fs::read(&path).unwrap(),
        b"old",
        "not replaced before the commit"
    );
    out.commit().unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"new");
    assert!(hidden_files(d.path()).is_empty());
}

#[test]
fn a_dropped_output_leaves_nothing_and_keeps_the_old_file() {
    let d = dir();
    let path = d.path().join("out.mp4");
    std::fs::write(&path, b"old").unwrap();
    {
        let out = OutFile::begin(&path, &[]).unwrap();
        std::fs::write(out.path(), b"half").unwrap();
    }
    assert_eq!(std::fs::read(&path).unwrap(), b"old");
    assert!(hidden_files(d.path()).is_empty());
}

#[test]
fn temporaries_are_listed_until_committed_or_dropped() {
    // remove_temporaries itself is tested through the CLI (a second Ctrl-C): here it would remove the
    // partial outputs of other tests running in this process.
    let listed = |p: &Path| TEMPORARIES.lock().unwrap().iter().any(|q| q == p);
    let d = dir();
    let a = OutFile::begin(&d.path().join("a.mkv"), &[]).unwrap();
    let b = OutFile::begin(&d.path().join("b.mkv"), &[]).unwrap();
    let (pa, pb) = (a.path().to_path_buf(), b.path().to_path_buf());
    std::fs::write(&pa, b"x").unwrap();
    assert!(listed(&pa) && listed(&pb));
    a.commit().unwrap();
    drop(b);
    assert!(!listed(&pa) && !listed(&pb));
}

#[test]
fn devices_and_fifos_are_written_directly() {
    assert!(is_direct(Path::new("-")));
    assert!(is_direct(Path::new("/dev/null")));
    let out = OutFile::begin(Path::new("/dev/null"), &[]).unwrap();
    assert!(out.is_direct());
    assert_eq!(out.path(), Path::new("/dev/null"));
    out.commit().unwrap();
    assert!(std::fs::metadata("/dev/null")
        .unwrap()
        .file_type()
        .is_char_device());

    let d = dir();
    let fifo = d.path().join("pipe.mp4");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid path; mkfifo only creates the node.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read(fifo).unwrap())
    };
    write_bytes(&fifo, b"through the fifo", &[]).unwrap();
    assert_eq!(reader.join().unwrap(), b"through the fifo");
    assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo());
    assert!(hidden_files(d.path()).is_empty());
}

#[test]
fn a_full_device_is_an_error_not_a_success() {
    let e = write_bytes(Path::new("/dev/full"), b"bytes", &[]).unwrap_err();
    assert!(e.to_string().contains("/dev/full"), "{e}");
}

#[test]
fn an_input_is_never_an_output_by_path_symlink_or_hard_link() {
    let d = dir();
    let input = d.path().join("in.png");
    std::fs::write(&input, b"photo").unwrap();
    let link = d.path().join("link.png");
    std::os::unix::fs::symlink(&input, &link).unwrap();
    let hard = d.path().join("hard.png");
    std::fs::hard_link(&input, &hard).unwrap();
    let dotted = d.path().join(".").join("in.png");
    for out in [&input, &link, &hard, &dotted] {
        let e = check(out, &[Path::new("-"), &input]).unwrap_err();
        assert!(
            matches!(e, OutError::IsInput { .. }),
            "{}: {e}",
            out.display()
        );
        assert!(e.to_string().contains("never overwritten"), "{e}");
    }
    assert_eq!(std::fs::read(&input).unwrap(), b"photo");
    check(&d.path().join("other.png"), &[&input]).unwrap();
}

#[test]
fn a_folder_a_missing_folder_and_a_read_only_folder_are_refused_before_work() {
    let d = dir();
    let e = check(d.path(), &[]).unwrap_err();
    assert!(matches!(e, OutError::Folder(_)), "{e}");
    assert!(e.to_string().contains("is a folder"), "{e}");
    let e = check(&d.path().join("missing/out.mp4"), &[]).unwrap_err();
    assert!(e.to_string().contains("does not exist"), "{e}");
    assert!(check(Path::new("out-here.mp4"), &[]).is_ok());
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        let ro = d.path().join("ro");
        std::fs::create_dir(&ro).unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o500)).unwrap();
        let e = check(&ro.join("x.mp4"), &[]).unwrap_err();
        assert!(e.to_string().contains("not writable"), "{e}");
    }
}

#[test]
fn the_leftovers_of_killed_runs_are_found_and_those_of_live_ones_are_not() {
    let d = dir();
    let path = d.path().join("rec.mp4");
    // No process has pid 2^22 + 1 (above Linux's pid_max).
    let dead = d.path().join(format!(".rec.partial-{}.mp4", (1 << 22) + 1));
    let live = d
        .path()
        .join(format!(".rec.partial-{}.mp4", std::process::id()));
    let other = d.path().join(".other.partial-4194305.mp4");
    for p in [&dead, &live, &other] {
        std::fs::write(p, b"x").unwrap();
    }
    assert_eq!(leftovers(&path), vec![dead]);
}
