//! The `marker-mocap` command: parse arguments, call the library, log one error line.
//!
//! Exit status: 0 done (or stopped by SIGTERM/SIGINT/SIGHUP), 2 an error (a bad config, a
//! missing file, a device that is there but cannot be used; one that is not there yet is
//! waited for): the systemd unit does not restart on 2
//! (`RestartPreventExitStatus=2`), so a config error shows in the journal instead of
//! hiding in a restart loop.

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    marker_mocap::run::logger::init();
    let cli = marker_mocap::run::cli::Cli::parse();
    match marker_mocap::run::cli::try_main(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            log::error!("{e}");
            ExitCode::from(2)
        }
    }
}
