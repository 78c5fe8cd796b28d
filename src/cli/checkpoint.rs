//! `mhs-des checkpoint info FILE`: what a MARL checkpoint is, how it was
//! trained (every field of its stored configuration) and the `train` line
//! that reproduces it.

use super::train::flags::command_line;
use crate::decision::AgentClass;
use crate::learn::checkpoint::{Checkpoint, Meta, Skeleton};
use crate::learn::mappo::checkpoint::{is_mappo, MappoModel};
use crate::learn::net::NetSpec;
use crate::learn::search::model::ScorerModel;
use anyhow::Result;
use std::fmt::Write as _;
use std::path::PathBuf;

/// Checkpoint subcommands.
#[derive(clap::Subcommand, Debug)]
pub enum CheckpointCommand {
    /// Print a checkpoint's networks, training record and configuration
    /// (checked: the file's checksum is verified).
    Info {
        /// The .safetensors file.
        file: PathBuf,
        /// Print the metadata as JSON instead.
        #[arg(long)]
        json: bool,
    },
}

/// Runs a checkpoint subcommand.
pub fn checkpoint_cmd(c: &CheckpointCommand) -> Result<()> {
    match c {
        CheckpointCommand::Info { file, json } => {
            // One read of the file, whichever kind of checkpoint it is.
            let bytes = match ScorerModel::load_if_scorer(file)? {
                Ok(m) => {
                    if *json {
                        println!("{}", serde_json::to_string_pretty(&m.meta)?);
                    } else {
                        print!("{}", scorer_info_text(&file.display().to_string(), &m));
                    }
                    return Ok(());
                }
                Err(bytes) => bytes,
            };
            if is_mappo(&bytes) {
                let m = MappoModel::from_bytes(&bytes, &file.display().to_string())?;
                if *json {
                    println!("{}", serde_json::to_string_pretty(&m.meta)?);
                } else {
                    print!("{}", mappo_info_text(&file.display().to_string(), &m));
                }
                return Ok(());
            }
            let ck = Checkpoint::from_bytes(&bytes, &file.display().to_string())?;
            if *json {
                println!("{}", serde_json::to_string_pretty(&ck.meta)?);
            } else {
                print!(
                    "{}",
                    info_text(&file.display().to_string(), &ck.meta, &ck.nets.spec)
                );
            }
            Ok(())
        }
    }
}

/// The plants a checkpoint serves, from its [`Skeleton`] (if it has one).
fn serves_text(layout: &str, skeleton: Option<&Skeleton>) -> String {
    match skeleton {
        Some(k) => format!(
            "any plant with these {} incoming points, {} storages, {} outgoing points and {} junctions ({}...): every what-if variant of {layout}; rates, demand, pallets, buffers, speeds and caps may differ",
            k.incoming.len(),
            k.storages.len(),
            k.outgoing.len(),
            k.junctions.len(),
            k.storages[..k.storages.len().min(3)].join(", ")
        ),
        None => format!("what-if variants of {layout} (same name and sizes; this file predates the recorded points list)"),
    }
}

