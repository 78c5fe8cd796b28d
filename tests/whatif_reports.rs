//! Bottleneck analysis, decision traces, drawings and the what-if commands
//! end to end. SVGs are checked for well-formed markup here; that they show
//! what they claim was checked by eye (docs/what-if.md).

use indicatif::ProgressBar;
use mhs_des::cli::{main_with, Cli};
use mhs_des::decision::AgentClass;
use mhs_des::decision::DispatchPolicy;
use mhs_des::model::plant::Plant;
use mhs_des::policy::Heuristic;
use mhs_des::render::analysis::{
    analysis_json, analysis_svg, analysis_text, binding_text, note_text,
};
use mhs_des::render::draw::{layout_svg, RunUse};
use mhs_des::render::timeline::{read_trace_csv, timeline_svg, write_trace_csv};
use mhs_des::rng::Streams;
use mhs_des::sim::engine::Sim;
use mhs_des::sim::episode::run_episode;
use mhs_des::sim::episode::seeds;
use mhs_des::study::analyze::{analyze, capacity_bound, Load, Note};
use mhs_des::study::eval::Contender;
use mhs_des::study::trace::Tracer;
use std::sync::Arc;

/// High at the incoming points and the junction rule, as `run` uses them.
fn high_and_rule() -> (Box<dyn DispatchPolicy>, Box<dyn DispatchPolicy>) {
    let build = |w: &str, c| Heuristic::parse(w, "three_loop").unwrap().build(c).unwrap();
    (
        build("high", AgentClass::Incoming),
        build("rule", AgentClass::Junction),
    )
}

/// Checks that `svg` is well-formed enough for a browser: one root element,
/// balanced tags, no stray `&` or `<`.
fn assert_well_formed(svg: &str) {
    assert!(svg.starts_with("<?xml"), "no XML declaration");
    let mut stack: Vec<String> = Vec::new();
    let mut rest = svg;
    let mut roots = 0;
    while let Some(i) = rest.find('<') {
        let text = &rest[..i];
        assert!(!text.contains('>'), "stray '>' in text {text:?}");
        for (k, _) in text.match_indices('&') {
            let ent = &text[k..text.len().min(k + 6)];
            assert!(
                ["&amp;", "&lt;", "&gt;", "&quot;", "&#39;"]
                    .iter()
                    .any(|e| ent.starts_with(e)),
                "bad entity {ent:?}"
            );
        }
        let j = rest[i..].find('>').expect("unclosed tag") + i;
        let tag = &rest[i + 1..j];
        assert!(!tag.contains('<'), "'<' inside tag {tag:?}");
        if tag.starts_with('?') {
        } else if let Some(name) = tag.strip_prefix('/') {
            assert_eq!(
                stack.pop().as_deref(),
                Some(name.trim()),
                "mismatched </{name}>"
            );
        } else {
            let name = tag
                .split_whitespace()
                .next()
                .unwrap_or("")
                .trim_end_matches('/');
            if stack.is_empty() {
                roots += 1;
                assert_eq!(name, "svg");
            }
            if !tag.ends_with('/') {
                stack.push(name.to_string());
            }
        }
        rest = &rest[j + 1..];
    }
    assert!(stack.is_empty(), "unclosed {stack:?}");
    assert_eq!(roots, 1);
    assert!(
        !svg.contains("NaN") && !svg.contains("inf\""),
        "non-finite coordinate"
    );
}

fn high() -> Contender {
    Contender::with_rule("high", &Plant::three_loop()).unwrap()
}

