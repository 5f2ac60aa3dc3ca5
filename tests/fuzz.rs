//! Seeded mutation tests over every reader, through the tools' binaries (issue 12 item 6).
//!
//! Small valid seed files are made once in a temporary folder (a label volume as `.npy` + sidecar,
//! as `_discrete_volume.gz` and as `.vdb`; surface positions and faces; a pyramid; a stencil prefix;
//! an untrained model folder; a one-volume training set; appearances; PNGs; a compare folder; the
//! materials file; a feature-grid representation's config and a model of it trained on the
//! pyramid). Each case copies the folder of one input, mutates one file in it (byte flips,
//! truncations, inserted bytes, words set to extremes, header fields set to extremes: `.npy` shape
//! numbers, discrete-volume resolution and bounding box, JSON leaves, the safetensors header; or a
//! numeric command-line argument set to an extreme) and runs one tool on it, under an address-space
//! limit of 4 GiB (`RLIMIT_AS`, with `PRINTVOL_MAX_ALLOCATION_BYTES=256M` so that the tools' own
//! limit lies below it, and a mutation that makes a volume of a few hundred million voxels, which
//! is valid and takes minutes, is refused) and a timeout of 10 s. Every run must: not panic, not die from a signal, not hang,
//! exit 0 or 1, leave no `*.tmp` or hidden temporary anywhere, leave nothing in its output folder
//! when it fails, and, when it succeeds, write `.npy` float outputs without NaN.
//!
//! CI runs a fixed set (`FUZZ_CASES_CI` cases, seed `FUZZ_SEED_CI`, about 15 s on 2 cores). A longer
//! campaign, with per-tool counts printed:
//!
//! ```sh
//! PRINTVOL_FUZZ_CASES=3000 PRINTVOL_FUZZ_SEED=20261215 \
//!     cargo test --release --test fuzz -- --nocapture
//! ```
//!
//! `PRINTVOL_FUZZ_ONLY=N` runs case N alone (the reproducer that a failure prints, with its seed);
//! `PRINTVOL_FUZZ_KEEP=DIR` keeps the folder of every failing case (inputs, `cmd.txt`, `stderr`)
//! under DIR; `PRINTVOL_FUZZ_THREADS=N` sets the parallel runs (default: the cores, at most 4).
//! Any failure fails the test, after the counts.

use printvol::io::npy::{read_array, write_array};
use printvol::io::png::{Rgb8, write_png};
use printvol::rng::Pcg32;
use printvol::volume::Volume;
use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

const FUZZ_CASES_CI: usize = 1200;
const FUZZ_SEED_CI: u64 = 12;
const TIMEOUT: Duration = Duration::from_secs(10);
const ADDRESS_SPACE: u64 = 4 << 30;

const SURFACE: &str = env!("CARGO_BIN_EXE_surface-voxels");
const PYRAMID: &str = env!("CARGO_BIN_EXE_blur-pyramid");
const STENCILS: &str = env!("CARGO_BIN_EXE_query-stencils");
const PREDICT: &str = env!("CARGO_BIN_EXE_rpnn-predict");
const RENDER: &str = env!("CARGO_BIN_EXE_mc-render");
const TO_VDB: &str = env!("CARGO_BIN_EXE_to-vdb");
const METRICS: &str = env!("CARGO_BIN_EXE_metrics");
const PICTURE: &str = env!("CARGO_BIN_EXE_picture");
const EVAL: &str = env!("CARGO_BIN_EXE_eval-rpnn");
const TRAIN: &str = env!("CARGO_BIN_EXE_train-rpnn");
const COMPARE: &str = env!("CARGO_BIN_EXE_compare");
const TRAINING_SET: &str = env!("CARGO_BIN_EXE_make-training-set");
const REPNET: &str = env!("CARGO_BIN_EXE_train-repnet");
const OPTIMIZE: &str = env!("CARGO_BIN_EXE_optimize-print");
const MIXTURES: &str = env!("CARGO_BIN_EXE_measure-mixtures");
const MAKE_TARGETS: &str = env!("CARGO_BIN_EXE_make-targets");

/// One way to run a tool: `mutate` is the seed file (relative to the seed folder; its first
/// component is the folder copied into the case) that each case mutates, or `""` for a case that
/// sets the argument `%` to an extreme. In `args`, `@rel` is a seed path (the case's copy when it is
/// in the mutated folder), `#name` a path in the case's output folder.
struct Target {
    tool: &'static str,
    exe: &'static str,
    mutate: &'static str,
    args: &'static [&'static str],
}

