//! `pss`: point set surfaces from volumes, on OpenCL or the CPU reference.

mod bench;
mod cmd;
mod flops;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "pss",
    version,
    about = "Point set surfaces from volumes and point clouds, on OpenCL (PoCL or a GPU)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List OpenCL platforms and devices.
    Devices,
    /// Print dims, spacing, origin, type and value range of a volume.
    Info(cmd::InfoArgs),
    /// Write an analytic volume with an exact surface.
    Synth(cmd::SynthArgs),
    /// Project the voxels near a surface onto its point set surface.
    Extract(cmd::ExtractArgs),
    /// Move every point of a cloud onto its point set surface (MLS projection).
    Project(cmd::ProjectArgs),
    /// Ray trace the point set surface of a cloud to a PNG.
    Render(cmd::RenderArgs),
    /// Triangle mesh of a volume's iso-surface (marching cubes).
    Mesh(cmd::MeshArgs),
    /// Convert points between PLY (surfel, 3DGS), glTF (points, discs), XYZ, OBJ and OFF.
    Convert(cmd::ConvertArgs),
    /// Measure throughput (candidates per second), OpenCL against the CPU reference.
    Bench(bench::BenchArgs),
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

fn main() -> ExitCode {
    // before any thread exists and before OpenCL is touched
    pss_cl::tune_pocl();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Devices => cmd::devices(),
        Command::Info(a) => cmd::info(a),
        Command::Synth(a) => cmd::synth(a),
        Command::Extract(a) => cmd::extract(a),
        Command::Project(a) => cmd::project(a),
        Command::Render(a) => cmd::render(a),
        Command::Convert(a) => cmd::convert(a),
        Command::Mesh(a) => cmd::mesh(a),
        Command::Bench(a) => bench::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pss: {e:#}");
            let user = e
                .chain()
                .any(|c| c.is::<UserError>() || c.is::<pss_io::InputError>());
            ExitCode::from(if user { 2 } else { 1 })
        }
    }
}
