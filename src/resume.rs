//! Progress logs, so that a long command that dies resumes where it was.
//!
//! A progress log is an append-only JSON-lines file. Its first line is a
//! header naming the command and every setting its results depend on; each
//! further line is one finished unit of work (an episode's outcome, keyed by
//! where it sits in the study: `{"k":"eval/0/17","v":[...]}`). A rerun with
//! `--resume` reads the log, refuses it when a setting differs (naming the
//! setting), takes every logged unit as done and runs only the rest. Units are
//! independent (each episode draws from its own seeded streams) and results
//! are gathered by position, so a resumed run ends with the same bytes as an
//! uninterrupted one.
//!
//! A line is written with one `write` call as soon as its unit finishes, so
//! a killed process loses only the units that were running; the file is
//! synced to disk at most once a second, so a machine crash loses at most
//! that second more. A kill while a line is being written leaves a torn last
//! line, which a resume drops. What is guaranteed where is written down in
//! `docs/robustness.md`.
//!
//! [`Cells`] is the log as the studies see it; [`request_stop`] is how the
//! command line's Ctrl-C handler asks every study to stop at the next unit.

use serde::{de::DeserializeOwned, Serialize};
use serde_json::Value;
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The `format` of a progress log's header.
pub const FORMAT: &str = "mhs-des-progress/1";

static STOP: AtomicBool = AtomicBool::new(false);

/// Asks every running study to stop before its next unit of work (what a
/// Ctrl-C handler calls; safe from any thread).
pub fn request_stop() {
    STOP.store(true, Ordering::SeqCst);
}

/// Whether [`request_stop`] was called.
pub fn stop_requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// Why a progress log could not be used or a study stopped early.
#[derive(Debug, thiserror::Error)]
pub enum ResumeError {
    /// Reading or writing the log failed (a full disk, a read-only folder).
    #[error("progress log {path}: {source}")]
    Io {
        /// The log.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
    /// The file has no header line: it is not a progress log.
    #[error("{0}: no header line, so not a progress log; rerun without --resume to start over")]
    NoHeader(PathBuf),
    /// The log was written by a run with other settings.
    #[error("{path} was written by another run: {what} differ{s}; rerun without --resume to start over", s = if *.count == 1 { "s" } else { "" })]
    Differs {
        /// The log.
        path: PathBuf,
        /// The settings that differ, with both values.
        what: String,
        /// How many settings differ.
        count: usize,
    },
    /// [`request_stop`] was called (Ctrl-C): the study stopped early and
    /// its results are incomplete.
    #[error("interrupted: {done} units of work are logged in {log}; rerun the same command with --resume to continue")]
    Interrupted {
        /// Units in the log.
        done: u64,
        /// The log, or a sentence saying there was none.
        log: String,
    },
}

/// A progress log's header: the command and its settings, by name.
pub fn header(command: &str, settings: Value) -> Value {
    serde_json::json!({ "format": FORMAT, "command": command, "settings": settings })
}

/// The names (with both values) of the fields where two headers differ:
/// top-level fields, and one level down inside object fields (`settings`,
/// `config`), so that a message names `seeds`, not `settings`.
pub fn differences(there: &Value, here: &Value) -> Vec<String> {
    let (Some(a), Some(b)) = (there.as_object(), here.as_object()) else {
        return vec!["the header".into()];
    };
    let mut out = Vec::new();
    let keys = a.keys().chain(b.keys().filter(|k| !a.contains_key(*k)));
    for k in keys {
        let (av, bv) = (
            a.get(k).unwrap_or(&Value::Null),
            b.get(k).unwrap_or(&Value::Null),
        );
        match (av.as_object(), bv.as_object()) {
            (Some(_), Some(_)) if av != bv => out.extend(
                differences(av, bv)
                    .into_iter()
                    .filter(|d| d != "the header"),
            ),
            _ if av != bv => out.push(format!("{k} ({av} there, {bv} here)")),
            _ => {}
        }
    }
    out
}

/// A log's header and the records after it, for a resumed run of `header`:
/// refused when the headers differ; a torn last line is dropped and the
/// file rewritten (atomically) without it, so appends continue cleanly.
pub fn read_for_resume(path: &Path, header: &Value) -> Result<Vec<Value>, ResumeError> {
    let io = |source| ResumeError::Io {
        path: path.to_path_buf(),
        source,
    };
    let text = std::fs::read_to_string(path).map_err(io)?;
    let mut lines = text.lines();
    let first: Value = lines
        .next()
        .and_then(|l| serde_json::from_str(l).ok())
        .ok_or_else(|| ResumeError::NoHeader(path.to_path_buf()))?;
    let diff = differences(&first, header);
    if !diff.is_empty() {
        return Err(ResumeError::Differs {
            path: path.to_path_buf(),
            count: diff.len(),
            what: diff.join(", "),
        });
    }
    // The kept lines as they were written (a `Value` would reorder keys).
    let mut kept = format!("{}\n", text.lines().next().unwrap_or_default());
    let mut records = Vec::new();
    for l in lines {
        let Ok(r) = serde_json::from_str::<Value>(l) else {
            break;
        };
        records.push(r);
        kept.push_str(l);
        kept.push('\n');
    }
    crate::atomic::write(path, kept.as_bytes()).map_err(io)?;
    Ok(records)
}

/// Starts a fresh log at `path` holding only `header` (atomically, replacing
/// any), open for appending.
pub fn create(path: &Path, header: &Value) -> Result<std::fs::File, ResumeError> {
    let io = |source| ResumeError::Io {
        path: path.to_path_buf(),
        source,
    };
    crate::atomic::write(path, format!("{header}\n").as_bytes()).map_err(io)?;
    append_to(path)
}

/// Opens an existing log for appending.
pub fn append_to(path: &Path) -> Result<std::fs::File, ResumeError> {
    std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .map_err(|source| ResumeError::Io {
            path: path.to_path_buf(),
            source,
        })
}

#[derive(Debug)]
struct Writer {
    file: std::fs::File,
    synced: Instant,
    /// The first write error: later units are not run, and
    /// [`Cells::finish`] reports it.
    failed: Option<std::io::Error>,
}

/// The finished units of a study and the log new ones go to.
///
/// [`Cells::cell`] is the one call a study makes per unit: it hands back
/// the logged result when there is one, else runs the unit and logs it.
/// Once a stop is requested or the log cannot be written, it runs nothing
/// more and hands back `T::default()`; the study's results are then
/// meaningless, which is why every caller ends with [`Cells::finish`]
/// before using them.
#[derive(Debug, Default)]
pub struct Cells {
    done: HashMap<String, Value>,
    path: Option<PathBuf>,
    writer: Option<Mutex<Writer>>,
    logged: AtomicU64,
}

impl Cells {
    /// No log: every unit runs, nothing is kept (a stop request still stops).
    pub fn none() -> Cells {
        Cells::default()
    }