const fn t(tool: &'static str, exe: &'static str, mutate: &'static str, args: &'static [&'static str]) -> Target {
    Target { tool, exe, mutate, args }
}

const VOL_NPY: &str = "vol/vol.npy";
const VOL_GZ: &str = "vol/vol_discrete_volume.gz";
const VOL_VDB: &str = "vol/vol.vdb";

#[rustfmt::skip]
const TARGETS: &[Target] = &[
    // Volume readers (npy + sidecar, discrete gz, vdb) through surface-voxels and blur-pyramid.
    t("surface-voxels", SURFACE, VOL_NPY, &["--volume", "@vol/vol.npy", "-o", "#surf"]),
    t("surface-voxels", SURFACE, "vol/vol.json", &["--volume", "@vol/vol.npy", "-o", "#surf"]),
    t("surface-voxels", SURFACE, VOL_GZ, &["--volume", "@vol/vol_discrete_volume.gz", "-o", "#surf"]),
    t("surface-voxels", SURFACE, VOL_VDB, &["--volume", "@vol/vol.vdb", "-o", "#surf"]),
    t("surface-voxels", SURFACE, VOL_VDB, &["--volume", "@vol/vol.vdb", "--method", "raymarch", "-o", "#surf"]),
    t("surface-voxels", SURFACE, "mat/m.json", &["--volume", "@vol/vol.npy", "--materials", "@mat/m.json", "-o", "#surf"]),
    t("surface-voxels", SURFACE, "", &["--volume", "@vol/vol.npy", "--normal-sigma-mm", "%", "-o", "#surf"]),
    t("blur-pyramid", PYRAMID, VOL_NPY, &["--volume", "@vol/vol.npy", "-o", "#p.npy"]),
    t("blur-pyramid", PYRAMID, "vol/vol.json", &["--volume", "@vol/vol.npy", "-o", "#p.npy"]),
    t("blur-pyramid", PYRAMID, VOL_GZ, &["--volume", "@vol/vol_discrete_volume.gz", "--kernel", "box", "-o", "#p.npy"]),
    t("blur-pyramid", PYRAMID, VOL_VDB, &["--volume", "@vol/vol.vdb", "-o", "#p.npy"]),
    t("blur-pyramid", PYRAMID, "mat/m.json", &["--volume", "@vol/vol.npy", "--materials", "@mat/m.json", "-o", "#p.npy"]),
    t("blur-pyramid", PYRAMID, "", &["--volume", "@vol/vol.npy", "--truncate", "%", "-o", "#p.npy"]),
    // Stencils: positions, the pyramid and its sidecar, the volume.
    t("query-stencils", STENCILS, "surf/positions.npy", &["--source", "box", "--volume", "@vol/vol.npy", "--positions", "@surf/positions.npy", "-o", "#s"]),
    t("query-stencils", STENCILS, VOL_VDB, &["--source", "box", "--volume", "@vol/vol.vdb", "--positions", "@surf/positions.npy", "-o", "#s"]),
    t("query-stencils", STENCILS, "pyr/p.npy", &["--source", "gauss", "--volume", "@vol/vol.npy", "--positions", "@surf/positions.npy", "--pyramid", "@pyr/p.npy", "-o", "#s"]),
    t("query-stencils", STENCILS, "pyr/p.json", &["--source", "gauss", "--volume", "@vol/vol.npy", "--positions", "@surf/positions.npy", "--pyramid", "@pyr/p.npy", "-o", "#s"]),
    t("query-stencils", STENCILS, VOL_NPY, &["--source", "gauss-compact", "--volume", "@vol/vol.npy", "--positions", "@surf/positions.npy", "-o", "#s"]),
    t("query-stencils", STENCILS, "surf/positions.npy", &["--source", "gauss-compact", "--volume", "@vol/vol.npy", "--positions", "@surf/positions.npy", "-o", "#s"]),
    t("query-stencils", STENCILS, "", &["--source", "gauss-compact", "--volume", "@vol/vol.npy", "--positions", "@surf/positions.npy", "--quality", "%", "-o", "#s"]),
    // Config C: the representation's config, its model folder, the pyramid and surface it trains on.
    t("train-repnet", REPNET, "rep/grid.json", &["volume", "--pyramid", "@pyr/p.npy", "--channel", "all", "--config", "@rep/grid.json", "--samples", "3000", "-o", "#m"]),
    t("train-repnet", REPNET, "pyr/p.npy", &["volume", "--pyramid", "@pyr/p.npy", "--channel", "all", "--config", "@rep/grid.json", "--samples", "3000", "-o", "#m"]),
    t("train-repnet", REPNET, "pyr/p.json", &["volume", "--pyramid", "@pyr/p.npy", "--channel", "0", "--config", "@rep/grid.json", "--samples", "3000", "-o", "#m"]),
    t("train-repnet", REPNET, "surf/positions.npy", &["volume", "--pyramid", "@pyr/p.npy", "--channel", "all", "--config", "@rep/grid.json", "--surface", "@surf/positions.npy", "--bandwidth-sampling", "--samples", "3000", "-o", "#m"]),
    t("train-repnet", REPNET, "rep/m/config.json", &["volume", "--pyramid", "@pyr/p.npy", "--channel", "all", "--config", "@rep/grid.json", "--init", "@rep/m", "--samples", "3000", "-o", "#m"]),
    t("train-repnet", REPNET, "", &["volume", "--pyramid", "@pyr/p.npy", "--channel", "all", "--config", "@rep/grid.json", "--bandwidth-sampling", "%", "--samples", "3000", "-o", "#m"]),
    t("train-repnet", REPNET, "", &["volume", "--pyramid", "@pyr/p.npy", "--channel", "all", "--config", "@rep/grid.json", "--learning-rate", "%", "--samples", "3000", "-o", "#m"]),
    t("query-stencils", STENCILS, "rep/m/config.json", &["--source", "repnet", "--model", "@rep/m", "--volume", "@vol/vol.npy", "--positions", "@surf/positions.npy", "-o", "#s"]),
    t("query-stencils", STENCILS, "rep/m/weights.safetensors", &["--source", "repnet", "--model", "@rep/m", "--volume", "@vol/vol.npy", "--positions", "@surf/positions.npy", "-o", "#s"]),
    // The model folder (config.json, safetensors) and the stencil prefix.
    t("rpnn-predict", PREDICT, "model/config.json", &["--model", "@model", "--stencils", "@st/s", "-o", "#a.npy"]),
    t("rpnn-predict", PREDICT, "model/weights.safetensors", &["--model", "@model", "--stencils", "@st/s", "-o", "#a.npy"]),
    t("rpnn-predict", PREDICT, "st/s_stencils.npy", &["--model", "@model", "--stencils", "@st/s", "-o", "#a.npy"]),
    t("rpnn-predict", PREDICT, "st/s_positions.npy", &["--model", "@model", "--stencils", "@st/s", "-o", "#a.npy"]),
    t("rpnn-predict", PREDICT, "st/s_out_shape.npy", &["--model", "@model", "--stencils", "@st/s", "-o", "#a.npy"]),
    // Monte Carlo: volume, positions, faces, materials, arguments.
    t("mc-render", RENDER, VOL_NPY, &["--volume", "@vol/vol.npy", "--positions", "@surf/positions.npy", "--faces", "@surf/faces.npy", "--spp", "2", "-o", "#d.npy"]),
    t("mc-render", RENDER, "vol/vol.json", &["--volume", "@vol/vol.npy", "--positions", "@surf/positions.npy", "--faces", "@surf/faces.npy", "--spp", "2", "-o", "#d.npy"]),
    t("mc-render", RENDER, VOL_GZ, &["--volume", "@vol/vol_discrete_volume.gz", "--positions", "@surf/positions.npy", "--faces", "@surf/faces.npy", "--spp", "2", "-o", "#d.npy"]),
    t("mc-render", RENDER, "surf/positions.npy", &["--volume", "@vol/vol.npy", "--positions", "@surf/positions.npy", "--faces", "@surf/faces.npy", "--spp", "2", "-o", "#d.npy"]),
    t("mc-render", RENDER, "surf/faces.npy", &["--volume", "@vol/vol.npy", "--positions", "@surf/positions.npy", "--faces", "@surf/faces.npy", "--spp", "2", "-o", "#d.npy"]),
    t("mc-render", RENDER, "mat/m.json", &["--volume", "@vol/vol.npy", "--materials", "@mat/m.json", "--positions", "@surf/positions.npy", "--faces", "@surf/faces.npy", "--spp", "2", "--time-budget", "5", "-o", "#d.npy"]),
    t("mc-render", RENDER, "", &["--volume", "@vol/vol.npy", "--positions", "@surf/positions.npy", "--faces", "@surf/faces.npy", "--spp", "2", "--ior", "%", "-o", "#d.npy"]),
    t("mc-render", RENDER, "", &["--volume", "@vol/vol.npy", "--positions", "@surf/positions.npy", "--faces", "@surf/faces.npy", "--spp", "2", "--supervoxel-mm", "%", "-o", "#d.npy"]),
    t("mc-render", RENDER, "", &["--volume", "@vol/vol.npy", "--positions", "@surf/positions.npy", "--faces", "@surf/faces.npy", "--spp", "2", "--time-budget", "%", "-o", "#d.npy"]),
    // to-vdb: values, positions, the --like volume.
    t("to-vdb", TO_VDB, "app/a.npy", &["--values", "@app/a.npy", "--positions", "@surf/positions.npy", "--like", "@vol/vol.npy", "--grid-name", "appearance", "-o", "#a.vdb"]),
    t("to-vdb", TO_VDB, "surf/positions.npy", &["--values", "@app/a.npy", "--positions", "@surf/positions.npy", "--like", "@vol/vol.npy", "--grid-name", "appearance", "-o", "#a.vdb"]),
    t("to-vdb", TO_VDB, "vol/volf.npy", &["--values", "@vol/volf.npy", "--like", "@vol/vol.npy", "--grid-name", "labels", "-o", "#v.vdb"]),
    t("to-vdb", TO_VDB, "vol/vol.json", &["--values", "@vol/volf.npy", "--like", "@vol/vol.npy", "--grid-name", "labels", "-o", "#v.vdb"]),
    t("to-vdb", TO_VDB, "", &["--values", "@vol/volf.npy", "--voxel-size", "%", "--grid-name", "labels", "-o", "#v.vdb"]),
    // metrics: arrays and PNGs.
    t("metrics", METRICS, "app/a.npy", &["--reference", "@app/r.npy", "--prediction", "@app/a.npy", "--json", "#m.json"]),
    t("metrics", METRICS, "app/r.npy", &["--reference", "@app/r.npy", "--prediction", "@app/a.npy", "--json", "#m.json"]),
    t("metrics", METRICS, "png/a.png", &["--reference", "@png/b.png", "--prediction", "@png/a.png", "--json", "#m.json"]),
    t("metrics", METRICS, "", &["--reference", "@app/r.npy", "--prediction", "@app/a.npy", "--range", "%", "--json", "#m.json"]),
    // picture: surface views and slices.
    t("picture", PICTURE, "app/a.npy", &["surface", "--values", "@app/a.npy", "--positions", "@surf/positions.npy", "--shape-like", "@vol/vol.npy", "-o", "#p.png"]),
    t("picture", PICTURE, "surf/positions.npy", &["surface", "--values", "@app/a.npy", "--positions", "@surf/positions.npy", "--shape-like", "@vol/vol.npy", "-o", "#p.png"]),
    t("picture", PICTURE, "vol/vol.json", &["surface", "--values", "@app/a.npy", "--positions", "@surf/positions.npy", "--shape-like", "@vol/vol.npy", "-o", "#p.png"]),
    t("picture", PICTURE, VOL_GZ, &["slice", "--volume", "@vol/vol_discrete_volume.gz", "--index", "2", "-o", "#s.png"]),
    t("picture", PICTURE, VOL_VDB, &["slice", "--volume", "@vol/vol.vdb", "--axis", "y", "--index", "2", "-o", "#s.png"]),
    t("picture", PICTURE, "pyr/p.npy", &["slice", "--pyramid", "@pyr/p.npy", "--shape-like", "@vol/vol.npy", "--level", "1", "--index", "2", "-o", "#s.png"]),
    t("picture", PICTURE, "", &["slice", "--volume", "@vol/vol.npy", "--index", "2", "--pixel-mm", "%", "-o", "#s.png"]),
    // Training sets: eval-rpnn and train-rpnn on a mutated manifest or item.
    t("eval-rpnn", EVAL, "ts/manifest.json", &["--data", "@ts", "--model", "@model", "--source", "box", "--json", "#e.json"]),
    t("eval-rpnn", EVAL, "ts/train-00000_appearance.npy", &["--data", "@ts", "--model", "@model", "--source", "box", "--json", "#e.json"]),
    t("eval-rpnn", EVAL, "ts/train-00000_positions.npy", &["--data", "@ts", "--model", "@model", "--source", "box", "--json", "#e.json"]),
    t("eval-rpnn", EVAL, "ts/volumes/train-00000.json", &["--data", "@ts", "--model", "@model", "--source", "box", "--json", "#e.json"]),
    t("eval-rpnn", EVAL, "ts/volumes/train-00000.npy", &["--data", "@ts", "--model", "@model", "--source", "gauss", "--json", "#e.json"]),
    t("train-rpnn", TRAIN, "ts/manifest.json", &["--data", "@ts", "--epochs", "1", "-o", "#model"]),
    t("train-rpnn", TRAIN, "ts/train-00000_stderr.npy", &["--data", "@ts", "--epochs", "1", "-o", "#model"]),
    t("train-rpnn", TRAIN, "ts/train-00000_faces.npy", &["--data", "@ts", "--epochs", "1", "-o", "#model"]),
    t("train-rpnn", TRAIN, "model/config.json", &["--data", "@ts", "--epochs", "1", "--init", "@model", "-o", "#model"]),
    t("train-rpnn", TRAIN, "model/weights.safetensors", &["--data", "@ts", "--epochs", "1", "--init", "@model", "-o", "#model"]),
    t("train-rpnn", TRAIN, "", &["--data", "@ts", "--epochs", "1", "--learning-rate", "%", "-o", "#model"]),
    // compare: the configs' logs and mc-render's sidecar.
    t("compare", COMPARE, "cmp/config-d/appearance.json", &["--dir", "@cmp", "--name", "v", "-o", "#c"]),
    t("compare", COMPARE, "cmp/config-a/log.json", &["--dir", "@cmp", "--name", "v", "-o", "#c"]),
    t("compare", COMPARE, "cmp/config-d/log.json", &["--dir", "@cmp", "--name", "v", "-o", "#c"]),
    t("compare", COMPARE, "cmp/config-a/appearance.npy", &["--dir", "@cmp", "--name", "v", "-o", "#c"]),
    t("compare", COMPARE, "cmp/config-d/appearance.stderr.npy", &["--dir", "@cmp", "--name", "v", "-o", "#c"]),
    // Print preparation: the target image, the mixture table, the volume, the shipped m34, arguments.
    t("optimize-print", OPTIMIZE, "png/a.png", &["--volume", "@vol/vol.npy", "--target", "@png/a.png", "--model", "@m34", "--mixtures", "@opt/mix.json", "--iterations", "1", "-o", "#o"]),
    t("optimize-print", OPTIMIZE, "opt/mix.json", &["--volume", "@vol/vol.npy", "--target", "@png/a.png", "--model", "@m34", "--mixtures", "@opt/mix.json", "--iterations", "1", "-o", "#o"]),
    t("optimize-print", OPTIMIZE, VOL_GZ, &["--volume", "@vol/vol_discrete_volume.gz", "--target", "@png/a.png", "--model", "@m34", "--mixtures", "@opt/mix.json", "--iterations", "1", "-o", "#o"]),
    t("optimize-print", OPTIMIZE, "m34/weights.safetensors", &["--volume", "@vol/vol.npy", "--target", "@png/a.png", "--model", "@m34", "--mixtures", "@opt/mix.json", "--iterations", "1", "-o", "#o"]),
    t("optimize-print", OPTIMIZE, "", &["--volume", "@vol/vol.npy", "--target", "@png/a.png", "--model", "@m34", "--mixtures", "@opt/mix.json", "--iterations", "1", "--depth-mm", "%", "-o", "#o"]),
    t("optimize-print", OPTIMIZE, "", &["--volume", "@vol/vol.npy", "--target", "@png/a.png", "--model", "@m34", "--mixtures", "@opt/mix.json", "--iterations", "1", "--learning-rate", "%", "-o", "#o"]),
    t("measure-mixtures", MIXTURES, "mat/m.json", &["--steps", "1", "--slab-mm", "0.4x0.4x0.1", "--patch-mm", "0.2", "--spp", "2", "--materials", "@mat/m.json", "-o", "#m.json"]),
    t("measure-mixtures", MIXTURES, "", &["--steps", "1", "--slab-mm", "0.4x0.4x0.1", "--patch-mm", "%", "--spp", "2", "-o", "#m.json"]),
    // A training part of given volumes (optimize-print's prints), and the target images.
    t("make-training-set", TRAINING_SET, VOL_NPY, &["--volumes", "@vol/vol.npy", "--faces", "+z", "--samples-per-volume", "4", "--spp", "2", "-o", "#ts"]),
    t("make-training-set", TRAINING_SET, "", &["--volumes", "@vol/vol.npy", "--samples-per-volume", "%", "--spp", "2", "-o", "#ts"]),
    t("make-targets", MAKE_TARGETS, "", &["--count", "2", "--size", "%", "-o", "#t"]),
];

/// Extremes for a numeric command-line argument.
const ARG_EXTREMES: &[&str] = &[
    "0",
    "-1",
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "1e-304",
    "-0",
    "4294967296",
    "1e9",
    "1e-9",
    "0,0,0",
    "1e308,1,1",
    "nan,1,1",
];

fn s(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

fn run_seed_tool(exe: &str, args: &[String]) {
    let out = Command::new(exe).args(args).arg("--quiet").output().unwrap();
    assert!(out.status.success(), "seed: {exe} {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

/// The small valid inputs every case starts from.
fn make_seeds(root: &Path) {
    let sub = |d: &str| {
        let p = root.join(d);
        std::fs::create_dir_all(&p).unwrap();
        p
    };
    let (vol, surf, pyr, st, app, png, cmp, mat) =
        (sub("vol"), sub("surf"), sub("pyr"), sub("st"), sub("app"), sub("png"), sub("cmp"), sub("mat"));
    // A block of material 1 around a block of material 3 in air (z 6, y 10, x 12).
    let shape = [6usize, 10, 12];
    let mut labels = vec![0u8; shape.iter().product()];
    for z in 1..5 {
        for y in 2..8 {
            for x in 2..10 {
                let inner = (2..4).contains(&z) && (3..6).contains(&y) && (4..8).contains(&x);
                labels[(z * shape[1] + y) * shape[2] + x] = if inner { 3 } else { 1 };
            }
        }
    }
    let floats: Vec<f32> = labels.iter().map(|&l| l as f32).collect();
    let volume = Volume::new(shape, labels, [0.042333, 0.084667, 0.027]);
    volume.save(&vol.join("vol.npy"), None).unwrap();
    volume.save(&vol.join("vol_discrete_volume.gz"), None).unwrap();
    write_array(&vol.join("volf.npy"), &shape, &floats).unwrap();
    let vnpy = s(&vol.join("vol.npy"));
    run_seed_tool(
        TO_VDB,
        &[
            "--values".into(),
            s(&vol.join("volf.npy")),
            "--like".into(),
            vnpy.clone(),
            "--grid-name".into(),
            "labels".into(),
            "-o".into(),
            s(&vol.join("vol.vdb")),
        ],
    );
    std::fs::copy(common_root().join("data/materials/thesis-table-3.1.json"), mat.join("m.json")).unwrap();
    // The shipped m34 (optimize-print refuses an untrained model) and a tiny mixture table.
    let m34 = sub("m34");
    for f in ["config.json", "weights.safetensors"] {
        std::fs::copy(common_root().join("data/models/m34").join(f), m34.join(f)).unwrap();
    }
    let opt = sub("opt");
    let mixtures: Vec<String> = ["--steps", "1", "--slab-mm", "0.4x0.4x0.1", "--patch-mm", "0.2", "--spp", "2", "-o"]
        .iter()
        .map(|a| a.to_string())
        .chain([s(&opt.join("mix.json"))])
        .collect();
    run_seed_tool(MIXTURES, &mixtures);
    let surf_tmp = root.join("surf-tmp");
    run_seed_tool(SURFACE, &["--volume".into(), vnpy.clone(), "-o".into(), s(&surf_tmp)]);
    for f in ["positions.npy", "faces.npy", "normals.npy"] {
        std::fs::rename(surf_tmp.join(f), surf.join(f)).unwrap();
    }
    let positions = s(&surf.join("positions.npy"));
    run_seed_tool(PYRAMID, &["--volume".into(), vnpy.clone(), "-o".into(), s(&pyr.join("p.npy"))]);
    run_seed_tool(
        STENCILS,
        &[
            "--source".into(),
            "box".into(),
            "--volume".into(),
            vnpy.clone(),
            "--positions".into(),
            positions.clone(),
            "-o".into(),
            s(&st.join("s")),
        ],
    );
    run_seed_tool(PREDICT, &["init".into(), "--seed".into(), "1".into(), "-o".into(), s(&root.join("model"))]);
    run_seed_tool(
        PREDICT,
        &[
            "--model".into(),
            s(&root.join("model")),
            "--stencils".into(),
            s(&st.join("s")),
            "-o".into(),
            s(&app.join("a.npy")),
        ],
    );
    let faces = s(&surf.join("faces.npy"));
    run_seed_tool(
        RENDER,
        &[
            "--volume".into(),
            vnpy.clone(),
            "--positions".into(),
            positions.clone(),
            "--faces".into(),
            faces,
            "--spp".into(),
            "2".into(),
            "-o".into(),
            s(&app.join("r.npy")),
        ],
    );
    run_seed_tool(
        TRAINING_SET,
        &[
            "--count".into(),
            "1".into(),
            "--samples-per-volume".into(),
            "4".into(),
            "--spp".into(),
            "2".into(),
            "-o".into(),
            s(&root.join("ts")),
        ],
    );
    // Two 8 x 6 PNGs.
    for (name, k) in [("a.png", 1usize), ("b.png", 2)] {
        let mut image = Rgb8::new(8, 6, [0, 0, 0]);
        for y in 0..6 {
            for x in 0..8 {
                image.set(x, y, [(x * 30 * k) as u8, (y * 40) as u8, (k * 60) as u8]);
            }
        }
        write_png(&png.join(name), &image).unwrap();
    }
    // A compare folder: A (rpnn-predict's output) and D (mc-render's), each with its log.json.
    for (c, files) in [
        ("a", vec![("a.npy", "appearance.npy")]),
        (
            "d",
            vec![
                ("r.npy", "appearance.npy"),
                ("r.stderr.npy", "appearance.stderr.npy"),
                ("r.samples.npy", "appearance.samples.npy"),
                ("r.json", "appearance.json"),
            ],
        ),
    ] {
        let d = cmp.join(format!("config-{c}"));
        std::fs::create_dir_all(&d).unwrap();
        for (from, to) in files {
            std::fs::copy(app.join(from), d.join(to)).unwrap();
        }
        std::fs::copy(surf.join("positions.npy"), d.join("positions.npy")).unwrap();
        let stage = if c == "d" { "mc-render" } else { "rpnn-predict" };
        let log = serde_json::json!({"volume": vnpy, "quality": "full", "stages": [
            {"stage": stage, "seconds": 1.5, "peak_mib": 20.0, "command": format!("{stage} --fake")}
        ]});
        std::fs::write(d.join("log.json"), log.to_string()).unwrap();
    }
    let out = Command::new(COMPARE)
        .args(["--dir", &s(&cmp), "--name", "v", "-o", &s(&root.join("c")), "--quiet"])
        .output()
        .unwrap();
    assert!(out.status.success(), "seed compare folder fails:\n{}", String::from_utf8_lossy(&out.stderr));
    std::fs::remove_dir_all(&surf_tmp).ok();
    // A small feature grid (all three channels) and a model of it trained on the pyramid.
    let rep = sub("rep");
    std::fs::write(
        rep.join("grid.json"),
        r#"{"representation": "grid", "encoding": {"levels": 3, "features_per_level": 2},
            "network": {"hidden_layers": 1, "width": 16, "output_dimensions": 6},
            "optimiser": {"learning_rate": 0.02, "batch_size": 256}}"#,
    )
    .unwrap();
    run_seed_tool(
        REPNET,
        &[
            "volume".into(),
            "--pyramid".into(),
            s(&pyr.join("p.npy")),
            "--channel".into(),
            "all".into(),
            "--config".into(),
            s(&rep.join("grid.json")),
            "--samples".into(),
            "3000".into(),
            "-o".into(),
            s(&rep.join("m")),
        ],
    );
}

fn common_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

// ---------------------------------------------------------------------------------------------
// Mutations
// ---------------------------------------------------------------------------------------------

struct Rng(Pcg32);

impl Rng {
    fn below(&mut self, n: usize) -> usize {
        if n == 0 { 0 } else { ((self.0.next_u32() as u64 * n as u64) >> 32) as usize }
    }
    fn byte(&mut self) -> u8 {
        self.0.next_u32() as u8
    }
    /// An offset in `len`, half the time in the first 512 bytes (where the headers are).
    fn offset(&mut self, len: usize) -> usize {
        if self.below(2) == 0 { self.below(len.min(512)) } else { self.below(len) }
    }
}

fn byte_mutation(rng: &mut Rng, bytes: &mut Vec<u8>) -> String {
    if bytes.is_empty() {
        bytes.extend((0..8).map(|_| rng.byte()));
        return "filled an empty file".into();
    }
    match rng.below(4) {
        0 => {
            let n = 1 + rng.below(8);
            let mut at = Vec::new();
            for _ in 0..n {
                let i = rng.offset(bytes.len());
                bytes[i] ^= 1 | rng.byte();
                at.push(i);
            }
            format!("flipped bytes at {at:?}")
        }
        1 => {
            let keep = rng.offset(bytes.len());
            bytes.truncate(keep);
            format!("truncated to {keep} bytes")
        }
        2 => {
            let at = rng.offset(bytes.len() + 1);
            let n = 1 + rng.below(64);
            let insert: Vec<u8> = (0..n).map(|_| rng.byte()).collect();
            bytes.splice(at..at, insert);
            format!("inserted {n} bytes at {at}")
        }
        _ => {
            let words: [&[u8]; 8] = [
                &[0xff; 4],
                &[0xff; 8],
                &[0xff, 0xff, 0xff, 0x7f],
                &[0, 0, 0, 0x80],
                &[0; 4],
                &[0; 8],
                &f64::NAN.to_le_bytes(),
                &1e308f64.to_le_bytes(),
            ];
            let w = words[rng.below(words.len())];
            let at = rng.offset(bytes.len());
            let end = (at + w.len()).min(bytes.len());
            bytes[at..end].copy_from_slice(&w[..end - at]);
            format!("word {w:02x?} at {at}")
        }
    }
}

/// A `.npy` with one shape number set to an extreme (the header re-padded), or its dtype changed.
fn npy_header_mutation(rng: &mut Rng, bytes: &mut Vec<u8>) -> Option<String> {
    let major = *bytes.get(6)?;
    let (len_bytes, start) = if major == 1 { (2, 10) } else { (4, 12) };
    let hlen = if major == 1 {
        u16::from_le_bytes(bytes.get(8..10)?.try_into().ok()?) as usize
    } else {
        u32::from_le_bytes(bytes.get(8..12)?.try_into().ok()?) as usize
    };
    let header = std::str::from_utf8(bytes.get(start..start + hlen)?).ok()?.to_string();
    let data = bytes[start + hlen..].to_vec();
    let (new_header, what) = if rng.below(4) == 0 {
        let descrs = ["'<f8'", "'|u1'", "'<i8'", "'>f4'", "'<f2'", "'|b1'", "'<c8'", "'<U4'", "'|O'"];
        let d = descrs[rng.below(descrs.len())];
        let a = header.find("'descr': ")? + 9;
        let b = a + header[a..].find(',')?;
        (format!("{}{d}{}", &header[..a], &header[b..]), format!("descr set to {d}"))
    } else {
        let a = header.find("'shape': (")? + 10;
        let b = a + header[a..].find(')')?;
        let mut dims: Vec<String> =
            header[a..b].split(',').map(|d| d.trim().to_string()).filter(|d| !d.is_empty()).collect();
        let extremes = ["0", "2147483647", "1099511627776", "4294967296", "18446744073709551615", "1", "-1"];
        let e = extremes[rng.below(extremes.len())];
        let what;
        if dims.is_empty() || rng.below(8) == 0 {
            dims.push(e.to_string());
            what = format!("shape dimension {e} appended");
        } else {
            let i = rng.below(dims.len());
            what = format!("shape[{i}] set to {e}");
            dims[i] = e.to_string();
        }
        let shape = if dims.len() == 1 { format!("{},", dims[0]) } else { dims.join(", ") };
        (format!("{}{shape}{}", &header[..a], &header[b..]), what)
    };
    let mut dict = new_header.trim_end().to_string();
    while (start + dict.len() + 1) % 64 != 0 {
        dict.push(' ');
    }
    dict.push('\n');
    let mut out = bytes[..8].to_vec();
    if len_bytes == 2 {
        out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    } else {
        out.extend_from_slice(&(dict.len() as u32).to_le_bytes());
    }
    out.extend_from_slice(dict.as_bytes());
    out.extend_from_slice(&data);
    *bytes = out;
    Some(what)
}

/// A discrete volume with one resolution int or bounding-box double set to an extreme.
fn gz_header_mutation(rng: &mut Rng, bytes: &mut Vec<u8>) -> Option<String> {
    let mut raw = Vec::new();
    flate2::read::GzDecoder::new(&bytes[..]).read_to_end(&mut raw).ok()?;
    if raw.len() < 60 {
        return None;
    }
    let what = if rng.below(2) == 0 {
        let i = rng.below(3);
        let e = [0i32, -1, i32::MAX, 1 << 20, i32::MIN, 7][rng.below(6)];
        raw[4 * i..4 * i + 4].copy_from_slice(&e.to_le_bytes());
        format!("resolution[{i}] set to {e}")
    } else {
        let i = rng.below(6);
        let e = [0.0f64, -1.0, 1e-304, 1e308, f64::NAN, f64::INFINITY, -1e308][rng.below(7)];
        raw[12 + 8 * i..20 + 8 * i].copy_from_slice(&e.to_le_bytes());
        format!("bbox[{i}] set to {e:e}")
    };
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    enc.write_all(&raw).unwrap();
    *bytes = enc.finish().unwrap();
    Some(what)
}

const JSON_MARK: &str = "\"__fuzz_extreme__\"";

/// Replaces one leaf of a JSON document with an extreme: returns the new text and what was done.
fn json_leaf_mutation(rng: &mut Rng, text: &str) -> Option<(String, String)> {
    let mut value: serde_json::Value = serde_json::from_str(text).ok()?;
    let mut leaves = Vec::new();
    fn collect(v: &serde_json::Value, path: String, out: &mut Vec<String>) {
        match v {
            serde_json::Value::Object(m) => m.iter().for_each(|(k, c)| collect(c, format!("{path}/{k}"), out)),
            serde_json::Value::Array(a) => {
                a.iter().enumerate().for_each(|(i, c)| collect(c, format!("{path}/{i}"), out))
            }
            _ => {}
        }
        out.push(path);
    }
    collect(&value, String::new(), &mut leaves);
    let pointer = leaves[rng.below(leaves.len())].clone();
    let extremes = [
        "1e308",
        "-1e308",
        "-1",
        "0",
        "1e-304",
        "18446744073709551615",
        "-9223372036854775808",
        "4294967296",
        "2147483647",
        "NaN",
        "Infinity",
        "1e999",
        "null",
        "\"\"",
        "\"NaN\"",
        "[]",
        "{}",
        "true",
        "0.5",
        "[1e308, 1e308, 1e308]",
        "[0, 0, 0]",
        "[-1, -1, -1]",
    ];
    let e = extremes[rng.below(extremes.len())];
    *value.pointer_mut(&pointer)? = serde_json::Value::String("__fuzz_extreme__".into());
    let out = serde_json::to_string_pretty(&value).ok()?.replacen(JSON_MARK, e, 1);
    Some((out, format!("JSON {pointer:?} set to {e}")))
}

fn safetensors_header_mutation(rng: &mut Rng, bytes: &mut Vec<u8>) -> Option<String> {
    let n = u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?) as usize;
    if rng.below(3) == 0 {
        let e = [0u64, u64::MAX, 1 << 32, (bytes.len() as u64) + 1, 7, (n as u64).wrapping_sub(1)][rng.below(6)];
        bytes[..8].copy_from_slice(&e.to_le_bytes());
        return Some(format!("safetensors header length set to {e}"));
    }
    let text = std::str::from_utf8(bytes.get(8..8 + n)?).ok()?;
    let (new, what) = json_leaf_mutation(rng, text)?;
    let mut out = (new.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(new.as_bytes());
    out.extend_from_slice(&bytes[8 + n..]);
    *bytes = out;
    Some(format!("safetensors header: {what}"))
}

/// Mutates `path` in place; returns what was done.
fn mutate_file(rng: &mut Rng, path: &Path) -> String {
    if rng.below(40) == 0 {
        std::fs::remove_file(path).unwrap();
        return "removed".into();
    }
    let mut bytes = std::fs::read(path).unwrap();
    let name = path.file_name().unwrap().to_string_lossy().to_string();
    let structured = if name.ends_with(".json") { rng.below(4) != 0 } else { rng.below(3) == 0 };
    let what = if structured {
        if name.ends_with(".npy") {
            npy_header_mutation(rng, &mut bytes)
        } else if name.ends_with(".gz") {
            gz_header_mutation(rng, &mut bytes)
        } else if name.ends_with(".json") {
            std::str::from_utf8(&bytes).ok().and_then(|t| json_leaf_mutation(rng, t)).map(|(t, w)| {
                bytes = t.into_bytes();
                w
            })
        } else if name.ends_with(".safetensors") {
            safetensors_header_mutation(rng, &mut bytes)
        } else {
            None
        }
    } else {
        None
    };
    let what = what.unwrap_or_else(|| byte_mutation(rng, &mut bytes));
    std::fs::write(path, &bytes).unwrap();
    what
}

// ---------------------------------------------------------------------------------------------
// Running a case
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Debug)]
enum Verdict {
    Exit0,
    Exit1,
    Panic,
    Signal,
    Timeout,
    BadExit,
    Leftover,
    NanOutput,
}

const VERDICTS: [Verdict; 8] = [
    Verdict::Exit0,
    Verdict::Exit1,
    Verdict::Panic,
    Verdict::Signal,
    Verdict::Timeout,
    Verdict::BadExit,
    Verdict::Leftover,
    Verdict::NanOutput,
];

struct Outcome {
    tool: &'static str,
    verdict: Verdict,
    report: String,
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            out.push(p.clone());
            if p.is_dir() {
                walk(&p, out);
            }
        }
    }
}

