//! Batch mode and job arrays: `fat deidentify DIR|FILE... -o OUTDIR/`, `fat batch plan | run |
//! status | submit`. Inputs are copies of the sample clip (90 frames, with its landmark file) under
//! different relative paths; the Slurm test needs a running cluster (`scripts/slurm-local.sh start`)
//! and skips, saying so, without one.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant, SystemTime};

use common::{
    decode_all, fat, put_sample as put, read_json, run_err, run_ok, sample_target, samples, skip,
    BATCH_LEAN as LEAN,
};
use serde_json::Value;

/// A folder `in/` with three videos at different depths, and the sample target.
fn setup() -> (tempfile::TempDir, PathBuf, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    for rel in ["a.mp4", "x/b.mp4", "x/y/c.mkv"] {
        put(&input, rel);
    }
    let target = sample_target(dir.path());
    (dir, input, target)
}

const RELS: [&str; 3] = ["a.mp4", "x/b.mp4", "x/y/c.mkv"];

/// `fat deidentify INPUTS --target T -o OUT/ --landmarks-suffix .csv` (and `LEAN`).
fn batch(inputs: &[&Path], out: &Path, target: &Path) -> Command {
    let mut c = fat();
    c.arg("deidentify").args(inputs).arg("--target").arg(target);
    c.arg("-o")
        .arg(format!("{}/", out.display()))
        .args(["--landmarks-suffix", ".csv"])
        .args(LEAN);
    c
}

/// `fat batch SUB INPUT --target T -o OUT --landmarks-suffix .csv` (and `LEAN`).
fn fat_batch(sub: &str, input: &Path, target: &Path, out: &Path) -> Command {
    let mut c = fat();
    c.args(["batch", sub])
        .arg(input)
        .arg("--target")
        .arg(target);
    c.arg("-o")
        .arg(out)
        .args(["--landmarks-suffix", ".csv"])
        .args(LEAN);
    c
}

fn json(path: &Path) -> Value {
    read_json(path)
}

fn mtime(p: &Path) -> SystemTime {
    std::fs::metadata(p).unwrap().modified().unwrap()
}

/// Files whose name starts with `.` and holds `partial` anywhere under `dir`.
fn partials(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(partials(&p));
        } else if e.file_name().to_string_lossy().contains(".partial-") {
            out.push(p);
        }
    }
    out
}

