//! Configs A–D end to end through `make` (the CI smoke test): a small volume added as a user adds one
//! (`data/volumes/<v>_discrete_volume.gz`), all four configs at `QUALITY=draft` with `make -j2`, the
//! outputs' shapes and values, the metrics of A, B, C against D, and the settings stamps: a second
//! run is a no-op, a changed setting reruns exactly the configs it concerns, a touched volume reruns.
//!
//! The volume's name carries this process's id, so that two runs of the test (two checkouts' CI, or
//! two people in one tree) cannot meet; leftovers of runs whose process is gone are removed first.
//! `make` runs the tools cargo built for this test (`BIN=`), so it never starts cargo itself.

mod common;

use common::{repo_root, run_ok};
use printvol::io::npy::{read_array, read_array_shaped};
use printvol::io::png::read_png;
use printvol::materials::{AIR, BLACK, CYAN, MAGENTA, WHITE, YELLOW};
use printvol::volume::{PRINTER_VOXEL_MM_XYZ, Volume};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Instant, SystemTime};

const METRICS: &str = env!("CARGO_BIN_EXE_metrics");
const PREFIX: &str = "ci-tiny";
const CONFIGS: [&str; 4] = ["a", "b", "c", "d"];
const TARGETS: [&str; 4] = ["config-a", "config-b", "config-c", "config-d"];
/// Shape (z, y, x) of the volume and its air border.
const SHAPE: [usize; 3] = [24, 20, 32];
const BORDER: usize = 2;
/// Layers of halftoned colour at the top (+z) of the white box.
const TOP_LAYERS: usize = 3;
const VDB_MAGIC: [u8; 8] = [0x20, 0x42, 0x44, 0x56, 0, 0, 0, 0];

/// A white box with a halftoned coloured top and an air border: an ordered (4 × 4 Bayer) dither of
/// cyan rising along x, magenta along y, yellow and black dots, so all five materials occur.
fn tiny_volume() -> Volume {
    const BAYER: [[usize; 4]; 4] = [[0, 8, 2, 10], [12, 4, 14, 6], [3, 11, 1, 9], [15, 7, 13, 5]];
    let [nz, ny, nx] = SHAPE;
    let mut labels = vec![AIR; nz * ny * nx];
    for z in BORDER..nz - BORDER {
        for y in BORDER..ny - BORDER {
            for x in BORDER..nx - BORDER {
                let label = if z >= nz - BORDER - TOP_LAYERS {
                    let t = (BAYER[y % 4][x % 4] as f64 + 0.5) / 16.0;
                    let u = (x - BORDER) as f64 / (nx - 2 * BORDER) as f64;
                    let v = (y - BORDER) as f64 / (ny - 2 * BORDER) as f64;
                    if (x + 2 * y + 3 * z) % 11 == 0 {
                        BLACK
                    } else if u * 0.6 > t {
                        CYAN
                    } else if v * 0.6 > t {
                        MAGENTA
                    } else if (x + y + z) % 5 == 0 {
                        YELLOW
                    } else {
                        WHITE
                    }
                } else {
                    WHITE
                };
                labels[(z * ny + y) * nx + x] = label;
            }
        }
    }
    Volume::new(SHAPE, labels, PRINTER_VOXEL_MM_XYZ)
}

/// The scratch volume `ci-tiny-<pid>`: its volume file and its out/ folder, removed on drop (also
/// when the test fails).
struct Scratch {
    root: PathBuf,
    name: String,
}

impl Scratch {
    /// `ci-tiny-<pid>`, or `ci-tiny-<pid>-<tag>` for a second scratch volume of the same process.
    fn new(root: &Path, tag: Option<&str>) -> Scratch {
        remove_stale(root);
        let name = match tag {
            None => format!("{PREFIX}-{}", std::process::id()),
            Some(tag) => format!("{PREFIX}-{}-{tag}", std::process::id()),
        };
        let scratch = Scratch { root: root.to_path_buf(), name };
        scratch.remove();
        scratch
    }

    fn volume_file(&self) -> PathBuf {
        self.root.join("data/volumes").join(format!("{}_discrete_volume.gz", self.name))
    }

