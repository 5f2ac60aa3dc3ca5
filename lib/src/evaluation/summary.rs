//! The combined report over volumes (`REPORT.md`): Tables 5.9 and 5.10 beside the thesis's, speed
//! against error per volume and config, the fine-tuned variants beside B and C (where they ran),
//! the pictures and the settings, from each volume's `compare.json`.

use super::comparison::{Comparison, PAIRS, SPEED_EXPLANATION, equal_error_cells, mib, num, secs, signed_rgb};
use super::{Config, thesis};
use crate::io::atomic::write_atomically;
use crate::io::json::read_json;
use crate::{Error, Result};
use std::fmt::Write;
use std::path::{Component, Path, PathBuf};

/// The machine the numbers were measured on, and the date of the report.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Machine {
    pub cpu: String,
    pub cores: usize,
    pub memory_gib: Option<f64>,
    /// UTC, YYYY-MM-DD.
    pub date: String,
}

/// This machine: `/proc/cpuinfo`'s model name and processor count, `/proc/meminfo`'s total.
pub fn this_machine() -> Machine {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let cpu = cpuinfo
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, v)| v.trim().to_string())
        .unwrap_or_else(|| "unknown CPU".into());
    let listed = cpuinfo.lines().filter(|l| l.starts_with("processor")).count();
    let cores = if listed > 0 { listed } else { std::thread::available_parallelism().map_or(1, |n| n.get()) };
    let memory_gib = std::fs::read_to_string("/proc/meminfo").ok().and_then(|m| {
        let line = m.lines().find(|l| l.starts_with("MemTotal:"))?;
        let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
        Some(kb / (1024.0 * 1024.0))
    });
    let days = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs() / 86_400);
    Machine { cpu, cores, memory_gib, date: civil_date(days as i64) }
}

/// Days since 1970-01-01 as YYYY-MM-DD (proleptic Gregorian; H. Hinnant's algorithm).
pub fn civil_date(days: i64) -> String {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

/// One volume of the report: its comparison, or `None` when `compare.json` does not exist.
#[derive(Debug, Clone)]
pub struct VolumeEntry {
    pub name: String,
    pub comparison: Option<Comparison>,
    /// The picture's link, relative to the report.
    pub picture: Option<String>,
    /// The link of the volume seen from several sides (`out/<v>/sides.png`), where it exists.
    pub sides: Option<String>,
}

/// Reads `<out>/<v>/compare.json` of each volume and copies `<out>/<v>/compare.png` to
/// `<images>/<v>-compare.png` (and `<out>/<v>/sides.png`, where `make report` made one, to
/// `<images>/<v>-sides.png`); links are made relative to the folder of `report`. Fails when no
/// volume has a `compare.json`, or when one exists but cannot be read.
pub fn gather(out: &Path, volumes: &[String], images: &Path, report: &Path) -> Result<Vec<VolumeEntry>> {
    let mut entries = Vec::new();
    for name in volumes {
        let json = out.join(name).join("compare.json");
        let comparison = if json.is_file() { Some(read_json::<Comparison>(&json)?) } else { None };
        entries.push(VolumeEntry { name: name.clone(), comparison, picture: None, sides: None });
    }
    if entries.iter().all(|e| e.comparison.is_none()) {
        let looked: Vec<String> =
            volumes.iter().map(|v| out.join(v).join("compare.json").display().to_string()).collect();
        return Err(Error::format(
            out,
            format!("no volume has been compared: none of {} exists (make compare VOLUME=v)", looked.join(", ")),
        ));
    }
    let base = report.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    for e in entries.iter_mut().filter(|e| e.comparison.is_some()) {
        e.picture =
            copy_picture(&out.join(&e.name).join("compare.png"), images, &format!("{}-compare.png", e.name), base)?;
        e.sides = copy_picture(&out.join(&e.name).join("sides.png"), images, &format!("{}-sides.png", e.name), base)?;
    }
    Ok(entries)
}

/// Copies the PNG `source`, if it exists, to `<images>/<name>`; its link relative to `base`.
fn copy_picture(source: &Path, images: &Path, name: &str, base: &Path) -> Result<Option<String>> {
    if !source.is_file() {
        return Ok(None);
    }
    std::fs::create_dir_all(images).map_err(|err| Error::io(images, err))?;
    let target = images.join(name);
    let bytes = std::fs::read(source).map_err(|err| Error::io(source, err))?;
    write_atomically(&target, |w| std::io::Write::write_all(w, &bytes))?;
    Ok(Some(relative_link(&target, base)))
}

/// `target` as seen from the folder `base`, with `/` separators.
fn relative_link(target: &Path, base: &Path) -> String {
    let (Ok(t), Ok(b)) = (std::path::absolute(target), std::path::absolute(base)) else {
        return target.display().to_string();
    };
    let (t, b) = (clean_components(&t), clean_components(&b));
    let common = t.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let mut rel = PathBuf::new();
    for _ in common..b.len() {
        rel.push("..");
    }
    for c in &t[common..] {
        rel.push(c.as_os_str());
    }
    rel.to_string_lossy().replace('\\', "/")
}

fn clean_components(p: &Path) -> Vec<Component<'_>> {
    p.components().filter(|c| *c != Component::CurDir).collect()
}