#[test]
fn analysis_agrees_with_plain_episodes_and_stays_under_its_bound() {
    let plant = Arc::new(Plant::three_loop());
    let s = seeds(0, 3);
    let a = analyze(
        &plant,
        &high(),
        &s,
        &ProgressBar::hidden(),
        &mhs_des::resume::Cells::none(),
    )
    .unwrap();
    // Instrumentation does not change the episodes.
    let plain: Vec<f64> = s
        .iter()
        .map(|&seed| {
            let (mut i, mut j) = high_and_rule();
            run_episode(&plant, seed, i.as_mut(), j.as_mut()).throughput as f64
        })
        .collect();
    assert_eq!(a.measures.throughput, mhs_des::stats::five_number(&plain));
    assert!(
        a.measures.fraction_of_bound > 0.5 && a.measures.fraction_of_bound <= 1.0,
        "{}",
        a.measures.fraction_of_bound
    );
    assert!(a.measures.bound.per_hour <= a.measures.bound.stations_per_hour);
    for p in &a.measures.points {
        let sum = p.busy + p.blocked + p.starved;
        assert!((0.0..=1.0 + 1e-9).contains(&sum), "{}: {sum}", p.name);
    }
    assert_eq!(a.measures.segments.len(), plant.segments.len());
    assert!(a.measures.segments.iter().all(|g| g.occupancy.len() == 60));
    assert!(!a.findings.binding.is_empty());
    assert!(a
        .findings
        .binding
        .windows(2)
        .all(|w| w[0].score >= w[1].score));
    // Recirculations per point add up to the engine's count.
    let total: f64 = a
        .measures
        .points
        .iter()
        .map(|p| p.recirculations_per_hour)
        .sum();
    let (mut i, mut j) = high_and_rule();
    let mean_recirc: f64 = s
        .iter()
        .map(|&seed| run_episode(&plant, seed, i.as_mut(), j.as_mut()).recirculations as f64)
        .sum::<f64>()
        / s.len() as f64;
    assert!(
        (total - mean_recirc).abs() < 1e-6,
        "{total} vs {mean_recirc}"
    );
    assert_well_formed(&analysis_svg(&a));
}

#[test]
fn findings_point_at_what_they_name_and_the_report_prints_each() {
    // ring4 under High: conveyors among the most loaded, points starved for
    // empties and recirculation, on 2 seeds.
    let plant = Arc::new(Plant::load(std::path::Path::new("layouts/ring4.ron")).unwrap());
    let c = Contender::with_rule("high", &plant).unwrap();
    let a = analyze(
        &plant,
        &c,
        &seeds(0, 2),
        &ProgressBar::hidden(),
        &mhs_des::resume::Cells::none(),
    )
    .unwrap();
    let m = &a.measures;
    for b in &a.findings.binding {
        let (named, score) = match b.load {
            Load::Point { point } => {
                let p = &m.points[point];
                (p.name.clone(), p.busy + p.blocked)
            }
            Load::Junction { junction } => {
                let j = &m.junctions[junction];
                (format!("junction {}", j.name), j.busy + j.blocked)
            }
            Load::Connector {
                junction,
                utilisation,
            } => {
                let j = &m.junctions[junction];
                (
                    format!("connector {}", j.connector),
                    utilisation.max(j.connector_full),
                )
            }
            Load::Conveyor {
                segment,
                utilisation,
            } => {
                let g = &m.segments[segment];
                (
                    format!("loop {} conveyor {}", g.loop_name, g.name),
                    utilisation.max(g.full),
                )
            }
        };
        assert_eq!(named, b.resource);
        assert_eq!(score, b.score, "{}", b.resource);
    }
    assert!(
        (a.findings.binding.iter()).any(|b| matches!(b.load, Load::Conveyor { .. })),
        "{:?}",
        a.findings.binding
    );
    let starved = a.findings.notes.iter().find_map(|n| match n {
        Note::Starved { points } => Some(points),
        _ => None,
    });
    let starved = starved.expect("ring4 starves some point for empties");
    assert!(starved.iter().all(|&i| m.points[i].starved >= 0.1));
    assert!(starved
        .windows(2)
        .all(|w| m.points[w[0]].starved >= m.points[w[1]].starved));
    // The text and the JSON carry the same sentences, in the same order.
    let text = analysis_text(&a);
    let json = serde_json::to_value(analysis_json(&a)).unwrap();
    for (i, b) in a.findings.binding.iter().enumerate() {
        let line = format!("  {}. {}\n", i + 1, binding_text(m, b));
        assert!(text.contains(&line), "{line}");
        assert_eq!(json["binding"][i]["text"], binding_text(m, b));
        assert_eq!(json["binding"][i]["resource"], b.resource.as_str());
    }
    for (i, n) in a.findings.notes.iter().enumerate() {
        assert!(text.contains(&format!("  * {}\n", note_text(m, n))));
        assert_eq!(json["notes"][i]["text"], note_text(m, n));
    }
}

