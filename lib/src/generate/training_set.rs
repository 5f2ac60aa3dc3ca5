//! Training sets of the appearance network (RPNN): random training volumes ([`super::training`]),
//! a random subset of each one's surface voxels and their Monte Carlo ground truth, listed in the
//! set's `manifest.json` ([`TrainingManifest`]). `make-training-set` writes the sets, the RPNN's
//! dataset reads them back, both through the types here.
//!
//! A set folder holds, for each volume <id> = train-<index>: `volumes/<id>.npy` with its `.json`
//! sidecar (whose `generator` field holds the options and what was drawn), `<id>_positions.npy`
//! (K, 3) int32 (z, y, x), `<id>_faces.npy` (K,) uint8 exposed-face masks, `<id>_stderr.npy` (K, 3)
//! float32 and `<id>_appearance.npy` (K, 3) float32 linear RGB; then `manifest.json` listing every
//! item.

use super::training::{self, TrainingOptions};
use crate::io::json::write_json;
use crate::io::npy::{Finite, write_array, write_array_checked};
use crate::io::shard::Shard;
use crate::materials::Materials;
use crate::rng::{Pcg32, splitmix64};
use crate::surface::{self, FaceSet, Positions};
use crate::transport::{RenderSettings, render};
use crate::volume::Volume;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The manifest's file name inside a set folder.
pub const MANIFEST_FILE: &str = "manifest.json";
/// The quantity the ground truth holds (mc-render's).
pub const QUANTITY: &str = "diffuse body reflectance / (1 - F_d,ext), linear RGB, per surface voxel (mc-render)";

/// Key of the sampled-voxel streams.
const SAMPLE_STREAM: u64 = 0x5341_4d50_4c45;
/// Key of the renderings' seeds.
const RENDER_STREAM: u64 = 0x5245_4e44_4552;

/// A training set's `manifest.json`.
///
/// It is written through a `serde_json::Value` ([`TrainingManifest::write`]), so every object's
/// keys come out sorted (as `json!` wrote them before this type existed), not in declaration order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingManifest {
    /// "make-training-set".
    pub tool: String,
    /// The writing crate's version.
    pub version: String,
    /// Seed of the volumes, the sampled voxels and the renderings.
    pub seed: u64,
    /// Index of the first volume.
    pub first: u64,
    /// Number of volumes.
    pub count: u64,
    /// Surface voxels rendered per volume (all of them when a volume has fewer).
    pub samples_per_volume: usize,
    /// Monte Carlo samples per voxel and channel.
    pub spp: u32,
    /// The materials file the ground truth was rendered with, or the built-in table's
    /// [`BUILT_IN_DESCRIPTION`](crate::materials::BUILT_IN_DESCRIPTION).
    pub materials: String,
    pub generator: GeneratorRecord,
    /// [`QUANTITY`].
    pub quantity: String,
    /// The array shapes no volume may have (the five test volumes').
    pub excluded_test_shapes_zyx: Vec<[usize; 3]>,
    /// Rendered surface voxels over all items.
    pub total_samples: usize,
    /// Wall time of the whole set, seconds (rounded to ms).
    pub seconds: f64,
    /// Wall time of the renderings, seconds (rounded to ms).
    pub render_seconds: f64,
    /// The shard of the volumes `first..first + count` that this manifest lists
    /// (`make-training-set --shard i/n`, written as [`manifest_file`]); absent in a whole set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<Shard>,
    pub items: Vec<TrainingItem>,
}

/// The manifest's file name: `manifest.json` for a whole set, `manifest.shard-<i>-of-<n>.json` for
/// a shard's part, which `merge-shards --kind training-set` joins into `manifest.json`.
pub fn manifest_file(shard: Option<Shard>) -> String {
    match shard {
        None => MANIFEST_FILE.to_string(),
        Some(s) => format!("manifest.shard-{}-of-{}.json", s.index, s.count),
    }
}

/// The generator of a set's volumes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeneratorRecord {
    /// "training", or "given" where the volumes are files (`make-training-set --volumes`).
    pub name: String,
    /// The generator's options; with given volumes only their `seed` is used (the sampled voxels
    /// and the renderings).
    pub options: TrainingOptions,
    /// The given volumes' files, in index order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub volumes: Vec<String>,
    /// The faces whose voxels were drawn, where not all.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub faces: Option<String>,
}