fn run_case(seeds: &Path, work: &Path, seed: u64, case: usize) -> Outcome {
    let target = &TARGETS[case % TARGETS.len()];
    let mut rng = Rng(Pcg32::new(seed, case as u64));
    let dir = work.join(format!("case-{case}"));
    let (inp, out) = (dir.join("in"), dir.join("out"));
    std::fs::create_dir_all(&out).unwrap();
    let bundle = target.mutate.split('/').next().unwrap();
    let what;
    let mut extreme = "";
    if target.mutate.is_empty() {
        extreme = ARG_EXTREMES[rng.below(ARG_EXTREMES.len())];
        what = format!("argument set to {extreme}");
    } else {
        copy_dir(&seeds.join(bundle), &inp.join(bundle));
        what = mutate_file(&mut rng, &inp.join(target.mutate));
    }
    let args: Vec<String> = target
        .args
        .iter()
        .map(|a| {
            if let Some(rel) = a.strip_prefix('@') {
                let first = rel.split('/').next().unwrap();
                if !target.mutate.is_empty() && first == bundle { s(&inp.join(rel)) } else { s(&seeds.join(rel)) }
            } else if let Some(name) = a.strip_prefix('#') {
                s(&out.join(name))
            } else if *a == "%" {
                extreme.to_string()
            } else {
                a.to_string()
            }
        })
        .collect();
    let stderr_path = dir.join("stderr");
    let repro = format!(
        "{} (target {}, mutating {:?}): {what}; PRINTVOL_FUZZ_SEED={seed} PRINTVOL_FUZZ_ONLY={case}",
        target.tool,
        case % TARGETS.len(),
        target.mutate
    );
    std::fs::write(dir.join("cmd.txt"), format!("{} {}\n{repro}\n", target.exe, args.join(" "))).unwrap();
    let mut cmd = Command::new(target.exe);
    cmd.args(&args)
        .arg("--quiet")
        .env("PRINTVOL_MAX_ALLOCATION_BYTES", "256M")
        .env("RUST_BACKTRACE", "0")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&stderr_path).unwrap());
    unsafe {
        cmd.pre_exec(|| {
            let limit = libc::rlimit { rlim_cur: ADDRESS_SPACE, rlim_max: ADDRESS_SPACE };
            if libc::setrlimit(libc::RLIMIT_AS, &limit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let start = Instant::now();
    let mut child = cmd.spawn().unwrap();
    let mut timed_out = false;
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if start.elapsed() > TIMEOUT {
            timed_out = true;
            child.kill().ok();
            break child.wait().unwrap();
        }
        std::thread::sleep(Duration::from_millis(3));
    };
    let stderr = std::fs::read_to_string(&stderr_path).unwrap_or_default();
    let mut files = Vec::new();
    walk(&dir, &mut files);
    let temporaries: Vec<_> = files
        .iter()
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy();
            n.ends_with(".tmp") || n.starts_with('.')
        })
        .collect();
    let mut outputs = Vec::new();
    walk(&out, &mut outputs);
    let tail: String =
        stderr.lines().rev().take(4).collect::<Vec<_>>().into_iter().rev().collect::<Vec<_>>().join("\n    ");
    let (verdict, detail) = if timed_out {
        (Verdict::Timeout, format!("killed after {TIMEOUT:?}"))
    } else if stderr.contains("panicked") {
        (Verdict::Panic, String::new())
    } else if let Some(sig) = status.signal() {
        (Verdict::Signal, format!("signal {sig}"))
    } else if status.code() == Some(2)
        && target.mutate.is_empty()
        && stderr.contains("For more information, try '--help'")
    {
        // clap's usage error (exit 2) for an argument it cannot parse or that its parser refuses.
        (Verdict::Exit1, String::new())
    } else if !matches!(status.code(), Some(0 | 1)) {
        (Verdict::BadExit, format!("exit {:?}", status.code()))
    } else if !temporaries.is_empty() {
        (Verdict::Leftover, format!("temporaries {temporaries:?}"))
    } else if status.code() == Some(1) && !outputs.is_empty() {
        (Verdict::Leftover, format!("failed but left {outputs:?}"))
    } else if status.code() == Some(1) {
        (Verdict::Exit1, String::new())
    } else {
        let nan = outputs
            .iter()
            .filter(|p| p.extension().is_some_and(|e| e == "npy"))
            .filter_map(|p| read_array::<f32>(p).ok().map(|a| (p.clone(), a)))
            .find_map(|(p, a)| a.data.iter().position(|v| v.is_nan()).map(|i| (p, i)));
        match nan {
            Some((p, i)) => (Verdict::NanOutput, format!("NaN at flat index {i} of {}", p.display())),
            None => (Verdict::Exit0, String::new()),
        }
    };
    let bad = !matches!(verdict, Verdict::Exit0 | Verdict::Exit1);
    if bad && let Ok(keep) = std::env::var("PRINTVOL_FUZZ_KEEP") {
        let to = Path::new(&keep).join(format!("case-{case}-{}", target.tool));
        std::fs::create_dir_all(&to).unwrap();
        copy_dir(&dir, &to);
    }
    std::fs::remove_dir_all(&dir).ok();
    let report = if bad { format!("{verdict:?}: {repro} {detail}\n    {tail}") } else { String::new() };
    Outcome { tool: target.tool, verdict, report }
}

