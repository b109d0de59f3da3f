//! Fuzz harness of hmmarl's loaders and parsers (issue "Hardening").
//!
//! Every target takes arbitrary bytes, hands them to one loader (anatomy JSON, Slicer markups,
//! fusion input, device and robot TOML, policy weights, action scripts, G-code replies and host
//! lines, tracker-ipc payloads, calibration files, tracker replay CSV, MCAP recordings) and
//! checks more than "no panic, no hang": an accepted input yields a value that passes the
//! loader's own validation, and where a writer exists, parse -> write -> parse gives the same
//! value ([`targets`]).
//!
//! Inputs come from a mutation engine on seed corpora (valid files, built in [`targets`]):
//! bit and byte flips, insertions, deletions, duplications, splices between seeds, numbers
//! replaced by extreme ones (1e308, NaN, -0, 2^64, ...), dictionary tokens, truncation; some
//! inputs are plain random bytes. Accepted mutants join the corpus (capped), so later mutations
//! start from deeper valid inputs. No coverage guidance (cargo-fuzz needs a nightly toolchain
//! and `libfuzzer-sys`, which `make test` must not depend on); the same targets could be wired
//! to it. Deterministic: same target, seed and count, same inputs.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub mod targets;

/// What a target made of one input.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// The loader accepted it and every invariant held.
    Accepted,
    /// The loader refused it with an error (the expected answer to bad input).
    Rejected,
}

/// One fuzz target.
pub struct Target {
    /// Name, as in docs/fuzzing.md.
    pub name: &'static str,
    /// Valid inputs to start from.
    pub seeds: fn() -> Vec<Vec<u8>>,
    /// Runs the loader on the input; `Err` names a broken invariant.
    pub run: fn(&[u8]) -> Result<Verdict, String>,
    /// Tokens worth inserting (field names, keywords of the format).
    pub dictionary: &'static [&'static str],
}

/// Something wrong found on one input.
#[derive(Debug, Clone)]
pub struct Finding {
    /// The input (saved by the caller for a reproduction).
    pub input: Vec<u8>,
    /// The panic message, the broken invariant or the time taken.
    pub message: String,
}

/// The outcome of a run.
#[derive(Debug, Clone)]
pub struct Report {
    /// Target name.
    pub target: &'static str,
    /// Inputs run.
    pub inputs: u64,
    /// Inputs accepted (with every invariant holding).
    pub accepted: u64,
    /// Inputs rejected with an error.
    pub rejected: u64,
    /// Inputs that panicked.
    pub panics: Vec<Finding>,
    /// Inputs that broke an invariant.
    pub broken: Vec<Finding>,
    /// Inputs slower than the hang limit.
    pub slow: Vec<Finding>,
    /// The slowest input's time.
    pub slowest: Duration,
    /// Wall time of the run.
    pub wall: Duration,
}

impl Report {
    /// No panic, no broken invariant, nothing over the hang limit.
    pub fn clean(&self) -> bool {
        self.panics.is_empty() && self.broken.is_empty() && self.slow.is_empty()
    }

    /// One line for the log and docs/fuzzing.md.
    pub fn summary(&self) -> String {
        format!(
            "{}: {} inputs ({} accepted, {} rejected), {} panics, {} broken invariants, {} over the hang limit; slowest {:.2} ms; {:.1} s",
            self.target,
            self.inputs,
            self.accepted,
            self.rejected,
            self.panics.len(),
            self.broken.len(),
            self.slow.len(),
            self.slowest.as_secs_f64() * 1e3,
            self.wall.as_secs_f64(),
        )
    }
}

/// Findings kept per kind (the first ones; the counts stay exact in `inputs`).
const KEEP: usize = 8;
/// Accepted mutants kept as extra seeds.
const CORPUS_CAP: usize = 256;
/// Largest input the mutator builds.
const MAX_LEN: usize = 1 << 17;

/// Numbers that break naive parsers and arithmetic.
const EXTREMES: [&str; 16] = [
    "1e308",
    "-1e308",
    "1e309",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "0",
    "-0",
    "1e-320",
    "-1",
    "18446744073709551616",
    "4294967296",
    "9007199254740993",
    "0.0",
    "\"\"",
];

