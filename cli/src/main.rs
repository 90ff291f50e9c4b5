//! `pss`: point set surfaces from volumes, on OpenCL or the CPU reference.

/// Large blocks on huge pages (fewer page faults: [`pss_core::alloc`]).
#[global_allocator]
static ALLOC: pss_core::alloc::HugePages = pss_core::alloc::HugePages;

/// `eprintln!` that never panics: a closed or full standard error
/// (`2>/dev/full`) loses the message, not the run.
#[macro_export]
macro_rules! note {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

/// How much the commands say on standard error: -1 quiet (`-q`: errors
/// and warnings only), 0 the default (notices, progress, the closing line), 1 verbose
/// (`-v`: also the run's statistics as JSON).
pub static VERBOSITY: std::sync::atomic::AtomicI8 = std::sync::atomic::AtomicI8::new(0);

/// The verbosity `-q` / `-v` set ([`VERBOSITY`]).
pub fn verbosity() -> i8 {
    VERBOSITY.load(std::sync::atomic::Ordering::Relaxed)
}

/// [`note!`] unless `-q`: notices and the closing `wrote ...` line.
#[macro_export]
macro_rules! info {
    ($($t:tt)*) => {{
        if $crate::verbosity() >= 0 {
            $crate::note!($($t)*);
        }
    }};
}

/// `println!` that never panics: `pss bench ... | head` stops reading, the
/// run goes on. Commands whose output is the point (`info`, `devices`) use
/// [`print_checked`] instead.
#[macro_export]
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}

/// Writes `text` to standard output; a failure (`> /dev/full`, a closed
/// pipe) is an error of the command (exit 1), not a panic.
pub fn print_checked(text: &str) -> anyhow::Result<()> {
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .map_err(|e| anyhow::anyhow!("writing to standard output: {e}"))
}

mod bench;
mod cmd;
mod flops;
mod outputs;
mod plot;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "pss",
    version,
    about = "Point set surfaces from volumes and point clouds, on OpenCL (PoCL or a GPU)"
)]
struct Cli {
    /// Errors and warnings only: no notices, progress bars or closing line on standard error.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    /// Also print the run's statistics (as `--stats` writes them) to standard error.
    #[arg(short, long, global = true)]
    verbose: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List OpenCL platforms and devices.
    Devices,
    /// Print dims, spacing, origin, type and value range of a volume.
    #[command(allow_negative_numbers = true)]
    Info(cmd::InfoArgs),
    /// Write an analytic volume with an exact surface.
    #[command(allow_negative_numbers = true)]
    Synth(cmd::SynthArgs),
    /// Project the voxels near a surface onto its point set surface.
    #[command(allow_negative_numbers = true)]
    Extract(cmd::ExtractArgs),
    /// Move every point of a cloud onto its point set surface (MLS projection).
    #[command(allow_negative_numbers = true)]
    Project(cmd::ProjectArgs),
    /// Ray trace a cloud's point set surface, or ray cast a volume's (--iso), to a PNG.
    #[command(allow_negative_numbers = true)]
    Render(cmd::RenderArgs),
    /// Triangle mesh of a volume's or a cloud's point set surface (--marching-cubes: the classic mesh of a volume).
    #[command(allow_negative_numbers = true)]
    Mesh(cmd::MeshArgs),
    /// Convert points between PLY (surfel, 3DGS), glTF (points, discs, instanced discs), XYZ, OBJ and OFF.
    Convert(cmd::ConvertArgs),
    /// Measure throughput (candidates per second), OpenCL against the CPU reference.
    Bench(bench::BenchArgs),
    /// Print a shell completion script: `pss completions bash > /etc/bash_completion.d/pss`.
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
    /// Print the man page of pss (roff), or of one command:
    /// `pss man extract | man -l -`.
    Man {
        /// The command whose page to print [default: pss itself].
        command: Option<String>,
    },
}

