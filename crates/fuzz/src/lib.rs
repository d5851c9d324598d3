//! dt-fuzz: fuzzing that runs under `cargo test` on stable Rust.
//!
//! A target is a generator (seeded, structure-aware: it builds a valid input and then makes
//! its fields hostile, as well as flipping bytes) and a check that must neither panic nor
//! allocate more than the target's stated bound for the input's size. [`run`] first replays
//! every file of the target's checked-in corpus, then runs the cases; a case that panics or
//! allocates past the bound is written to the corpus folder as `found-<hash>` (commit it: it
//! replays on every later run) and fails the test naming it.
//!
//! The allocation bound needs the test binary to count allocations: install [`Counting`] as
//! its `#[global_allocator]`. Counts are per thread, so tests running side by side do not see
//! each other's.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::Instant;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

/// A global allocator that records, per thread and while a check runs, the largest single
/// allocation (what a hostile length field would inflate).
#[derive(Debug)]
pub struct Counting;

fn note(size: usize) {
    let _ = ARMED.try_with(|armed| {
        if armed.get() {
            let _ = LARGEST.try_with(|l| l.set(l.get().max(size)));
        }
    });
}

// SAFETY: every call is forwarded unchanged to the system allocator; the bookkeeping touches
// const-initialised thread-locals only (no allocation, no reentry).
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: the caller's contract, forwarded.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: the caller's contract, forwarded.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract, forwarded.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        // SAFETY: the caller's contract, forwarded.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// The largest single allocation `f` makes on this thread (0 unless [`Counting`] is the
/// global allocator).
pub fn largest_allocation<T>(f: impl FnOnce() -> T) -> (T, usize) {
    LARGEST.with(|l| l.set(0));
    ARMED.with(|a| a.set(true));
    let out = f();
    ARMED.with(|a| a.set(false));
    (out, LARGEST.with(Cell::get))
}

/// Deterministic numbers (xorshift64*): the same seed, the same cases.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator from `seed`.
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ 0x2545_f491_4f6c_dd1d | 1)
    }

    /// The next 64 random bits.
    pub fn u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    /// A number below `n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.u64() % n as u64) as usize
        }
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        (self.u64() >> 11) as f64 / (1u64 << 53) as f64 <= p
    }

    /// One of `items`.
    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }

    /// A hostile 32-bit value: a boundary, a power of two near one, or random.
    pub fn hostile_u32(&mut self) -> u32 {
        match self.below(12) {
            0 => 0,
            1 => 1,
            2 => u32::MAX,
            3 => u32::MAX - 1,
            4 => i32::MAX as u32,
            5 => 1 << self.below(32),
            6 => (1u32 << self.below(32)).wrapping_sub(1),
            7 => (1u32 << self.below(32)).wrapping_add(1),
            8 => u16::MAX as u32,
            9 => self.below(64) as u32,
            _ => self.u64() as u32,
        }
    }

    /// A hostile f32: NaN, an infinity, a huge or tiny value, zero, a negative.
    pub fn hostile_f32(&mut self) -> f32 {
        let random = f32::from_bits(self.u64() as u32);
        *self.pick(&[
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            3e38,
            -3e38,
            1e-40,
            0.0,
            -0.0,
            -1.0,
            1.0,
            65504.0,
            random,
        ])
    }
}

/// Byte-level mutations any target can add to its structured ones.
pub fn mutate_bytes(rng: &mut Rng, bytes: &mut Vec<u8>) {
    for _ in 0..1 + rng.below(4) {
        if bytes.is_empty() {
            bytes.push(rng.u64() as u8);
            continue;
        }
        let at = rng.below(bytes.len());
        match rng.below(7) {
            0 => bytes[at] ^= 1 << rng.below(8),
            1 => bytes[at] = rng.u64() as u8,
            2 => bytes[at] = *rng.pick(&[0, 0xff, 0x7f, 0x80, b'\n', b'~']),
            3 => bytes.insert(at, rng.u64() as u8),
            4 => {
                bytes.remove(at);
            }
            5 => bytes.truncate(at),
            _ => {
                let len = rng.below(16).min(bytes.len() - at);
                let chunk: Vec<u8> = bytes[at..at + len].to_vec();
                let to = rng.below(bytes.len());
                bytes.splice(to..to, chunk);
            }
        }
    }
}