#[test]
fn station_bound_of_three_loop_by_hand() {
    // Goods 4 x 660 = 2640/h < loading 4 x 720; orders 2400/h split
    // 28/22/17/14/11/8 %: O1's 672/h is capped at its 600/h, so shipments
    // <= 600 + 528 + 408 + 336 + 264 + 192 = 2328; storages 20 x 360 = 7200.
    let plant = Plant::three_loop();
    let b = capacity_bound(&plant, 0.0, &[], &[], 1.0);
    assert!(
        (b.stations_per_hour - (2640.0 + 2328.0)).abs() < 1e-6,
        "{b:?}"
    );
}

#[test]
fn trace_has_every_decision_and_the_engines_overrides() {
    let dir = tempfile::tempdir().unwrap();
    let tmp = |n: &str| dir.path().join(n);
    let plant = Arc::new(Plant::three_loop());
    let seed = 5;
    let (mut inc, mut jun) = high_and_rule();
    let mut sim = Sim::new(plant.clone(), seed);
    sim.enable_log();
    let tracer = Tracer::default();
    let mut rng = Streams::new(seed).policy();
    {
        let (mut a, mut b) = (tracer.wrap(inc.as_mut()), tracer.wrap(jun.as_mut()));
        sim.run(&mut a, &mut b, &mut rng);
    }
    let k = sim.kpis();
    let rows = tracer.finish(&plant, &sim.take_log());
    // Tracing changes nothing.
    let (mut inc2, mut jun2) = high_and_rule();
    assert_eq!(run_episode(&plant, seed, inc2.as_mut(), jun2.as_mut()), k);
    assert_eq!(rows.len() as u64, k.decisions.iter().sum::<u64>());
    for (a, n) in k.decisions.iter().enumerate() {
        assert_eq!(
            rows.iter().filter(|r| r.agent as usize == a).count() as u64,
            *n
        );
    }
    let overridden = rows.iter().filter(|r| r.overridden == Some(1)).count() as u64;
    assert_eq!(overridden, k.overrides);
    assert!(rows.windows(2).all(|w| w[0].tick <= w[1].tick));
    assert!(rows.iter().all(|r| r.pallet.is_some()));
    assert!(rows
        .iter()
        .filter(|r| r.class == "incoming")
        .all(|r| r.overridden.is_none() && r.action_name.starts_with('S')));

    let p = tmp("trace.csv");
    write_trace_csv(&rows, &p).unwrap();
    let back = read_trace_csv(&p).unwrap();
    assert_eq!(back, rows);
    let svg = timeline_svg(
        &[("high".into(), rows.clone()), ("again".into(), back)],
        Some((0.0, 300.0)),
    );
    assert_well_formed(&svg);
}

#[test]
fn drawings_are_well_formed_and_use_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let tmp = |n: &str| dir.path().join(n);
    let plant = Plant::three_loop();
    let plain = layout_svg(&plant, None);
    assert_well_formed(&plain);
    for name in ["L1", "S20", "J32", "M12", "O6", "cap 6"] {
        assert!(plain.contains(&format!(">{name}")), "{name} not labelled");
    }
    let p = Arc::new(plant);
    let (mut i, mut j) = high_and_rule();
    let k = run_episode(&p, 1, i.as_mut(), j.as_mut());
    let f = tmp("run.json");
    std::fs::write(&f, serde_json::to_string_pretty(&k).unwrap()).unwrap();
    let run = RunUse::load(&f, &p).unwrap();
    let coloured = layout_svg(&p, Some(&run));
    assert_well_formed(&coloured);
    assert!(coloured.contains("busy share"));
    let s1 = k.points.iter().find(|x| x.name == "S1").unwrap();
    assert!(coloured.contains(&format!("S1 {:.0}%", s1.busy * 100.0)));
    // A run of another plant is refused.
    let tiny = Plant::tiny();
    let mut t = k.clone();
    for (n, pt) in t.points.iter_mut().enumerate() {
        pt.name = format!("X{n}");
    }
    std::fs::write(&f, serde_json::to_string(&t).unwrap()).unwrap();
    assert!(RunUse::load(&f, &tiny).is_err());
    std::fs::write(&f, "{ not json").unwrap();
    let e = RunUse::load(&f, &p).unwrap_err().to_string();
    assert!(e.contains("run --json"), "{e}");
}