fn status(out: &Path) -> Value {
    let o = run_ok(fat().args(["batch", "status", "--json"]).arg(out));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn count(v: &Value, key: &str) -> u64 {
    v[key].as_u64().unwrap_or_else(|| panic!("{key} in {v}"))
}

#[test]
fn a_folder_is_deidentified_with_its_paths_and_a_rerun_does_nothing() {
    let (dir, input, target) = setup();
    let out = dir.path().join("out");
    let report = dir.path().join("batch.json");
    run_ok(
        batch(&[&input], &out, &target)
            .args(["--jobs", "2", "--report"])
            .arg(&report),
    );
    let r = json(&report);
    assert_eq!(count(&r["run"], "processed"), 3, "{r}");
    assert_eq!(count(&r["totals"], "frames"), 270);
    assert_eq!(count(&r["totals"], "replaced"), 270);
    for rel in RELS {
        let d = decode_all(&out.join(rel));
        assert_eq!(d.frames.len(), 90, "{rel}");
    }
    assert!(partials(&out).is_empty(), "{:?}", partials(&out));
    let before: Vec<SystemTime> = RELS.iter().map(|r| mtime(&out.join(r))).collect();

    // Again: nothing to do, nothing touched.
    run_ok(batch(&[&input], &out, &target).arg("--report").arg(&report));
    let r = json(&report);
    assert_eq!(count(&r["run"], "processed"), 0, "{r}");
    assert_eq!(count(&r["run"], "already_done"), 3);
    assert_eq!(
        count(&r["totals"], "frames"),
        270,
        "the sums cover the done videos"
    );
    let after: Vec<SystemTime> = RELS.iter().map(|r| mtime(&out.join(r))).collect();
    assert_eq!(before, after);

    // A deleted output and a replaced one are redone, the third is not.
    std::fs::remove_file(out.join("a.mp4")).unwrap();
    std::fs::write(out.join("x/b.mp4"), b"truncated").unwrap();
    run_ok(batch(&[&input], &out, &target).arg("--report").arg(&report));
    let r = json(&report);
    assert_eq!(count(&r["run"], "processed"), 2, "{r}");
    assert_eq!(decode_all(&out.join("x/b.mp4")).frames.len(), 90);
    assert_eq!(mtime(&out.join("x/y/c.mkv")), after[2]);

    // Another setting redoes every video; the records say which.
    run_ok(
        batch(&[&input], &out, &target)
            .args(["--crf", "30", "--report"])
            .arg(&report),
    );
    assert_eq!(count(&json(&report)["run"], "processed"), 3);
    let record = json(&out.join(".fat-batch/done/x/y/c.mkv.json"));
    let args = record["settings"]["args"].as_array().unwrap();
    assert!(args.iter().any(|a| a == "--crf=30"), "{record}");
    let s = status(&out);
    assert_eq!((count(&s, "done"), count(&s, "pending")), (3, 0), "{s}");
}

#[test]
fn an_output_folder_inside_the_input_is_not_taken_for_input() {
    let (_dir, input, target) = setup();
    let out = input.join("deid");
    for _ in 0..2 {
        run_ok(batch(&[&input], &out, &target));
        assert_eq!(count(&status(&out), "total"), 3);
    }
    assert!(!out.join("deid").exists());
}

#[test]
fn a_broken_video_fails_alone_and_is_listed() {
    let (dir, input, target) = setup();
    std::fs::write(input.join("x/broken.mp4"), b"this is not a video").unwrap();
    std::fs::copy(samples().join("clip.csv"), input.join("x/broken.csv")).unwrap();
    let out = dir.path().join("out");
    let e = run_err(batch(&[&input], &out, &target));
    assert!(
        e.contains("1 of 4 videos failed") && e.contains("broken.mp4"),
        "{e}"
    );
    for rel in RELS {
        assert_eq!(decode_all(&out.join(rel)).frames.len(), 90, "{rel}");
    }
    assert!(!out.join("x/broken.mp4").exists());
    let s = status(&out);
    assert_eq!((count(&s, "done"), count(&s, "failed")), (3, 1), "{s}");
    let failed = s["items"]
        .as_array()
        .unwrap()
        .iter()
        .find(|i| i["state"] == "failed");
    let error = failed.unwrap()["error"].as_str().unwrap();
    assert!(error.contains("broken.mp4"), "{error}");
    // Run again: only the broken one is tried (and fails again).
    let report = dir.path().join("r.json");
    run_err(batch(&[&input], &out, &target).arg("--report").arg(&report));
    let r = json(&report);
    assert_eq!(
        (count(&r["run"], "failed"), count(&r["run"], "already_done")),
        (1, 3)
    );
}

#[test]
fn the_target_map_gives_each_participant_their_own_face() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    for rel in ["P01/s1.mp4", "P01_s2.mp4", "P02/s1.mp4", "other.mp4"] {
        put(&input, rel);
    }
    let t1 = sample_target(dir.path());
    let synth = dir.path().join("synth");
    run_ok(
        fat()
            .args(["synth", "--seed", "5", "--frames", "2", "--sample"])
            .arg(&synth),
    );
    let t2 = common::make_named_target(
        dir.path(),
        "t2",
        &synth.join("target.png"),
        &synth.join("target.pts"),
    );
    let map = dir.path().join("map.csv");
    std::fs::write(
        &map,
        "input,target\nP01,target.fatt\n# a glob\nP02/*,t2.fatt\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let mut c = fat();
    c.arg("deidentify")
        .arg(&input)
        .arg("--target-map")
        .arg(&map);
    c.arg("-o")
        .arg(&out)
        .args(["--landmarks-suffix", ".csv"])
        .args(LEAN);
    run_ok(c);
    let target_of = |rel: &str| {
        let r = json(&out.join(format!(".fat-batch/done/{rel}.json")));
        let t = r["settings"]["targets"].as_array().unwrap().clone();
        t.iter()
            .map(|t| t["path"].as_str().unwrap().to_string())
            .collect::<Vec<_>>()
    };
    let t1s = std::fs::canonicalize(&t1).unwrap().display().to_string();
    let t2s = std::fs::canonicalize(&t2).unwrap().display().to_string();
    assert_eq!(target_of("P01/s1.mp4"), std::slice::from_ref(&t1s));
    assert_eq!(target_of("P01_s2.mp4"), [t1s]);
    assert_eq!(target_of("P02/s1.mp4"), [t2s]);
    assert!(
        target_of("other.mp4").is_empty(),
        "no --target: the built-in default"
    );
    // The same input with the same target looks the same; with the other target it does not.
    let frame = |rel: &str| decode_all(&out.join(rel)).frames.swap_remove(45).1;
    let (a, b, c) = (
        frame("P01/s1.mp4"),
        frame("P01_s2.mp4"),
        frame("P02/s1.mp4"),
    );
    let track = fat::landmarks::LandmarkTrack::load(&samples().join("clip.csv")).unwrap();
    let (x0, y0, x1, y1) = common::face_box(&track, 45, 1.0, a.width, a.height);
    let same = common::mean_abs_diff_in(&a, &b, x0, y0, x1, y1);
    let other = common::mean_abs_diff_in(&a, &c, x0, y0, x1, y1);
    assert!(
        same < 0.5 && other > 2.0,
        "same target {same}, other target {other}"
    );
    // A video the map does not name, without --target: a built-in target, as for one video (or,
    // in a build that ships none, every face obscured).
    let other = json(&out.join(".fat-batch/done/other.mp4.json"));
    match other["report"]["targets"]["0"]["name"].as_str() {
        Some(name) => {
            assert!(name.starts_with("builtin:"), "{other}");
            assert_eq!(count(&other["report"], "replaced"), 90, "{other}");
        }
        None => assert_eq!(count(&other["report"], "obscured"), 90, "{other}"),
    }
}

#[test]
fn mistakes_are_refused_before_any_work() {
    let (dir, input, target) = setup();
    let d = dir.path();
    let out = d.join("out");
    let map = d.join("map.csv");
    std::fs::write(&map, "input,target\nP01,target.fatt\nP02,nobody.fatt\n").unwrap();
    let e = run_err(
        batch(&[&input], &out, &target)
            .arg("--target-map")
            .arg(&map),
    );
    assert!(e.contains("line 3") && e.contains("nobody.fatt"), "{e}");
    std::fs::write(&map, "input,target\nP01\n").unwrap();
    let e = run_err(
        batch(&[&input], &out, &target)
            .arg("--target-map")
            .arg(&map),
    );
    assert!(e.contains("line 2"), "{e}");
    let e = run_err(batch(&[&input], &out, &d.join("missing.fatt")));
    assert!(
        e.contains("missing.fatt") && e.contains("nothing was started"),
        "{e}"
    );
    std::fs::remove_file(input.join("x/b.csv")).unwrap();
    let e = run_err(batch(&[&input], &out, &target));
    assert!(e.contains("landmark file") && e.contains("b.csv"), "{e}");
    std::fs::create_dir_all(d.join("empty")).unwrap();
    let e = run_err(batch(&[&d.join("empty")], &out, &target));
    assert!(e.contains("no videos found"), "{e}");
    let e = run_err(
        batch(&[&input], &out, &target)
            .arg("--landmarks")
            .arg(samples().join("clip.csv")),
    );
    assert!(e.contains("--landmarks-suffix"), "{e}");
    let file = d.join("file.mp4");
    std::fs::write(&file, b"x").unwrap();
    let mut c = fat();
    c.arg("deidentify")
        .arg(input.join("a.mp4"))
        .arg(input.join("x/b.mp4"))
        .arg("-o")
        .arg(&file);
    let e = run_err(c);
    assert!(e.contains("not a folder"), "{e}");
    let mut c = fat();
    c.arg("deidentify")
        .arg(input.join("a.mp4"))
        .arg("-o")
        .arg(d.join("o.mp4"));
    let e = run_err(c.args(["--jobs", "2"]));
    assert!(e.contains("--jobs is for batch mode"), "{e}");
    assert!(!out.join("a.mp4").exists() && !d.join("o.mp4").exists());
}

#[test]
fn batch_run_does_one_item_once_whoever_asks() {
    let (dir, input, target) = setup();
    let out = dir.path().join("out");
    let o = run_ok(fat_batch("plan", &input, &target, &out));
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "3");
    let s = status(&out);
    assert_eq!((count(&s, "total"), count(&s, "pending")), (3, 3), "{s}");

    let run = |index: &str| {
        let mut c = fat();
        c.args(["batch", "run"]).arg(&out).args(["--index", index]);
        c
    };
    run_ok(run("1"));
    let b = out.join("x/b.mp4");
    let made = mtime(&b);
    let again = run_ok(run("1"));
    assert!(String::from_utf8_lossy(&again.stderr).contains("already done"));
    assert_eq!(mtime(&b), made);

    // Two runs of one index at once: one de-identifies it, the other finds it taken or done.
    let spawn = |c: &mut Command| c.stderr(std::process::Stdio::piped()).spawn().unwrap();
    let (p, q) = (spawn(&mut run("2")), spawn(&mut run("2")));
    let logs: Vec<String> = [p, q]
        .into_iter()
        .map(|c| {
            let o = c.wait_with_output().unwrap();
            assert!(o.status.success(), "{o:?}");
            String::from_utf8_lossy(&o.stderr).into_owned()
        })
        .collect();
    let did = logs.iter().filter(|l| l.contains("done in")).count();
    assert_eq!(did, 1, "{logs:?}");
    assert_eq!(decode_all(&out.join("x/y/c.mkv")).frames.len(), 90);

    // The index from the engine's variable (a Kubernetes Indexed Job).
    let mut k8s = fat();
    k8s.args(["batch", "run"])
        .arg(&out)
        .env("JOB_COMPLETION_INDEX", "0");
    run_ok(k8s);
    let s = status(&out);
    assert_eq!(count(&s, "done"), 3, "{s}");
    let e = run_err(run("7"));
    assert!(e.contains("has 3 items"), "{e}");
}

