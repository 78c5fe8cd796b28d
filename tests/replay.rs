//! The replay page (`run --replay`) in a real browser: headless Chromium
//! opens it at t = 1800 s, and the numbers the page shows must be the
//! engine's for a run that ends at that tick (`run --hours 0.5 --json`, the
//! same seed and policies); the page logs nothing to the console; a
//! screenshot shows the plant with pallets on it.
//!
//! Without Chromium on PATH (or `MHS_CHROMIUM`) these tests print why and
//! pass, unless `MHS_REQUIRE_BROWSER=1` (as `.ci/run` sets), where they fail.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_mhs-des");

fn chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("MHS_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    for dir in std::env::split_paths(&path) {
        for name in ["chromium", "chromium-browser", "google-chrome"] {
            let p = dir.join(name);
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

/// The browser, or None after saying why these tests do not run.
fn browser_or_skip() -> Option<PathBuf> {
    let found = chromium();
    if found.is_none() {
        let required = std::env::var("MHS_REQUIRE_BROWSER").is_ok_and(|v| v == "1");
        assert!(
            !required,
            "MHS_REQUIRE_BROWSER=1 but no chromium on PATH: install it (apt-get install chromium) or set MHS_CHROMIUM"
        );
        eprintln!("SKIPPED: no chromium on PATH (set MHS_CHROMIUM, or MHS_REQUIRE_BROWSER=1 to make this a failure)");
    }
    found
}

fn mhs(args: &[&str]) -> std::process::Output {
    let out = Command::new(BIN).args(args).output().expect("run mhs-des");
    assert!(
        out.status.success(),
        "mhs-des {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs headless Chromium on `page#fragment` with `extra` flags: (stdout,
/// stderr).
fn browse(chrome: &Path, page: &Path, fragment: &str, extra: &[&str]) -> (String, String) {
    let profile = tempfile::tempdir().expect("temp dir");
    let url = format!("file://{}#{fragment}", page.display());
    let out = Command::new(chrome)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            "--enable-logging=stderr",
            "--v=0",
            "--virtual-time-budget=4000",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .args(extra)
        .arg(url)
        .output()
        .expect("start chromium");
    assert!(out.status.success(), "chromium failed: {out:?}");
    (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Console messages (errors, warnings, logs) the page produced.
fn console_lines(stderr: &str) -> Vec<&str> {
    stderr.lines().filter(|l| l.contains("CONSOLE")).collect()
}

/// The text after `marker` up to the next `<` or `"`.
fn after<'a>(dom: &'a str, marker: &str) -> &'a str {
    let i = dom
        .find(marker)
        .unwrap_or_else(|| panic!("{marker} not in the page"))
        + marker.len();
    let rest = &dom[i..];
    &rest[..rest.find(['<', '"']).unwrap_or(rest.len())]
}

/// Checks every point's counters in the page's table against the engine's.
fn check_points(dom: &str, kpis: &Value) {
    let points = kpis["points"].as_array().expect("points");
    for p in points {
        let name = p["name"].as_str().expect("name");
        let row_at = dom
            .find(&format!("<tr data-point=\"{name}\">"))
            .unwrap_or_else(|| panic!("no row for {name}"));
        let row = &dom[row_at..row_at + dom[row_at..].find("</tr>").expect("row end")];
        for f in [
            "completions",
            "retrievals",
            "max_buffer",
            "mean_buffer",
            "busy",
            "blocked",
            "starved",
        ] {
            let shown: f64 = after(row, &format!("data-k=\"{f}\" data-v=\""))
                .parse()
                .expect("a number");
            let engine = p[f].as_f64().expect("a number");
            assert_eq!(shown, engine, "{name}.{f} at t = 1800 s");
        }
    }
}

/// Decodes a PNG and checks it is a drawing with pallets on it: many
/// colours, mostly not background, and dots in the loaded-to-storage blue.
fn check_screenshot(png_path: &Path) {
    let decoder = png::Decoder::new(std::fs::File::open(png_path).expect("screenshot"));
    let mut reader = decoder.read_info().expect("a PNG");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("a frame");
    let ch = info.color_type.samples();
    assert!(ch >= 3, "colour screenshot");
    let px: Vec<&[u8]> = buf[..info.buffer_size()].chunks(ch).collect();
    let colours: std::collections::HashSet<[u8; 3]> = px
        .iter()
        .map(|p| [p[0] & 0xf0, p[1] & 0xf0, p[2] & 0xf0])
        .collect();
    let inked = px
        .iter()
        .filter(|p| p[0] < 200 || p[1] < 200 || p[2] < 200)
        .count();
    let blue = px.iter().filter(|p| p[..3] == [0x1f, 0x5f, 0xbf]).count();
    eprintln!(
        "screenshot {}x{}: {} colours, {:.1} % inked, {blue} pallet-blue pixels",
        info.width,
        info.height,
        colours.len(),
        100.0 * inked as f64 / px.len() as f64
    );
    assert!(colours.len() > 30, "too few colours: a blank page?");
    assert!(inked * 50 > px.len(), "almost nothing drawn");
    assert!(blue > 20, "no loaded pallets drawn");
}

/// Writes a replay of `layout`, opens it at t = 1800 s, and compares the
/// page's numbers with `run --hours 0.5 --json`.
fn replay_matches_engine(layout: &str, seed: &str) {
    let Some(chrome) = browser_or_skip() else {
        return;
    };
    let dir = tempfile::tempdir().expect("temp dir");
    let page = dir.path().join("replay.html");
    let base = ["run", "--layout", layout, "--seed", seed];
    mhs(&[&base[..], &["--replay", page.to_str().expect("utf-8")]].concat());
    let size = std::fs::metadata(&page).expect("replay written").len();
    let half = mhs(&[&base[..], &["--hours", "0.5", "--json"]].concat());
    let kpis: Value = serde_json::from_slice(&half.stdout).expect("run --json");

    let (dom, log) = browse(&chrome, &page, "t=1800", &["--dump-dom"]);
    assert!(
        console_lines(&log).is_empty(),
        "console: {:?}",
        console_lines(&log)
    );
    assert_eq!(after(&dom, "data-ready=\""), "1");
    assert_eq!(after(&dom, "data-t=\""), "1800");
    let tp: u64 = after(&dom, "id=\"throughput\">").parse().expect("count");
    assert_eq!(tp, kpis["throughput"].as_u64().expect("throughput"));
    let backlog: u64 = after(&dom, "id=\"backlog\">").parse().expect("count");
    assert_eq!(backlog, kpis["order_backlog"].as_u64().expect("backlog"));
    check_points(&dom, &kpis);
    eprintln!(
        "{layout}: replay {:.2} MB, loaded in {} ms, throughput {tp} at t = 1800 s",
        size as f64 / 1e6,
        after(&dom, "data-load-ms=\"")
    );
    assert!(size <= 10_000_000, "an hour's replay is {size} bytes");

    let shot = dir.path().join("shot.png");
    let arg = format!("--screenshot={}", shot.display());
    browse(&chrome, &page, "t=1800", &[&arg, "--window-size=1400,1100"]);
    check_screenshot(&shot);
}

#[test]
fn three_loop_replay_shows_the_engines_numbers() {
    replay_matches_engine("layouts/three_loop.ron", "3");
}

#[test]
fn ring_replay_shows_the_engines_numbers() {
    replay_matches_engine("layouts/ring4.ron", "1");
}

/// The console check above can fail: a page with a script error is caught.
#[test]
fn console_errors_are_caught() {
    let Some(chrome) = browser_or_skip() else {
        return;
    };
    let dir = tempfile::tempdir().expect("temp dir");
    let page = dir.path().join("bad.html");
    std::fs::write(
        &page,
        "<!DOCTYPE html><html><head><link rel=\"icon\" href=\"data:,\"></head><body><script>notDefined();</script></body></html>",
    )
    .expect("write");
    let (_, log) = browse(&chrome, &page, "t=0", &["--dump-dom"]);
    assert_eq!(console_lines(&log).len(), 1, "{log}");
}
