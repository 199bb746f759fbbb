//! A seeded mutation fuzzer for fat's parsers, without fuzzing infrastructure: valid inputs are
//! mutated (bytes, lines, numbers, binary values) and each parser must return a value or an error
//! with a message, never panic.
//!
//! `tests/fuzz.rs` uses it for the library's parsers; the binary's unit tests (the CLI's numbers)
//! include this file by path, since a binary crate cannot see `tests/common`. The number of cases per
//! parser is `FAT_FUZZ_CASES` (default: what the caller passes; `scripts/fuzz.sh` sets more), and
//! `FAT_FUZZ_SEED` changes the seed of every run.

#![allow(dead_code)]

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Cases per parser: `FAT_FUZZ_CASES` if set, else `default`.
pub fn cases(default: usize) -> usize {
    std::env::var("FAT_FUZZ_CASES")
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(default)
}

/// The base seed: `FAT_FUZZ_SEED` if set, else 1.
pub fn base_seed() -> u64 {
    std::env::var("FAT_FUZZ_SEED")
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(1)
}

/// Numbers that break parsers: limits of the integer types and one past them, float edge cases,
/// signs, empties and almost-numbers.
pub const NUMBERS: &[&str] = &[
    "0",
    "-0",
    "1",
    "-1",
    "2",
    "-2",
    "7",
    "255",
    "256",
    "65535",
    "65536",
    "2147483647",
    "-2147483648",
    "4294967295",
    "4294967296",
    "9007199254740993",
    "9223372036854775807",
    "-9223372036854775808",
    "18446744073709551615",
    "18446744073709551616",
    "340282366920938463463374607431768211456",
    "1e308",
    "1e309",
    "-1e309",
    "1e-320",
    "1e999999",
    "nan",
    "NaN",
    "-nan",
    "-nan(ind)",
    "inf",
    "-inf",
    "infinity",
    "0.5",
    "-0.5",
    "1.5",
    "1e3",
    "0x10",
    "",
    " ",
    "+",
    "-",
    ".",
    "1.2.3",
    "1,5",
    "\u{661}",
];

/// Bytes that mean something to one of the formats, and some that are never UTF-8 on their own.
const BYTES: &[u8] = b"\0\n\r\t ,;:{}[]\"'\\-+.e0123456789nax_y\x7f\x80\xbf\xc3\xe2\xef\xfe\xff";

/// 4-byte values for binary payloads: f32 NaN, ±inf, the largest u32, zero, one.
const WORDS: [[u8; 4]; 6] = [
    [0x00, 0x00, 0xc0, 0x7f],
    [0x00, 0x00, 0x80, 0x7f],
    [0x00, 0x00, 0x80, 0xff],
    [0xff, 0xff, 0xff, 0xff],
    [0, 0, 0, 0],
    [1, 0, 0, 0],
];

/// The longest range a mutation copies, so that inputs stay small.
const MAX_RANGE: usize = 256;

pub struct Mutator {
    pub rng: ChaCha8Rng,
}

