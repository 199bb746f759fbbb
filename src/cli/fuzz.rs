//! The CLI's numbers, fuzzed: each subcommand's valid command line with one numeric value mutated
//! (the limits of the integer types and one past them, NaN, inf, negatives, empties, non-UTF-8, byte
//! mutations) must be parsed or refused by clap, and a value that clap accepts must be refused by the
//! subcommand's own checks ([`super::Command::validate`]) unless it lies in the flag's documented
//! range. Nothing panics; nothing is run. Cases per command line: `FAT_FUZZ_CASES` (default
//! [`CASES`]).

#[path = "../../tests/common/mutate.rs"]
mod mutate;

use std::ffi::OsString;
use std::os::unix::ffi::OsStringExt;
use std::panic::{catch_unwind, AssertUnwindSafe};

use clap::error::ErrorKind;
use clap::Parser;
use rand::Rng;

use super::Cli;
use mutate::{cases, shown, Mutator, NUMBERS};

const CASES: usize = 3000;

/// Whether `v` lies in the documented range of `flag`; `None` for flags without one.
fn in_range(flag: &str, v: f64) -> Option<bool> {
    let within = |lo: f64, hi: f64| (lo..=hi).contains(&v);
    Some(match flag {
        "--crf" => within(0.0, 51.0),
        "--hold-frames" => within(0.0, 10.0),
        "--min-face" => within(12.0, 4096.0),
        "--detect-every" => within(1.0, 300.0),
        "--verify-min-face" => within(16.0, 4096.0),
        "--verify-small-every" => within(0.0, 300.0),
        "--feather" => within(0.0, 0.5),
        "--forehead" => within(0.0, 2.0),
        "--min-confidence" => within(0.0, 1.0),
        "--channel-capacity" => within(1.0, 256.0),
        "--threads" => within(0.0, 1024.0),
        "--max-frames" | "--neutral-frame" | "--cores" => v >= 1.0,
        "--ring" => within(1.0, 64.0),
        "--in-flight" => within(1.0, 16.0),
        "--duration" => v > 0.0 && v <= 1e9,
        "--landmark-wait-ms" => within(0.0, 60_000.0),
        "--detect-size" => within(80.0, 8192.0),
        "--template-size" => within(32.0, 256.0),
        "--folds" => within(2.0, 20.0),
        "--iterations" => within(1.0, 200.0),
        "--rank" => within(1.0, 50.0),
        "--repeats" => within(1.0, 1000.0),
        "--subjects" => within(2.0, 10_000.0),
        "--width" | "--height" => within(64.0, 8192.0) && v % 2.0 == 0.0,
        "--frames" => within(1.0, 90_000.0),
        "--faces" => within(1.0, 16.0),
        "--ridge" | "--personal-ridge" => v > 0.0 && v.is_finite(),
        "--shape-bandwidth" | "--appearance-bandwidth" => v > 0.0,
        _ => return None,
    })
}

/// Valid command lines, every numeric flag of each subcommand given.
#[rustfmt::skip]
const BASES: &[&[&str]] = &[
    &[
        "deidentify", "in.mp4", "-o", "out.mp4", "--landmarks", "l.csv", "--target", "t.fatt",
        "--crf", "20", "--threads", "2", "--hold-frames", "3", "--min-face", "48",
        "--detect-every", "5", "--verify-every", "1", "--verify-min-face", "320",
        "--verify-small-every", "5", "--feather", "0.06", "--min-confidence", "0.5",
        "--channel-capacity", "4", "--neutral-frame", "1", "--max-frames", "100", "--forehead", "0.9",
    ],
    &[
        "live", "-i", "lavfi:testsrc2", "--no-window", "--ring", "4", "--in-flight", "2",
        "--duration", "5", "--landmark-wait-ms", "20", "--crf", "23", "--max-frames", "10",
        "--hold-frames", "3", "--min-face", "48", "--detect-every", "5", "--verify-every", "3",
        "--verify-min-face", "320", "--feather", "0.06", "--min-confidence", "0.5",
        "--forehead", "0.9",
    ],
    &[
        "landmarks", "in.mp4", "-o", "o.csv", "--redetect-every", "10", "--detect-size", "640",
        "--min-confidence", "0.5", "--max-frames", "5", "--face", "1",
    ],
    &[
        "transfer", "src.mp4", "-l", "l.csv", "-t", "t.fatt", "-o", "o.mp4", "--neutral-frame",
        "2", "--min-confidence", "0.5", "--crf", "20",
    ],
    &[
        "synth", "--sample", "dir", "--frames", "90", "--width", "480", "--height", "360",
        "--seed", "1", "--faces", "2",
    ],
    &["synth", "--subjects", "4", "-o", "d", "--seed", "3"],
    &[
        "bench", "--faces", "1", "--frames", "150", "--resolution", "1280x720", "--threads",
        "0", "--cores", "1", "--channel-capacity", "4", "--crf", "20", "--min-face", "48",
        "--detect-every", "5", "--verify-min-face", "320",
    ],
    &[
        "train", "ds", "-o", "m.fatm", "--rank", "3", "--template-size", "112", "--folds", "2",
        "--iterations", "15", "--seed", "1", "--ridge", "1", "--personal-ridge", "100",
        "--shape-bandwidth", "2", "--appearance-bandwidth", "inf",
    ],
    &[
        "eval", "ds", "--repeats", "20", "--rank", "5", "--template-size", "64", "--folds", "3",
        "--iterations", "10", "--ridge", "0.1",
    ],
];