/// How many cases a target runs, and from which seed.
#[derive(Debug, Clone, Copy)]
pub struct Budget {
    /// Generated cases (after the corpus).
    pub cases: u64,
    /// The first case's seed; case `i` uses `seed + i`.
    pub seed: u64,
}

impl Budget {
    /// What `cargo test` runs: enough to exercise every mutation within seconds.
    pub const CI: Budget = Budget {
        cases: 3_000,
        seed: 0,
    };
    /// The documented local run (`cargo test --release -p tinydt-tests --test
    /// hostile_inputs_never_crash -- --ignored`): a million cases a target.
    pub const LOCAL: Budget = Budget {
        cases: 1_000_000,
        seed: 1 << 40,
    };
}

/// A fuzz target: a name (its corpus folder), an allocation bound and its two halves.
#[derive(Debug, Clone, Copy)]
pub struct Target<G, C> {
    /// Its corpus folder's name.
    pub name: &'static str,
    /// The largest single allocation a check may make for an input of `n` bytes is
    /// `factor · n + slack` bytes.
    pub factor: usize,
    /// See `factor`.
    pub slack: usize,
    /// Builds case `seed`'s input.
    pub generate: G,
    /// Runs the code under test on an input; an `Err` is a wrong answer (reported like a
    /// panic). Refusing the input is a right answer.
    pub check: C,
}

/// A target of plain functions (what every tinydt target is).
pub type FnTarget = Target<fn(&mut Rng) -> Vec<u8>, fn(&[u8]) -> Result<(), String>>;

/// What a run did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Report {
    /// Corpus files replayed.
    pub corpus: usize,
    /// Generated cases.
    pub cases: u64,
    /// Largest allocation over the input's size seen (bytes per byte, 0 if none measured).
    pub worst_ratio: f64,
    /// Cases per second (generation included).
    pub rate: f64,
}

fn hash(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// What is wrong with `target`'s check of `input`, if anything (a panic, a wrong answer, an
/// allocation past the bound), and the largest allocation it made.
fn check_one<G, C>(target: &Target<G, C>, input: &[u8]) -> (Option<String>, usize)
where
    C: Fn(&[u8]) -> Result<(), String> + Sync,
{
    let (outcome, largest) =
        largest_allocation(|| catch_unwind(AssertUnwindSafe(|| (target.check)(input))));
    let fault = match outcome {
        Err(p) => Some(format!(
            "panicked: {}",
            p.downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| p.downcast_ref::<&str>().copied())
                .unwrap_or("(no message)")
        )),
        Ok(Err(wrong)) => Some(format!("wrong answer: {wrong}")),
        Ok(Ok(())) if largest > target.factor * input.len() + target.slack => Some(format!(
            "allocated {largest} bytes at once for a {}-byte input (bound {} · n + {})",
            input.len(),
            target.factor,
            target.slack
        )),
        Ok(Ok(())) => None,
    };
    (fault, largest)
}

/// Checks one input (its bytes, and where it came from for the message).
type CheckOne<'a> = &'a (dyn Fn(&[u8], &str) -> Result<(), String> + Sync);

/// `budget`'s generated cases, each checked by `one`, on `threads` threads; the first fault.
fn run_cases<G>(generate: &G, one: CheckOne<'_>, budget: Budget, threads: usize) -> Option<String>
where
    G: Fn(&mut Rng) -> Vec<u8> + Sync,
{
    let threads = threads.max(1) as u64;
    let failed = std::sync::atomic::AtomicBool::new(false);
    let faults: Vec<String> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let failed = &failed;
                s.spawn(move || {
                    let mut i = t;
                    while i < budget.cases && !failed.load(std::sync::atomic::Ordering::Relaxed) {
                        let seed = budget.seed + i;
                        let input = generate(&mut Rng::new(seed));
                        if let Err(fault) = one(&input, &format!("case {seed}")) {
                            failed.store(true, std::sync::atomic::Ordering::Relaxed);
                            return Some(fault);
                        }
                        i += threads;
                    }
                    None
                })
            })
            .collect();
        handles
            .into_iter()
            .filter_map(|h| {
                h.join()
                    .unwrap_or_else(|_| Some("a generator panicked".into()))
            })
            .collect()
    });
    faults.into_iter().next()
}

