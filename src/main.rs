//! The `mhs-des` command line; everything lives in the library.

fn main() {
    restore_sigpipe();
    let cli = mhs_des::cli::parse();
    if let Err(e) = mhs_des::cli::main_with(cli) {
        // Plain words for people: the whole cause chain, no backtrace.
        eprintln!("error: {e:#}");
        // 130, as a shell reports a Ctrl-C: the run stopped, it did not fail.
        let interrupted = matches!(
            e.downcast_ref::<mhs_des::resume::ResumeError>(),
            Some(mhs_des::resume::ResumeError::Interrupted { .. })
        );
        std::process::exit(if interrupted { 130 } else { 1 });
    }
}

/// Rust ignores SIGPIPE, so writing to a closed pipe (`mhs-des layout check
/// F | head -1`) fails and `println!` panics with "failed printing to
/// stdout". Like other Unix tools, end quietly instead: the default action
/// ends the process by the signal (status 141 in a shell).
fn restore_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first thing in main, before any other thread exists;
    // SIG_DFL is a valid disposition for SIGPIPE.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
