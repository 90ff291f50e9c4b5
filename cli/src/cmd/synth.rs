//! `pss synth`: analytic volumes with exact surfaces.

use super::*;

#[derive(Args)]
pub struct SynthArgs {
    /// sphere | torus | gyroid | bucky | marschner-lobb
    shape: String,
    /// Output volume: .nrrd (gzip), .nhdr (+ .raw), .nii or .nii.gz.
    #[arg(short, long)]
    output: PathBuf,
    /// Voxels per axis.
    #[arg(long, default_value_t = 64)]
    size: usize,
    /// Gaussian noise, standard deviation as a fraction of the value range (0.08 = 8%).
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// Seed of the noise (the same seed gives the same volume).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Voxel spacing.
    #[arg(long, value_parser = parse3::<f64>, default_value = "1,1,1", value_name = "SX,SY,SZ", allow_hyphen_values = true)]
    spacing: [f64; 3],
    /// Sphere and torus: edge width of the profile in voxels (its slope at
    /// the surface is 1/width; wider is smoother).
    #[arg(long, default_value_t = 2.0)]
    blur: f64,
    /// Sphere and torus: the edge's profile, tanh or erf (a step blurred by
    /// a Gaussian, as a scanner's point spread blurs it), or mask (255
    /// inside, 0 outside, as a segmentation writes it; --blur unused).
    #[arg(long, value_enum, default_value_t = ProfileArg::Tanh)]
    profile: ProfileArg,
    /// Stored type (u8 by default; f32 keeps the noise unquantised).
    #[arg(long, value_parser = parse_dtype, default_value = "u8")]
    dtype: DType,
}

#[derive(Clone, Copy, Debug, PartialEq, clap::ValueEnum)]
enum ProfileArg {
    Tanh,
    Erf,
    Mask,
}

/// What decides where synth's flags apply.
pub(super) struct Ctx {
    shape: Shape,
    noise: bool,
}

/// Where synth's flags apply: the shape's own parameters.
pub(super) const APPLIES: Table<Ctx> = Table {
    rules: &[
        Rule {
            flags: &["--blur", "--profile"],
            applies: |c| matches!(c.shape, Shape::Sphere | Shape::Torus | Shape::Gyroid),
            why: "is for sphere, torus and gyroid (the width and profile of their edge)",
        },
        Rule {
            flags: &["--seed"],
            applies: |c| c.noise,
            why: "seeds --noise, which is not given",
        },
    ],
    everywhere: &[&["--output", "--size", "--noise", "--spacing", "--dtype"]],
};

pub fn synth(a: SynthArgs, given: &Given) -> Result<()> {
    let shape = Shape::parse(&a.shape).ok_or_else(|| {
        user(format!(
            "unknown shape {:?} (sphere, torus, gyroid, bucky, marschner-lobb)",
            a.shape
        ))
    })?;
    let noise = given.has("--noise");
    APPLIES.check(given, &a.shape, &Ctx { shape, noise })?;
    if a.profile == ProfileArg::Mask && given.has("--blur") {
        return Err(user(
            "--blur is unused with --profile mask (its edge is a step)",
        ));
    }
    if !(4..=2048).contains(&a.size) {
        return Err(user(format!("--size {} must lie in [4, 2048]", a.size)));
    }
    if !(a.noise >= 0.0 && a.noise.is_finite()) {
        return Err(user("--noise must be a non-negative fraction of the range"));
    }
    if !(a.blur > 0.0 && a.blur.is_finite()) {
        return Err(user(format!(
            "--blur {} must be a positive width in voxels",
            a.blur
        )));
    }
    if !a.spacing.iter().all(|s| s.is_finite() && *s > 0.0) {
        return Err(user(format!(
            "--spacing {:?} must be three positive finite numbers",
            a.spacing
        )));
    }
    // the f32 samples, the stored copy and a compressed buffer of the same size
    let voxels = (a.size as u128).pow(3);
    pss_io::check_memory(
        &format!("a {0}x{0}x{0} volume", a.size),
        voxels * (4 + 2 * a.dtype.size() as u128),
    )
    .map_err(|e| user(format!("synth --size {}: {e}", a.size)))?;
    let spec = Spec {
        shape,
        dims: [a.size; 3],
        spacing: a.spacing,
        noise: a.noise,
        seed: a.seed,
        dtype: a.dtype,
        blur: a.blur,
        profile: match a.profile {
            ProfileArg::Tanh => pss_core::synth::Profile::Tanh,
            ProfileArg::Erf => pss_core::synth::Profile::Erf,
            ProfileArg::Mask => pss_core::synth::Profile::Mask,
        },
    };
    Plan::new()
        .output("-o", &a.output, &outputs::VOLUME)?
        .check()?;
    let vol = spec.sample();
    write_volume(&a.output, &vol, a.dtype)?;
    crate::info!(
        "wrote {} ({}^3 {} {:?}, iso-value {})",
        a.output.display(),
        a.size,
        a.dtype.short(),
        shape,
        shape.iso()
    );
    Ok(())
}

fn write_volume(path: &Path, vol: &Volume, dtype: DType) -> Result<()> {
    let ext = crate::outputs::ext_in(path, crate::outputs::VOLUME.exts);
    if matches!(ext, Some(".nii" | ".nii.gz")) {
        pss_io::nifti::write(path, vol, dtype, false)?;
    } else if ext == Some(".nhdr") {
        let data = path.with_extension("raw");
        pss_io::nrrd::write(
            path,
            vol,
            dtype,
            pss_io::nrrd::Encoding::Raw,
            false,
            Some(&data),
        )?;
    } else if ext == Some(".nrrd") {
        pss_io::nrrd::write(path, vol, dtype, pss_io::nrrd::Encoding::Gzip, false, None)?;
    } else {
        return Err(user(format!(
            "{}: output must end in .nrrd, .nhdr, .nii or .nii.gz",
            path.display()
        )));
    }
    Ok(())
}