    fn out(&self) -> PathBuf {
        self.root.join("out").join(&self.name)
    }

    fn config(&self, x: &str) -> PathBuf {
        self.out().join(format!("config-{x}"))
    }

    fn remove(&self) {
        remove_scratch(&self.root, &self.name);
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        self.remove();
    }
}

fn remove_scratch(root: &Path, name: &str) {
    let _ = std::fs::remove_dir_all(root.join("out").join(name));
    for file in [format!("{name}_discrete_volume.gz"), format!("{name}.npy"), format!("{name}.json")] {
        let _ = std::fs::remove_file(root.join("data/volumes").join(file));
    }
}

/// Removes the scratch volumes (`ci-tiny`, `ci-tiny-<pid>`) of earlier runs whose process is gone.
fn remove_stale(root: &Path) {
    let mut names = std::collections::BTreeSet::new();
    for dir in [root.join("out"), root.join("data/volumes")] {
        for entry in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            let file = entry.file_name().to_string_lossy().into_owned();
            let Some(rest) = file.strip_prefix(PREFIX) else { continue };
            let stem = rest.split(['_', '.']).next().unwrap_or("");
            // The pid is what follows the prefix up to the next '-' (a tag may follow).
            let pid = stem.strip_prefix('-').map(|rest| rest.split('-').next().unwrap_or("").parse::<u32>());
            let alive = match pid {
                Some(Ok(pid)) => Path::new(&format!("/proc/{pid}")).exists(),
                Some(Err(_)) => continue, // not one of ours
                None if stem.is_empty() => false,
                None => continue,
            };
            if !alive {
                names.insert(format!("{PREFIX}{stem}"));
            }
        }
    }
    for name in names {
        remove_scratch(root, &name);
    }
}

struct MakeRun {
    code: i32,
    output: String,
    seconds: f64,
}

/// Runs `make ARGS VOLUME=<name> BIN=<cargo's tools>` in the repository root, independent of any
/// make that runs this test (its MAKEFLAGS) and of settings in the environment.
fn make(scratch: &Scratch, args: &[&str]) -> MakeRun {
    let bin = Path::new(METRICS).parent().unwrap();
    let start = Instant::now();
    let mut command = Command::new("make");
    command
        .current_dir(&scratch.root)
        .arg("--no-print-directory")
        .args(args)
        .arg(format!("VOLUME={}", scratch.name))
        .arg(format!("BIN={}", bin.display()));
    for var in [
        "MAKEFLAGS",
        "MFLAGS",
        "MAKELEVEL",
        "MAKEFILES",
        "QUALITY",
        "SPP",
        "REPNET_SAMPLES",
        "REPNET_TIME_BUDGET",
        "REPNET_CONFIG",
    ] {
        command.env_remove(var);
    }
    for var in ["RPNN_MODEL", "KERNEL", "VOLUME"] {
        command.env_remove(var);
    }
    let out = command.output().expect("cannot start make");
    let output = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    MakeRun { code: out.status.code().unwrap_or(-1), output, seconds: start.elapsed().as_secs_f64() }
}

fn make_ok(scratch: &Scratch, args: &[&str]) -> MakeRun {
    let run = make(scratch, args);
    assert_eq!(run.code, 0, "make {args:?} failed:\n{}", run.output);
    run
}

/// `make -q ARGS`: 0 when everything is up to date, 1 when something would be remade.
fn make_q(scratch: &Scratch, args: &[&str]) -> i32 {
    let mut all = vec!["-q"];
    all.extend_from_slice(args);
    let run = make(scratch, &all);
    assert!(run.code == 0 || run.code == 1, "make {all:?} failed (exit {}):\n{}", run.code, run.output);
    run.code
}

