//! Every command in a ```sh block of the README and the guide pages runs, as
//! written, from a fresh copy of the repository's `layouts/` and `policies/`,
//! and exits with status 0; afterwards those two folders are unchanged and
//! nothing but `out/` has appeared beside them (examples write to the
//! git-ignored `out/`). A line the test has no rule for fails it, so a page
//! cannot show a command that nobody runs.
//!
//! Rules: `mhs-des ARGS` and `cargo run --release -- ARGS` run the binary
//! cargo built for this test with ARGS; `> FILE` sends its stdout to FILE
//! (the folder must exist, as in a shell); `mkdir -p DIR` and `cp SRC DST`
//! do what they say; `A && B` runs A then B; `# ...` is a comment. The lines
//! of [`EXCUSED`] are not run, each for the reason it gives.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The pages whose commands run, the README first.
const PAGES: &[&str] = &[
    "README.md",
    "docs/README.md",
    "docs/layouts.md",
    "docs/policies.md",
    "docs/what-if.md",
    "docs/training.md",
    "docs/python.md",
    "docs/replay.md",
    "docs/kpis.md",
    "docs/cli.md",
    "docs/code.md",
    "docs/semantics.md",
    "docs/robustness.md",
];

/// The pages of `docs/` whose commands do not run, and why.
const NOT_RUN: &[(&str, &str)] = &[
    (
        "docs/results.md",
        "results page: its commands regenerate the published table (about 45 minutes)",
    ),
    (
        "docs/headroom.md",
        "results page: its commands regenerate the published headroom study (minutes each)",
    ),
    (
        "docs/calibration.md",
        "results page: its commands regenerate the published fit (minutes each)",
    ),
    (
        "docs/performance.md",
        "results page: its commands are timing measurements on a quiet machine",
    ),
];

/// Command lines (by their start) that are shown but not run, and why.
const EXCUSED: &[(&str, &str)] = &[
    (
        "cargo test --release",
        "the test suite itself, which is running this test",
    ),
    (
        "cargo install --path .",
        "installs into ~/.cargo/bin; this test runs the binary cargo built",
    ),
    (
        "cargo build --release",
        "the binary this test runs is already built",
    ),
    (
        "bash python/ci.sh",
        "the Python package's tests (minutes); CI runs them after cargo test",
    ),
    (
        "pip install",
        "Python: installing packages is python/ci.sh's job",
    ),
    ("maturin build", "Python: python/ci.sh builds the wheel"),
    (
        "python python/examples/tune_sweep.py",
        "Python: python/ci.sh runs this script on a 2 x 2 grid of the mini layout",
    ),
    (
        "python python/examples/rllib_mappo.py",
        "Python: needs ray[rllib] and torch (several GB, not in CI)",
    ),
    (
        "sh docs/img/regenerate.sh",
        "rewrites the tracked figures under docs/img (a minute of CPU); \
         regenerate_block_is_the_script checks what it runs",
    ),
];

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn read(page: &str) -> String {
    std::fs::read_to_string(root().join(page)).unwrap_or_else(|e| panic!("{page}: {e}"))
}

/// The commands of a page's ```sh blocks: (line number of the command's
/// first line, the command with continuations joined and comments removed).
fn sh_commands(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut in_sh = false;
    let mut pending: Option<(usize, String)> = None;
    for (i, line) in text.lines().enumerate() {
        let trimmed = line.trim();
        if trimmed.starts_with("```") {
            in_sh = !in_sh && trimmed == "```sh";
            continue;
        }
        if !in_sh {
            continue;
        }
        let code = strip_comment(line);
        let (start, mut joined) = pending.take().unwrap_or((i + 1, String::new()));
        match code.trim_end().strip_suffix('\\') {
            Some(head) => {
                joined.push_str(head.trim());
                joined.push(' ');
                pending = Some((start, joined));
            }
            None => {
                joined.push_str(code.trim());
                if !joined.trim().is_empty() {
                    out.push((start, joined.trim().to_string()));
                }
            }
        }
    }
    out
}

/// The line without a `#` comment (one at the start or after a blank,
/// outside quotes).
fn strip_comment(line: &str) -> &str {
    let mut quote = None;
    let mut prev_blank = true;
    for (i, c) in line.char_indices() {
        match (quote, c) {
            (None, '\'' | '"') => quote = Some(c),
            (Some(q), _) if c == q => quote = None,
            (None, '#') if prev_blank => return &line[..i],
            _ => {}
        }
        prev_blank = c.is_whitespace();
    }
    line
}