fn env_num(name: &str) -> Option<u64> {
    std::env::var(name).ok().map(|v| v.parse().unwrap_or_else(|_| panic!("{name}={v}: not a number")))
}

#[test]
fn mutated_inputs_never_crash_hang_or_leave_files() {
    let cases = env_num("PRINTVOL_FUZZ_CASES").map_or(FUZZ_CASES_CI, |n| n as usize);
    let seed = env_num("PRINTVOL_FUZZ_SEED").unwrap_or(FUZZ_SEED_CI);
    let only = env_num("PRINTVOL_FUZZ_ONLY").map(|n| n as usize);
    let threads = env_num("PRINTVOL_FUZZ_THREADS")
        .map_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()).min(4), |n| n as usize)
        .max(1);
    let tmp = tempfile::tempdir().unwrap();
    let seeds = tmp.path().join("seeds");
    let work = tmp.path().join("work");
    let start = Instant::now();
    make_seeds(&seeds);
    let seeding = start.elapsed();
    let list: Vec<usize> = match only {
        Some(c) => vec![c],
        None => (0..cases).collect(),
    };
    let next = AtomicUsize::new(0);
    let outcomes = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&case) = list.get(i) else { break };
                    let outcome = run_case(&seeds, &work, seed, case);
                    outcomes.lock().unwrap().push(outcome);
                }
            });
        }
    });
    let outcomes = outcomes.into_inner().unwrap();
    let mut counts: BTreeMap<&str, [usize; 8]> = BTreeMap::new();
    for o in &outcomes {
        counts.entry(o.tool).or_default()[VERDICTS.iter().position(|v| *v == o.verdict).unwrap()] += 1;
    }
    let mut table = format!(
        "fuzz: seed {seed}, {} runs in {:.1} s (seeds {:.1} s), {threads} threads\n{:<16} {:>5} {:>6} {:>6} {:>6} {:>7} {:>8} {:>8} {:>9} {:>5}\n",
        outcomes.len(),
        start.elapsed().as_secs_f64(),
        seeding.as_secs_f64(),
        "tool",
        "runs",
        "exit0",
        "exit1",
        "panic",
        "signal",
        "timeout",
        "bad-exit",
        "leftover",
        "NaN"
    );
    let mut total = [0usize; 8];
    for (tool, c) in counts.iter().map(|(t, c)| (t.to_string(), *c)).chain(std::iter::once(("total".into(), [0; 8]))) {
        let c = if tool == "total" { total } else { c };
        for (t, v) in total.iter_mut().zip(c) {
            if tool != "total" {
                *t += v;
            }
        }
        table += &format!(
            "{tool:<16} {:>5} {:>6} {:>6} {:>6} {:>7} {:>8} {:>8} {:>9} {:>5}\n",
            c.iter().sum::<usize>(),
            c[0],
            c[1],
            c[2],
            c[3],
            c[4],
            c[5],
            c[6],
            c[7]
        );
    }
    println!("{table}");
    let failures: Vec<&str> = outcomes.iter().filter(|o| !o.report.is_empty()).map(|o| o.report.as_str()).collect();
    assert!(
        failures.is_empty(),
        "{} of {} runs failed:\n{}\n{table}",
        failures.len(),
        outcomes.len(),
        failures.join("\n")
    );
}
