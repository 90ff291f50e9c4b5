//! `pss info`: what a volume file holds.

use super::*;

#[derive(Args)]
pub struct InfoArgs {
    /// Volume: .nrrd, .nhdr, .nii, .nii.gz, .mha, .mhd, .vti, .vtk, .tif/.tiff (or a folder of TIFF slices), DICOM (a folder of slices or one file), or raw (--dims/--dtype, or a name like vol_256x256x128_uint8.raw).
    input: PathBuf,
    #[command(flatten)]
    raw: RawArgs,
}

pub fn info(a: InfoArgs) -> Result<()> {
    let v = read(&a.input, &a.raw)?;
    let (lo, hi) = v.value_range().unwrap_or((f32::NAN, f32::NAN));
    use std::fmt::Write as _;
    let mut text = String::new();
    let _ = writeln!(text, "file:    {}", a.input.display());
    let _ = writeln!(
        text,
        "dims:    {} x {} x {} ({} voxels)",
        v.dims[0],
        v.dims[1],
        v.dims[2],
        v.len()
    );
    let _ = writeln!(
        text,
        "spacing: {} {} {}",
        v.spacing[0], v.spacing[1], v.spacing[2]
    );
    let _ = writeln!(
        text,
        "origin:  {} {} {}",
        v.origin[0], v.origin[1], v.origin[2]
    );
    let _ = writeln!(text, "type:    {}", v.dtype.short());
    let _ = writeln!(text, "range:   [{lo}, {hi}]");
    let missing = v.missing_count();
    if missing > 0 {
        let _ = writeln!(text, "missing: {missing} NaN/Inf voxels");
    }
    crate::print_checked(&text)
}