fn mtime(path: &Path) -> SystemTime {
    std::fs::metadata(path).and_then(|m| m.modified()).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// How many recipe lines of a make run start `tool` (the tools run as `<BIN>/tool`).
fn runs_of(run: &MakeRun, tool: &str) -> usize {
    let bin = Path::new(METRICS).parent().unwrap().display().to_string();
    run.output.matches(&format!("{bin}/{tool} ")).count()
}

fn finite(v: &Value, what: &str) -> f64 {
    let x = v.as_f64().unwrap_or_else(|| panic!("{what} is not a number: {v}"));
    assert!(x.is_finite(), "{what} = {x} is not finite");
    x
}

/// Shapes and values of one config's outputs; returns its stage names.
fn check_config(scratch: &Scratch, x: &str, positions: &printvol::io::npy::Array<i32>) -> Vec<String> {
    let dir = scratch.config(x);
    let n = positions.shape[0];
    let appearance = read_array_shaped::<f32>(&dir.join("appearance.npy"), &[Some(n), Some(3)])
        .unwrap_or_else(|e| panic!("config-{x}: {e}"));
    if let Some((i, v)) = appearance.data.iter().enumerate().find(|(_, v)| !v.is_finite() || **v < 0.0) {
        panic!("config-{x}: appearance element {i} (voxel {}, channel {}) is {v}", i / 3, i % 3);
    }
    assert!(appearance.data.iter().any(|&v| v > 0.0), "config-{x}: appearance is all zero");
    let own = read_array::<i32>(&dir.join("positions.npy")).unwrap();
    assert_eq!(&own, positions, "config-{x}: positions.npy differs from the volume's");

    let vdb = std::fs::read(dir.join("appearance.vdb")).unwrap_or_else(|e| panic!("config-{x}: appearance.vdb: {e}"));
    assert!(vdb.len() > 64 && vdb[..8] == VDB_MAGIC, "config-{x}: appearance.vdb is not an OpenVDB file");
    let png = read_png(&dir.join("appearance.png")).unwrap_or_else(|e| panic!("config-{x}: {e}"));
    assert!(png.width > 0 && png.height > 0, "config-{x}: empty picture");

    let log: Value = serde_json::from_slice(&std::fs::read(dir.join("log.json")).unwrap())
        .unwrap_or_else(|e| panic!("config-{x}: log.json does not parse: {e}"));
    assert_eq!(log["quality"], "draft", "config-{x}: log.json {log}");
    let stages = log["stages"].as_array().unwrap_or_else(|| panic!("config-{x}: log.json has no stages: {log}"));
    assert!(!stages.is_empty(), "config-{x}: log.json has no stages");
    let mut names = Vec::new();
    for stage in stages {
        let name = stage["stage"].as_str().unwrap_or_else(|| panic!("config-{x}: stage without a name: {stage}"));
        let seconds = finite(&stage["seconds"], &format!("config-{x} stage {name} seconds"));
        assert!(seconds >= 0.0, "config-{x}: stage {name} took {seconds} s");
        assert!(stage["command"].as_str().is_some_and(|c| !c.is_empty()), "config-{x}: stage {name}: no command");
        names.push(name.to_string());
        print!("{}{name} {seconds:.1} s", if names.len() == 1 { format!("config-{x} stages: ") } else { ", ".into() });
    }
    println!();
    names
}

fn settings(scratch: &Scratch, x: &str) -> String {
    std::fs::read_to_string(scratch.config(x).join("settings.txt"))
        .unwrap_or_else(|e| panic!("config-{x}: settings.txt: {e}"))
}

/// `metrics` of config `x` against D: every headline metric and every per-channel one finite.
fn check_metrics(scratch: &Scratch, x: &str) -> Value {
    let json = scratch.out().join(format!("metrics-{x}-vs-d.json"));
    let reference = scratch.config("d").join("appearance.npy");
    let prediction = scratch.config(x).join("appearance.npy");
    run_ok(
        METRICS,
        &[
            "--reference",
            reference.to_str().unwrap(),
            "--prediction",
            prediction.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
            "--quiet",
        ],
    );
    let report: Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    for key in ["rmse", "rmse_srgb", "nrmse", "psnr", "mape"] {
        finite(&report[key], &format!("{x} vs D: {key}"));
    }
    for key in ["mean", "max"] {
        let de = finite(&report["de2000"][key], &format!("{x} vs D: de2000 {key}"));
        assert!(de >= 0.0, "{x} vs D: de2000 {key} = {de}");
    }
    let channels = report["per_channel"].as_object().expect("per_channel");
    assert_eq!(channels.len(), 3, "{x} vs D: per_channel {channels:?}");
    for (channel, m) in channels {
        for key in ["rmse", "nrmse", "psnr", "mape"] {
            finite(&m[key], &format!("{x} vs D: {channel} {key}"));
        }
    }
    report
}

#[test]
fn all_four_configs_at_draft_quality_and_their_settings() {
    let root = repo_root();
    let scratch = Scratch::new(&root, None);
    let start = Instant::now();
    tiny_volume().save(&scratch.volume_file(), None).unwrap();
    let draft: Vec<&str> = ["-j2"].into_iter().chain(TARGETS).chain(["QUALITY=draft"]).collect();

    // All four configs, in parallel where make can.
    let first = make_ok(&scratch, &draft);
    println!("make -j2 config-a config-b config-c config-d QUALITY=draft: {:.1} s", first.seconds);
    assert_eq!(runs_of(&first, "surface-voxels"), 1, "surface voxels made once:\n{}", first.output);
    assert_eq!(
        runs_of(&first, "blur-pyramid"),
        1,
        "one Gaussian pyramid, for C (B builds its compact one in memory):\n{}",
        first.output
    );

    let positions = read_array_shaped::<i32>(&scratch.out().join("positions.npy"), &[None, Some(3)]).unwrap();
    let n = positions.shape[0];
    assert!(n > 0, "no surface voxels");
    println!("{}: {n} surface voxels", scratch.name);
    let stages: Vec<Vec<String>> = CONFIGS.iter().map(|x| check_config(&scratch, x, &positions)).collect();
    assert_eq!(stages[0], ["stencils-rpnn"], "config-a stages (stencils piped into the network)");
    assert_eq!(stages[1], ["stencils-rpnn"], "config-b stages (stencils piped into the network)");
    for x in ["a", "b"] {
        let stored: Vec<_> = std::fs::read_dir(scratch.config(x))
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().ends_with("_stencils.npy"))
            .map(|e| e.file_name())
            .collect();
        assert!(stored.is_empty(), "config-{x} piped its stencils, yet stored {stored:?}");
    }
    assert!(stages[2].iter().any(|s| s.starts_with("repnet")), "config-c trains networks: {:?}", stages[2]);
    assert_eq!(stages[2].last().map(String::as_str), Some("rpnn"), "config-c stages {:?}", stages[2]);
    assert_eq!(stages[3], ["mc-render"], "config-d stages");
    for x in CONFIGS {
        assert!(settings(&scratch, x).contains("quality=draft"), "config-{x}: {}", settings(&scratch, x));
    }
    assert!(settings(&scratch, "d").contains("spp=16"), "config-d: {}", settings(&scratch, "d"));

    for x in ["a", "b", "c"] {
        let report = check_metrics(&scratch, x);
        let m = |v: &Value| v.as_f64().unwrap();
        println!(
            "{} vs D: rmse {:.4}, nrmse {:.4}, psnr {:.2} dB, de2000 mean {:.2}",
            x.to_uppercase(),
            m(&report["rmse"]),
            m(&report["nrmse"]),
            m(&report["psnr"]),
            m(&report["de2000"]["mean"])
        );
    }

    // make compare: Table 5.9 from Config C's stencils, every pair and speed row finite.
    make_ok(&scratch, &["compare", "QUALITY=draft"]);
    let compare: Value =
        serde_json::from_str(&std::fs::read_to_string(scratch.out().join("compare.json")).unwrap()).unwrap();
    let nrmse = finite(&compare["table_5_9"]["nrmse"], "table 5.9 nrmse");
    assert!(nrmse > 0.0 && nrmse < 1.0, "Table 5.9 nRMSE {nrmse}");
    // The fine-tuned variants (config-b-tuned, config-c-tuned) are optional and not run here.
    for row in compare["speed"].as_array().unwrap().iter().filter(|r| !r["config"].as_str().unwrap().ends_with("tuned"))
    {
        assert_eq!(row["ran"], true, "{row}");
        if row["config"] != "d" {
            let rmse = finite(&row["rmse_vs_d"], "speed row rmse_vs_d");
            assert!(rmse > 0.0, "{row}");
            finite(&row["seconds"], "speed row seconds");
        }
    }
    for (key, pair) in compare["pairs"].as_object().unwrap().iter().filter(|(k, _)| !k.contains("tuned")) {
        finite(&pair["rmse"], key);
        finite(&pair["de2000_mean"], key);
    }
    assert!(scratch.out().join("compare.png").is_file() && scratch.out().join("compare.md").is_file());

    // A second run is a no-op: make -q agrees, and make runs no tool and rewrites nothing.
    let npys: Vec<PathBuf> = CONFIGS.iter().map(|x| scratch.config(x).join("appearance.npy")).collect();
    let times: Vec<SystemTime> = npys.iter().map(|p| mtime(p)).collect();
    let stamps: Vec<SystemTime> = CONFIGS.iter().map(|x| mtime(&scratch.config(x).join("settings.txt"))).collect();
    assert_eq!(make_q(&scratch, &draft), 0, "make -q after a complete run");
    let again = make_ok(&scratch, &draft);
    let bin = Path::new(METRICS).parent().unwrap().display().to_string();
    assert!(!again.output.contains(&format!("{bin}/")), "a second run ran tools:\n{}", again.output);
    assert!(again.output.contains("Nothing to be done") || again.output.contains("up to date"), "{}", again.output);
    assert_eq!(npys.iter().map(|p| mtime(p)).collect::<Vec<_>>(), times, "a second run rewrote outputs");
    let stamps_again: Vec<SystemTime> =
        CONFIGS.iter().map(|x| mtime(&scratch.config(x).join("settings.txt"))).collect();
    assert_eq!(stamps_again, stamps, "a second run rewrote the settings stamps");

    // A changed setting reruns what it concerns: QUALITY every config, REPNET_SAMPLES only C, SPP only D.
    for target in TARGETS {
        assert_eq!(make_q(&scratch, &[target]), 1, "make -q {target} at QUALITY=full after draft");
        let spp8 = make_q(&scratch, &[target, "QUALITY=draft", "SPP=8"]);
        assert_eq!(spp8, if target == "config-d" { 1 } else { 0 }, "make -q {target} QUALITY=draft SPP=8");
        let budget = make_q(&scratch, &[target, "QUALITY=draft", "REPNET_SAMPLES=6000"]);
        assert_eq!(
            budget,
            if target == "config-c" { 1 } else { 0 },
            "make -q {target} QUALITY=draft REPNET_SAMPLES=6000"
        );
    }
    let spp8: Vec<&str> = draft.iter().copied().chain(["SPP=8"]).collect();
    let rerun = make_ok(&scratch, &spp8);
    println!("make -j2 ... QUALITY=draft SPP=8: {:.1} s", rerun.seconds);
    assert_eq!(runs_of(&rerun, "mc-render"), 1, "SPP=8 reruns D:\n{}", rerun.output);
    for tool in ["surface-voxels", "blur-pyramid", "query-stencils", "rpnn-predict", "train-repnet"] {
        assert_eq!(runs_of(&rerun, tool), 0, "SPP=8 reran {tool}:\n{}", rerun.output);
    }
    assert_eq!(rerun.output.matches("to-vdb ").count(), 1, "only D's .vdb is remade:\n{}", rerun.output);
    for (i, x) in CONFIGS.iter().enumerate() {
        let changed = mtime(&npys[i]) != times[i];
        assert_eq!(changed, *x == "d", "config-{x}: appearance.npy rewritten: {changed}");
    }
    assert!(settings(&scratch, "d").contains("spp=8"), "config-d: {}", settings(&scratch, "d"));
    let log_d: Value = serde_json::from_slice(&std::fs::read(scratch.config("d").join("log.json")).unwrap()).unwrap();
    assert!(log_d["stages"][0]["command"].as_str().unwrap().contains("--spp 8"), "config-d log: {log_d}");
    check_config(&scratch, "d", &positions);
    assert_eq!(make_q(&scratch, &spp8), 0, "make -q after the SPP=8 run");

    // A touched volume reruns everything.
    std::fs::File::options()
        .write(true)
        .open(scratch.volume_file())
        .and_then(|f| f.set_modified(SystemTime::now()))
        .unwrap();
    assert_eq!(make_q(&scratch, &spp8), 1, "make -q after touching the volume");
    for target in TARGETS.iter().chain(&["surface", "pyramid"]) {
        assert_eq!(
            make_q(&scratch, &[target, "QUALITY=draft", "SPP=8"]),
            1,
            "make -q {target} after touching the volume"
        );
    }
    println!("configs test: {:.1} s in all", start.elapsed().as_secs_f64());
}

