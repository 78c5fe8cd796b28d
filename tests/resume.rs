//! Nothing is lost when a long command dies (docs/robustness.md): every long
//! command killed with SIGKILL at seeded moments and rerun with `--resume`
//! writes the same bytes as an uninterrupted run; Ctrl-C stops cleanly and
//! says how to resume; a full disk or a read-only folder is an error naming
//! the path with no partial file; a reader never sees a half-written output.

#![cfg(unix)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const EXE: &str = env!("CARGO_BIN_EXE_mhs-des");

/// One long command, small enough for a test: `{d}` in its arguments is
/// the folder of one try; `outputs` are the files it writes there.
struct Case {
    /// The arguments, split at spaces.
    args: &'static str,
    outputs: &'static [&'static str],
}

const EVAL: Case = Case {
    args: "eval --hours 0.5 --seeds 48 --policies random,high --threads 2 --quiet --csv {d}/e.csv --json {d}/e.json --svg {d}/e.svg",
    outputs: &["e.csv", "e.json", "e.svg"],
};

const SWEEP: Case = Case {
    args: "sweep --hours 0.5 --seeds 16 --set demand_scale=0.9,1.1 --threads 2 --quiet --csv {d}/s.csv --json {d}/s.json",
    outputs: &["s.csv", "s.json"],
};

const TUNE: Case = Case {
    args: "tune --heuristic all --hours 0.1 --seeds 2 --threads 2 --out-dir {d}/t",
    outputs: &["t/high.ron", "t/medium.ron"],
};

const HEADROOM: Case = Case {
    args: "headroom --layout layouts/ring4.ron --hours 0.3 --seeds 4 --train-seeds 4 --iters 4 --population 8 --elite 2 --look 60 --threads 2 --quiet --json {d}/h.json",
    outputs: &["h.json"],
};

const ANALYZE: Case = Case {
    args: "analyze --hours 1 --seeds 24 --threads 2 --quiet --json {d}/a.json --csv {d}/a.csv",
    outputs: &["a.json", "a.csv"],
};

const MAPPO: Case = Case {
    args: "train --recipe mappo --layout layouts/ring4.ron --updates 6 --episodes-per-update 2 --eval-seeds 2 --held-out-seeds 2 --select-every 2 --critic-warmup-epochs 2 --threads 2 --quiet --out {d}/m.safetensors",
    outputs: &["m.safetensors"],
};

fn command(case: &Case, dir: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(EXE);
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    for a in case.args.split_whitespace() {
        c.arg(a.replace("{d}", &dir.display().to_string()));
    }
    c.args(extra).stdout(Stdio::null()).stderr(Stdio::piped());
    c
}

fn name(case: &Case) -> &str {
    case.args.split_whitespace().next().unwrap_or_default()
}