/// Runs `target`: its corpus in `corpus_root/NAME/` (every file, sorted), then `budget`'s
/// cases on `threads` threads. Panics (failing the test) on the first crash, wrong answer or
/// allocation past the bound, after saving the input to the corpus folder.
pub fn run<G, C>(
    target: &Target<G, C>,
    corpus_root: &Path,
    budget: Budget,
    threads: usize,
) -> Report
where
    G: Fn(&mut Rng) -> Vec<u8> + Sync,
    C: Fn(&[u8]) -> Result<(), String> + Sync,
{
    let dir = corpus_root.join(target.name);
    let mut corpus: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    corpus.sort();
    let start = Instant::now();
    let worst = std::sync::Mutex::new(0.0f64);
    let one = |input: &[u8], origin: &str| {
        let (fault, largest) = check_one(target, input);
        if !input.is_empty() {
            let ratio = largest as f64 / input.len() as f64;
            let mut w = worst.lock().unwrap_or_else(|e| e.into_inner());
            *w = w.max(ratio);
        }
        match fault {
            None => Ok(()),
            Some(fault) => {
                let _ = std::fs::create_dir_all(&dir);
                let saved = dir.join(format!("found-{:016x}", hash(input)));
                let _ = std::fs::write(&saved, input);
                Err(format!(
                    "fuzz target {}: {origin} {fault}; the input is saved as {} (commit it to the corpus)",
                    target.name,
                    saved.display()
                ))
            }
        }
    };
    for path in &corpus {
        let input = std::fs::read(path).expect("corpus files are readable");
        if let Err(fault) = one(&input, &format!("corpus file {}", path.display())) {
            panic!("{fault}");
        }
    }
    if let Some(fault) = run_cases(&target.generate, &one, budget, threads) {
        panic!("{fault}");
    }
    let seconds = start.elapsed().as_secs_f64().max(1e-9);
    let report = Report {
        corpus: corpus.len(),
        cases: budget.cases,
        worst_ratio: *worst.lock().unwrap_or_else(|e| e.into_inner()),
        rate: budget.cases as f64 / seconds,
    };
    eprintln!(
        "fuzz {}: {} corpus files and {} cases in {seconds:.1} s ({:.0} cases/s), the largest allocation {:.1}× its input",
        target.name, report.corpus, report.cases, report.rate, report.worst_ratio
    );
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_gives_the_same_numbers() {
        let (mut a, mut b) = (Rng::new(5), Rng::new(5));
        assert_eq!(
            (0..10).map(|_| a.u64()).collect::<Vec<_>>(),
            (0..10).map(|_| b.u64()).collect::<Vec<_>>()
        );
        assert_ne!(Rng::new(5).u64(), Rng::new(6).u64());
    }

    #[test]
    fn a_crashing_case_is_saved_and_fails() {
        let root = std::env::temp_dir().join(format!("dt-fuzz-{}", std::process::id()));
        let target = Target {
            name: "crashes",
            factor: 1,
            slack: 0,
            generate: |rng: &mut Rng| vec![rng.u64() as u8],
            check: |input: &[u8]| {
                assert!(input[0] != 7, "seven");
                Ok(())
            },
        };
        let budget = Budget {
            cases: 5000,
            seed: 0,
        };
        let failed = catch_unwind(AssertUnwindSafe(|| run(&target, &root, budget, 1)));
        let message = failed.unwrap_err().downcast::<String>().unwrap();
        assert!(message.contains("panicked: seven"), "{message}");
        let saved: Vec<_> = std::fs::read_dir(root.join("crashes")).unwrap().collect();
        assert_eq!(saved.len(), 1);
        // Replayed first on the next run, where it fails again before any case.
        let none = Budget { cases: 0, seed: 0 };
        assert!(catch_unwind(AssertUnwindSafe(|| run(&target, &root, none, 1))).is_err());
        std::fs::remove_dir_all(&root).unwrap();
    }
}