/// `make help` names every target that a Makefile declares phony (internal helpers aside).
#[test]
fn help_lists_every_target() {
    let root = repo_root();
    let out = Command::new("make")
        .current_dir(&root)
        .args(["--no-print-directory", "help"])
        .env_remove("MAKEFLAGS")
        .env_remove("MAKELEVEL")
        .output()
        .expect("cannot start make");
    assert!(out.status.success(), "make help failed: {}", String::from_utf8_lossy(&out.stderr));
    let help = String::from_utf8_lossy(&out.stdout).into_owned();
    // The phony targets of the files make actually reads, from its database (`make -p`).
    let database = Command::new("make")
        .current_dir(&root)
        .args(["--no-print-directory", "-pq", "help"])
        .env_remove("MAKEFLAGS")
        .env_remove("MAKELEVEL")
        .output()
        .expect("cannot start make");
    let database = String::from_utf8_lossy(&database.stdout).into_owned();
    let phony: Vec<String> = database
        .lines()
        .filter_map(|line| line.strip_prefix(".PHONY:"))
        .flat_map(|names| names.split_whitespace().map(str::to_string))
        .collect();
    assert!(phony.len() > 10, "no .PHONY targets found");
    // Named in help as `make NAME`, or with its siblings as `make config-a|b|c|d`.
    let listed: Vec<String> = help
        .split_whitespace()
        .collect::<Vec<_>>()
        .windows(2)
        .filter(|w| w[0] == "make")
        .flat_map(|w| {
            let mut parts = w[1].split('|');
            let first = parts.next().unwrap().to_string();
            let stem = first.rsplit_once('-').map(|(s, _)| format!("{s}-")).unwrap_or_default();
            std::iter::once(first.clone()).chain(parts.map(move |p| format!("{stem}{p}"))).collect::<Vec<_>>()
        })
        .collect();
    for name in phony.iter().filter(|n| !["help", "FORCE", "rpnn-model-present"].contains(&n.as_str())) {
        assert!(listed.contains(name), "make help does not list `{name}`:\n{help}");
    }
}