fn wait_for(path: &Path, within: Duration) {
    let start = Instant::now();
    while !path.exists() {
        assert!(
            start.elapsed() < within,
            "{} never appeared",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn interrupt(child: &std::process::Child) {
    // SAFETY: sending SIGINT to our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
}

fn finish(child: std::process::Child) -> Output {
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{o:?}");
    o
}

#[test]
fn ctrl_c_finishes_the_videos_in_flight_and_twice_abandons_them() {
    let (dir, input, target) = setup();
    let out = dir.path().join("out");
    let lock = out.join(".fat-batch/locks/a.mp4.lock");
    let child = batch(&[&input], &out, &target).spawn().unwrap();
    wait_for(&lock, Duration::from_secs(30));
    interrupt(&child);
    finish(child);
    assert_eq!(decode_all(&out.join("a.mp4")).frames.len(), 90);
    assert!(out.join(".fat-batch/done/a.mp4.json").exists());
    assert!(!out.join("x/b.mp4").exists() && partials(&out).is_empty());

    // Twice: the video in flight is abandoned, nothing of it left. The second signal is sent once
    // fat has said it saw the first (two signals close together may be delivered as one); if the
    // video was finished before the second arrived (a fast machine), that run says nothing of the
    // second press: run again, saying why.
    let mut attempt = 0;
    let (out, lock) = loop {
        attempt += 1;
        let out = dir.path().join(format!("out2-{attempt}"));
        let lock = out.join(".fat-batch/locks/a.mp4.lock");
        let mut child = batch(&[&input], &out, &target)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut stderr = std::io::BufReader::new(child.stderr.take().unwrap());
        wait_for(&lock, Duration::from_secs(30));
        interrupt(&child);
        let mut said = String::new();
        let mut line = String::new();
        while std::io::BufRead::read_line(&mut stderr, &mut line).unwrap() > 0 {
            said.push_str(&line);
            if line.contains("fat: interrupted:") {
                break;
            }
            line.clear();
        }
        assert!(said.contains("fat: interrupted:"), "{said}");
        interrupt(&child);
        std::io::Read::read_to_string(&mut stderr, &mut said).unwrap();
        finish(child);
        if said.contains("interrupted again") || attempt == 3 {
            assert!(said.contains("interrupted again"), "{said}");
            break (out, lock);
        }
        eprintln!("attempt {attempt}: the video was finished before the second Ctrl-C came: again");
    };
    assert!(!out.join("a.mp4").exists(), "abandoned output left");
    assert!(partials(&out).is_empty(), "{:?}", partials(&out));
    assert!(!out.join(".fat-batch/done/a.mp4.json").exists() && !lock.exists());
}

/// Whether a Slurm cluster answers and has a node that takes jobs.
fn slurm_up(test: &str) -> bool {
    let sinfo = Command::new("sinfo").args(["-h", "-o", "%T"]).output();
    let state = match sinfo {
        Err(_) => {
            skip(&format!(
                "{test}: skipped: Slurm is not installed (no sinfo; scripts/slurm-local.sh start)"
            ));
            return false;
        }
        Ok(o) => String::from_utf8_lossy(&o.stdout).into_owned(),
    };
    let up = state
        .lines()
        .any(|s| ["idle", "mixed", "allocated"].contains(&s.trim()));
    if !up {
        skip(&format!(
            "{test}: skipped: the Slurm cluster is not up (sinfo: {:?}; scripts/slurm-local.sh start)",
            state.trim()
        ));
    }
    up
}

#[test]
fn a_slurm_job_array_deidentifies_the_batch() {
    if !slurm_up("a_slurm_job_array_deidentifies_the_batch") {
        return;
    }
    let (dir, input, target) = setup();
    let out = dir.path().join("out");
    let submit = || {
        let mut c = fat_batch("submit", &input, &target, &out);
        c.args(["--array-limit", "2", "--wait"]);
        c
    };
    let o = run_ok(submit());
    let id = String::from_utf8_lossy(&o.stdout).trim().to_string();
    assert!(
        !id.is_empty() && id.chars().all(|c| c.is_ascii_digit()),
        "{o:?}"
    );
    for rel in RELS {
        assert_eq!(decode_all(&out.join(rel)).frames.len(), 90, "{rel}");
    }
    let s = status(&out);
    assert_eq!((count(&s, "done"), count(&s, "failed")), (3, 0), "{s}");
    for task in 0..3 {
        let log = out.join(format!(".fat-batch/logs/{id}_{task}.log"));
        let text = std::fs::read_to_string(&log).unwrap();
        assert!(text.contains("done in"), "{}: {text}", log.display());
    }
    let again = run_ok(submit());
    assert!(String::from_utf8_lossy(&again.stderr).contains("nothing to submit"));
}