/// One volume of a training set: its files (relative to the set folder) and what was drawn.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingItem {
    /// File stem, `train-<index>`.
    pub id: String,
    /// Position in the set.
    pub index: u64,
    /// `volumes/<id>.npy`.
    pub volume: String,
    /// `volumes/<id>.json`.
    pub sidecar: String,
    /// `<id>_positions.npy`, (K, 3) int32 (z, y, x).
    pub positions: String,
    /// `<id>_faces.npy`, (K,) uint8.
    pub faces: String,
    /// `<id>_appearance.npy`, (K, 3) float32 linear RGB.
    pub appearance: String,
    /// `<id>_stderr.npy`, (K, 3) float32: the ground truth's standard error, where the set has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stderr: Option<String>,
    pub shape_zyx: [usize; 3],
    /// The drawn form's name.
    pub form: String,
    /// The drawn kind and design, e.g. `face:strokes`.
    pub colour: String,
    /// Voxels per material name.
    pub counts: BTreeMap<String, usize>,
    /// Surface voxels of the volume.
    pub surface_voxels: usize,
    /// Surface voxels rendered (K).
    pub samples: usize,
    pub spp: u32,
    pub render_seed: u64,
    /// Mean of the ground truth per channel (rounded to 1e-6).
    pub mean_rgb: [f64; 3],
    /// Mean standard error (rounded to 1e-6).
    pub mean_stderr: f64,
    /// Wall times, seconds (rounded to ms).
    pub seconds_generate: f64,
    pub seconds_render: f64,
    pub seconds: f64,
}

/// What a training set is drawn with (besides the range of volume indices and the materials).
#[derive(Clone, Debug)]
pub struct TrainingSetSettings {
    /// The volumes' generator options; their `seed` also keys the sampled voxels and the renderings.
    pub options: TrainingOptions,
    /// Surface voxels rendered per volume (all of them when a volume has fewer).
    pub samples_per_volume: usize,
    /// Monte Carlo samples per voxel and channel.
    pub spp: u32,
    /// Only surface voxels showing one of these faces are drawn (optimize-print's prints: +z).
    pub faces: FaceSet,
}

/// What names an item: its file stem, form and colour (the drawn ones, or "given" and the file).
struct Drawn {
    id: String,
    form: String,
    colour: String,
}

impl TrainingSetSettings {
    pub fn check(&self) -> Result<()> {
        self.options.check()?;
        if self.samples_per_volume == 0 || self.spp == 0 {
            return Err(Error::invalid(
                "a training set needs at least one sampled voxel per volume and one sample per voxel",
            ));
        }
        Ok(())
    }

    /// Generates, samples and renders volume `index` into the set folder `dir` (whose `volumes/`
    /// must exist); returns its manifest entry. The appearance file is written last, so that its
    /// presence means the item is complete.
    pub fn make_item(&self, dir: &Path, materials: &Materials, index: u64) -> Result<TrainingItem> {
        let start = Instant::now();
        let tv = training::build(&self.options, index)?;
        let volume_rel = format!("volumes/{}.npy", tv.id);
        tv.volume.save(&dir.join(&volume_rel), Some(tv.generator_json(&self.options)))?;
        let drawn = Drawn { id: tv.id.clone(), form: tv.item.form.name().to_string(), colour: tv.item.colour.label() };
        self.sample_and_render(dir, materials, index, &tv.volume, drawn, start)
    }

    /// Item `index` made of the volume file `path` (for example one of optimize-print's prints),
    /// copied into `dir/volumes/given-<index>.npy`: sampled and rendered as a drawn one is.
    pub fn make_given_item(&self, dir: &Path, materials: &Materials, index: u64, path: &Path) -> Result<TrainingItem> {
        let start = Instant::now();
        let volume = load_given(path, materials)?;
        let id = format!("given-{index:05}");
        let source = serde_json::json!({ "name": "given", "source": path.display().to_string() });
        volume.save(&dir.join(format!("volumes/{id}.npy")), Some(source))?;
        let drawn = Drawn { id, form: "given".into(), colour: path.display().to_string() };
        self.sample_and_render(dir, materials, index, &volume, drawn, start)
    }