fn cli(args: &[&str]) -> anyhow::Result<()> {
    let mut v = vec!["mhs-des"];
    v.extend_from_slice(args);
    main_with(<Cli as clap::Parser>::try_parse_from(v)?)
}

#[test]
fn commands_run_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let tmp = |n: &str| dir.path().join(n);
    let out = |n: &str| tmp(n).display().to_string();
    let tiny = "layouts/tiny.ron";
    cli(&[
        "sweep",
        "--layout",
        tiny,
        "--set",
        "pallets=4..8:2",
        "--set",
        "demand_scale=1,1.5",
        "--policies",
        "high,low",
        "--seeds",
        "4",
        "--quiet",
        "--csv",
        &out("s.csv"),
        "--json",
        &out("s.json"),
        "--svg",
        &out("s.svg"),
        "--x",
        "demand_scale",
    ])
    .unwrap();
    assert_well_formed(&std::fs::read_to_string(tmp("s.svg")).unwrap());
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp("s.json")).unwrap()).unwrap();
    assert_eq!(json["points"].as_array().unwrap().len(), 6);

    cli(&[
        "analyze",
        "--layout",
        tiny,
        "--seeds",
        "3",
        "--quiet",
        "--set",
        "pallets=6",
        "--json",
        &out("a.json"),
        "--csv",
        &out("a.csv"),
        "--svg",
        &out("a.svg"),
    ])
    .unwrap();
    assert_well_formed(&std::fs::read_to_string(tmp("a.svg")).unwrap());

    cli(&[
        "eval",
        "--layout",
        tiny,
        "--policies",
        "low,high",
        "--seeds",
        "5",
        "--quiet",
        "--svg",
        &out("e.svg"),
    ])
    .unwrap();
    let e = std::fs::read_to_string(tmp("e.svg")).unwrap();
    assert_well_formed(&e);
    assert!(e.contains("% paired"));

    cli(&[
        "run",
        "--layout",
        tiny,
        "--seed",
        "2",
        "--trace",
        &out("t.csv"),
        "--trace-svg",
        &out("t.svg"),
    ])
    .unwrap();
    assert_well_formed(&std::fs::read_to_string(tmp("t.svg")).unwrap());
    cli(&[
        "timeline",
        &out("t.csv"),
        &out("t.csv"),
        "--labels",
        "a,b",
        "--svg",
        &out("tl.svg"),
        "--to-s",
        "300",
    ])
    .unwrap();
    assert_well_formed(&std::fs::read_to_string(tmp("tl.svg")).unwrap());

    cli(&["layout", "draw", tiny, "--svg", &out("l.svg")]).unwrap();
    assert_well_formed(&std::fs::read_to_string(tmp("l.svg")).unwrap());
}

#[test]
fn bad_input_is_refused_with_a_clear_message() {
    let msg = |args: &[&str]| format!("{:#}", cli(args).unwrap_err());
    let m = msg(&["sweep", "--set", "pallet=300", "--quiet"]);
    assert!(
        m.contains("unknown parameter \"pallet\"") && m.contains("storage.buffer"),
        "{m}"
    );
    let m = msg(&["sweep", "--set", "pallets=300..700:0"]);
    assert!(m.contains("step must be > 0"), "{m}");
    let m = msg(&["sweep"]);
    assert!(m.contains("nothing to sweep"), "{m}");
    let m = msg(&["sweep", "--set", "pallets=300", "--x", "storage.buffer"]);
    assert!(m.contains("not one of the swept parameters"), "{m}");
    let m = msg(&[
        "sweep",
        "--layout",
        "layouts/tiny.ron",
        "--set",
        "pallets=100,200",
        "--seeds",
        "1",
        "--quiet",
    ]);
    assert!(
        m.contains("every grid point") && m.contains("do not fit"),
        "{m}"
    );
    let m = msg(&["analyze", "--set", "pallets=300,400"]);
    assert!(m.contains("one value per parameter"), "{m}");
    let m = msg(&["timeline", "nope.csv", "--svg", "x.svg"]);
    assert!(m.contains("nope.csv"), "{m}");
}