    /// The log at `path` for a run described by `header`: when `resume`
    /// and the file exists, its units are done (after checking its header);
    /// otherwise a fresh log replaces any there.
    pub fn open(path: &Path, header: &Value, resume: bool) -> Result<Cells, ResumeError> {
        let mut done = HashMap::new();
        let file = if resume && path.exists() {
            for r in read_for_resume(path, header)? {
                if let (Some(k), Some(v)) = (r.get("k").and_then(Value::as_str), r.get("v")) {
                    done.insert(k.to_string(), v.clone());
                }
            }
            append_to(path)?
        } else {
            create(path, header)?
        };
        Ok(Cells {
            logged: AtomicU64::new(done.len() as u64),
            done,
            path: Some(path.to_path_buf()),
            writer: Some(Mutex::new(Writer {
                file,
                synced: Instant::now(),
                failed: None,
            })),
        })
    }

    /// Units taken from the log when it was opened.
    pub fn resumed(&self) -> usize {
        self.done.len()
    }

    /// Whether the unit `key` was taken from the log.
    pub fn has(&self, key: &str) -> bool {
        self.done.contains_key(key)
    }

    /// The log's path (None without a log).
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// The result of the unit `key`: the logged one, else `run()`'s, which
    /// is logged. After a stop request or a failed write, `T::default()`
    /// without running anything (see [`Cells::finish`]).
    pub fn cell<T, F>(&self, key: &str, run: F) -> T
    where
        T: Serialize + DeserializeOwned + Default,
        F: FnOnce() -> T,
    {
        self.try_cell(key, || Ok::<T, std::convert::Infallible>(run()))
            .unwrap_or_else(|e| match e {})
    }

    /// [`Cells::cell`] for a unit that can fail: an error is handed back
    /// and nothing is logged.
    pub fn try_cell<T, E, F>(&self, key: &str, run: F) -> Result<T, E>
    where
        T: Serialize + DeserializeOwned + Default,
        F: FnOnce() -> Result<T, E>,
    {
        if let Some(v) = self.done.get(key) {
            // The log was written by this code from a `T`, so it reads back;
            // a hand-edited line that does not is run again.
            if let Ok(t) = T::deserialize(v) {
                return Ok(t);
            }
        }
        if self.stopped() {
            return Ok(T::default());
        }
        let t = run()?;
        self.log(key, &t);
        Ok(t)
    }