/// The input being run and since when (shared with the watchdog).
type Running = Arc<Mutex<Option<(Instant, Vec<u8>)>>>;

/// Where a watchdog writes an input that ran past ten times the hang limit before it ends the
/// process (a hang cannot be interrupted in-process, and a hung fuzz run must not hang CI).
pub fn hang_file(target: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../target/fuzz-findings")
        .join(target)
        .join("hang.bin")
}

/// Runs `inputs` mutated inputs through `target`; inputs slower than `hang` are findings; an
/// input still running after ten times `hang` is written to [`hang_file`] and the process exits
/// with status 3.
pub fn fuzz(target: &Target, inputs: u64, seed: u64, hang: Duration) -> Report {
    let current: Running = Arc::new(Mutex::new(None));
    let done = Arc::new(AtomicBool::new(false));
    let watchdog = {
        let (current, done, name) = (current.clone(), done.clone(), target.name);
        std::thread::spawn(move || {
            while !done.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(100));
                let guard = current.lock().unwrap_or_else(|e| e.into_inner());
                if let Some((t0, input)) = guard.as_ref()
                    && t0.elapsed() > hang * 10
                {
                    let path = hang_file(name);
                    let _ = std::fs::create_dir_all(path.parent().expect("a folder"));
                    let _ = std::fs::write(&path, input);
                    eprintln!(
                        "{name}: an input has run for {:.1} s (a hang); written to {}",
                        t0.elapsed().as_secs_f64(),
                        path.display()
                    );
                    std::process::exit(3);
                }
            }
        })
    };
    let seeds = (target.seeds)();
    assert!(!seeds.is_empty(), "{}: no seeds", target.name);
    for s in &seeds {
        // A seed the loader refuses is a broken harness, not a finding.
        match (target.run)(s) {
            Ok(Verdict::Accepted) => {}
            other => panic!("{}: a seed is not accepted: {other:?}", target.name),
        }
    }
    let mut corpus = seeds.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut report = Report {
        target: target.name,
        inputs: 0,
        accepted: 0,
        rejected: 0,
        panics: Vec::new(),
        broken: Vec::new(),
        slow: Vec::new(),
        slowest: Duration::ZERO,
        wall: Duration::ZERO,
    };
    let start = Instant::now();
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    for _ in 0..inputs {
        let input = mutate(&mut rng, &corpus, target.dictionary);
        let t0 = Instant::now();
        *current.lock().unwrap_or_else(|e| e.into_inner()) = Some((t0, input.clone()));
        let result = catch_unwind(AssertUnwindSafe(|| (target.run)(&input)));
        let took = t0.elapsed();
        *current.lock().unwrap_or_else(|e| e.into_inner()) = None;
        report.inputs += 1;
        report.slowest = report.slowest.max(took);
        if took > hang && report.slow.len() < KEEP {
            report.slow.push(Finding {
                input: input.clone(),
                message: format!("took {:.1} ms", took.as_secs_f64() * 1e3),
            });
        }
        match result {
            Ok(Ok(Verdict::Accepted)) => {
                report.accepted += 1;
                if corpus.len() < CORPUS_CAP {
                    corpus.push(input);
                } else {
                    let i = rng.random_range(seeds.len()..CORPUS_CAP);
                    corpus[i] = input;
                }
            }
            Ok(Ok(Verdict::Rejected)) => report.rejected += 1,
            Ok(Err(message)) => {
                if report.broken.len() < KEEP {
                    report.broken.push(Finding { input, message });
                }
            }
            Err(payload) => {
                let message = payload
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| payload.downcast_ref::<&str>().map(|s| (*s).to_owned()))
                    .unwrap_or_else(|| "non-string panic".into());
                if report.panics.len() < KEEP {
                    report.panics.push(Finding { input, message });
                }
            }
        }
    }
    std::panic::set_hook(hook);
    done.store(true, Ordering::Relaxed);
    let _ = watchdog.join();
    report.wall = start.elapsed();
    report
}