/// Flags whose values are numbers (or, `--resolution` and `--face`, hold one).
fn is_numeric(flag: &str) -> bool {
    in_range(flag, 0.0).is_some()
        || matches!(
            flag,
            "--seed" | "--verify-every" | "--redetect-every" | "--face" | "--resolution"
        )
}

enum Outcome {
    /// Refused by clap: its error kind and message.
    Clap(ErrorKind, String),
    /// Parsed, then refused by the command's own checks.
    Invalid(String),
    Accepted,
}

/// One mutated command line: `(arguments, the flag mutated, its new value)`.
fn mutated(m: &mut Mutator, base: &[&str]) -> (Vec<OsString>, String, Vec<u8>) {
    let spots: Vec<usize> = (1..base.len())
        .filter(|&i| is_numeric(base[i - 1]))
        .collect();
    let i = spots[m.rng.gen_range(0..spots.len())];
    let flag = base[i - 1].to_string();
    let number = |m: &mut Mutator| {
        NUMBERS[m.rng.gen_range(0..NUMBERS.len())]
            .as_bytes()
            .to_vec()
    };
    let value: Vec<u8> = match m.rng.gen_range(0..10) {
        0..=4 => number(m),
        5..=7 => m.mutate(base[i].as_bytes(), &[]),
        _ => {
            let mut v = base[i].as_bytes().to_vec();
            v.extend(number(m));
            v
        }
    };
    let mut args: Vec<OsString> = std::iter::once("fat")
        .chain(base.iter().copied())
        .map(OsString::from)
        .collect();
    match m.rng.gen_range(0..10) {
        // `--flag=VALUE`: the only way a value may start with '-'.
        0..=2 => {
            let mut joined = format!("{flag}=").into_bytes();
            joined.extend_from_slice(&value);
            args[i] = OsString::from_vec(joined);
            args.remove(i + 1);
        }
        // The flag twice.
        3 => {
            args.push(OsString::from(&flag));
            args.push(OsString::from_vec(value.clone()));
        }
        // The flag without its value, at the end.
        4 => {
            args.drain(i..=i + 1);
            args.push(OsString::from(&flag));
        }
        _ => args[i + 1] = OsString::from_vec(value.clone()),
    }
    (args, flag, value)
}

/// The flag's name as messages may spell it: `min-face` in `--min-face`, `min_face` in a config
/// error.
fn names(message: &str, flag: &str) -> bool {
    let bare = flag.trim_start_matches('-');
    message.contains(bare) || message.contains(&bare.replace('-', "_"))
}

#[test]
fn every_base_command_line_is_valid() {
    for base in BASES {
        let cli = Cli::try_parse_from(std::iter::once(&"fat").chain(base.iter()))
            .unwrap_or_else(|e| panic!("{base:?}: {e}"));
        cli.command
            .validate()
            .unwrap_or_else(|e| panic!("{base:?}: {e}"));
    }
}

