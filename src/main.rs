//! The `mhs-des` command line; everything lives in the library.

use clap::Parser;

fn main() {
    let cli = mhs_des::cli::Cli::parse();
    if let Err(e) = mhs_des::cli::main_with(cli) {
        // Plain words for people: the whole cause chain, no backtrace.
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