/// The `layout` and `serves` rows of a search or MAPPO checkpoint.
fn plant_rows(
    layout: &str,
    hash: &str,
    structure: &str,
    skeleton: Option<&Skeleton>,
) -> [(&'static str, String); 2] {
    [
        (
            "layout",
            format!("{layout} (hash {hash}, structure {structure})"),
        ),
        ("serves", serves_text(layout, skeleton)),
    ]
}

/// One comparison with a tuned heuristic, as `checkpoint info` prints it.
fn comparison_text(x: &crate::learn::search::model::Comparison) -> String {
    format!(
        "{:+.2} % [{:+.2}, {:+.2}] paired, {}/{} W/L, median ratio {:.4}, means {:.1} vs {:.1} ({} seeds from {})",
        x.paired_pct, x.ci[0], x.ci[1], x.wins, x.losses, x.median_ratio, x.mean, x.base_mean, x.seeds, x.seed_base
    )
}

/// A MAPPO checkpoint's networks in words: both actors and the critic.
fn mappo_networks(
    meta: &crate::learn::mappo::checkpoint::MappoMeta,
) -> [(&'static str, String); 3] {
    let z = &meta.sizes;
    let own = |who: &str| match z.agent_bias {
        true => format!(" + a bias of its own per {who}"),
        false => String::new(),
    };
    [
        (
            "incoming actor",
            format!(
                "one shared: per reachable storage, logit beta * warm_pick + MLP {}-{h}-{h}-1 (tanh) of its row{}; row = {}",
                meta.incoming_features.len(),
                own("storage"),
                meta.incoming_features.join(", "),
                h = z.actor_hidden
            ),
        ),
        (
            "junction actor",
            format!(
                "one shared: logit of crossing beta * rule_sign + MLP {}-{h}-{h}-1 (tanh){}; row = {}",
                meta.junction_features.len(),
                own("junction"),
                meta.junction_features.join(", "),
                h = z.actor_hidden
            ),
        ),
        (
            "critic",
            format!(
                "centralised, {}, {}-{h}-{h}-1 (tanh) on the global state (training only)",
                if z.separate_critic {
                    "one per class"
                } else {
                    "one for both classes"
                },
                z.global,
                h = z.critic_hidden
            ),
        ),
    ]
}

/// How a MAPPO checkpoint's actors play, in words: the warm start they
/// read, the classes that learned, the training assistant.
fn mappo_play(meta: &crate::learn::mappo::checkpoint::MappoMeta) -> [(&'static str, String); 3] {
    use crate::learn::mappo::{Learn, Warm};
    let c = &meta.config;
    [
        (
            "warm start",
            match &meta.warm {
                Warm::None => "none (from scratch: near-uniform actors)".into(),
                w => format!("tuned {} ({w:?})", meta.warm_word),
            },
        ),
        (
            "learns",
            match c.learn {
                Learn::Both => "incoming agents and junctions".into(),
                Learn::Incoming => "incoming agents (junctions follow the junction rule)".into(),
            },
        ),
        (
            "assistant",
            if c.assist == "none" {
                "none".to_string()
            } else {
                format!(
                    "{} on each learning agent's odd decisions in training (`eval --assist` evaluates with it)",
                    c.assist
                )
            },
        ),
    ]
}

/// One update's diagnostics of a MAPPO curve in words.
fn curve_row_text(c: &crate::learn::mappo::train::CurveRow) -> String {
    let st = &c.stats;
    format!(
        "{}: train {:.1}, approx KL {:.5}/{:.5}, clip fraction {:.3}/{:.3}, entropy {:.3}/{:.3}, explained variance {:.2}/{:.2} (incoming/junction), value loss {:.4}, decisions {}/{}",
        c.update,
        c.train_throughput,
        st.approx_kl[0],
        st.approx_kl[1],
        st.clip_frac[0],
        st.clip_frac[1],
        st.entropy[0],
        st.entropy[1],
        st.explained_variance[0],
        st.explained_variance[1],
        st.value_loss,
        st.decisions[0],
        st.decisions[1]
    )
}

/// The text `checkpoint info` prints for a MAPPO recipe checkpoint: the
/// recipe, the networks and what they read, the warm start and how the
/// actors are served, every setting, the selection, the held-out report,
/// the learning curve's diagnostics at its start and end.
pub fn mappo_info_text(origin: &str, m: &MappoModel) -> String {
    let meta = &m.meta;
    let mut s = String::new();
    let mut row = |k: &str, v: String| {
        let _ = writeln!(s, "{k:<22} {v}");
    };
    row("file", origin.to_string());
    row("format", meta.format.clone());
    row(
        "recipe",
        format!(
            "{} (multi-agent PPO on the plant's events; docs/training.md)",
            meta.recipe
        ),
    );
    let rows = plant_rows(
        &meta.layout,
        &meta.layout_hash,
        &meta.structure_hash,
        meta.skeleton.as_ref(),
    );
    for (k, v) in rows {
        row(k, v);
    }
    row("version", meta.version.clone());
    for (k, v) in mappo_networks(meta) {
        row(k, v);
    }
    row("reads", meta.observation.clone());
    for (k, v) in mappo_play(meta) {
        row(k, v);
    }
    row("served", format!("{:?}", meta.serve).to_ascii_lowercase());
    let v = serde_json::to_string(&meta.config)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
    if let Some(v) = v {
        let mut lines = Vec::new();
        flatten("", &v, &mut lines);
        for (k, v) in lines {
            row(&format!("config.{k}"), v);
        }
    }
    let r = &meta.record;
    row(
        "kept",
        format!(
            "update {} {} (selection mean {:.1}; the warm start: greedy {:.1}, sampled {:.1})",
            r.kept.update,
            r.kept.serve.word(),
            r.kept.mean,
            r.candidates.first().map_or(f64::NAN, |c| c.mean),
            r.candidates.get(1).map_or(f64::NAN, |c| c.mean)
        ),
    );
    if let Some(a) = &r.arms {
        let each: Vec<String> = a
            .runs
            .iter()
            .enumerate()
            .map(|(i, (e, c))| {
                let mark = if i == a.kept { ", kept" } else { "" };
                format!(
                    "entropy {e}: update {} {} {:.1}{mark}",
                    c.update,
                    c.serve.word(),
                    c.mean
                )
            })
            .collect();
        row("arms", each.join("; "));
    }
    row("episodes", r.episodes.to_string());
    for x in &r.held_out {
        row(&format!("held-out vs {}", x.against), comparison_text(x));
    }
    for (what, c) in [
        ("first update", r.curve.first()),
        ("last update", r.curve.last()),
    ] {
        if let Some(c) = c {
            row(what, curve_row_text(c));
        }
    }
    row("checksum", format!("{} (verified)", meta.checksum));
    row(
        "reproduce",
        format!(
            "{} --layout <the {} layout>",
            command_line(&meta.config),
            meta.layout
        ),
    );
    s
}

/// How a generalist's weights become a plant's biases and thresholds.
fn generalist_biases(meta: &crate::learn::search::model::ScorerMeta) -> String {
    use crate::env::features::{JUNCTION_FACTS, STORAGE_FACTS};
    if meta.shape.facts {
        format!(
            "each storage's bias from its static facts {}, each junction's threshold from its {}",
            STORAGE_FACTS.join(", "),
            JUNCTION_FACTS.join(", ")
        )
    } else {
        "one storage bias, one junction threshold for all".into()
    }
}

/// What plants a scorer checkpoint is for: a generalist's training plants,
/// or the layout and the plants it serves.
fn scorer_plant_rows(
    meta: &crate::learn::search::model::ScorerMeta,
) -> Vec<(&'static str, String)> {
    match &meta.family {
        Some(plants) => vec![
            (
                "trained on",
                format!("{} plants: {}", plants.len(), plants.join(", ")),
            ),
            (
                "serves",
                format!(
                    "any plant: a generalist, nothing plant-sized in its weights ({})",
                    generalist_biases(meta)
                ),
            ),
        ],
        None => plant_rows(
            &meta.layout,
            &meta.layout_hash,
            &meta.structure_hash,
            meta.skeleton.as_ref(),
        )
        .to_vec(),
    }
}

/// The text `checkpoint info` prints for rule-shaped actors: the recipe
/// and every setting, the features and what they read, the plant, and the
/// record of selection and held-out comparisons.
pub fn scorer_info_text(origin: &str, m: &ScorerModel) -> String {
    let meta = &m.meta;
    let sh = meta.shape;
    let mut s = String::new();
    let mut row = |k: &str, v: String| {
        let _ = writeln!(s, "{k:<22} {v}");
    };
    row("file", origin.to_string());
    row("format", meta.format.clone());
    row(
        "recipe",
        format!(
            "{} (rule-shaped actors, cross-entropy search; docs/results.md)",
            meta.recipe
        ),
    );
    for (k, v) in scorer_plant_rows(meta) {
        row(k, v);
    }
    row("version", meta.version.clone());
    row(
        "parameters",
        format!(
            "{} ({} storages, {} junctions, residual width {})",
            sh.dim(),
            sh.storages,
            sh.junctions,
            sh.hidden
        ),
    );
    row("incoming actors", format!("one shared: argmin over reachable storages of bias[s] + w . f(s) + {h}-wide ReLU residual of f(s); f = {}", meta.incoming_features.join(", "), h = sh.hidden));
    row("junction actors", format!("one shared: cross when g0 + w . g[1..] + {h}-wide ReLU residual of g > theta[j]; g = {}", meta.junction_features.join(", "), h = sh.hidden));
    row("reads", meta.observation.clone());
    let c = &meta.config;
    for (k, v) in [
        ("hidden", c.hidden.to_string()),
        ("warm_iters", c.warm_iters.to_string()),
        ("fine_iters", c.fine_iters.to_string()),
        ("population", c.population.to_string()),
        ("elite", c.elite.to_string()),
        (
            "train_seeds",
            format!("{} from {}", c.train_seeds, c.train_seed_base),
        ),
        (
            "select_seeds",
            format!("{} from {}", c.select_seeds, c.select_seed_base),
        ),
        (
            "test_seeds",
            format!("{} from {}", c.test_seeds, c.test_seed_base),
        ),
        ("seed", c.seed.to_string()),
        ("unpaired", c.unpaired.to_string()),
        ("fine_width", c.fine_width.to_string()),
        ("residual_width", c.residual_width.to_string()),
    ] {
        row(&format!("config.{k}"), v);
    }
    let r = &meta.record;
    row(
        "selected",
        format!(
            "{} (selection means: {})",
            r.selected,
            r.selection_means
                .iter()
                .map(|(n, v)| format!("{n} {v:.1}"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    );
    for (what, list) in [("selection", &r.selection), ("held-out", &r.held_out)] {
        for x in list.iter() {
            row(&format!("{what} vs {}", x.against), comparison_text(x));
        }
    }
    row("checksum", format!("{} (verified)", meta.checksum));
    let plants = match &meta.family {
        Some(p) => format!("--family <the layouts of {}>", p.join(", ")),
        None => format!("--layout <the {} layout>", meta.layout),
    };
    row("reproduce", format!("{} {plants}", command_line(c)));
    s
}

/// An actor's shape in words, e.g. `per agent, 45-64-64-20`.
fn actors(spec: &NetSpec, class: AgentClass) -> String {
    if !spec.learns(class) {
        return match class {
            AgentClass::Incoming => "none (the assistant decides)".into(),
            AgentClass::Junction => "none (the junction rule decides)".into(),
        };
    }
    let who = if spec.share {
        "one shared"
    } else {
        "one per agent"
    };
    let n = spec.n_actors(class);
    match (spec.is_per_storage(class), spec.per_storage) {
        (true, Some(p)) => format!(
            "{n} ({who}), per-storage: {f}-{h}-{h}-1 on each storage's row, softmax over storages",
            f = p.features,
            h = p.hidden
        ),
        _ => format!(
            "{n} ({who}), {}-{h}-{h}-{}",
            spec.shape.obs_len,
            spec.n_actions(class),
            h = spec.shape.hidden
        ),
    }
}

/// The text `checkpoint info` prints.
pub fn info_text(origin: &str, m: &Meta, spec: &NetSpec) -> String {
    let mut s = String::new();
    summary_rows(&mut s, origin, m, spec);
    config_lines(&mut s, m);
    s
}

/// The rows above the configuration: checksum, origin, sizes, networks,
/// selection and where the checkpoint moves.
fn summary_rows(s: &mut String, origin: &str, m: &Meta, spec: &NetSpec) {
    let params: usize = spec
        .var_shapes()
        .values()
        .map(|s| s.iter().product::<usize>())
        .sum();
    let checksum = match &m.checksum {
        Some(c) => format!("{c}, verified"),
        None => "none recorded (an older file; loaded unverified)".into(),
    };
    let _ = writeln!(s, "{origin}: MARL checkpoint, format {}", m.format);
    let mut row = |k: &str, v: String| {
        let _ = writeln!(s, "  {k:<14} {v}");
    };
    row("checksum", checksum);
    row(
        "trained on",
        format!(
            "{} (layout hash {}{})",
            m.layout,
            m.layout_hash,
            m.structure_hash
                .as_deref()
                .map(|h| format!(", structure {h}"))
                .unwrap_or_default()
        ),
    );
    row("serves", serves_text(&m.layout, m.skeleton.as_ref()));
    row(
        "by",
        m.version
            .as_deref()
            .map(|v| format!("mhs-des {v}"))
            .unwrap_or_else(|| "(not recorded)".into()),
    );
    row(
        "agents",
        format!(
            "{} incoming ({} actions), {} junction ({} actions); observation {} numbers",
            m.shape.n_incoming,
            m.shape.incoming_actions,
            m.shape.n_junction,
            m.shape.junction_actions,
            m.shape.obs_len
        ),
    );
    row("incoming", actors(spec, AgentClass::Incoming));
    row("junctions", actors(spec, AgentClass::Junction));
    row(
        "critics",
        format!(
            "{} ({}), {}-{h}-{h}-1",
            spec.critic.word(),
            spec.critic_names().join(", "),
            spec.shape.obs_len,
            h = spec.shape.hidden
        ),
    );
    row("parameters", params.to_string());
    row("assistant", m.assist.clone());
    row(
        "selected",
        format!(
            "episode {}, mean evaluation throughput {:.1} on {} seeds (non-assisted)",
            m.episodes, m.eval_score, m.eval_seeds
        ),
    );
    row("moves", moves(m));
}

/// Which plants the checkpoint can be served on.
fn moves(m: &Meta) -> String {
    match m.per_storage {
            Some(_) if !m.hybrid && (m.share || m.shape.n_incoming == 1) => {
                "to other plants with the same number of junctions (--other-layout)".into()
            }
            Some(_) if !m.hybrid => format!(
                "to other plants with {} incoming agents and the same number of junctions (--other-layout)",
                m.shape.n_incoming
            ),
            _ => "to plants of the same sizes, e.g. sweep points of its own (--other-layout)".into(),
        }
}

/// The recorded training configuration and the command that reproduces it.
fn config_lines(s: &mut String, m: &Meta) {
    match &m.config {
        None => {
            let _ = writeln!(
                s,
                "  configuration  not recorded (trained before checkpoints stored it)"
            );
        }
        Some(c) => {
            let _ = writeln!(s, "  configuration");
            // Through the JSON text, so f32 fields print as written (0.2,
            // not the f64 widening 0.20000000298023224).
            let v = serde_json::to_string(c)
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
            if let Some(v) = v {
                let mut lines = Vec::new();
                flatten("", &v, &mut lines);
                for (k, v) in lines {
                    let _ = writeln!(s, "    {k:<22} {v}");
                }
            }
            let _ = writeln!(
                s,
                "  reproduce      {} --layout <{} layout file> --out FILE",
                command_line(c),
                m.layout
            );
        }
    }
}

/// `a.b`, value pairs of a JSON object, keys in name order.
fn flatten(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, String)>) {
    match v {
        serde_json::Value::Object(map) => {
            for (k, x) in map {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, x, out);
            }
        }
        serde_json::Value::Null => out.push((prefix.to_string(), "none".into())),
        serde_json::Value::String(x) => out.push((prefix.to_string(), x.clone())),
        x => out.push((prefix.to_string(), x.to_string())),
    }
}
