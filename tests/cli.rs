//! The command line refuses bad arguments up front with their range, ends
//! quietly on a closed pipe, prepares every output before the work, and
//! never panics (exit status 101) on what a user types.

use std::io::Read;
use std::process::{Command, Output, Stdio};

fn mhs(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mhs-des"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the binary runs")
}

/// Fails with status 1 or 2 (never a panic) and says `needle` on stderr.
fn refuses(args: &[&str], needle: &str) {
    let out = mhs(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        matches!(out.status.code(), Some(1) | Some(2)),
        "{args:?}: status {:?}: {err}",
        out.status
    );
    assert!(err.contains(needle), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
}

#[test]
fn negative_and_huge_numbers_get_their_range() {
    refuses(
        &["run", "--seed", "-1"],
        "must be a whole number in 0..=18446744073709551615",
    );
    refuses(
        &["run", "--hours", "-1"],
        "must be a number of hours > 0 and at most 2777.8",
    );
    refuses(&["run", "--hours", "1e9"], "at most 2777.8");
    refuses(&["eval", "--seeds", "4294967296"], "1..=100000");
    refuses(&["eval", "--seeds", "0"], "1..=100000");
    refuses(&["eval", "--threads", "10000"], "1..=256");
    refuses(
        &["analyze", "--seed-base", "-5"],
        "0..=18446744073709551615",
    );
    refuses(
        &[
            "eval",
            "--seed-base",
            "18446744073709551615",
            "--seeds",
            "4",
        ],
        "runs past the last seed",
    );
    refuses(
        &["timeline", "x.csv", "--svg", "y.svg", "--from-s", "-3"],
        "seconds >= 0",
    );
}

#[cfg(feature = "marl")]
#[test]
fn training_numbers_get_their_range() {
    for (flag, value, range) in [
        ("--lr", "-1", "(0, 1]"),
        ("--lr", "0", "(0, 1]"),
        ("--gamma", "1.5", "[0, 1]"),
        ("--clip", "-0.2", "(0, 1]"),
        ("--entropy", "-1", "[0, 100]"),
        ("--imitation", "nan", "[0, 100]"),
        ("--time-horizon-s", "-5", "(0, "),
        ("--max-grad-norm", "0", "(0, "),
        ("--hidden", "0", "1..=4096"),
        ("--per-storage-hidden", "100000", "1..=4096"),
    ] {
        refuses(&["train", "--out", "x.safetensors", flag, value], range);
    }
}

#[test]
fn calibrate_and_headroom_refuse_bad_input() {
    refuses(
        &[
            "calibrate",
            "--layout",
            "layouts/tiny.ron",
            "--free",
            "palets=1..5",
            "--target",
            "layouts/targets/paper_table.ron",
            "--out",
            "/tmp/x.ron",
        ],
        "unknown parameter",
    );
    refuses(
        &[
            "calibrate",
            "--layout",
            "layouts/tiny.ron",
            "--free",
            "pallets=2..5",
            "--target",
            "layouts/tiny.ron",
            "--out",
            "/tmp/x.ron",
        ],
        "layouts/tiny.ron",
    );
}

#[test]
fn endless_input_is_refused_with_a_limit() {
    refuses(&["run", "--layout", "/dev/zero"], "larger than 16 MiB");
    refuses(&["layout", "check", "/dev/zero"], "larger than 16 MiB");
}

#[test]
fn outputs_are_checked_before_the_work() {
    let tmpd = tempfile::tempdir().unwrap();
    let dir = tmpd.path();
    let file = dir.join("a-file");
    std::fs::write(&file, "x").unwrap();
    let under_file = file.join("out.csv");
    let under = under_file.to_str().unwrap();
    // A folder that cannot be made: refused at once, no episode ran.
    for args in [
        vec!["eval", "--seeds", "1", "--policies", "high", "--csv", under],
        vec![
            "eval",
            "--seeds",
            "1",
            "--policies",
            "high",
            "--json",
            under,
        ],
        vec!["run", "--events-out", under],
        vec!["run", "--trace", under],
        vec![
            "sweep",
            "--set",
            "pallets=400",
            "--seeds",
            "1",
            "--csv",
            under,
        ],
        vec!["analyze", "--seeds", "1", "--json", under],
        vec!["layout", "draw", "layouts/tiny.ron", "--svg", under],
    ] {
        let out = mhs(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains("creating folder"), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?} did the work first");
    }
    // A missing folder is made, for every output alike.
    let made = dir.join("new/sub/e.csv");
    let out = mhs(&[
        "eval",
        "--seeds",
        "1",
        "--policies",
        "high",
        "--hours",
        "0.05",
        "--csv",
        made.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(made.exists());
}

#[test]
fn a_closed_pipe_ends_quietly() {
    for args in [
        &["layout", "check", "layouts/three_loop.ron"][..],
        &["sweep", "--list"][..],
        &["run", "--hours", "0.05"][..],
    ] {
        // Close the reading end before the tool writes: every write fails.
        let mut child = Command::new(env!("CARGO_BIN_EXE_mhs-des"))
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let mut err = String::new();
        child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut err)
            .unwrap();
        let status = child.wait().unwrap();
        assert!(!err.contains("failed printing"), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert_ne!(status.code(), Some(101), "{args:?}: {err}");
    }
}

#[test]
fn a_checkpoint_of_another_plant_is_an_error_not_a_panic() {
    // A what-if grid point keeps its plant's checkpoint (tests/whatif_checkpoints.rs);
    // a checkpoint of a plant with other points is refused with both names.
    let out = mhs(&[
        "sweep",
        "--set",
        "pallets=400",
        "--policies",
        "marl",
        "--seeds",
        "2",
        "--quiet",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    refuses(
        &[
            "sweep",
            "--layout",
            "layouts/ring4.ron",
            "--set",
            "pallets=100",
            "--policies",
            "policies/three_loop/marl.safetensors",
            "--seeds",
            "2",
        ],
        "trained for layout \"three_loop\"",
    );
}

#[test]
fn analyze_never_prints_nan() {
    // Nothing arrives: the capacity bound is 0 and there is no share of it.
    let text = mhs_des::model::layout::TINY
        .replace("arrivals_per_hour: 120.0", "arrivals_per_hour: 0.0")
        .replace("per_hour: 90.0", "per_hour: 0.0");
    let tmpd = tempfile::tempdir().unwrap();
    let f = tmpd.path().join("mhs-des-nan.ron");
    std::fs::write(&f, text).unwrap();
    let out = mhs(&["analyze", "--layout", f.to_str().unwrap(), "--seeds", "2"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        !stdout.contains("NaN") && stdout.contains("n/a"),
        "{stdout}"
    );
}

#[cfg(feature = "marl")]
#[test]
fn a_flag_of_the_other_recipe_is_a_usage_error_and_help_groups_them() {
    let out = mhs(&["train", "--recipe", "search", "--episodes", "5"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    for needle in [
        "--episodes belongs to --recipe paper; add --recipe paper to use it",
        "Usage: mhs-des train",
    ] {
        assert!(err.contains(needle), "{needle}: {err}");
    }
    let help = mhs(&["train", "--help"]);
    let text = String::from_utf8_lossy(&help.stdout);
    let search = text.find("Search recipe (--recipe search, the default):");
    let paper = text.find("Paper recipe (--recipe paper: MAPPO):");
    let (Some(search), Some(paper)) = (search, paper) else {
        panic!("{text}")
    };
    // Where each flag is listed (other flags' help may name it earlier).
    let (warm, episodes) = (
        text.find("--warm-iters <WARM_ITERS>"),
        text.find("--episodes <EPISODES>"),
    );
    assert!(warm.is_some_and(|w| search < w && w < paper), "{text}");
    assert!(episodes.is_some_and(|e| paper < e), "{text}");
}

#[test]
fn checkpoint_info_prints_the_record_and_its_training_line() {
    let out = mhs(&["checkpoint", "info", "policies/marl.safetensors"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for needle in [
        "verified",
        "three_loop",
        "junctions ",
        "parameters",
        "assistant      high",
    ] {
        assert!(text.contains(needle), "{needle}: {text}");
    }
    // A checkpoint trained now records its whole configuration.
    let tmpd = tempfile::tempdir().unwrap();
    let dir = tmpd.path();
    let ck = dir.join("x.safetensors");
    let ck = ck.to_str().unwrap();
    let t = mhs(&[
        "train",
        "--recipe",
        "paper",
        "--episodes",
        "2",
        "--eval-seeds",
        "2",
        "--per-storage",
        "--share",
        "--max-grad-norm",
        "0.5",
        "--quiet",
        "--out",
        ck,
    ]);
    assert!(t.status.success(), "{}", String::from_utf8_lossy(&t.stderr));
    let out = mhs(&["checkpoint", "info", ck]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("ppo.max_grad_norm      0.5"), "{text}");
    assert!(
        text.contains(
            "reproduce      mhs-des train --recipe paper --episodes 2 --share --per-storage"
        ),
        "{text}"
    );
    let json = mhs(&["checkpoint", "info", "--json", ck]);
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(v["config"]["ppo"]["max_grad_norm"], 0.5);
    // It moves to ring4 only when asked.
    refuses(
        &["run", "--layout", "layouts/ring4.ron", "--policy", ck],
        "--other-layout",
    );
    let moved = mhs(&[
        "run",
        "--layout",
        "layouts/ring4.ron",
        "--policy",
        ck,
        "--other-layout",
    ]);
    assert!(
        moved.status.success(),
        "{}",
        String::from_utf8_lossy(&moved.stderr)
    );
    assert!(String::from_utf8_lossy(&moved.stderr).contains("trained on \"three_loop\""));
    refuses(&["checkpoint", "info", "layouts/tiny.ron"], "tiny.ron");
}

/// `tune --junction` scores the grid with that junction policy, says which
/// in the file it writes, and refuses an incoming heuristic there.
#[test]
fn tune_takes_the_junction_policy_it_is_tuned_for() {
    refuses(
        &[
            "tune",
            "--heuristic",
            "medium",
            "--junction",
            "high",
            "--dry-run",
        ],
        "decides for Incoming agents",
    );
    let tmpd = tempfile::tempdir().unwrap();
    let dir = tmpd.path();
    let d = dir.to_str().unwrap();
    let out = mhs(&[
        "tune",
        "--layout",
        "layouts/tiny.ron",
        "--hours",
        "0.05",
        "--heuristic",
        "medium",
        "--seeds",
        "2",
        "--junction",
        "junction-random",
        "--out-dir",
        d,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.join("medium.ron")).unwrap();
    assert!(text.contains("junctions: junction-random"), "{text}");
}

#[test]
fn policy_word_errors_suggest_and_list_incoming_and_junction_words_apart() {
    refuses(&["run", "--policy", "hihg"], "(did you mean high?)");
    refuses(&["run", "--junction", "rul"], "(did you mean rule?)");
    refuses(
        &["eval", "--policies", "high,mediun"],
        "(did you mean medium?)",
    );
    let err = String::from_utf8_lossy(&mhs(&["run", "--policy", "hihg"]).stderr).into_owned();
    let (incoming, junction) = err
        .split_once("junction policies are")
        .unwrap_or_else(|| panic!("junction words listed apart: {err}"));
    assert!(incoming.contains("incoming policies are"), "{err}");
    assert!(
        !incoming.contains("junction-random") && junction.contains("junction-random"),
        "{err}"
    );
    // A far miss gets the lists but no guess.
    let far = String::from_utf8_lossy(&mhs(&["run", "--policy", "qqqqqq"]).stderr).into_owned();
    assert!(!far.contains("did you mean"), "{far}");
    // A path that is not there is a missing file, not an unknown word.
    refuses(
        &["run", "--policy", "policies/nothere.ron"],
        "no such policy file \"policies/nothere.ron\"",
    );
    refuses(
        &["eval", "--policies", "high,out/nothere.safetensors"],
        "no such policy file",
    );
}

#[test]
fn a_space_after_a_comma_in_policies_is_accepted() {
    let out = mhs(&[
        "eval",
        "--policies",
        "high, medium",
        "--seeds",
        "2",
        "--hours",
        "0.1",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.lines().any(|l| l.trim_start().starts_with("medium")),
        "{table}"
    );
}

/// The stderr lines of a successful run.
fn wrote_lines(args: &[&str]) -> Vec<String> {
    let out = mhs(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{args:?}: {err}");
    err.lines()
        .filter(|l| l.starts_with("wrote "))
        .map(String::from)
        .collect()
}

#[test]
fn every_output_file_says_wrote_once() {
    let tmpd = tempfile::tempdir().unwrap();
    let p = |name: &str| tmpd.path().join(name).to_str().unwrap().to_string();
    let (csv, json, svg) = (p("e.csv"), p("e.json"), p("e.svg"));
    let lines = wrote_lines(&[
        "eval",
        "--seeds",
        "2",
        "--hours",
        "0.1",
        "--policies",
        "high",
        "--csv",
        &csv,
        "--json",
        &json,
        "--svg",
        &svg,
    ]);
    for f in [&csv, &json, &svg] {
        assert!(lines.contains(&format!("wrote {f}")), "{f}: {lines:?}");
    }
    // The trace's line names the file once and counts the decisions once.
    let (trace, events) = (p("t.csv"), p("ev.csv"));
    let lines = wrote_lines(&[
        "run",
        "--hours",
        "0.1",
        "--trace",
        &trace,
        "--events-out",
        &events,
    ]);
    let t = lines
        .iter()
        .find(|l| l.starts_with(&format!("wrote {trace} (")))
        .unwrap_or_else(|| panic!("{lines:?}"));
    let rows = std::fs::read_to_string(&trace).unwrap().lines().count() - 1;
    assert_eq!(t.matches(&format!("{rows} decisions")).count(), 1, "{t}");
    assert_eq!(t.matches("decisions").count(), 1, "{t}");
    let ev_rows = std::fs::read_to_string(&events).unwrap().lines().count() - 1;
    assert!(
        lines.contains(&format!("wrote {ev_rows} events to {events}")),
        "{lines:?}"
    );
}

#[cfg(feature = "marl")]
#[test]
fn train_says_the_room_first_and_a_resume_counts_only_what_it_ran() {
    let tmpd = tempfile::tempdir().unwrap();
    let out = tmpd.path().join("r.safetensors");
    let args = [
        "train",
        "--layout",
        "layouts/ring4.ron",
        "--out",
        out.to_str().unwrap(),
        "--warm-iters",
        "2",
        "--fine-iters",
        "1",
        "--population",
        "4",
        "--elite",
        "2",
        "--train-seeds",
        "2",
        "--test-seeds",
        "2",
        "--eval-seeds",
        "2",
    ];
    let first = mhs(&args);
    let err = String::from_utf8_lossy(&first.stderr);
    assert!(first.status.success(), "{err}");
    let room = err.lines().next().unwrap_or_default();
    assert!(
        room.starts_with("room: tuned High moves") && room.contains("% of its capacity bound"),
        "{err}"
    );
    assert!(err.contains("searched 42 episodes on ring4"), "{err}");
    // The log of the finished run holds its 3 iterations x 4 x 2 episodes.
    let again = mhs(&[&args[..], &["--resume"]].concat());
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(
        err.contains("searched 18 episodes on ring4") && err.contains("(24 more read from the log"),
        "{err}"
    );
    let quiet = mhs(&[&args[..], &["--quiet"]].concat());
    assert!(!String::from_utf8_lossy(&quiet.stderr).contains("room:"));
}

#[test]
fn every_command_names_the_line_of_a_layout_problem() {
    // One loader (Plant::load_with) serves them all: a graph problem found
    // when compiling points at the line that defines the node.
    let f = "tests/layouts/unreachable.ron";
    for args in [
        &["run", "--layout", f][..],
        &["eval", "--layout", f, "--seeds", "2"],
        &["analyze", "--layout", f, "--seeds", "2"],
        &[
            "sweep",
            "--layout",
            f,
            "--set",
            "pallets=10",
            "--seeds",
            "2",
        ],
        &["tune", "--layout", f, "--seeds", "2", "--dry-run"],
        &["layout", "check", f],
        &[
            "calibrate",
            "--layout",
            f,
            "--free",
            "pallets=1..2",
            "--target",
            "no.ron",
            "--out",
            "no_out.ron",
        ],
    ] {
        refuses(args, "line 21: loops[1].nodes[1]: S2 cannot reach I1");
    }
}