    fn stopped(&self) -> bool {
        stop_requested()
            || self
                .writer
                .as_ref()
                .is_some_and(|w| w.lock().map(|w| w.failed.is_some()).unwrap_or(true))
    }

    fn log<T: Serialize>(&self, key: &str, t: &T) {
        let Some(w) = &self.writer else { return };
        let line = serde_json::json!({ "k": key, "v": t }).to_string() + "\n";
        let Ok(mut w) = w.lock() else { return };
        if w.failed.is_some() {
            return;
        }
        // One write call per line: a kill tears at most this line.
        let mut r = w.file.write_all(line.as_bytes());
        if r.is_ok() && w.synced.elapsed() > Duration::from_secs(1) {
            r = w.file.sync_data();
            w.synced = Instant::now();
        }
        match r {
            Ok(()) => {
                self.logged.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) => w.failed = Some(e),
        }
    }

    /// Ends the study's use of the log: syncs it, and fails when a write
    /// failed or a stop was requested (the results are then incomplete and
    /// must not be written out).
    pub fn finish(&self) -> Result<(), ResumeError> {
        let path = || self.path.clone().unwrap_or_default();
        if let Some(w) = &self.writer {
            let mut w = w.lock().map_err(|_| ResumeError::Io {
                path: path(),
                source: std::io::Error::other("a worker panicked while logging"),
            })?;
            if let Some(e) = w.failed.take() {
                return Err(ResumeError::Io {
                    path: path(),
                    source: e,
                });
            }
            w.file.sync_data().map_err(|source| ResumeError::Io {
                path: path(),
                source,
            })?;
        }
        if stop_requested() {
            return Err(ResumeError::Interrupted {
                done: self.logged.load(Ordering::Relaxed),
                log: match &self.path {
                    Some(p) => p.display().to_string(),
                    None => "no progress log (this run had no output file to put one beside)"
                        .to_string(),
                },
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("mhs-resume-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d.join("log.jsonl")
    }

    #[test]
    fn a_resumed_log_hands_back_what_was_logged_and_drops_a_torn_line() {
        let p = tmp("torn");
        let h = header("t", serde_json::json!({ "seeds": 3 }));
        let c = Cells::open(&p, &h, false).unwrap();
        assert_eq!(c.cell("a", || 7u64), 7);
        assert_eq!(c.cell("b", || (8u64, true)), (8, true));
        c.finish().unwrap();
        let mut text = std::fs::read_to_string(&p).unwrap();
        text.push_str("{\"k\":\"c\",\"v\":");
        std::fs::write(&p, &text).unwrap();
        let c = Cells::open(&p, &h, true).unwrap();
        assert_eq!(c.resumed(), 2);
        assert_eq!(c.cell("a", || -> u64 { panic!("ran a logged unit") }), 7);
        assert_eq!(c.cell("c", || 9u64), 9);
        c.finish().unwrap();
        let lines: Vec<String> = std::fs::read_to_string(&p)
            .unwrap()
            .lines()
            .map(String::from)
            .collect();
        assert_eq!(lines.len(), 4, "{lines:?}");
        assert_eq!(lines[3], r#"{"k":"c","v":9}"#);
    }

    #[test]
    fn a_log_of_other_settings_is_refused_by_name() {
        let p = tmp("differs");
        let there = header("t", serde_json::json!({ "seeds": 3, "hours": 1.0 }));
        Cells::open(&p, &there, false).unwrap();
        let here = header("t", serde_json::json!({ "seeds": 4, "hours": 1.0 }));
        let e = Cells::open(&p, &here, true).unwrap_err().to_string();
        assert!(e.contains("seeds (3 there, 4 here) differs"), "{e}");
        let other = header("u", serde_json::json!({ "seeds": 3, "hours": 1.0 }));
        let e = Cells::open(&p, &other, true).unwrap_err().to_string();
        assert!(e.contains("command (\"t\" there, \"u\" here)"), "{e}");
    }

    #[test]
    fn differences_name_fields_on_both_sides() {
        let a = serde_json::json!({ "x": 1, "s": { "p": 1, "q": 2 } });
        let b = serde_json::json!({ "x": 1, "s": { "p": 1, "r": 2 } });
        assert_eq!(
            differences(&a, &b),
            vec!["q (2 there, null here)", "r (null there, 2 here)"]
        );
    }
}