#[test]
fn fuzz_cli_numbers() {
    let n = cases(CASES);
    let mut m = Mutator::new(mutate::base_seed() ^ 0xc11);
    for base in BASES {
        let (mut clap_refused, mut invalid, mut accepted) = (0, 0, 0);
        for _ in 0..n {
            let (args, flag, value) = mutated(&mut m, base);
            let outcome = catch_unwind(AssertUnwindSafe(|| match Cli::try_parse_from(&args) {
                Err(e) => Outcome::Clap(e.kind(), e.to_string()),
                Ok(cli) => match cli.command.validate() {
                    Err(e) => Outcome::Invalid(format!("{e:#}")),
                    Ok(()) => Outcome::Accepted,
                },
            }));
            let Ok(outcome) = outcome else {
                panic!("fuzz cli: panicked on {args:?}");
            };
            match outcome {
                Outcome::Clap(kind, msg) => {
                    clap_refused += 1;
                    assert!(!msg.trim().is_empty(), "{args:?}: an empty clap error");
                    if matches!(kind, ErrorKind::ValueValidation | ErrorKind::InvalidValue) {
                        assert!(names(&msg, &flag), "{args:?}: {msg}");
                    }
                }
                Outcome::Invalid(msg) => {
                    invalid += 1;
                    assert!(
                        names(&msg, &flag) && msg.chars().count() < 300,
                        "{args:?}: the error does not name {flag} (or is too long): {msg}"
                    );
                }
                Outcome::Accepted => {
                    accepted += 1;
                    let text = String::from_utf8_lossy(&value);
                    let v: Option<f64> = text.trim().parse().ok();
                    if v.and_then(|v| in_range(&flag, v)) == Some(false) {
                        panic!(
                            "{args:?}: {flag} {} is accepted outside its range",
                            shown(&value)
                        );
                    }
                }
            }
        }
        eprintln!(
            "fuzz cli {}: {n} cases ({accepted} accepted, {clap_refused} refused by clap, \
             {invalid} by the command's checks)",
            base[..2].join(" ")
        );
    }
}

/// Values that the checks let through before, each of which failed later: a panic converting or
/// adding the duration, an allocation of the clip's frames or pixels, a thread count wrapped to a
/// C int, a rendezvous channel.
#[test]
fn values_that_used_to_fail_later_are_refused_up_front() {
    let refused = |args: &[&str], want: &str| {
        let cli = Cli::try_parse_from(std::iter::once(&"fat").chain(args.iter()));
        let msg = match cli {
            Err(e) => e.to_string(),
            Ok(cli) => format!("{:#}", cli.command.validate().unwrap_err()),
        };
        assert!(msg.contains(want), "{args:?}: {msg}");
    };
    let live = ["live", "-i", "x.mp4", "--no-window"];
    let with = |base: &[&'static str], more: &[&'static str]| -> Vec<&'static str> {
        base.iter().chain(more).copied().collect()
    };
    refused(
        &with(&live, &["--duration", "1e300"]),
        "invalid --duration 1e300",
    );
    refused(
        &with(&live, &["--landmark-wait-ms", "18446744073709551615"]),
        "invalid --landmark-wait-ms",
    );
    let synth = ["synth", "--sample", "d"];
    refused(
        &with(&synth, &["--width", "1000000", "--height", "1000000"]),
        "invalid --width/--height 1000000x1000000",
    );
    refused(
        &with(&synth, &["--frames", "18446744073709551615"]),
        "invalid --frames",
    );
    refused(&with(&synth, &["--frames", "0"]), "invalid --frames 0");
    refused(
        &["bench", "--frames", "18446744073709551615"],
        "invalid --frames",
    );
    refused(
        &["bench", "--channel-capacity", "0"],
        "invalid --channel-capacity 0",
    );
    refused(
        &["bench", "--resolution", "99999x720"],
        "invalid --resolution 99999x720",
    );
    refused(
        &[
            "deidentify",
            "a.mp4",
            "-o",
            "b.mp4",
            "--threads",
            "4294967296",
        ],
        "invalid --threads",
    );
    refused(
        &[
            "transfer", "a.mp4", "-l", "l.csv", "-t", "t.fatt", "-o", "o.mp4", "--crf", "99",
        ],
        "--crf",
    );
    refused(
        &[
            "transfer",
            "a.mp4",
            "-l",
            "l.csv",
            "-t",
            "t.fatt",
            "-o",
            "o.mp4",
            "--min-confidence",
            "nan",
        ],
        "invalid --min-confidence NaN",
    );
}