/// Splits a command into words as a POSIX shell does for the quoting these
/// pages use (single and double quotes, no escapes or expansions).
fn words(cmd: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut word: Option<String> = None;
    let mut quote = None;
    for c in cmd.chars() {
        match (quote, c) {
            (None, '\'' | '"') => {
                quote = Some(c);
                word.get_or_insert_with(String::new);
            }
            (Some(q), _) if c == q => quote = None,
            (None, c) if c.is_whitespace() => out.extend(word.take()),
            _ => word.get_or_insert_with(String::new).push(c),
        }
    }
    assert!(quote.is_none(), "unbalanced quotes in `{cmd}`");
    out.extend(word);
    out
}

/// Runs one command of `page` in `dir`; `Err` says what went wrong.
fn run_step(dir: &Path, step: &str) -> Result<(), String> {
    let mut w = words(step);
    let mut stdout_to = None;
    if let Some(i) = w.iter().position(|x| x == ">") {
        if i + 2 != w.len() {
            return Err("a redirect must be the last two words".into());
        }
        stdout_to = Some(dir.join(&w[i + 1]));
        w.truncate(i);
    }
    let args: Vec<String> = match w.iter().map(String::as_str).collect::<Vec<_>>()[..] {
        ["mhs-des", ..] => w[1..].to_vec(),
        ["cargo", "run", "--release", "--", ..] => w[4..].to_vec(),
        ["mkdir", "-p", d] => {
            return std::fs::create_dir_all(dir.join(d)).map_err(|e| e.to_string());
        }
        ["cp", src, dst] => {
            return std::fs::copy(dir.join(src), dir.join(dst))
                .map(drop)
                .map_err(|e| format!("cp: {e}"));
        }
        _ => return Err("no rule for this command (see tests/guides.rs)".into()),
    };
    let stdout = match &stdout_to {
        Some(p) => {
            Stdio::from(std::fs::File::create(p).map_err(|e| format!("> {}: {e}", p.display()))?)
        }
        None => Stdio::piped(),
    };
    let out = Command::new(env!("CARGO_BIN_EXE_mhs-des"))
        .args(&args)
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(stdout)
        .output()
        .map_err(|e| format!("could not start the binary: {e}"))?;
    if out.status.success() {
        return Ok(());
    }
    let err = String::from_utf8_lossy(&out.stderr);
    let tail: Vec<&str> = err.lines().rev().take(8).collect();
    Err(format!(
        "exit status {:?}; stderr ends:\n{}",
        out.status.code(),
        tail.into_iter().rev().collect::<Vec<_>>().join("\n")
    ))
}

fn excuse(cmd: &str) -> Option<&'static str> {
    EXCUSED
        .iter()
        .find(|(start, _)| cmd.starts_with(start))
        .map(|(_, why)| *why)
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}

/// Every file under `dir`, by its path relative to `dir`, with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(base: &Path, dir: &Path, into: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(base, &p, into);
            } else {
                let bytes = std::fs::read(&p).unwrap();
                into.insert(p.strip_prefix(base).unwrap().to_path_buf(), bytes);
            }
        }
    }
    let mut m = BTreeMap::new();
    walk(dir, dir, &mut m);
    m
}

/// Runs a page's commands in a fresh scratch copy; returns (ran, excused)
/// and pushes every failure, naming page, line and command.
fn run_page(page: &str, failures: &mut Vec<String>) -> (usize, usize) {
    let scratch = tempfile::tempdir().unwrap();
    let dir = scratch.path();
    for tracked in ["layouts", "policies"] {
        copy_dir(&root().join(tracked), &dir.join(tracked));
    }
    let before = snapshot(dir);
    let (mut ran, mut excused) = (0, 0);
    let text = read(page);
    for (line, cmd) in sh_commands(&text) {
        let why = if text.contains("which runs exactly") && is_regenerate_line(&cmd) {
            Some("a line of docs/img/regenerate.sh (regenerate_block_is_the_script)")
        } else {
            excuse(&cmd)
        };
        if let Some(why) = why {
            eprintln!("not run: {page}:{line}: `{cmd}`: {why}");
            excused += 1;
            continue;
        }
        for step in cmd.split(" && ") {
            ran += 1;
            if let Err(e) = run_step(dir, step.trim()) {
                failures.push(format!("{page}:{line}: `{cmd}`: {e}"));
            }
        }
    }
    let after = snapshot(dir);
    for (path, bytes) in &before {
        if after.get(path) != Some(bytes) {
            failures.push(format!(
                "{page}: its commands changed the tracked file {}",
                path.display()
            ));
        }
    }
    for path in after.keys().filter(|p| !before.contains_key(*p)) {
        if !path.starts_with("out") {
            failures.push(format!(
                "{page}: its commands wrote {} outside out/",
                path.display()
            ));
        }
    }
    (ran, excused)
}