/// One mutated input: a corpus entry with 1 to 8 mutations, or (1 in 32) random bytes.
fn mutate(rng: &mut ChaCha8Rng, corpus: &[Vec<u8>], dictionary: &[&str]) -> Vec<u8> {
    if rng.random_ratio(1, 32) {
        let n = rng.random_range(0..512);
        return (0..n).map(|_| rng.random()).collect();
    }
    let mut v = corpus[rng.random_range(0..corpus.len())].clone();
    for _ in 0..rng.random_range(1..=8) {
        let len = v.len();
        match rng.random_range(0..10) {
            // Flip a bit.
            0 if len > 0 => {
                let i = rng.random_range(0..len);
                v[i] ^= 1 << rng.random_range(0..8);
            }
            // Set a byte, often to a structural character.
            1 if len > 0 => {
                let i = rng.random_range(0..len);
                v[i] = if rng.random_bool(0.5) {
                    *b"{}[]\",:=\n\r#. -+eE0\\"
                        .get(rng.random_range(0..20))
                        .unwrap_or(&b'0')
                } else {
                    rng.random()
                };
            }
            // Insert random bytes.
            2 => {
                let i = rng.random_range(0..=len);
                let n = rng.random_range(1..16);
                let bytes: Vec<u8> = (0..n).map(|_| rng.random()).collect();
                v.splice(i..i, bytes);
            }
            // Delete a range.
            3 if len > 0 => {
                let i = rng.random_range(0..len);
                let n = rng.random_range(1..=(len - i).min(64));
                v.drain(i..i + n);
            }
            // Duplicate a range.
            4 if len > 0 => {
                let i = rng.random_range(0..len);
                let n = rng.random_range(1..=(len - i).min(256));
                let part = v[i..i + n].to_vec();
                let at = rng.random_range(0..=len);
                v.splice(at..at, part);
            }
            // Splice with another corpus entry.
            5 => {
                let other = &corpus[rng.random_range(0..corpus.len())];
                if !other.is_empty() && len > 0 {
                    let cut = rng.random_range(0..len);
                    let from = rng.random_range(0..other.len());
                    v.truncate(cut);
                    v.extend_from_slice(&other[from..]);
                }
            }
            // Replace a number with an extreme one.
            6 | 7 => replace_number(rng, &mut v),
            // Insert a dictionary token.
            8 if !dictionary.is_empty() => {
                let t = dictionary[rng.random_range(0..dictionary.len())].as_bytes();
                let i = rng.random_range(0..=len);
                v.splice(i..i, t.iter().copied());
            }
            // Truncate.
            9 if len > 0 => v.truncate(rng.random_range(0..len)),
            _ => {}
        }
        v.truncate(MAX_LEN);
    }
    v
}

/// Replaces one decimal number in `v` (a run of digits, signs, dots and exponents starting at
/// a digit) with one of [`EXTREMES`]; binary inputs get a random little-endian word instead.
fn replace_number(rng: &mut ChaCha8Rng, v: &mut Vec<u8>) {
    if v.is_empty() {
        return;
    }
    let start = rng.random_range(0..v.len());
    let Some(off) = v[start..].iter().position(|b| b.is_ascii_digit()) else {
        // No digit after `start`: overwrite up to 8 bytes with a float's bits.
        let x: f64 = [
            f64::NAN,
            f64::INFINITY,
            -0.0,
            1e308,
            f64::MIN_POSITIVE / 2.0,
        ][rng.random_range(0..5)];
        let at = rng.random_range(0..v.len());
        for (k, b) in x.to_le_bytes().iter().enumerate() {
            if let Some(slot) = v.get_mut(at + k) {
                *slot = *b;
            }
        }
        return;
    };
    let i = start + off;
    let mut j = i;
    while j < v.len() && (v[j].is_ascii_digit() || b".eE+-".contains(&v[j])) {
        j += 1;
    }
    let with = EXTREMES[rng.random_range(0..EXTREMES.len())].as_bytes();
    v.splice(i..j, with.iter().copied());
}

/// Fills `n` random bytes (for targets that want raw payloads).
pub fn random_bytes(rng: &mut impl Rng, n: usize) -> Vec<u8> {
    let mut v = vec![0u8; n];
    rng.fill_bytes(&mut v);
    v
}