/// `pss completions SHELL`: the script clap_complete generates, on stdout.
fn completions(shell: clap_complete::Shell) -> anyhow::Result<()> {
    use clap::CommandFactory;
    let mut out = Vec::new();
    clap_complete::generate(shell, &mut Cli::command(), "pss", &mut out);
    print_checked(&String::from_utf8_lossy(&out))
}

/// `pss man [COMMAND]`: the roff page clap_mangen renders, on stdout.
fn man(command: Option<&str>) -> anyhow::Result<()> {
    use clap::CommandFactory;
    let root = Cli::command();
    let (page, title) = match command {
        None => (root, "pss".to_string()),
        Some(name) => {
            let Some(sub) = root.find_subcommand(name) else {
                let names: Vec<&str> = root.get_subcommands().map(|c| c.get_name()).collect();
                return Err(UserError(format!(
                    "man: no command {name:?} (one of: {})",
                    names.join(", ")
                ))
                .into());
            };
            (
                sub.clone().version(env!("CARGO_PKG_VERSION")),
                format!("pss-{name}"),
            )
        }
    };
    let mut out = Vec::new();
    clap_mangen::Man::new(page).title(title).render(&mut out)?;
    print_checked(&String::from_utf8_lossy(&out))
}

/// An error that is the user's input or options: exit code 2.
#[derive(Debug)]
pub struct UserError(pub String);

impl std::fmt::Display for UserError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UserError {}

/// On SIGINT, SIGTERM or SIGHUP: removes every temporary and spool file, then
/// exits with 128 + the signal (130, 143, 129), as a shell reports it.
fn clean_up_on_signals() {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP]) else {
        return;
    };
    std::thread::spawn(move || {
        if let Some(sig) = signals.forever().next() {
            pss_io::atomic::remove_temporaries();
            note!("pss: interrupted (signal {sig}); no output written");
            // _exit: no atexit handlers (OpenCL runtimes may hold locks)
            signal_hook::low_level::exit(128 + sig);
        }
    });
}

fn main() -> ExitCode {
    // before any thread exists and before OpenCL is touched
    pss_cl::tune_pocl();
    let root = <Cli as clap::CommandFactory>::command();
    let parsed = root.clone().try_get_matches().and_then(|m| {
        let cli = <Cli as clap::FromArgMatches>::from_arg_matches(&m)
            .map_err(|e| e.format(&mut root.clone()))?;
        Ok((cli, m))
    });
    let (cli, matches) = match parsed {
        Ok(c) => c,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                e.exit();
            }
            // one line, like every other refusal (`pss CMD --help` has the rest)
            let text = e.to_string();
            let first = text.lines().next().unwrap_or("invalid arguments");
            note!("pss: {}", first.trim_start_matches("error: "));
            return ExitCode::from(2);
        }
    };
    // the command's flags given on the command line, not by default: those
    // that do not apply to its input are refused (cmd::Given)
    let given = matches
        .subcommand()
        .and_then(|(name, m)| Some(cmd::Given::of(root.find_subcommand(name)?, m)))
        .unwrap_or_default();
    VERBOSITY.store(
        if cli.quiet { -1 } else { i8::from(cli.verbose) },
        std::sync::atomic::Ordering::Relaxed,
    );
    clean_up_on_signals();
    // every output of a command appears at the end, all of them or none
    // (benchmarks write and measure files of their own as they go)
    let batch = (!matches!(
        cli.command,
        Command::Bench(_) | Command::Completions { .. } | Command::Man { .. }
    ))
    .then(pss_io::atomic::Batch::begin);
    let result = match cli.command {
        Command::Devices => cmd::devices(),
        Command::Info(a) => cmd::info(a, &given),
        Command::Synth(a) => cmd::synth(a, &given),
        Command::Extract(a) => cmd::extract(a, &given),
        Command::Project(a) => cmd::project(a),
        Command::Render(a) => cmd::render(a, &given),
        Command::Convert(a) => cmd::convert(a),
        Command::Mesh(a) => cmd::mesh(a, &given),
        Command::Bench(a) => bench::run(a),
        Command::Completions { shell } => completions(shell),
        Command::Man { command } => man(command.as_deref()),
    };
    let result = result.and_then(|()| {
        if let Some(b) = batch {
            b.commit()?;
        }
        Ok(())
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            note!("pss: {}", one_line(&e));
            let user = e
                .chain()
                .any(|c| c.is::<UserError>() || c.is::<pss_io::InputError>());
            ExitCode::from(if user { 2 } else { 1 })
        }
    }
}

