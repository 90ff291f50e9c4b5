//! `pss info`: what a volume file holds.

use super::*;

#[derive(Args)]
pub struct InfoArgs {
    /// Volume file (.nrrd, .nhdr, .nii, .nii.gz, raw).
    input: PathBuf,
    #[command(flatten)]
    raw: RawArgs,
}

pub fn info(a: InfoArgs) -> Result<()> {
    let v = read(&a.input, &a.raw)?;
    let (lo, hi) = v.value_range().unwrap_or((f32::NAN, f32::NAN));
    println!("file:    {}", a.input.display());
    println!(
        "dims:    {} x {} x {} ({} voxels)",
        v.dims[0],
        v.dims[1],
        v.dims[2],
        v.len()
    );
    println!(
        "spacing: {} {} {}",
        v.spacing[0], v.spacing[1], v.spacing[2]
    );
    println!("origin:  {} {} {}", v.origin[0], v.origin[1], v.origin[2]);
    println!("type:    {}", v.dtype.short());
    println!("range:   [{lo}, {hi}]");
    let missing = v.missing_count();
    if missing > 0 {
        println!("missing: {missing} NaN/Inf voxels");
    }
    Ok(())
}