/// A private SLURM cluster (tests/slurm/cluster.sh) for the length of a test; stopped on drop.
struct Cluster {
    dir: tempfile::TempDir,
}

impl Cluster {
    /// Starts one, or returns None where SLURM is not installed (a failure under CI=true, whose
    /// .ci/run installs it).
    fn start() -> Option<Cluster> {
        let installed = Command::new("sh").args(["-c", "command -v slurmctld && command -v munged"]).output();
        if !installed.is_ok_and(|o| o.status.success()) {
            assert!(
                std::env::var("CI").as_deref() != Ok("true"),
                "CI=true but SLURM is not installed: apt-get install slurm-wlm munge"
            );
            eprintln!("skipping the SLURM runs: slurmctld or munged not found (apt-get install slurm-wlm munge)");
            return None;
        }
        let dir = tempfile::tempdir().unwrap();
        let script = repo_root().join("tests/slurm/cluster.sh");
        let out = Command::new("bash").arg(&script).args(["start"]).arg(dir.path()).output().unwrap();
        assert!(out.status.success(), "cluster.sh start failed:\n{}", String::from_utf8_lossy(&out.stderr));
        Some(Cluster { dir })
    }

    fn conf(&self) -> PathBuf {
        self.dir.path().join("slurm.conf")
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let script = repo_root().join("tests/slurm/cluster.sh");
        let _ = Command::new("bash").arg(&script).arg("stop").arg(self.dir.path()).output();
    }
}