/// The error and its causes on one line, a cause whose text an outer one
/// already holds said once (an input error quotes its library's error,
/// which the chain holds again: "Could not decode pixel data: Could not
/// decode pixel data: ...").
fn one_line(e: &anyhow::Error) -> String {
    let mut msg = String::new();
    for c in e.chain() {
        let t = c.to_string();
        if msg.is_empty() {
            msg = t;
        } else if !msg.contains(&t) {
            msg.push_str(": ");
            msg.push_str(&t);
        }
    }
    msg
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// Every argument of every command, positional ones too, and every
    /// command has a help text (issue 11: --size, --eye, --target and --up
    /// had none).
    #[test]
    fn every_flag_has_help() {
        fn walk(cmd: &clap::Command, path: &str, missing: &mut Vec<String>) {
            if cmd
                .get_about()
                .is_none_or(|a| a.to_string().trim().is_empty())
            {
                missing.push(format!("{path} (the command)"));
            }
            for a in cmd.get_arguments() {
                let id = a.get_id().as_str();
                if matches!(id, "help" | "version") {
                    continue;
                }
                let help = a.get_help().map(|h| h.to_string()).unwrap_or_default();
                if help.trim().is_empty() {
                    let name = match a.get_long() {
                        Some(l) => format!("--{l}"),
                        None => format!("<{}>", id.to_uppercase()),
                    };
                    missing.push(format!("{path} {name}"));
                }
            }
            for sub in cmd.get_subcommands() {
                if sub.get_name() != "help" {
                    walk(sub, &format!("{path} {}", sub.get_name()), missing);
                }
            }
        }
        let mut missing = Vec::new();
        walk(&super::Cli::command(), "pss", &mut missing);
        assert!(missing.is_empty(), "without help: {missing:?}");
    }

    /// The help text of `pss CMD`, or of one of its arguments.
    fn help(cmd: &str, arg: Option<&str>) -> String {
        let root = super::Cli::command();
        let c = root.find_subcommand(cmd).unwrap();
        match arg {
            None => c.get_about().unwrap().to_string(),
            Some(id) => c
                .get_arguments()
                .find(|a| a.get_id().as_str() == id)
                .unwrap_or_else(|| panic!("pss {cmd}: no argument {id}"))
                .get_help()
                .unwrap()
                .to_string(),
        }
    }

    /// The help texts issue 11 found wrong say what the commands do.
    #[test]
    fn issue_11_help_texts() {
        // mesh: the PSS mesher by default, of volumes and clouds
        let m = help("mesh", None);
        assert!(m.contains("volume") && m.contains("cloud"), "{m}");
        // mesh --h: a cloud's, in world units (a volume's mesh takes --refine-h)
        let h = help("mesh", Some("h"));
        assert!(
            h.contains("world units") && !h.contains("voxels"),
            "mesh --h: {h}"
        );
        // convert: every glTF geometry, instanced too
        for arg in [None, Some("output")] {
            let c = help("convert", arg);
            assert!(c.contains("instanced"), "convert {arg:?}: {c}");
        }
        // render: clouds and volumes
        for arg in [None, Some("input")] {
            let r = help("render", arg);
            assert!(
                r.contains("cloud") && r.contains("volume"),
                "render {arg:?}: {r}"
            );
        }
        // render --k: the value band's default is 15% of the signal range,
        // as extraction's (Volume::signal_range), not of min..max
        for (cmd, arg) in [("render", "k"), ("render", "band"), ("extract", "k")] {
            let k = help(cmd, Some(arg));
            assert!(k.contains("15% of the signal range"), "{cmd} --{arg}: {k}");
        }
    }
}