    /// Samples up to `samples_per_volume` of the volume's surface voxels that show one of
    /// `faces`, renders them and writes the item's files.
    fn sample_and_render(
        &self,
        dir: &Path,
        materials: &Materials,
        index: u64,
        volume: &Volume,
        drawn: Drawn,
        start: Instant,
    ) -> Result<TrainingItem> {
        let seed = self.options.seed;
        let seconds_generate = start.elapsed().as_secs_f64();
        let found = surface::find(volume, &surface::Options::default())?;
        // Every exposed face stays in a voxel's mask (the ground truth is of all of them, as
        // mc-render's is); `faces` only chooses which voxels may be drawn.
        let eligible: Vec<usize> = (0..found.len()).filter(|&i| found.faces[i] & self.faces.0 != 0).collect();
        let chosen = choose(eligible.len(), self.samples_per_volume, Pcg32::keyed(seed, [SAMPLE_STREAM, index, 0]));
        let positions: Vec<[i32; 3]> = chosen.iter().map(|&i| found.positions[eligible[i]]).collect();
        let faces: Vec<u8> = chosen.iter().map(|&i| found.faces[eligible[i]]).collect();
        if positions.is_empty() {
            // The colour of a given volume is its file.
            let (id, what) = (&drawn.id, &drawn.colour);
            return Err(Error::invalid(format!("{id} ({what}): no surface voxel shows the faces {}", self.faces)));
        }
        let settings = RenderSettings {
            spp: self.spp,
            seed: splitmix64(seed ^ splitmix64(RENDER_STREAM ^ splitmix64(index))),
            ..Default::default()
        };
        let render_start = Instant::now();
        let appearance = render(volume, materials, &positions, &faces, &settings, &|_, _| {})?;
        let seconds_render = render_start.elapsed().as_secs_f64();

        let k = positions.len();
        let id = drawn.id;
        let file = |suffix: &str| format!("{id}_{suffix}.npy");
        let flat = |rows: &[[f32; 3]]| rows.iter().flatten().copied().collect::<Vec<f32>>();
        let path = |name: &str| dir.join(name);
        Positions::write(&path(&file("positions")), &positions)?;
        write_array(&path(&file("faces")), &[k], &faces)?;
        // inf where a channel has fewer than 2 samples, as in mc-render's OUT.stderr.npy.
        let stderr = flat(&appearance.stderr);
        write_array_checked(&path(&file("stderr")), &[k, 3], &stderr, Finite::AllowInfinity)?;
        write_array(&path(&file("appearance")), &[k, 3], &flat(&appearance.mean))?;
        let mean_stderr = appearance.stderr.iter().flatten().map(|&e| e as f64).sum::<f64>() / (3 * k.max(1)) as f64;
        let mean_rgb: [f64; 3] =
            std::array::from_fn(|c| appearance.mean.iter().map(|m| m[c] as f64).sum::<f64>() / k.max(1) as f64);
        Ok(TrainingItem {
            index,
            volume: format!("volumes/{id}.npy"),
            sidecar: format!("volumes/{id}.json"),
            positions: file("positions"),
            faces: file("faces"),
            appearance: file("appearance"),
            stderr: Some(file("stderr")),
            shape_zyx: volume.shape,
            form: drawn.form,
            colour: drawn.colour,
            counts: super::label_counts(volume),
            surface_voxels: found.len(),
            samples: k,
            spp: self.spp,
            render_seed: settings.seed,
            mean_rgb: mean_rgb.map(|m| (m * 1e6).round() / 1e6),
            mean_stderr: (mean_stderr * 1e6).round() / 1e6,
            seconds_generate: round3(seconds_generate),
            seconds_render: round3(seconds_render),
            seconds: round3(start.elapsed().as_secs_f64()),
            id,
        })
    }

