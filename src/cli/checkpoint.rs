//! `mhs-des checkpoint info FILE`: what a MARL checkpoint is, how it was
//! trained (every field of its stored configuration) and the `train` line
//! that reproduces it.

use crate::decision::AgentClass;
use crate::marl::checkpoint::{Checkpoint, Meta};
use crate::marl::net::NetSpec;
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
            let ck = Checkpoint::load(file)?;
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
            spec.obs_len,
            spec.n_actions(class),
            h = spec.hidden
        ),
    }
}

/// The text `checkpoint info` prints.
pub fn info_text(origin: &str, m: &Meta, spec: &NetSpec) -> String {
    let params: usize = spec
        .var_shapes()
        .values()
        .map(|s| s.iter().product::<usize>())
        .sum();
    let mut s = String::new();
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
            m.n_incoming, m.incoming_actions, m.n_junction, m.junction_actions, m.obs_len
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
            spec.obs_len,
            h = spec.hidden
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
    row(
        "moves",
        match m.per_storage {
            Some(_) if !m.hybrid && (m.share || m.n_incoming == 1) => {
                "to other plants with the same number of junctions (--other-layout)".into()
            }
            Some(_) if !m.hybrid => format!(
                "to other plants with {} incoming agents and the same number of junctions (--other-layout)",
                m.n_incoming
            ),
            _ => "to plants of the same sizes, e.g. sweep points of its own (--other-layout)".into(),
        },
    );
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
                c.command_line(),
                m.layout
            );
        }
    }
    s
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
