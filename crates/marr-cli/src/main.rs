//! The `marr` command: a thin shell over the `marr` library (argument parsing, file I/O,
//! progress and reports; no algorithm lives here).

/// `println!` that returns an error instead of panicking when stdout is closed (Rust ignores
/// SIGPIPE, so `println!` into a closed pipe would panic); use inside functions returning
/// `anyhow::Result`.
macro_rules! outln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($t)*)?
    }};
}

/// `print!` counterpart of `outln!`.
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        write!(std::io::stdout().lock(), $($t)*)?
    }};
}

mod args;
mod commands;
mod progress;

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = args::Cli::parse();
    match commands::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        // `marr ... | head`: the reader closed the pipe; stop quietly as `cat` does.
        Err(e) if is_broken_pipe(&e) => std::process::ExitCode::SUCCESS,
        Err(e) if e.downcast_ref::<commands::Exit>().is_some() => {
            let code = e
                .downcast_ref::<commands::Exit>()
                .map(|x| x.code)
                .unwrap_or(1);
            let msg = commands::chain(&e);
            if !msg.is_empty() {
                eprintln!("{msg}");
            }
            std::process::ExitCode::from(code)
        }
        Err(e) => {
            eprintln!("error: {}", commands::chain(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// Whether the error is a write to a closed pipe.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