fn run(case: &Case, dir: &Path, extra: &[&str]) -> Output {
    let out = command(case, dir, extra).output().unwrap();
    assert!(
        out.status.success(),
        "{:?} {extra:?} failed: {}",
        name(case),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn read_all(case: &Case, dir: &Path) -> Vec<Vec<u8>> {
    case.outputs
        .iter()
        .map(|o| std::fs::read(dir.join(o)).unwrap_or_else(|e| panic!("{o}: {e}")))
        .collect()
}

/// A fixed-seed generator of kill moments (no RNG crate needed for five numbers).
fn moments(seed: u64, n: usize, span: Duration) -> Vec<Duration> {
    let mut x = seed;
    (0..n)
        .map(|_| {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let us = span.as_micros().max(1) as u64;
            Duration::from_micros((x >> 33) % us)
        })
        .collect()
}

/// The case run whole, then killed at five seeded moments and resumed
/// (twice: killed again part way through the first resume): the outputs
/// must be the whole run's bytes each time.
fn killed_then_resumed_is_whole(case: &Case, seed: u64) {
    let root = tempfile::tempdir().unwrap();
    let whole = root.path().join("whole");
    std::fs::create_dir_all(&whole).unwrap();
    let t0 = Instant::now();
    run(case, &whole, &[]);
    let span = t0.elapsed();
    let want = read_all(case, &whole);
    let mut resumed = 0;
    for (i, at) in moments(seed, 5, span).into_iter().enumerate() {
        let d = root.path().join(format!("k{i}"));
        std::fs::create_dir_all(&d).unwrap();
        let mut child = command(case, &d, &[]).spawn().unwrap();
        std::thread::sleep(at);
        let _ = child.kill(); // SIGKILL; it may have finished already
        let _ = child.wait();
        // A second kill, in the resumed run, half as far in.
        let mut again = command(case, &d, &["--resume"]).spawn().unwrap();
        std::thread::sleep(at / 2);
        let _ = again.kill();
        let _ = again.wait();
        let last = run(case, &d, &["--resume"]);
        resumed += usize::from(String::from_utf8_lossy(&last.stderr).contains("resuming: "));
        assert!(
            read_all(case, &d) == want,
            "{}: killed at {at:?} (of {span:?}), resumed: outputs differ from the whole run's",
            name(case)
        );
    }
    // Else every kill came before the first episode finished, and nothing
    // was resumed from a log.
    assert!(
        resumed > 0,
        "{}: no try resumed from a partial log",
        name(case)
    );
}

#[test]
fn eval_killed_anywhere_resumes_to_the_same_bytes() {
    killed_then_resumed_is_whole(&EVAL, 1);
}

#[test]
fn sweep_killed_anywhere_resumes_to_the_same_bytes() {
    killed_then_resumed_is_whole(&SWEEP, 2);
}

#[test]
fn tune_killed_anywhere_resumes_to_the_same_bytes() {
    killed_then_resumed_is_whole(&TUNE, 3);
}

#[test]
fn headroom_killed_anywhere_resumes_to_the_same_bytes() {
    killed_then_resumed_is_whole(&HEADROOM, 4);
}

#[test]
fn analyze_killed_anywhere_resumes_to_the_same_bytes() {
    killed_then_resumed_is_whole(&ANALYZE, 5);
}

#[test]
fn mappo_training_killed_anywhere_resumes_to_the_same_bytes() {
    killed_then_resumed_is_whole(&MAPPO, 6);
}

#[test]
fn a_resume_with_other_settings_is_refused_by_name() {
    let d = tempfile::tempdir().unwrap();
    run(&EVAL, d.path(), &[]);
    let out = command(&EVAL, d.path(), &["--resume", "--seed-base", "5"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("seeds ([0,48] there, [5,48] here) differs"),
        "{err}"
    );
    assert!(err.contains("rerun without --resume"), "{err}");
}

#[test]
fn resume_without_a_log_to_find_says_so() {
    let out = Command::new(EXE)
        .args(["eval", "--seeds", "1", "--hours", "0.05", "--resume"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--resume needs the progress log"), "{err}");
}

#[test]
fn ctrl_c_stops_cleanly_and_says_how_to_resume() {
    let d = tempfile::tempdir().unwrap();
    let long = Case {
        args: "eval --hours 1 --seeds 5000 --policies high --threads 2 --quiet --csv {d}/e.csv",
        outputs: &["e.csv"],
    };
    let child = command(&long, d.path(), &[]).spawn().unwrap();
    let log = d.path().join("e.progress.jsonl");
    let t0 = Instant::now();
    // Interrupt once some episodes are logged.
    while std::fs::read_to_string(&log).map_or(0, |t| t.lines().count()) < 3 {
        assert!(t0.elapsed() < Duration::from_secs(120), "nothing logged");
        std::thread::sleep(Duration::from_millis(20));
    }
    // SAFETY: the child's pid; SIGINT is what a terminal's Ctrl-C sends.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(
        err.contains("rerun the same command with --resume"),
        "{err}"
    );
    assert!(
        !d.path().join("e.csv").exists(),
        "an interrupted run wrote its CSV"
    );
    let logged = std::fs::read_to_string(&log).unwrap().lines().count() - 1;
    assert!((3..5000).contains(&logged), "{logged} episodes logged");
}

#[test]
fn a_full_disk_is_an_error_naming_the_path() {
    if !Path::new("/dev/full").exists() {
        return;
    }
    for args in [
        &[
            "eval",
            "--seeds",
            "2",
            "--hours",
            "0.05",
            "--csv",
            "/dev/full",
        ][..],
        &["run", "--hours", "0.05", "--json", "/dev/full"][..],
        &["layout", "draw", "layouts/tiny.ron", "--svg", "/dev/full"][..],
    ] {
        let out = Command::new(EXE)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded on a full disk");
        assert!(err.contains("/dev/full"), "{args:?}: {err}");
        assert!(!Path::new("/dev/full.progress.jsonl").exists());
    }
}

/// A folder nobody may write: a 0555 temporary folder, or for root (whom
/// permissions do not stop) /sys, which refuses new files to everyone.
fn read_only_folder(tmp: &Path) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let d = tmp.join("ro");
    std::fs::create_dir_all(&d).unwrap();
    std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o555)).unwrap();
    if std::fs::write(d.join("probe"), b"x").is_ok() {
        return PathBuf::from("/sys");
    }
    d
}

#[test]
fn a_read_only_folder_is_an_error_naming_the_path() {
    let tmp = tempfile::tempdir().unwrap();
    let ro = read_only_folder(tmp.path());
    let target = ro.join("e.csv");
    let out = Command::new(EXE)
        .args(["eval", "--seeds", "2", "--hours", "0.05", "--csv"])
        .arg(&target)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains(&ro.display().to_string()), "{err}");
    assert!(!target.exists());
}

#[test]
fn a_reader_never_sees_a_half_written_output_and_writers_never_interleave() {
    let d = tempfile::tempdir().unwrap();
    let case = Case {
        args: "eval --hours 0.05 --seeds 60 --policies random,low,high --threads 1 --quiet --csv {d}/e.csv",
        outputs: &["e.csv"],
    };
    run(&case, d.path(), &[]);
    let want = std::fs::read(d.path().join("e.csv")).unwrap();
    let path = d.path().join("e.csv");
    let done = std::sync::atomic::AtomicBool::new(false);
    let seen = std::thread::scope(|s| {
        let reader = s.spawn(|| {
            let mut seen = 0;
            while !done.load(std::sync::atomic::Ordering::Relaxed) {
                if let Ok(b) = std::fs::read(&path) {
                    assert!(
                        b == want,
                        "a reader saw {} bytes of {}",
                        b.len(),
                        want.len()
                    );
                    seen += 1;
                }
            }
            seen
        });
        // Two writers of the same path at once, twice.
        for _ in 0..2 {
            let a = command(&case, d.path(), &[]).spawn().unwrap();
            let b = command(&case, d.path(), &[]).spawn().unwrap();
            for c in [a, b] {
                assert!(c.wait_with_output().unwrap().status.success());
            }
        }
        done.store(true, std::sync::atomic::Ordering::Relaxed);
        reader.join().unwrap()
    });
    assert!(seen > 0);
    assert_eq!(std::fs::read(&path).unwrap(), want);
}
