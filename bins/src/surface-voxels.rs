//! `surface-voxels`: the visible outer voxels of a volume, their exposed faces and outward normals.

use clap::Parser;
use printvol::Error;
use printvol::log::{Log, run_tool_naming};
use printvol::materials::Materials;
use printvol::surface::{self, Face, FaceSet, Method, Options};
use printvol::volume::Volume;
use printvol_bins::{MaterialsArg, QuietArg, refuse_output_over_input};
use serde_json::{Map, json};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Finds the surface voxels of a volume: material voxels (every label but air, 5) with a face on
/// exterior air, i.e. air connected to the outside of the array (closed cavities do not count).
///
/// Writes, in z-y-x raster order, OUT_DIR/positions.npy (N, 3) int32 (z, y, x), OUT_DIR/faces.npy
/// (N,) uint8 exposed-face bit mask (bit 0 -z, 1 +z, 2 -y, 3 +y, 4 -x, 5 +x) and
/// OUT_DIR/normals.npy (N, 3) float32 outward unit normals (z, y, x) in millimetre space. Logs one
/// JSON line with N and the count per face. Fails, writing nothing, if no voxel qualifies.
#[derive(Parser)]
#[command(name = "surface-voxels", version, verbatim_doc_comment)]
struct Args {
    /// Input volume: *_discrete_volume.gz, or .npy (uint8, z y x) with its .json sidecar.
    #[arg(long, value_name = "V")]
    volume: PathBuf,

    /// flood: every face touching exterior air (air flood-filled from the array's border);
    /// raymarch: the faces first hit by axis-aligned rays from outside (thesis §3.2, Rittig et
    /// al. 2021), a subset of flood's that misses faces reached only around a corner.
    #[arg(long, default_value = "flood", value_name = "flood|raymarch")]
    method: Method,

    /// Comma-separated faces among +z, -z, +y, -y, +x, -x, or all. Flood keeps only voxels with
    /// one of these faces exposed and reports only these faces (--faces +z: the top layer, as the
    /// thesis used for slabs, §5.4.1); raymarch marches rays only from these sides (+z: from
    /// above, towards -z).
    #[arg(long, default_value = "all", allow_hyphen_values = true, value_name = "FACES")]
    faces: FaceSet,

    /// SD in mm of the Gaussian smoothing the occupancy (material 1, air and outside 0) whose
    /// negative gradient gives the normals; converted per axis to voxels. Must be > 0.
    #[arg(long, default_value_t = surface::DEFAULT_NORMAL_SIGMA_MM, value_name = "MM")]
    normal_sigma_mm: f64,

    #[command(flatten)]
    materials: MaterialsArg,

    #[command(flatten)]
    quiet: QuietArg,

    /// Output folder (created if missing).
    #[arg(short = 'o', long = "output", value_name = "OUT_DIR")]
    output: PathBuf,
}

fn main() -> ExitCode {
    let args = Args::parse();
    run_tool_naming(&[("normal smoothing SD", "--normal-sigma-mm")], || {
        let log = Log::new("surface-voxels", args.quiet.quiet);
        let files = [surface::POSITIONS_FILE, surface::FACES_FILE, surface::NORMALS_FILE].map(|f| args.output.join(f));
        let mut inputs = vec![args.volume.as_path()];
        inputs.extend(args.materials.materials.as_deref());
        refuse_output_over_input(&[&args.output, &files[0], &files[1], &files[2]], &inputs)?;
        let materials = Materials::load_or_default(args.materials.materials.as_deref())?;
        let volume = Volume::load_checked(&args.volume, &materials)?;
        let options = Options { method: args.method, faces: args.faces, normal_sigma_mm: args.normal_sigma_mm };
        let start = Instant::now();
        let found = surface::find(&volume, &options)?;
        let seconds = start.elapsed().as_secs_f64();
        if found.is_empty() {
            let why = if volume.material_voxels() == 0 {
                "the volume is all air".to_string()
            } else {
                format!("no material voxel has an exposed face among {} (method {})", options.faces, options.method)
            };
            return Err(Error::format(&args.volume, format!("no surface voxels: {why}")));
        }
        // Built beside OUT_DIR and moved in at the end: nothing is left on failure or interrupt.
        let folder = printvol::io::atomic::OutputFolder::create(&args.output)?;
        found.save(folder.path())?;
        folder.commit()?;
        let counts: Map<_, _> =
            Face::ALL.iter().zip(found.face_counts()).map(|(f, n)| (f.name().into(), json!(n))).collect();
        log.event(
            "surface",
            json!({"volume": args.volume, "method": options.method.to_string(), "faces": options.faces.to_string(),
                   "n": found.len(), "face_counts": counts, "seconds": seconds}),
        );
        Ok(())
    })
}