/// The files of config x that must not depend on how it was run: the appearance and its side files.
fn outputs(scratch: &Scratch, x: &str) -> Vec<(String, Vec<u8>)> {
    let names: &[&str] = match x {
        "d" => &["appearance.npy", "appearance.stderr.npy", "appearance.samples.npy", "positions.npy"],
        _ => &["appearance.npy", "positions.npy"],
    };
    names
        .iter()
        .map(|n| {
            let path = scratch.config(x).join(n);
            (n.to_string(), std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
        })
        .collect()
}

/// Configs A and D (a network and Monte Carlo) in 3 shards with make -j2, and then as a SLURM job
/// array and a merge job on a private single-node cluster: byte for byte the unsharded runs.
#[test]
fn sharded_configs_locally_and_on_slurm_equal_the_unsharded_runs() {
    let root = repo_root();
    let scratch = Scratch::new(&root, Some("shards"));
    tiny_volume().save(&scratch.volume_file(), None).unwrap();
    let targets = ["config-a", "config-d", "QUALITY=draft"];
    make_ok(&scratch, &[&["-j2"], &targets[..]].concat());
    let whole: Vec<_> = ["a", "d"].iter().map(|x| outputs(&scratch, x)).collect();
    let same = |how: &str| {
        for (x, want) in ["a", "d"].iter().zip(&whole) {
            for ((name, got), (_, want)) in outputs(&scratch, x).iter().zip(want) {
                assert!(got == want, "config-{x} {how}: {name} differs from the unsharded run's");
            }
        }
    };
    let clear = || {
        for x in ["a", "d"] {
            std::fs::remove_dir_all(scratch.config(x)).unwrap();
        }
    };

    clear();
    let run = make_ok(&scratch, &[&["-j2", "SHARDS=3"], &targets[..]].concat());
    assert_eq!(runs_of(&run, "merge-shards"), 2, "one merge per config:\n{}", run.output);
    same("in 3 shards");
    let log: Value = serde_json::from_slice(&std::fs::read(scratch.config("d").join("log.json")).unwrap()).unwrap();
    let names: Vec<&str> = log["stages"].as_array().unwrap().iter().map(|s| s["stage"].as_str().unwrap()).collect();
    assert_eq!(names, ["mc-render", "mc-render", "mc-render", "merge-shards"], "config-d's stages in 3 shards");
    assert_eq!(make_q(&scratch, &[&["SHARDS=3"], &targets[..]].concat()), 0, "a sharded run is up to date after it");

    let Some(cluster) = Cluster::start() else { return };
    clear();
    let start = Instant::now();
    let conf = format!("SLURM_CONF={}", cluster.conf().display());
    // make passes SLURM_CONF on to its recipes' environment as a command-line variable.
    let run = make_ok(&scratch, &[&["SHARDS=3", "SCHEDULER=slurm", conf.as_str()], &targets[..]].concat());
    println!("SLURM: configs A and D in 3 shards each: {:.1} s", start.elapsed().as_secs_f64());
    assert!(run.output.contains("submitted job array"), "no job array was submitted:\n{}", run.output);
    same("on SLURM in 3 shards");
    let logs: Vec<_> = std::fs::read_dir(scratch.config("d").join("slurm")).unwrap().flatten().collect();
    assert!(logs.len() >= 4, "config-d: expected 3 task logs and a merge log, found {}", logs.len());

    // A shard that fails fails the config and names the task; nothing new is merged.
    clear();
    let run = make(&scratch, &["SHARDS=2", "SCHEDULER=slurm", conf.as_str(), "config-d", "QUALITY=draft", "SPP=0"]);
    assert_ne!(run.code, 0, "a failing shard on SLURM did not fail make:\n{}", run.output);
    assert!(run.output.contains("failed") && run.output.contains("task 0"), "{}", run.output);
    assert!(!scratch.config("d").join("appearance.npy").exists(), "a failed SLURM run left an appearance");
}