/// The command lines of `docs/img/regenerate.sh` (comments, blank lines,
/// the shebang and `set -eu` left out), continuations joined.
fn regenerate_script() -> Vec<String> {
    let script = read("docs/img/regenerate.sh");
    let fenced = format!("```sh\n{script}```\n");
    sh_commands(&fenced)
        .into_iter()
        .map(|(_, c)| c)
        .filter(|c| c != "set -eu")
        .collect()
}

fn is_regenerate_line(cmd: &str) -> bool {
    cmd.starts_with("M=") || cmd.starts_with("I=") || cmd.starts_with("$M ")
}

#[test]
fn every_docs_page_is_run_or_excused() {
    for page in PAGES {
        assert!(root().join(page).exists(), "{page} is listed but missing");
    }
    for e in std::fs::read_dir(root().join("docs")).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        if !name.ends_with(".md") {
            continue;
        }
        let page = format!("docs/{name}");
        assert!(
            PAGES.contains(&page.as_str()) || NOT_RUN.iter().any(|(p, _)| *p == page),
            "{page} is neither in PAGES nor in NOT_RUN of tests/guides.rs"
        );
    }
}

#[test]
fn every_guide_command_runs() {
    let mut failures = Vec::new();
    let (mut ran, mut excused) = (0, 0);
    for page in PAGES {
        let (r, e) = run_page(page, &mut failures);
        ran += r;
        excused += e;
    }
    eprintln!("tests/guides.rs: ran {ran} commands, {excused} lines excused");
    assert!(
        ran >= 40,
        "only {ran} commands ran: is the sh block parser broken?"
    );
    assert!(failures.is_empty(), "\n{}", failures.join("\n\n"));
}

#[test]
fn regenerate_block_is_the_script() {
    let page = read("docs/what-if.md");
    let start = page
        .find("which runs exactly")
        .expect("the what-if regenerate block");
    let block: Vec<String> = sh_commands(&page[start..])
        .into_iter()
        .map(|(_, c)| c)
        .take_while(|c| c != "sh docs/img/regenerate.sh")
        .take(regenerate_script().len())
        .collect();
    assert_eq!(
        block,
        regenerate_script(),
        "docs/what-if.md's 'which runs exactly' block must be docs/img/regenerate.sh's commands"
    );
}

#[test]
fn what_if_path_table_is_sweep_list() {
    let out = Command::new(env!("CARGO_BIN_EXE_mhs-des"))
        .args(["sweep", "--list"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let listed: Vec<String> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .skip(1)
        .filter(|l| l.starts_with("  ") && !l.starts_with("   "))
        .map(|l| l.trim().split("  ").next().unwrap().to_string())
        .collect();
    let page = read("docs/what-if.md");
    let table = &page[page.find("| path | changes |").expect("the path table")..];
    let documented: Vec<String> = table
        .lines()
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| l.split(" | ").next().unwrap()[2..].replace('`', ""))
        .collect();
    assert!(listed.len() >= 20, "{listed:?}");
    assert_eq!(
        documented, listed,
        "docs/what-if.md's path table must list `sweep --list`'s paths in its order"
    );
}

#[test]
fn the_parser_reads_continuations_comments_and_quotes() {
    let page = "```sh\nmhs-des a \\\n  --b c   # note\n# only a comment\nx 'y z' \"#w\"\n```\n```text\nnot run\n```\n";
    assert_eq!(
        sh_commands(page),
        vec![(2, "mhs-des a --b c".into()), (5, "x 'y z' \"#w\"".into())]
    );
    assert_eq!(words("x 'y z' \"#w\""), ["x", "y z", "#w"]);
    let dir = tempfile::tempdir().unwrap();
    assert!(run_step(dir.path(), "ls -l").is_err());
    assert!(run_step(dir.path(), "mhs-des no-such-command").is_err());
    assert!(run_step(dir.path(), "mhs-des run --hours 0.01").is_ok());
}
