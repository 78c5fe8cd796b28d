//! One-off: re-save a MARL checkpoint in the current format (which adds the
//! tensors' checksum to its metadata), keeping every weight bit for bit, so
//! results do not change. Used once on `policies/marl.safetensors`:
//!
//! ```text
//! cargo run --release --example resave_checkpoint -- policies/marl.safetensors
//! ```

use anyhow::{bail, Context, Result};
use mhs_des::learn::checkpoint::Checkpoint;
use safetensors::SafeTensors;
use std::path::PathBuf;

fn main() -> Result<()> {
    let path = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "policies/marl.safetensors".into()),
    );
    let old_bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
    let c = Checkpoint::from_bytes(&old_bytes, &path.display().to_string())?;
    let new_bytes = c.to_bytes()?;
    // The re-saved file must load (checksum verified) and hold the same
    // tensors, byte for byte, as the old one.
    Checkpoint::from_bytes(&new_bytes, "re-saved")?;
    let (old, new) = (
        SafeTensors::deserialize(&old_bytes)?,
        SafeTensors::deserialize(&new_bytes)?,
    );
    let mut names = old.names();
    names.sort();
    let mut new_names = new.names();
    new_names.sort();
    if names != new_names {
        bail!("tensor names differ after re-saving");
    }
    for name in &names {
        let (a, b) = (old.tensor(name)?, new.tensor(name)?);
        if a.data() != b.data() || a.shape() != b.shape() || a.dtype() != b.dtype() {
            bail!("{name} differs after re-saving");
        }
    }
    c.save(&path)?;
    println!(
        "re-saved {} ({} tensors identical; {} -> {} bytes; checksum {})",
        path.display(),
        names.len(),
        old_bytes.len(),
        new_bytes.len(),
        Checkpoint::from_bytes(&new_bytes, "re-saved")?
            .meta
            .checksum
            .unwrap_or_default()
    );
    Ok(())
}