/// `REPORT.md`.
pub fn report_markdown(entries: &[VolumeEntry], machine: &Machine) -> String {
    let mut s = String::new();
    let done: Vec<(&str, &Comparison)> =
        entries.iter().filter_map(|e| e.comparison.as_ref().map(|c| (e.name.as_str(), c))).collect();
    let not_run: Vec<&str> = entries.iter().filter(|e| e.comparison.is_none()).map(|e| e.name.as_str()).collect();

    // The tuned variants that ran on any volume; the others are left out everywhere.
    let tuned_ran: Vec<Config> =
        Config::TUNED.into_iter().filter(|&t| done.iter().any(|(_, c)| c.run(t).is_some())).collect();

    s += "# Appearance of full-colour 3D prints: Configs A–D against the thesis\n\n";
    s += "Every surface voxel's appearance (diffuse body reflectance in linear RGB, `docs/pipeline.md` §8) \
          predicted four ways, as in Nejedlý (2024), §5.4:\n\n";
    for c in Config::CORE {
        let _ = writeln!(s, "- **{}**: {}", c.label(), c.description());
    }
    if !tuned_ran.is_empty() {
        s += "\nand, where they ran, the fine-tuned variants the thesis proposes (§5.4, §6):\n\n";
        for &c in &tuned_ran {
            let _ = writeln!(s, "- **{}**: {}", c.label(), c.description());
        }
    }
    let _ = writeln!(
        s,
        "\nMeasured on {} ({} cores{}), reported {}. Volumes: {}{}.\n",
        machine.cpu,
        machine.cores,
        machine.memory_gib.map_or(String::new(), |g| format!(", {g:.0} GiB")),
        machine.date,
        done.iter().map(|(n, _)| format!("`{n}`")).collect::<Vec<_>>().join(", "),
        if not_run.is_empty() {
            String::new()
        } else {
            format!("; not run: {}", not_run.iter().map(|n| format!("`{n}`")).collect::<Vec<_>>().join(", "))
        }
    );

    // Table 5.9
    s += "## Table 5.9: the representation network's stencil values against the Gaussian-blurred data\n\n";
    s += "nRMSE: RMSE at all cells of all stencils used, divided by the reference maximum.\n\n";
    s += "| volume | ours, nRMSE | R | G | B | epochs (R, G, B) | training s (R, G, B) | thesis, nRMSE | thesis, epochs |\n";
    s += "|---|---|---|---|---|---|---|---|---|\n";
    for e in entries {
        let t = thesis::lookup(&e.name);
        let thesis_cells = t.map_or(["–".into(), "–".into()], |t| {
            [num(Some(t.representation_nrmse)), t.representation_epochs.to_string()]
        });
        let name = volume_label(&e.name);
        match e.comparison.as_ref().and_then(|c| c.table_5_9.as_ref().map(|t| (c, t))) {
            Some((c, t9)) => {
                let trainings = c.run(Config::C).and_then(|r| r.repnet.as_ref());
                let joined = |f: &dyn Fn(&super::runs::RepnetTraining) -> String| {
                    trainings.map_or("–".into(), |ts| ts.iter().map(f).collect::<Vec<_>>().join(", "))
                };
                let _ = writeln!(
                    s,
                    "| {name} | {} | {} | {} | {} | {} | {} | {} | {} |",
                    num(t9.nrmse),
                    num(t9.per_channel.get("R").copied()),
                    num(t9.per_channel.get("G").copied()),
                    num(t9.per_channel.get("B").copied()),
                    joined(&|t| num(t.epochs)),
                    joined(&|t| secs(t.seconds)),
                    thesis_cells[0],
                    thesis_cells[1]
                );
            }
            None => {
                let _ = writeln!(s, "| {name} | not run | | | | | | {} | {} |", thesis_cells[0], thesis_cells[1]);
            }
        }
    }

    // Table 5.10
    s += "\n## Table 5.10: RMSE of the appearance\n\n";
    s += "The thesis compares C with A for the four slabs and C with D for the complex volume; linear RGB.\n\n";
    s += "| volume | pair | ours, RMSE | ours, RMSE sRGB | thesis, RMSE |\n|---|---|---|---|---|\n";
    for e in entries {
        let Some(t) = thesis::lookup(&e.name) else { continue };
        let (p, r) = t.pair;
        let ours = e.comparison.as_ref().and_then(|c| c.pair(p, r));
        let _ = writeln!(
            s,
            "| {} | {} vs {} | {} | {} | {} |",
            volume_label(&e.name),
            p.label(),
            r.label(),
            ours.map_or("not run".into(), |m| num(Some(m.rmse))),
            num(ours.and_then(|m| m.rmse_srgb)),
            num(Some(t.appearance_rmse))
        );
    }
    // A pair with a tuned variant is a column only where that variant ran on some volume.
    let columns: Vec<(Config, Config)> =
        PAIRS.into_iter().filter(|(p, r)| [p, r].iter().all(|c| !c.is_optional() || tuned_ran.contains(c))).collect();
    s += "\nOur full matrix (RMSE, linear RGB; ΔE2000 mean in brackets):\n\n| volume |";
    for (p, r) in &columns {
        let _ = write!(s, " {} vs {} |", p.label(), r.label());
    }
    s += "\n|---|";
    s += &"---|".repeat(columns.len());
    s += "\n";
    for e in entries {
        let _ = write!(s, "| {} |", volume_label(&e.name));
        for &(p, r) in &columns {
            let cell = match e.comparison.as_ref().map(|c| c.pair(p, r)) {
                None => "not run".into(),
                Some(None) => "–".into(),
                Some(Some(m)) => format!("{} ({})", num(Some(m.rmse)), num(m.de2000_mean)),
            };
            let _ = write!(s, " {cell} |");
        }
        s += "\n";
    }

    // Speed against error
    s += "\n## Speed against error\n\n";
    s += "| volume | config | wall time (s) | peak memory (MiB) | RMSE vs D | e_true | ΔE2000 mean vs D | mean error vs D (R, G, B) | D's spp at equal error | speed-up at equal error |\n";
    s += "|---|---|---|---|---|---|---|---|---|---|\n";
    for e in entries {
        let name = volume_label(&e.name);
        let Some(c) = &e.comparison else {
            let _ = writeln!(s, "| {name} | – | not run | | | | | | | |");
            continue;
        };
        for row in c.speed.iter().filter(|r| c.shown(r.config)) {
            let label = row.config.label();
            if !row.ran {
                let _ = writeln!(s, "| {name} | {label} | not run | | | | | | | |");
            } else if row.config == Config::D {
                let _ = writeln!(
                    s,
                    "| {name} | D ({} spp) | {} | {} | noise: {} | – | – | – | {} | 1× |",
                    num(row.spp),
                    secs(row.seconds),
                    mib(row.peak_mib),
                    num(row.noise_rmse),
                    num(row.spp)
                );
            } else {
                let [spp, _, speedup] = equal_error_cells(row);
                let bias = c.pair(row.config, Config::D).and_then(|m| m.mean_error);
                let _ = writeln!(
                    s,
                    "| {name} | {label} | {} | {} | {} | {} | {} | {} | {spp} | {speedup} |",
                    secs(row.seconds),
                    mib(row.peak_mib),
                    num(row.rmse_vs_d),
                    num(row.e_true),
                    num(row.de2000_mean_vs_d),
                    signed_rgb(bias)
                );
            }
        }
    }
    let _ = write!(
        s,
        "\nWall times are the sums of each config's stages (measurement stages `eval…` left out); {} the \
         Gaussian pyramid's time where `pyramid-gauss.json` exists (see the notes; B builds its compact pyramid \
         in its own stage). Peak memory is the largest resident set of a config's stages (they run one after \
         another; `–`: not recorded). ",
        if tuned_ran.iter().any(|c| c.uses_gauss_pyramid()) { "C and C tuned include" } else { "C includes" }
    );
    s += SPEED_EXPLANATION;
    s += "\n";

    fine_tuning_markdown(&mut s, entries);

    // Pictures
    s += "\n## Pictures\n\n";
    s += PICTURES_EXPLANATION;
    s += "\n\n";
    for e in entries {
        let _ = writeln!(s, "### `{}`\n", e.name);
        let _ = match (&e.comparison, &e.picture) {
            (None, _) => writeln!(s, "Not run.\n"),
            (Some(_), None) => writeln!(s, "No picture (`compare.png` missing).\n"),
            (Some(_), Some(link)) => {
                writeln!(s, "![{}: each config's appearance, and its ΔE2000 against D]({link})\n", e.name)
            }
        };
        if let (Some(_), Some(link)) = (&e.comparison, &e.sides) {
            let _ = writeln!(s, "{SIDES_EXPLANATION}\n\n![{}: seen from several sides]({link})\n", e.name);
        }
    }

    // Settings
    s += "\n## Settings\n\n| volume | quality (A, B, C, D) | D's spp | D's time (s) | representation networks: epochs / s (R, G, B) |\n";
    s += "|---|---|---|---|---|\n";
    for e in entries {
        let name = volume_label(&e.name);
        let Some(c) = &e.comparison else {
            let _ = writeln!(s, "| {name} | not run | | | |");
            continue;
        };
        let quality: Vec<String> = Config::CORE
            .into_iter()
            .map(|k| c.run(k).map_or("–".into(), |r| r.quality.clone().unwrap_or_else(|| "?".into())))
            .collect();
        let d = c.run(Config::D);
        let repnet = c.run(Config::C).and_then(|r| r.repnet.as_ref()).map_or("–".into(), |ts| {
            ts.iter().map(|t| format!("{} / {}", num(t.epochs), secs(t.seconds))).collect::<Vec<_>>().join(", ")
        });
        let _ = writeln!(
            s,
            "| {name} | {} | {} | {} | {repnet} |",
            quality.join(", "),
            num(d.and_then(|d| d.spp)),
            secs(d.and_then(|d| d.seconds))
        );
    }
    let noted: Vec<&(&str, &Comparison)> = done.iter().filter(|(_, c)| !c.notes.is_empty()).collect();
    if !noted.is_empty() {
        s += "\n## Notes\n\n";
        for (n, c) in noted {
            for note in &c.notes {
                let _ = writeln!(s, "- `{n}`: {note}");
            }
        }
    }
    s += "\nEach volume's details (every pair's PSNR and ΔE2000 max, the per-level Table 5.9, the commands): \
          `out/<v>/compare.md`.\n";
    s
}