impl Mutator {
    pub fn new(seed: u64) -> Mutator {
        Mutator {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// A mutated copy of `input` (1 to 4 mutations, sometimes 8); `others` are spliced from.
    pub fn mutate(&mut self, input: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
        let mut out = input.to_vec();
        let n = if self.rng.gen_bool(0.1) {
            8
        } else {
            self.rng.gen_range(1..=4)
        };
        for _ in 0..n {
            self.once(&mut out, others);
        }
        out
    }

    /// A random range of `len` (at most [`MAX_RANGE`] long); `(0, 0)` for an empty input.
    fn range(&mut self, len: usize) -> (usize, usize) {
        if len == 0 {
            return (0, 0);
        }
        let a = self.rng.gen_range(0..len);
        let b = (a + self.rng.gen_range(1..=MAX_RANGE)).min(len);
        (a, b)
    }

    fn once(&mut self, s: &mut Vec<u8>, others: &[Vec<u8>]) {
        let len = s.len();
        let at = if len == 0 {
            0
        } else {
            self.rng.gen_range(0..=len)
        };
        match self.rng.gen_range(0..15) {
            0 if len > 0 => {
                let i = self.rng.gen_range(0..len);
                s[i] ^= 1 << self.rng.gen_range(0..8);
            }
            1 if len > 0 => {
                let i = self.rng.gen_range(0..len);
                s[i] = if self.rng.gen_bool(0.7) {
                    BYTES[self.rng.gen_range(0..BYTES.len())]
                } else {
                    self.rng.gen()
                };
            }
            2 => {
                let (a, b) = self.range(len);
                s.drain(a..b);
            }
            3 => {
                let (a, b) = self.range(len);
                let piece = s[a..b].to_vec();
                s.splice(at..at, piece);
            }
            4 if !others.is_empty() => {
                let o = &others[self.rng.gen_range(0..others.len())];
                let (a, b) = self.range(o.len());
                s.splice(at..at, o[a..b].iter().copied());
            }
            5 => s.truncate(at),
            6 | 7 => self.replace_number(s),
            8 => {
                let t = NUMBERS[self.rng.gen_range(0..NUMBERS.len())];
                s.splice(at..at, t.bytes());
            }
            9 | 10 => self.line_op(s, others),
            11 => {
                // Never UTF-8: a lone continuation byte, a cut multi-byte sequence, an overlong one.
                let bad: &[&[u8]] = &[
                    b"\x80",
                    b"\xe2\x82",
                    b"\xc0\xaf",
                    b"\xff\xfe",
                    b"\xed\xa0\x80",
                ];
                s.splice(
                    at..at,
                    bad[self.rng.gen_range(0..bad.len())].iter().copied(),
                );
            }
            12 if len >= 4 => {
                let i = self.rng.gen_range(0..=len - 4);
                let i = if self.rng.gen_bool(0.5) { i & !3 } else { i };
                s[i..i + 4].copy_from_slice(&WORDS[self.rng.gen_range(0..WORDS.len())]);
            }
            13 if self.rng.gen_bool(0.05) => s.clear(),
            _ => {
                let t = NUMBERS[self.rng.gen_range(0..NUMBERS.len())];
                s.splice(at..at, t.bytes());
            }
        }
    }

    /// Replaces one number of the text (a run of digits, with its sign, point and exponent) by one
    /// of [`NUMBERS`].
    fn replace_number(&mut self, s: &mut Vec<u8>) {
        let numeric = |b: u8| b.is_ascii_digit() || matches!(b, b'.' | b'-' | b'+' | b'e' | b'E');
        let mut runs = Vec::new();
        let mut i = 0;
        while i < s.len() {
            if numeric(s[i]) {
                let start = i;
                while i < s.len() && numeric(s[i]) {
                    i += 1;
                }
                if s[start..i].iter().any(u8::is_ascii_digit) {
                    runs.push((start, i));
                }
            } else {
                i += 1;
            }
        }
        if runs.is_empty() {
            return;
        }
        let (a, b) = runs[self.rng.gen_range(0..runs.len())];
        let t = NUMBERS[self.rng.gen_range(0..NUMBERS.len())];
        s.splice(a..b, t.bytes());
    }

    /// Deletes, duplicates, swaps, empties or imports a line.
    fn line_op(&mut self, s: &mut Vec<u8>, others: &[Vec<u8>]) {
        let mut lines: Vec<Vec<u8>> = s.split(|&b| b == b'\n').map(<[u8]>::to_vec).collect();
        let n = lines.len();
        let i = self.rng.gen_range(0..n);
        match self.rng.gen_range(0..5) {
            0 => {
                lines.remove(i);
            }
            1 => {
                let l = lines[i].clone();
                lines.insert(i, l);
            }
            2 => {
                let j = self.rng.gen_range(0..n);
                lines.swap(i, j);
            }
            3 => lines[i].clear(),
            _ => {
                if let Some(o) = others.get(self.rng.gen_range(0..others.len().max(1))) {
                    let theirs: Vec<&[u8]> = o.split(|&b| b == b'\n').collect();
                    let l = theirs[self.rng.gen_range(0..theirs.len())].to_vec();
                    lines.insert(i, l);
                }
            }
        }
        *s = lines.join(&b'\n');
    }
}

/// What a fuzz run did.
#[derive(Debug, Clone, Copy)]
pub struct Report {
    pub cases: usize,
    pub accepted: usize,
    pub refused: usize,
}

/// A printable, shortened form of an input, for the failure message.
pub fn shown(input: &[u8]) -> String {
    let head = &input[..input.len().min(600)];
    let more = if input.len() > head.len() { "…" } else { "" };
    format!(
        "{} bytes: {:?}{more}",
        input.len(),
        String::from_utf8_lossy(head)
    )
}

/// Fuzzes `parse` with `cases` inputs: the seeds as they are first (each must be accepted, so that
/// the fuzzing starts from inputs the parser takes), then mutations of them made by `mutate`. A
/// panic fails with the input that caused it; an error must have a message of some substance that,
/// when `file` is given, names the file. Prints the counts.
pub fn run<T, E: std::fmt::Display>(
    name: &str,
    seeds: &[Vec<u8>],
    cases: usize,
    file: Option<&str>,
    mut mutate: impl FnMut(&mut Mutator, &[u8], &[Vec<u8>]) -> Vec<u8>,
    mut parse: impl FnMut(&[u8]) -> Result<T, E>,
) -> Report {
    assert!(!seeds.is_empty(), "fuzz {name}: no seeds");
    let seed = base_seed()
        ^ name
            .bytes()
            .fold(0u64, |h, b| h.wrapping_mul(31) ^ b as u64);
    let mut m = Mutator::new(seed);
    let t0 = Instant::now();
    let mut report = Report {
        cases,
        accepted: 0,
        refused: 0,
    };
    for case in 0..cases {
        let input = if case < seeds.len() {
            seeds[case].clone()
        } else {
            let k = m.rng.gen_range(0..seeds.len());
            mutate(&mut m, &seeds[k], seeds)
        };
        let result = catch_unwind(AssertUnwindSafe(|| parse(&input)));
        match result {
            Err(_) => panic!(
                "fuzz {name}: case {case} (FAT_FUZZ_SEED={}) panicked on {}",
                base_seed(),
                shown(&input)
            ),
            Ok(Ok(_)) => report.accepted += 1,
            Ok(Err(e)) => {
                assert!(
                    case >= seeds.len(),
                    "fuzz {name}: seed {case} is refused: {e}"
                );
                report.refused += 1;
                let msg = e.to_string();
                let rest = match file {
                    Some(f) => {
                        assert!(
                            msg.contains(f),
                            "fuzz {name}: the error does not name {f}: {msg:?} on {}",
                            shown(&input)
                        );
                        msg.replacen(f, "", 1)
                    }
                    None => msg.clone(),
                };
                assert!(
                    rest.trim().len() >= 10 && msg.chars().count() < 500,
                    "fuzz {name}: an error without substance (or without bounds): {msg:?} on {}",
                    shown(&input)
                );
            }
        }
    }
    eprintln!(
        "fuzz {name}: {cases} cases ({} accepted, {} refused) in {:.2} s",
        report.accepted,
        report.refused,
        t0.elapsed().as_secs_f64()
    );
    report
}

/// The default mutation: [`Mutator::mutate`].
pub fn bytes(m: &mut Mutator, input: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    m.mutate(input, others)
}
