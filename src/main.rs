//! The `mhs-des` command line; everything lives in the library.

use clap::Parser;

fn main() -> anyhow::Result<()> {
    mhs_des::cli::main_with(mhs_des::cli::Cli::parse())
}