/// What the comparison figures show (the Pictures section of `REPORT.md`).
pub const PICTURES_EXPLANATION: &str = "Each volume seen from +z (`picture compare`, nearest surface voxel per \
     pixel, enlarged to at least 400 px): the top row shows each config that ran and D (Monte Carlo); under each \
     of A, B, C its ΔE2000 (CIEDE2000) against D per visible surface voxel in the same projection, on the colour \
     bar's scale from 0 (dark) to 10 (yellow; larger differences are drawn as 10), with the mean over all \
     surface voxels in the caption. Part of every map is D's own Monte Carlo noise (D's noise in the speed \
     table).";

/// What the sides figure shows.
pub const SIDES_EXPLANATION: &str = "The same volume from several sides (`picture sides`), a row per config, \
     every view at the same scale:";

/// "Fine-tuning (thesis §6)": per volume and tuned variant that ran, the variant against D beside
/// the config whose stencils it shares (B beside B tuned, C beside C tuned).
fn fine_tuning_markdown(s: &mut String, entries: &[VolumeEntry]) {
    *s += "\n## Fine-tuning (thesis §6)\n\n";
    let rows: Vec<(&VolumeEntry, &Comparison, Config)> = entries
        .iter()
        .filter_map(|e| e.comparison.as_ref().map(|c| (e, c)))
        .flat_map(|(e, c)| Config::TUNED.into_iter().filter(|&t| c.run(t).is_some()).map(move |t| (e, c, t)))
        .collect();
    if rows.is_empty() {
        *s += "No volume has run a fine-tuned variant (`make config-b-tuned|c-tuned VOLUME=v`, then \
               `make compare VOLUME=v`).\n";
        return;
    }
    *s += "The thesis proposes fine-tuning the RPNN on the stencils it is given (§5.4, §6): B tuned feeds B's \
           Gaussian stencils to m34 fine-tuned on Gaussian stencils, C tuned C's representation-network stencils \
           to m34 fine-tuned on representation-network stencils. Each against D (RMSE in linear RGB), untuned \
           beside tuned:\n\n";
    *s += "| volume | configs | RMSE vs D, untuned | RMSE vs D, tuned | ΔE2000 mean vs D, untuned | \
           ΔE2000 mean vs D, tuned | RMSE tuned vs untuned |\n";
    *s += "|---|---|---|---|---|---|---|\n";
    for (e, c, tuned) in rows {
        let base = tuned.untuned();
        let against_d = |k: Config| -> [String; 2] {
            match (c.run(k), c.pair(k, Config::D)) {
                (None, _) => ["not run".into(), "not run".into()],
                (Some(_), None) => ["– (no D)".into(), "– (no D)".into()],
                (Some(_), Some(m)) => [num(Some(m.rmse)), num(m.de2000_mean)],
            }
        };
        let ([base_rmse, base_de], [tuned_rmse, tuned_de]) = (against_d(base), against_d(tuned));
        let between = match (c.run(base), c.pair(tuned, base)) {
            (None, _) => "–".into(),
            (Some(_), m) => num(m.map(|m| m.rmse)),
        };
        let _ = writeln!(
            s,
            "| {} | {} → {} | {base_rmse} | {tuned_rmse} | {base_de} | {tuned_de} | {between} |",
            volume_label(&e.name),
            base.label(),
            tuned.label()
        );
    }
}

/// `name` with the thesis's name of it where that differs.
fn volume_label(name: &str) -> String {
    match thesis::lookup(name) {
        Some(t) if t.label != name => format!("`{name}` ({})", t.label),
        _ => format!("`{name}`"),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn dates() {
        assert_eq!(super::civil_date(0), "1970-01-01");
        assert_eq!(super::civil_date(19_723), "2024-01-01");
        assert_eq!(super::civil_date(11_016), "2000-02-29");
    }

    #[test]
    fn links() {
        let l = super::relative_link(std::path::Path::new("docs/report/x.png"), std::path::Path::new("."));
        assert_eq!(l, "docs/report/x.png");
        let l = super::relative_link(std::path::Path::new("/a/b/img/x.png"), std::path::Path::new("/a/c"));
        assert_eq!(l, "../b/img/x.png");
    }
}