    /// The manifest of the set of volumes `first..first + count` made of `items`, rendered with
    /// the materials file `materials` (`None`: the built-in table), `seconds` its wall time;
    /// `given` lists the volume files where they were not drawn.
    pub fn manifest(
        &self,
        first: u64,
        count: u64,
        materials: Option<&Path>,
        given: &[PathBuf],
        items: Vec<TrainingItem>,
        seconds: f64,
    ) -> TrainingManifest {
        TrainingManifest {
            tool: "make-training-set".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            seed: self.options.seed,
            first,
            count,
            samples_per_volume: self.samples_per_volume,
            spp: self.spp,
            materials: Materials::source_description(materials),
            generator: GeneratorRecord {
                name: if given.is_empty() { "training" } else { "given" }.into(),
                options: self.options.clone(),
                volumes: given.iter().map(|p| p.display().to_string()).collect(),
                faces: (self.faces != FaceSet::ALL).then(|| self.faces.to_string()),
            },
            quantity: QUANTITY.into(),
            excluded_test_shapes_zyx: training::test_shapes(),
            total_samples: items.iter().map(|item| item.samples).sum(),
            seconds: round3(seconds),
            render_seconds: round3(items.iter().map(|item| item.seconds_render).sum()),
            shard: None,
            items,
        }
    }
}

/// A given volume of a training set (`make-training-set --volumes`), loaded and checked: every
/// label has a material, and it does not have the shape of one of the five test volumes, which
/// the generator never draws either. Errors name the file.
pub fn load_given(path: &Path, materials: &Materials) -> Result<Volume> {
    let volume = Volume::load_checked(path, materials)?;
    if training::test_shapes().contains(&volume.shape) {
        return Err(Error::format(
            path,
            format!("has the shape {:?} of a test volume, which no training set may hold", volume.shape),
        ));
    }
    Ok(volume)
}

impl TrainingManifest {
    /// Writes `dir/manifest.json`, or a shard's `dir/`[`manifest_file`], atomically, every
    /// object's keys sorted.
    pub fn write(&self, dir: &Path) -> Result<()> {
        self.write_to(&dir.join(manifest_file(self.shard)))
    }

    /// Writes the manifest to `path` (atomically), every object's keys sorted.
    pub fn write_to(&self, path: &Path) -> Result<()> {
        let path = path.to_path_buf();
        let value = serde_json::to_value(self)
            .map_err(|e| Error::format(&path, format!("cannot encode the training-set manifest: {e}")))?;
        write_json(&path, &value)
    }

    /// Reads `dir/manifest.json`; an error names the file and, for a missing or mistyped field,
    /// the field (and the item).
    pub fn read(dir: &Path) -> Result<TrainingManifest> {
        Self::read_file(&dir.join(MANIFEST_FILE))
    }

    /// Reads a manifest file (a whole set's or a shard's part).
    pub fn read_file(path: &Path) -> Result<TrainingManifest> {
        let path = path.to_path_buf();
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let bad = |message: String| Error::format(&path, message);
        let mut value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| bad(format!("invalid JSON: {e}")))?;
        // The items one by one, so that an error says which one.
        let items = match value.get_mut("items").map(serde_json::Value::take) {
            Some(serde_json::Value::Array(items)) => items,
            Some(_) => return Err(bad("`items` is not a list".into())),
            None => return Err(bad("no `items` list".into())),
        };
        let items = items
            .into_iter()
            .enumerate()
            .map(|(i, item)| {
                let id = item.get("id").and_then(serde_json::Value::as_str).map(str::to_string);
                serde_json::from_value::<TrainingItem>(item).map_err(|e| match id {
                    Some(id) => bad(format!("item {i} ({id:?}): {e}")),
                    None => bad(format!("item {i}: {e}")),
                })
            })
            .collect::<Result<Vec<_>>>()?;
        value["items"] = serde_json::Value::Array(Vec::new());
        let mut manifest: TrainingManifest =
            serde_json::from_value(value).map_err(|e| bad(format!("not a training-set manifest: {e}")))?;
        manifest.items = items;
        Ok(manifest)
    }

    /// Joins the manifests of the shards `0/n … (n−1)/n` of one set (`parts`, in that order, each
    /// named in errors by its path) into the whole set's: the items in shard order, the sample
    /// counts and seconds summed. Refuses, naming the file, a part that is not shard i/n of the
    /// same set (seed, range, settings, generator, materials, version) or whose items are not
    /// exactly its shard's volumes.
    pub fn merge_shards(parts: &[(PathBuf, TrainingManifest)]) -> Result<TrainingManifest> {
        let Some((first_path, first)) = parts.first() else {
            return Err(Error::invalid("no shards to merge"));
        };
        let count = parts.len();
        // Everything but the items, their sums and the shard must agree.
        let settings = |m: &TrainingManifest| {
            let mut m = m.clone();
            (m.items, m.shard, m.total_samples, m.seconds, m.render_seconds) = (Vec::new(), None, 0, 0.0, 0.0);
            m
        };
        let reference = settings(first);
        let mut merged = reference.clone();
        for (index, (path, part)) in parts.iter().enumerate() {
            let bad = |message: String| Err(Error::format(path, message));
            match part.shard {
                Some(s) if s == (Shard { index, count }) => {}
                Some(s) => {
                    return bad(format!(
                        "shard {s}, but it is part {index} of {count} given: expected {index}/{count}"
                    ));
                }
                None => return bad("a whole set's manifest, not a shard's".into()),
            }
            if settings(part) != reference {
                return bad(format!(
                    "not a shard of the same set as {} (seed, range, settings or materials differ)",
                    first_path.display()
                ));
            }
            let range = Shard { index, count }.range(part.count as usize);
            let want: Vec<u64> = range.map(|i| part.first + i as u64).collect();
            let got: Vec<u64> = part.items.iter().map(|item| item.index).collect();
            if got != want {
                return bad(format!("its items are volumes {got:?}, but shard {index}/{count} is volumes {want:?}"));
            }
            merged.total_samples += part.total_samples;
            merged.seconds = round3(merged.seconds + part.seconds);
            merged.render_seconds = round3(merged.render_seconds + part.render_seconds);
            merged.items.extend(part.items.iter().cloned());
        }
        Ok(merged)
    }

    /// The materials file the ground truth was rendered with: `None` for the built-in table.
    pub fn materials_file(&self) -> Option<&str> {
        Materials::file_of_description(&self.materials)
    }
}

fn round3(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}

/// `k` of `0..n` (all when n ≤ k), drawn without replacement by a partial Fisher–Yates shuffle,
/// returned in increasing order (the surface's raster order).
pub fn choose(n: usize, k: usize, mut rng: Pcg32) -> Vec<usize> {
    let mut all: Vec<usize> = (0..n).collect();
    if n > k {
        for i in 0..k {
            let j = i + ((rng.next_u32() as u64 * (n - i) as u64) >> 32) as usize;
            all.swap(i, j);
        }
        all.truncate(k);
        all.sort_unstable();
    }
    all
}

#[cfg(test)]
mod tests {
    use super::*;

    fn item(id: &str) -> TrainingItem {
        TrainingItem {
            id: id.into(),
            index: 0,
            volume: format!("volumes/{id}.npy"),
            sidecar: format!("volumes/{id}.json"),
            positions: format!("{id}_positions.npy"),
            faces: format!("{id}_faces.npy"),
            appearance: format!("{id}_appearance.npy"),
            stderr: Some(format!("{id}_stderr.npy")),
            shape_zyx: [3, 4, 5],
            form: "box".into(),
            colour: "pattern".into(),
            counts: BTreeMap::from([("air".to_string(), 10), ("white".to_string(), 50)]),
            surface_voxels: 40,
            samples: 20,
            spp: 4,
            render_seed: u64::MAX,
            mean_rgb: [0.5, 0.25, 0.125],
            mean_stderr: 0.01,
            seconds_generate: 0.001,
            seconds_render: 0.25,
            seconds: 0.3,
        }
    }

    #[test]
    fn manifest_round_trips_with_sorted_keys() {
        let dir = tempfile::tempdir().unwrap();
        let settings = TrainingSetSettings {
            options: TrainingOptions::default(),
            samples_per_volume: 20,
            spp: 4,
            faces: FaceSet::ALL,
        };
        let manifest = settings.manifest(0, 2, None, &[], vec![item("train-00000"), item("train-00001")], 1.23456);
        assert_eq!((manifest.total_samples, manifest.render_seconds, manifest.seconds), (40, 0.5, 1.235));
        manifest.write(dir.path()).unwrap();
        assert_eq!(TrainingManifest::read(dir.path()).unwrap(), manifest);
        assert_eq!(manifest.materials_file(), None);
        // Keys sorted at every level, as json! wrote them.
        let text = std::fs::read_to_string(dir.path().join(MANIFEST_FILE)).unwrap();
        let at = |key: &str| text.find(&format!("\"{key}\"")).unwrap();
        assert!(at("count") < at("excluded_test_shapes_zyx") && at("version") > at("total_samples"));
        assert!(at("appearance") < at("colour") && at("backing_mm") < at("wall_share"));
    }

    #[test]
    fn read_errors_name_the_file_and_the_field() {
        let dir = tempfile::tempdir().unwrap();
        let settings = TrainingSetSettings {
            options: TrainingOptions::default(),
            samples_per_volume: 20,
            spp: 4,
            faces: FaceSet::ALL,
        };
        let manifest = settings.manifest(0, 1, None, &[], vec![item("train-00000")], 1.0);
        let mut value = serde_json::to_value(&manifest).unwrap();
        value["items"][0].as_object_mut().unwrap().remove("positions");
        std::fs::write(dir.path().join(MANIFEST_FILE), value.to_string()).unwrap();
        let message = TrainingManifest::read(dir.path()).unwrap_err().to_string();
        assert!(message.contains(MANIFEST_FILE) && message.contains("`positions`"), "{message}");
        assert!(message.contains("train-00000"), "{message}");

        let mut value = serde_json::to_value(&manifest).unwrap();
        value.as_object_mut().unwrap().remove("seed");
        std::fs::write(dir.path().join(MANIFEST_FILE), value.to_string()).unwrap();
        let message = TrainingManifest::read(dir.path()).unwrap_err().to_string();
        assert!(message.contains(MANIFEST_FILE) && message.contains("`seed`"), "{message}");

        std::fs::write(dir.path().join(MANIFEST_FILE), "{\"seed\": 1}").unwrap();
        let message = TrainingManifest::read(dir.path()).unwrap_err().to_string();
        assert!(message.contains(MANIFEST_FILE) && message.contains("`items`"), "{message}");
    }

    #[test]
    fn a_given_volume_is_sampled_on_its_faces_and_a_test_volume_refused() {
        use crate::generate::{Generator, TileOptions};
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("volumes")).unwrap();
        let tile = Generator::Tile(TileOptions { size_mm: [1.0, 1.0, 0.5], ..Default::default() }).build().unwrap();
        let file = dir.path().join("print_discrete_volume.gz");
        tile.save(&file, None).unwrap();
        let plus_z = "+z".parse::<FaceSet>().unwrap();
        let settings =
            TrainingSetSettings { options: TrainingOptions::default(), samples_per_volume: 30, spp: 4, faces: plus_z };
        let materials = Materials::thesis_table();
        let item = settings.make_given_item(dir.path(), &materials, 3, &file).unwrap();
        assert_eq!((item.id.as_str(), item.form.as_str(), item.samples), ("given-00003", "given", 30));
        let faces: Vec<u8> = crate::io::npy::read_array(&dir.path().join(&item.faces)).unwrap().data;
        assert!(faces.iter().all(|&f| f & plus_z.0 != 0), "{faces:?}");
        let copied = Volume::load(&dir.path().join(&item.volume)).unwrap();
        assert_eq!(copied.labels, tile.labels);
        let manifest = settings.manifest(3, 1, None, std::slice::from_ref(&file), vec![item], 1.0);
        assert_eq!(manifest.generator.name, "given");
        assert_eq!(manifest.generator.faces.as_deref(), Some("+z"));

        let checker = Generator::by_name("checker").unwrap().build().unwrap();
        let test_file = dir.path().join("checker_discrete_volume.gz");
        checker.save(&test_file, None).unwrap();
        let message = settings.make_given_item(dir.path(), &materials, 4, &test_file).unwrap_err().to_string();
        assert!(message.contains("checker_discrete_volume.gz") && message.contains("test volume"), "{message}");

        let mut air = tile.clone();
        air.labels.fill(crate::materials::AIR);
        let air_file = dir.path().join("air_discrete_volume.gz");
        air.save(&air_file, None).unwrap();
        let message = settings.make_given_item(dir.path(), &materials, 5, &air_file).unwrap_err().to_string();
        assert!(message.contains("air_discrete_volume.gz") && message.contains("no surface voxel"), "{message}");

        let mut unknown = tile.clone();
        unknown.labels[0] = 9;
        let unknown_file = dir.path().join("unknown_discrete_volume.gz");
        unknown.save(&unknown_file, None).unwrap();
        let message = load_given(&unknown_file, &materials).unwrap_err().to_string();
        assert!(message.contains("unknown_discrete_volume.gz") && message.contains("label 9"), "{message}");
    }
}
