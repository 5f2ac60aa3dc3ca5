//! Tests of the volume formats (`*_discrete_volume.gz`, `.npy` + sidecar), the `.npy` array
//! reader and writers, and the materials files (docs/pipeline.md §2–3).
//!
//! Expected bytes and values are built here independently of the library's encoders: the discrete
//! format by hand with `to_le_bytes`, gzip with `flate2` directly, `.npy` headers by parsing the
//! text, and the materials by the numbers printed in thesis Table 3.1.

mod common;

use flate2::Compression;
use flate2::read::MultiGzDecoder;
use flate2::write::GzEncoder;
use printvol::Error;
use printvol::io::discrete::{encode, read_discrete_volume, write_discrete_volume};
use printvol::io::npy::{Array, NpyBlockWriter, read_array, read_array_shaped, write_array};
use printvol::materials::{AIR, BLACK, CYAN, MAGENTA, Materials, TRANSPARENT, WHITE, YELLOW};
use printvol::volume::{PRINTER_VOXEL_MM_XYZ, Volume};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

// ---------------------------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------------------------

/// The uncompressed discrete-volume bytes, built by hand from the format's description.
fn discrete_bytes(res_xyz: [i32; 3], min_xyz: [f64; 3], max_xyz: [f64; 3], labels: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    for r in res_xyz {
        out.extend_from_slice(&r.to_le_bytes());
    }
    for v in min_xyz.iter().chain(&max_xyz) {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(labels);
    out
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut enc = GzEncoder::new(Vec::new(), Compression::default());
    enc.write_all(bytes).unwrap();
    enc.finish().unwrap()
}

fn gunzip(bytes: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    MultiGzDecoder::new(bytes).read_to_end(&mut out).expect("valid gzip");
    out
}

/// Labels of the test volumes, a formula of (z, y, x) that is asymmetric in every axis.
fn label_formula(z: usize, y: usize, x: usize) -> u8 {
    ((z + 2 * y + 3 * x) % 7) as u8
}

/// Labels z slowest, x fastest, from `label_formula`.
fn formula_labels(shape_zyx: [usize; 3]) -> Vec<u8> {
    let mut labels = Vec::new();
    for z in 0..shape_zyx[0] {
        for y in 0..shape_zyx[1] {
            for x in 0..shape_zyx[2] {
                labels.push(label_formula(z, y, x));
            }
        }
    }
    labels
}

/// A deterministic pseudo-random byte sequence (every byte value can occur).
fn lcg_bytes(n: usize, seed: u64) -> Vec<u8> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 56) as u8
        })
        .collect()
}

/// The error of a result that must have failed; its message must name `path` and contain every
/// one of `phrases`.
#[track_caller]
fn expect_err<T: std::fmt::Debug>(result: printvol::Result<T>, path: &Path, phrases: &[&str]) -> Error {
    let err = match result {
        Ok(v) => panic!("expected an error for {}, got Ok({v:?})", path.display()),
        Err(e) => e,
    };
    let message = err.to_string();
    let shown = path.display().to_string();
    assert!(message.contains(&shown), "error should name {shown}, got: {message}");
    for phrase in phrases {
        assert!(message.contains(phrase), "error should contain {phrase:?}, got: {message}");
    }
    err
}

/// Asserts that `path` does not exist and its folder holds no temporary file.
#[track_caller]
fn assert_nothing_left(path: &Path) {
    assert!(!path.exists(), "{} was left behind", path.display());
    let dir = path.parent().unwrap();
    if dir.is_dir() {
        let leftovers: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".tmp"))
            .collect();
        assert!(leftovers.is_empty(), "temporary files left in {}: {leftovers:?}", dir.display());
    }
}

fn write_file(path: &Path, bytes: &[u8]) {
    std::fs::write(path, bytes).unwrap_or_else(|e| panic!("cannot write {}: {e}", path.display()));
}

fn read_file(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}

/// The `.npy` header dictionary text and the offset where the data start (format version 1–3).
fn npy_header(bytes: &[u8]) -> (String, usize) {
    assert_eq!(&bytes[..6], b"\x93NUMPY", "npy magic");
    let (len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => (u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize, 12),
        v => panic!("unknown npy version {v}"),
    };
    let text = String::from_utf8(bytes[start..start + len].to_vec()).unwrap();
    (text, start + len)
}

/// The `'shape'` tuple of an `.npy` header dictionary, parsed.
fn header_shape(header: &str) -> Vec<usize> {
    let start = header.find("'shape': (").expect("header has a shape") + "'shape': (".len();
    let end = start + header[start..].find(')').expect("shape tuple closes");
    header[start..end].split(',').map(str::trim).filter(|s| !s.is_empty()).map(|s| s.parse().unwrap()).collect()
}

/// A sidecar `<stem>.json` beside an `.npy` volume, written by hand.
fn write_sidecar(npy: &Path, voxel_xyz: [f64; 3], shape_zyx: [usize; 3]) -> PathBuf {
    let path = npy.with_extension("json");
    let text = format!(
        r#"{{"voxel_size_mm": [{}, {}, {}], "shape_zyx": [{}, {}, {}]}}"#,
        voxel_xyz[0], voxel_xyz[1], voxel_xyz[2], shape_zyx[0], shape_zyx[1], shape_zyx[2]
    );
    write_file(&path, text.as_bytes());
    path
}

// ---------------------------------------------------------------------------------------------
// 1. `*_discrete_volume.gz`
// ---------------------------------------------------------------------------------------------

const SHAPE_ZYX: [usize; 3] = [3, 4, 5];
// Dyadic numbers, so the voxel size (max − min)/res is exact.
const MIN_XYZ: [f64; 3] = [1.0, -2.0, 0.5];
const MAX_XYZ: [f64; 3] = [2.25, 0.0, 0.875];
const VOXEL_XYZ: [f64; 3] = [0.25, 0.5, 0.125];

fn sample_raw() -> Vec<u8> {
    let [z, y, x] = SHAPE_ZYX;
    discrete_bytes([x as i32, y as i32, z as i32], MIN_XYZ, MAX_XYZ, &formula_labels(SHAPE_ZYX))
}

#[test]
fn discrete_volume_reads_hand_built_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sample_discrete_volume.gz");
    write_file(&path, &gzip(&sample_raw()));

    let v = Volume::load(&path).unwrap();
    assert_eq!(v.shape, [3, 4, 5], "shape is (z, y, x) = (res_z, res_y, res_x)");
    assert_eq!(v.labels.len(), 60);
    assert_eq!(v.bbox_min_xyz, MIN_XYZ);
    assert_eq!(v.bbox_max_xyz, MAX_XYZ);
    assert_eq!(v.voxel_size_xyz(), VOXEL_XYZ);
    assert_eq!(v.voxel_size_zyx(), [0.125, 0.5, 0.25]);
    // Known voxels: label_formula(z, y, x) = (z + 2y + 3x) mod 7.
    for (z, y, x, want) in
        [(0, 0, 0, 0u8), (0, 0, 1, 3), (0, 1, 0, 2), (1, 0, 0, 1), (2, 3, 4, 6), (2, 1, 3, 6), (1, 2, 4, 3)]
    {
        assert_eq!(v.get(z, y, x), want, "label at (z, y, x) = ({z}, {y}, {x})");
    }
    // Flat order: z slowest, x fastest.
    assert_eq!(v.index(1, 2, 3), 20 + 10 + 3);
    for z in 0..3 {
        for y in 0..4 {
            for x in 0..5 {
                assert_eq!(v.labels[(z * 4 + y) * 5 + x], label_formula(z, y, x));
            }
        }
    }
    // The same through the format's own reader.
    assert_eq!(read_discrete_volume(&path).map(|(h, l)| Volume::from_discrete(h, l)).unwrap(), v);
}

#[test]
fn discrete_volume_round_trip_is_byte_exact_and_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    // A volume with every byte value and bbox numbers that are not dyadic (bits must survive).
    let (rx, ry, rz) = (17usize, 6usize, 9usize);
    let labels = lcg_bytes(rx * ry * rz, 42);
    let min = [0.1, -0.0, -3.3333333333333335];
    let max = [0.1 + 17.0 * 25.4 / 600.0, 6.0 * 25.4 / 300.0, -3.3333333333333335 + 9.0 * 0.027];
    let raw = discrete_bytes([rx as i32, ry as i32, rz as i32], min, max, &labels);
    let input = dir.path().join("in_discrete_volume.gz");
    write_file(&input, &gzip(&raw));

    let v = Volume::load(&input).unwrap();
    assert_eq!(v.shape, [rz, ry, rx]);
    assert_eq!(v.bbox_min_xyz[1].to_bits(), (-0.0f64).to_bits(), "the sign of -0.0 survives");
    assert_eq!(encode(&v.discrete_header(), &v.labels), raw, "encode reproduces the decompressed bytes");

    let out1 = dir.path().join("out1_discrete_volume.gz");
    let out2 = dir.path().join("out2_discrete_volume.gz");
    v.save(&out1, None).unwrap();
    write_discrete_volume(&out2, &v.discrete_header(), &v.labels).unwrap();
    let gz1 = read_file(&out1);
    let gz2 = read_file(&out2);
    assert_eq!(gunzip(&gz1), raw, "read then write reproduces the decompressed bytes exactly");
    assert_eq!(gz1, gz2, "writing twice gives identical .gz bytes");
    // Deterministic header: gzip magic, deflate, no file name, mtime 0.
    assert_eq!(&gz1[..4], &[0x1f, 0x8b, 8, 0], "gzip magic, deflate, no flags (no file name)");
    assert_eq!(&gz1[4..8], &[0, 0, 0, 0], "mtime 0");
    // And reading the written file gives the same volume again.
    assert_eq!(Volume::load(&out1).unwrap(), v);
    assert_nothing_left(&dir.path().join("no-such-file"));
}

/// The golden file: written by the code only with UPDATE_GOLDEN=1, checked here by decoding it
/// independently (flate2 and manual parsing) against the formula and the printer voxel size.
#[test]
fn discrete_volume_golden_file() {
    let path = common::golden_dir("formats").join("tiny_discrete_volume.gz");
    let shape = [4usize, 3, 5];
    if common::update_golden() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        let mut v = Volume::new(shape, formula_labels(shape), PRINTER_VOXEL_MM_XYZ);
        v.bbox_min_xyz = [-1.0, 0.5, 2.0];
        for a in 0..3 {
            v.bbox_max_xyz[a] += v.bbox_min_xyz[a];
        }
        v.save(&path, None).unwrap();
    }
    assert!(path.exists(), "{} is missing: run the tests with UPDATE_GOLDEN=1 once", path.display());
    let raw = gunzip(&read_file(&path));
    assert_eq!(raw.len(), 60 + 4 * 3 * 5, "header plus 60 labels");
    let int = |i: usize| i32::from_le_bytes(raw[4 * i..4 * i + 4].try_into().unwrap());
    let float = |i: usize| f64::from_le_bytes(raw[12 + 8 * i..20 + 8 * i].try_into().unwrap());
    assert_eq!([int(0), int(1), int(2)], [5, 3, 4], "res (x, y, z)");
    let min = [float(0), float(1), float(2)];
    let max = [float(3), float(4), float(5)];
    assert_eq!(min, [-1.0, 0.5, 2.0]);
    let res = [5.0, 3.0, 4.0];
    for a in 0..3 {
        let voxel = (max[a] - min[a]) / res[a];
        assert!((voxel - PRINTER_VOXEL_MM_XYZ[a]).abs() < 1e-12, "axis {a}: voxel {voxel} mm");
    }
    assert!((PRINTER_VOXEL_MM_XYZ[0] - 25.4 / 600.0).abs() < 1e-15);
    assert!((PRINTER_VOXEL_MM_XYZ[1] - 25.4 / 300.0).abs() < 1e-15);
    assert!((PRINTER_VOXEL_MM_XYZ[2] - 0.027).abs() < 1e-15);
    assert_eq!(&raw[60..], &formula_labels(shape)[..], "labels z slowest, x fastest");

    // The library reads it to the same numbers and writes it back byte-exactly.
    let v = Volume::load(&path).unwrap();
    assert_eq!(v.shape, shape);
    assert_eq!(v.bbox_min_xyz, min);
    assert_eq!(v.bbox_max_xyz, max);
    assert_eq!(v.get(3, 2, 4), label_formula(3, 2, 4));
    assert_eq!(encode(&v.discrete_header(), &v.labels), raw);
    let dir = tempfile::tempdir().unwrap();
    let again = dir.path().join("again_discrete_volume.gz");
    v.save(&again, None).unwrap();
    assert_eq!(gunzip(&read_file(&again)), raw);
}

// ---------------------------------------------------------------------------------------------
// 2. Bad input
// ---------------------------------------------------------------------------------------------

#[test]
fn discrete_volume_truncated_gzip() {
    let dir = tempfile::tempdir().unwrap();
    let labels = lcg_bytes(40 * 30 * 20, 7);
    let gz = gzip(&discrete_bytes([40, 30, 20], [0.0; 3], [1.0; 3], &labels));
    assert!(gz.len() > 1000, "the stream is long enough to cut inside the deflate data");
    let path = dir.path().join("cut_discrete_volume.gz");
    write_file(&path, &gz[..gz.len() / 2]);
    expect_err(Volume::load(&path), &path, &["truncated gzip stream"]);
    // Cut just before the end (inside the gzip trailer).
    write_file(&path, &gz[..gz.len() - 3]);
    expect_err(Volume::load(&path), &path, &["truncated gzip stream"]);
}

#[test]
fn discrete_volume_payload_must_match_header() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("size_discrete_volume.gz");
    let labels = formula_labels(SHAPE_ZYX);
    let res = [5, 4, 3];
    write_file(&path, &gzip(&discrete_bytes(res, MIN_XYZ, MAX_XYZ, &labels[..59])));
    expect_err(Volume::load(&path), &path, &["header says 5 × 4 × 3 = 60 labels", "payload has 59 bytes"]);
    let mut more = labels.clone();
    more.push(1);
    write_file(&path, &gzip(&discrete_bytes(res, MIN_XYZ, MAX_XYZ, &more)));
    expect_err(Volume::load(&path), &path, &["60 labels", "payload has 61 bytes"]);
    // Header only.
    write_file(&path, &gzip(&discrete_bytes(res, MIN_XYZ, MAX_XYZ, &[])));
    expect_err(Volume::load(&path), &path, &["payload has 0 bytes"]);
}

#[test]
fn discrete_volume_resolution_must_be_positive_and_sane() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("res_discrete_volume.gz");
    for res in [[0, 4, 3], [5, -4, 3], [5, 4, 0], [-1, -1, -1]] {
        write_file(&path, &gzip(&discrete_bytes(res, MIN_XYZ, MAX_XYZ, &[])));
        expect_err(Volume::load(&path), &path, &["resolution", "must be positive"]);
    }
    // A header whose label count overflows (2^21 · 2^21 · 2^22 = 2^64) must be an error, not a
    // panic or a wrapped count of zero that matches an empty payload.
    write_file(&path, &gzip(&discrete_bytes([1 << 21, 1 << 21, 1 << 22], MIN_XYZ, MAX_XYZ, &[])));
    expect_err(Volume::load(&path), &path, &["resolution", "too large"]);
}

#[test]
fn discrete_volume_bbox_must_be_ordered_and_finite() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bbox_discrete_volume.gz");
    let labels = formula_labels(SHAPE_ZYX);
    let cases: [([f64; 3], [f64; 3]); 6] = [
        ([1.0, 0.0, 0.0], [1.0, 1.0, 1.0]),      // max = min on x
        ([0.0, 0.0, 0.0], [1.0, -1.0, 1.0]),     // max < min on y
        ([0.0, 0.0, 2.0], [1.0, 1.0, 1.0]),      // max < min on z
        ([f64::NAN, 0.0, 0.0], [1.0, 1.0, 1.0]), // NaN min
        ([0.0, 0.0, 0.0], [1.0, 1.0, f64::NAN]), // NaN max
        ([0.0, 0.0, 0.0], [f64::INFINITY, 1.0, 1.0]),
    ];
    for (min, max) in cases {
        write_file(&path, &gzip(&discrete_bytes([5, 4, 3], min, max, &labels)));
        expect_err(Volume::load(&path), &path, &["inconsistent bounding box", "max > min"]);
    }
}

#[test]
fn discrete_volume_shorter_than_header() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("short_discrete_volume.gz");
    let full = sample_raw();
    write_file(&path, &gzip(&full[..20]));
    expect_err(Volume::load(&path), &path, &["truncated header", "20 bytes", "60"]);
    write_file(&path, &gzip(&[]));
    expect_err(Volume::load(&path), &path, &["truncated header", "0 bytes"]);
}

#[test]
fn discrete_volume_missing_or_not_gzip() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing_discrete_volume.gz");
    let err = expect_err(Volume::load(&missing), &missing, &[]);
    match err {
        Error::Io { source, .. } => assert_eq!(source.kind(), std::io::ErrorKind::NotFound),
        other => panic!("a missing file should be an I/O error, got {other:?}"),
    }
    // A plain file, and the uncompressed bytes of a valid volume.
    let plain = dir.path().join("plain_discrete_volume.gz");
    write_file(&plain, b"this is not a gzip stream at all, just some text\n");
    expect_err(Volume::load(&plain), &plain, &["not a valid gzip stream"]);
    write_file(&plain, &sample_raw());
    expect_err(Volume::load(&plain), &plain, &["not a valid gzip stream"]);
    // Garbage after a valid member is not a second member.
    let mut trailing = gzip(&sample_raw());
    trailing.extend_from_slice(b"garbage!garbage!");
    write_file(&plain, &trailing);
    assert!(Volume::load(&plain).is_err(), "trailing garbage after the gzip member must be rejected");
}

/// Writes `labels` as a `.npy` volume with a valid sidecar; returns the `.npy` path.
fn npy_volume(dir: &Path, name: &str, shape: [usize; 3], labels: &[u8]) -> PathBuf {
    let path = dir.join(format!("{name}.npy"));
    write_array(&path, &shape, labels).unwrap();
    write_sidecar(&path, VOXEL_XYZ, shape);
    path
}

#[test]
fn npy_volume_reads_with_its_sidecar() {
    let dir = tempfile::tempdir().unwrap();
    let shape = [3, 4, 5];
    let path = npy_volume(dir.path(), "good", shape, &formula_labels(shape));
    let v = Volume::load(&path).unwrap();
    assert_eq!(v.shape, shape);
    assert_eq!(v.get(2, 1, 3), 6);
    assert_eq!(v.voxel_size_xyz(), VOXEL_XYZ);
    assert_eq!(v.bbox_min_xyz, [0.0; 3]);
    assert_eq!(v.bbox_max_xyz, [1.25, 2.0, 0.375]);
    // Volume::save writes an .npy and a sidecar that read back to the same volume.
    let saved = dir.path().join("saved.npy");
    let mut w = v.clone();
    w.bbox_min_xyz = [1.0, 2.0, 3.0];
    for a in 0..3 {
        w.bbox_max_xyz[a] += w.bbox_min_xyz[a];
    }
    w.save(&saved, Some(serde_json::json!({"generator": "test"}))).unwrap();
    assert!(saved.with_extension("json").exists());
    assert_eq!(Volume::load(&saved).unwrap(), w);
}

#[test]
fn npy_volume_wrong_dtype() {
    let dir = tempfile::tempdir().unwrap();
    let shape = [2usize, 3, 4];
    let f = dir.path().join("float.npy");
    write_array(&f, &shape, &[1.0f32; 24]).unwrap();
    write_sidecar(&f, VOXEL_XYZ, shape);
    expect_err(Volume::load(&f), &f, &["wrong dtype", "expected uint8", "found float32"]);
    let i = dir.path().join("int.npy");
    write_array(&i, &shape, &[1i32; 24]).unwrap();
    write_sidecar(&i, VOXEL_XYZ, shape);
    expect_err(Volume::load(&i), &i, &["wrong dtype", "expected uint8", "found int32"]);
}

#[test]
fn npy_volume_wrong_rank() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flat.npy");
    write_array(&path, &[4, 5], &[4u8; 20]).unwrap();
    write_sidecar(&path, VOXEL_XYZ, [1, 4, 5]);
    expect_err(Volume::load(&path), &path, &["wrong shape", "expected (*, *, *)", "[4, 5]"]);
    let path4 = dir.path().join("four.npy");
    write_array(&path4, &[1, 2, 3, 4], &[4u8; 24]).unwrap();
    expect_err(Volume::load(&path4), &path4, &["wrong shape"]);
}

#[test]
fn npy_volume_truncated() {
    let dir = tempfile::tempdir().unwrap();
    let shape = [3, 4, 5];
    let path = npy_volume(dir.path(), "cut", shape, &formula_labels(shape));
    let bytes = read_file(&path);
    write_file(&path, &bytes[..bytes.len() - 10]);
    expect_err(Volume::load(&path), &path, &["truncated", "60 elements"]);
    // Cut inside the header.
    write_file(&path, &bytes[..30]);
    expect_err(Volume::load(&path), &path, &["not a valid .npy file"]);
    // Not an npy at all.
    write_file(&path, b"hello");
    expect_err(Volume::load(&path), &path, &["not a valid .npy file"]);
}

#[test]
fn npy_volume_sidecar_problems() {
    let dir = tempfile::tempdir().unwrap();
    let shape = [3, 4, 5];
    let labels = formula_labels(shape);

    let lonely = dir.path().join("lonely.npy");
    write_array(&lonely, &shape, &labels).unwrap();
    expect_err(Volume::load(&lonely), &lonely, &["missing JSON sidecar", "lonely.json"]);

    let mismatch = dir.path().join("mismatch.npy");
    write_array(&mismatch, &shape, &labels).unwrap();
    let side = write_sidecar(&mismatch, VOXEL_XYZ, [3, 5, 4]);
    expect_err(Volume::load(&mismatch), &side, &["sidecar shape [3, 5, 4] does not match the array's [3, 4, 5]"]);

    for voxel in [[0.0, 0.5, 0.125], [0.25, -0.5, 0.125], [0.25, 0.5, -1e-3], [0.0, 0.0, 0.0]] {
        let path = dir.path().join("voxel.npy");
        write_array(&path, &shape, &labels).unwrap();
        let side = write_sidecar(&path, voxel, shape);
        expect_err(Volume::load(&path), &side, &["voxel size", "must be positive"]);
    }

    let bad_json = dir.path().join("badjson.npy");
    write_array(&bad_json, &shape, &labels).unwrap();
    let side = bad_json.with_extension("json");
    write_file(&side, b"{\"voxel_size_mm\": [0.1, 0.1");
    expect_err(Volume::load(&bad_json), &side, &["invalid JSON"]);
}

#[test]
fn labels_missing_from_the_materials_file() {
    let dir = tempfile::tempdir().unwrap();
    // A materials file with white only; air (5) and transparent (6) default to (0, 0).
    let mat_path = dir.path().join("white-only.json");
    write_file(
        &mat_path,
        br#"[{"label": 4, "name": "white", "albedo": [0.9, 0.9, 0.9], "density": [10, 10, 10], "anisotropy": [0.4, 0.4, 0.4]}]"#,
    );
    let white_only = Materials::load(&mat_path).unwrap();

    let shape = [2, 2, 2];
    let ok = npy_volume(dir.path(), "ok", shape, &[4, 4, 5, 5, 6, 6, 4, 5]);
    assert_eq!(Volume::load_checked(&ok, &white_only).unwrap().shape, shape);

    let yellow = npy_volume(dir.path(), "yellow", shape, &[4, 4, 5, 5, 2, 4, 4, 5]);
    expect_err(Volume::load_checked(&yellow, &white_only), &yellow, &["labels [2]", "not in the materials file"]);

    // Label 9 against the thesis table, in both volume formats.
    let thesis = Materials::thesis_table();
    let all = npy_volume(dir.path(), "all", [1, 1, 7], &[0, 1, 2, 3, 4, 5, 6]);
    assert!(Volume::load_checked(&all, &thesis).is_ok(), "labels 0–6 are all known");
    let nine = npy_volume(dir.path(), "nine", shape, &[4, 4, 5, 9, 9, 4, 0, 5]);
    expect_err(Volume::load_checked(&nine, &thesis), &nine, &["labels [9]", "not in the materials file"]);
    let gz = dir.path().join("nine_discrete_volume.gz");
    write_file(&gz, &gzip(&discrete_bytes([2, 1, 1], [0.0; 3], [1.0; 3], &[9, 200])));
    expect_err(Volume::load_checked(&gz, &thesis), &gz, &["labels [9, 200]", "not in the materials file"]);
}

#[test]
fn unsupported_extension() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("volume.raw");
    write_file(&raw, &sample_raw());
    expect_err(Volume::load(&raw), &raw, &["unsupported volume format '.raw'"]);
    let none = dir.path().join("volume");
    write_file(&none, &sample_raw());
    expect_err(Volume::load(&none), &none, &["unsupported volume format"]);
    let v = Volume::filled([1, 1, 1], 4, VOXEL_XYZ);
    let out = dir.path().join("out.vol");
    expect_err(v.save(&out, None), &out, &["cannot write volumes as '.vol'"]);
    assert_nothing_left(&out);
}

#[test]
fn failing_writes_leave_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let npy = dir.path().join("mismatch.npy");
    expect_err(write_array(&npy, &[2, 3], &[1.0f32; 5]), &npy, &["holds 6 elements but 5 were given"]);
    assert_nothing_left(&npy);

    let missing = dir.path().join("no-such-folder");
    let in_missing = missing.join("x.npy");
    expect_err(write_array(&in_missing, &[2], &[1u8, 2]), &in_missing, &["output folder does not exist"]);
    assert!(!missing.exists(), "the missing folder must not be created");
    let gz = missing.join("v_discrete_volume.gz");
    let v = Volume::filled([2, 2, 2], 4, VOXEL_XYZ);
    expect_err(write_discrete_volume(&gz, &v.discrete_header(), &v.labels), &gz, &["output folder does not exist"]);
    expect_err(v.save(&missing.join("v.npy"), None), &missing.join("v.npy"), &["output folder does not exist"]);
    assert!(NpyBlockWriter::create(&missing.join("b.npy"), &[4]).is_err());
    assert!(!missing.exists());

    // A volume whose labels do not fill its shape cannot be written (it would not read back).
    let mut bad = Volume::filled([2, 2, 2], 4, VOXEL_XYZ);
    bad.labels.pop();
    let out = dir.path().join("bad_discrete_volume.gz");
    expect_err(write_discrete_volume(&out, &bad.discrete_header(), &bad.labels), &out, &["cannot be stored"]);
    assert_nothing_left(&out);
    let mut empty = Volume::filled([1, 1, 1], 4, VOXEL_XYZ);
    empty.shape = [0, 1, 1];
    empty.labels.clear();
    expect_err(write_discrete_volume(&out, &empty.discrete_header(), &empty.labels), &out, &["cannot be stored"]);
    assert_nothing_left(&out);

    // A failed write does not touch an existing destination.
    write_file(&npy, b"previous contents");
    assert!(write_array(&npy, &[3], &[1u8, 2]).is_err());
    assert_eq!(read_file(&npy), b"previous contents");
    assert_nothing_left(&dir.path().join("nothing"));
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().flatten().map(|e| e.file_name()).collect();
    assert_eq!(names.len(), 1, "only the previous file remains: {names:?}");
}

/// Outputs get the permissions of an ordinary new file (0o666 less the umask), not the private
/// 0o600 of a temporary file.
#[cfg(unix)]
#[test]
fn written_files_have_ordinary_permissions() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let plain = dir.path().join("plain.bin");
    write_file(&plain, b"x");
    let want = std::fs::metadata(&plain).unwrap().permissions().mode() & 0o777;
    let npy = dir.path().join("a.npy");
    write_array(&npy, &[2], &[1u8, 2]).unwrap();
    let gz = dir.path().join("a_discrete_volume.gz");
    Volume::filled([1, 1, 2], 4, VOXEL_XYZ).save(&gz, None).unwrap();
    let blocks = dir.path().join("b.npy");
    NpyBlockWriter::create(&blocks, &[3]).unwrap().finish().unwrap();
    for path in [&npy, &gz, &blocks] {
        let mode = std::fs::metadata(path).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, want, "{}: mode {mode:o}, a plain new file gets {want:o}", path.display());
    }
}

// ---------------------------------------------------------------------------------------------
// 3. `.npy` arrays
// ---------------------------------------------------------------------------------------------

const SHAPES: [&[usize]; 6] = [&[7], &[3, 4], &[2, 3, 4], &[2, 1, 3, 2], &[1, 2, 3, 2, 2], &[2, 1, 2, 1, 3, 2]];

/// The element types under test; the library's generic functions are called through this trait
/// because `npyz`'s traits are not nameable from this crate.
trait Element: Clone + std::fmt::Debug + Sized {
    fn write(path: &Path, shape: &[usize], data: &[Self]) -> printvol::Result<()>;
    fn read(path: &Path) -> printvol::Result<Array<Self>>;
    fn read_shaped(path: &Path, dims: &[Option<usize>]) -> printvol::Result<Array<Self>>;
}

macro_rules! element {
    ($($t:ty),*) => {$(
        impl Element for $t {
            fn write(path: &Path, shape: &[usize], data: &[Self]) -> printvol::Result<()> {
                write_array(path, shape, data)
            }
            fn read(path: &Path) -> printvol::Result<Array<Self>> {
                read_array::<$t>(path)
            }
            fn read_shaped(path: &Path, dims: &[Option<usize>]) -> printvol::Result<Array<Self>> {
                read_array_shaped::<$t>(path, dims)
            }
        }
    )*};
}
element!(u8, i32, f32);

/// Writes with `write_array`, checks the file's header and bytes independently, reads it back.
fn npy_round_trip<T: Element>(
    descr: &str,
    values: impl Fn(usize) -> T,
    le_bytes: impl Fn(&T) -> Vec<u8>,
    same: impl Fn(&T, &T) -> bool,
) {
    let dir = tempfile::tempdir().unwrap();
    for shape in SHAPES {
        let n: usize = shape.iter().product();
        let data: Vec<T> = (0..n).map(&values).collect();
        let path = dir.path().join(format!("rank{}.npy", shape.len()));
        T::write(&path, shape, &data).unwrap();

        let bytes = read_file(&path);
        let (header, data_start) = npy_header(&bytes);
        assert!(header.contains(&format!("'descr': '{descr}'")), "{descr} rank {}: header {header}", shape.len());
        assert!(header.contains("'fortran_order': False"), "header {header}");
        assert_eq!(header_shape(&header), shape.to_vec(), "header {header}");
        assert_eq!(data_start % 16, 0, "data aligned");
        let expected: Vec<u8> = data.iter().flat_map(&le_bytes).collect();
        assert_eq!(&bytes[data_start..], &expected[..], "{descr} rank {} data bytes, C order", shape.len());

        let back = T::read(&path).unwrap();
        assert_eq!(back.shape, shape.to_vec());
        assert_eq!(back.data.len(), n);
        for (i, (a, b)) in back.data.iter().zip(&data).enumerate() {
            assert!(same(a, b), "{descr} rank {}: element {i} read {a:?}, wrote {b:?}", shape.len());
        }
        let dims: Vec<Option<usize>> = shape.iter().map(|&d| Some(d)).collect();
        assert!(T::read_shaped(&path, &dims).is_ok());
        let mut wrong = dims.clone();
        wrong[0] = Some(shape[0] + 1);
        expect_err(T::read_shaped(&path, &wrong), &path, &["wrong shape"]);
        let mut longer = dims.clone();
        longer.push(None);
        expect_err(T::read_shaped(&path, &longer), &path, &["wrong shape"]);
    }
}

#[test]
fn npy_round_trip_u8() {
    npy_round_trip::<u8>("|u1", |i| (i * 37 + 11) as u8, |v| vec![*v], |a, b| a == b);
}

#[test]
fn npy_round_trip_i32() {
    npy_round_trip::<i32>(
        "<i4",
        |i| match i {
            0 => i32::MIN,
            1 => i32::MAX,
            _ => (i as i32) * 7919 - 50_000,
        },
        |v| v.to_le_bytes().to_vec(),
        |a, b| a == b,
    );
}

#[test]
fn npy_round_trip_f32() {
    // NaN and ±inf are refused by the writers (issue 12 item 4; tests/hostile.rs), so the specials
    // are the finite extremes.
    let special = [-0.0, f32::MIN_POSITIVE / 4.0, f32::MAX, f32::MIN, 1.0e-30];
    let dir = tempfile::tempdir().unwrap();
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let path = dir.path().join("bad.npy");
        expect_err(write_array(&path, &[2], &[1.0, bad]), &path, &["1 value(s)", "[1]"]);
        assert!(!path.exists());
    }
    npy_round_trip::<f32>(
        "<f4",
        |i| special.get(i).copied().unwrap_or(i as f32 * 0.37 - 3.5),
        |v| v.to_le_bytes().to_vec(),
        |a, b| a.to_bits() == b.to_bits(),
    );
}

#[test]
fn npy_empty_and_wrong_type() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("empty.npy");
    write_array::<f32>(&path, &[0, 3], &[]).unwrap();
    let back = read_array::<f32>(&path).unwrap();
    assert_eq!(back.shape, vec![0, 3]);
    assert!(back.data.is_empty());
    let f = dir.path().join("f.npy");
    write_array(&f, &[2], &[1.0f32, 2.0]).unwrap();
    expect_err(read_array::<i32>(&f), &f, &["wrong dtype", "expected int32 (i4), found float32 (f4)"]);
    expect_err(read_array::<u8>(&f), &f, &["expected uint8"]);
    let missing = dir.path().join("missing.npy");
    expect_err(read_array::<f32>(&missing), &missing, &[]);
}

/// A version-1.0 `.npy` file built by hand, as numpy writes it (header padded to 64 bytes).
fn hand_npy(descr: &str, fortran: bool, shape: &str, data: &[u8]) -> Vec<u8> {
    let order = if fortran { "True" } else { "False" };
    common::npy_bytes(1, &format!("{{'descr': '{descr}', 'fortran_order': {order}, 'shape': {shape}, }}"), data)
}

#[test]
fn npy_reads_big_endian_and_rejects_fortran_order() {
    let dir = tempfile::tempdir().unwrap();
    let values: Vec<f32> = (0..6).map(|i| 0.5 * i as f32 - 2.0 + 1e-3).collect();
    let be = dir.path().join("be.npy");
    write_file(
        &be,
        &hand_npy(">f4", false, "(2, 3)", &values.iter().flat_map(|v| v.to_be_bytes()).collect::<Vec<_>>()),
    );
    let back = read_array::<f32>(&be).unwrap();
    assert_eq!(back.shape, vec![2, 3]);
    assert_eq!(back.data, values, "big-endian float32 is byte-swapped on reading");
    let be_i4 = dir.path().join("be_i4.npy");
    write_file(&be_i4, &hand_npy(">i4", false, "(2,)", &[0, 0, 1, 2, 0xff, 0xff, 0xff, 0xfe]));
    assert_eq!(read_array::<i32>(&be_i4).unwrap().data, vec![258, -2]);
    // A big-endian array of the wrong type is still the wrong type.
    expect_err(read_array::<i32>(&be), &be, &["wrong dtype", "expected int32 (i4), found float32 (f4)"]);

    let fortran = dir.path().join("fortran.npy");
    write_file(&fortran, &hand_npy("|u1", true, "(2, 3, 4)", &[4; 24]));
    expect_err(read_array::<u8>(&fortran), &fortran, &["Fortran order", "np.ascontiguousarray"]);
    write_sidecar(&fortran, VOXEL_XYZ, [2, 3, 4]);
    expect_err(Volume::load(&fortran), &fortran, &["Fortran order"]);
    // Rank 1 is the same in both orders.
    let fortran1 = dir.path().join("fortran1.npy");
    write_file(&fortran1, &hand_npy("<f4", true, "(2,)", &[0, 0, 0x80, 0x3f, 0, 0, 0, 0x40]));
    assert_eq!(read_array::<f32>(&fortran1).unwrap().data, vec![1.0, 2.0]);
    // And a hand-built little-endian C-order file reads as written.
    let c = dir.path().join("c.npy");
    write_file(&c, &hand_npy("|u1", false, "(1, 2, 3)", &[0, 1, 2, 3, 4, 5]));
    write_sidecar(&c, VOXEL_XYZ, [1, 2, 3]);
    assert_eq!(Volume::load(&c).unwrap().get(0, 1, 2), 5);
}

#[test]
fn npy_block_writer_matches_write_array() {
    let dir = tempfile::tempdir().unwrap();
    let shape = [3usize, 4, 5];
    let data: Vec<f32> = (0..60).map(|i| i as f32 * 0.5 - 7.25).collect();
    let whole = dir.path().join("whole.npy");
    write_array(&whole, &shape, &data).unwrap();

    let blocks = dir.path().join("blocks.npy");
    let mut w = NpyBlockWriter::create(&blocks, &shape).unwrap();
    assert!(!blocks.exists(), "nothing at the destination before finish");
    // Out of order, uneven blocks, one rewritten.
    w.write_block(40, &data[40..60]).unwrap();
    w.write_block(0, &[99.0; 15]).unwrap();
    w.write_block(15, &data[15..40]).unwrap();
    w.write_block(0, &data[0..15]).unwrap();
    expect_err(w.write_block(55, &[0.0; 6]), &blocks, &["past the end"]);
    w.finish().unwrap();
    assert_eq!(read_file(&blocks), read_file(&whole), "same bytes as write_array of the full data");
    assert_eq!(read_array::<f32>(&blocks).unwrap().data, data);

    // Regions never written read as zero.
    let sparse = dir.path().join("sparse.npy");
    let mut w = NpyBlockWriter::create(&sparse, &[2, 3]).unwrap();
    w.write_block(2, &[1.5, 2.5]).unwrap();
    w.finish().unwrap();
    assert_eq!(read_array::<f32>(&sparse).unwrap().data, vec![0.0, 0.0, 1.5, 2.5, 0.0, 0.0]);
}

#[test]
fn npy_block_writer_dropped_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("unfinished.npy");
    {
        let mut w = NpyBlockWriter::create(&path, &[10, 10]).unwrap();
        w.write_block(0, &[1.0; 50]).unwrap();
        let temps = std::fs::read_dir(dir.path()).unwrap().count();
        assert_eq!(temps, 1, "the writer holds one temporary file while open");
    }
    assert_nothing_left(&path);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "the folder is empty again");
}

// ---------------------------------------------------------------------------------------------
// 4. Materials
// ---------------------------------------------------------------------------------------------

/// (σs, σa) in mm⁻¹ for R, G, B.
type Rgb = [(f64, f64); 3];

/// Thesis Table 3.1: (label, name, coefficients).
const TABLE_3_1: [(u8, &str, Rgb); 6] = [
    (CYAN, "cyan", [(0.45, 8.55), (3.15, 1.35), (7.35, 0.15)]),
    (MAGENTA, "magenta", [(2.45, 0.05), (0.30, 2.70), (9.00, 1.00)]),
    (YELLOW, "yellow", [(2.24, 0.01), (3.73, 0.02), (2.85, 16.15)]),
    (BLACK, "black", [(1.75, 3.25), (1.93, 3.58), (2.28, 4.23)]),
    (WHITE, "white", [(5.99, 0.01), (9.00, 0.003), (23.98, 0.02)]),
    (AIR, "air", [(0.0, 0.0), (0.0, 0.0), (0.0, 0.0)]),
];

fn thesis_file() -> PathBuf {
    common::repo_root().join("data/materials/thesis-table-3.1.json")
}

#[test]
fn shipped_materials_reproduce_thesis_table_3_1() {
    let path = thesis_file();
    let m = Materials::load(&path).unwrap();
    for (label, name, coefficients) in TABLE_3_1 {
        let material = m.get(label).unwrap_or_else(|| panic!("label {label} ({name}) missing"));
        assert_eq!(material.name, name, "label {label}");
        assert_eq!(material.anisotropy, [0.4; 3], "{name}: HG g = 0.4");
        for (c, &(s, a)) in coefficients.iter().enumerate() {
            let (gs, ga) = m.coefficients(label, c);
            assert!((gs - s).abs() < 1e-9, "{name} channel {c}: σs {gs}, thesis {s}");
            assert!((ga - a).abs() < 1e-9, "{name} channel {c}: σa {ga}, thesis {a}");
            // σs = albedo·density, σa = density − σs.
            let density = material.density[c];
            assert!((density - (s + a)).abs() < 1e-9, "{name} channel {c}: density {density}");
            assert_eq!(material.coefficients(c), (gs, ga));
            let table = m.coefficient_table(c);
            assert_eq!(table[label as usize], (gs, ga));
        }
    }
    // Transparent is not in the table: (0, 0) whether or not the file lists it.
    for c in 0..3 {
        assert_eq!(m.coefficients(TRANSPARENT, c), (0.0, 0.0));
    }
    let labels: Vec<u8> = m.list().map(|x| x.label).collect();
    assert!(labels.iter().all(|&l| l <= TRANSPARENT), "only labels 0–6: {labels:?}");
    assert!(m.get(7).is_none());
}

#[test]
fn built_in_table_equals_the_shipped_file() {
    let file = Materials::load(&thesis_file()).unwrap();
    let built_in = Materials::thesis_table();
    assert_eq!(built_in, file);
    assert_eq!(Materials::load_or_default(None).unwrap(), file);
    assert_eq!(Materials::load_or_default(Some(&thesis_file())).unwrap(), built_in);
    assert_ne!(built_in.get(WHITE), built_in.get(BLACK));
}

#[test]
fn invalid_materials_files_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let entry = |label: u8, albedo: &str, density: &str| {
        format!(
            r#"{{"label": {label}, "name": "m{label}", "albedo": {albedo}, "density": {density}, "anisotropy": [0.4, 0.4, 0.4]}}"#
        )
    };
    let valid = entry(4, "[0.9, 0.9, 0.9]", "[10, 10, 10]");
    let cases: Vec<(&str, String, &[&str])> = vec![
        ("albedo.json", format!("[{}]", entry(4, "[0.9, 1.01, 0.9]", "[1, 1, 1]")), &["albedo", "channel 1"]),
        ("negalbedo.json", format!("[{}]", entry(4, "[-0.1, 0.5, 0.9]", "[1, 1, 1]")), &["albedo"]),
        ("density.json", format!("[{}]", entry(4, "[0.5, 0.5, 0.5]", "[1, 1, -0.5]")), &["density ≥ 0", "channel 2"]),
        (
            "duplicate.json",
            format!("[{valid}, {}]", entry(4, "[0.5, 0.5, 0.5]", "[1, 1, 1]")),
            &["label 4 is defined twice"],
        ),
        (
            "air.json",
            format!("[{valid}, {}]", entry(5, "[0, 0, 0]", "[0, 0.001, 0]")),
            &["air (label 5) must have zero density"],
        ),
        ("syntax.json", format!("[{valid},"), &["invalid materials file"]),
        ("shape.json", r#"{"label": 4}"#.to_string(), &["invalid materials file"]),
        ("label.json", format!("[{}]", valid.replace("\"label\": 4", "\"label\": 256")), &["invalid materials file"]),
        ("anisotropy.json", format!("[{}]", valid.replace("[0.4, 0.4, 0.4]", "[0.4, 1.0, 0.4]")), &["anisotropy"]),
    ];
    for (name, text, phrases) in cases {
        let path = dir.path().join(name);
        write_file(&path, text.as_bytes());
        expect_err(Materials::load(&path), &path, phrases);
    }
    // The valid entry itself is accepted, and air with zero density is fine.
    let ok = dir.path().join("ok.json");
    write_file(&ok, format!("[{valid}, {}]", entry(5, "[0, 0, 0]", "[0, 0, 0]")).as_bytes());
    let m = Materials::load(&ok).unwrap();
    let (s, a) = m.coefficients(4, 0);
    assert!((s - 9.0).abs() < 1e-12 && (a - 1.0).abs() < 1e-12);
    let missing = dir.path().join("missing.json");
    expect_err(Materials::load(&missing), &missing, &[]);
}

// ---------------------------------------------------------------------------------------------
// 5. numpy interop (runs tests/python/check_formats.py when PRINTVOL_PYTHON is set)
// ---------------------------------------------------------------------------------------------

// The formulas, shared with check_formats.py (flat C-order index i):
//   u8.npy   (3, 4, 5)     uint8    (7·i + 3) mod 256
//   i32.npy  (2, 3, 4, 5)  int32    1000·i − 60000
//   f32.npy  (6, 7)        float32  0.25·i − 5
//   f32_rank1.npy (11,)    float32  0.25·i − 5
//   vol_discrete_volume.gz (z, y, x) = (3, 4, 5), labels (z + 2y + 3x) mod 7, voxel VOXEL_XYZ,
//                          bbox_min (1, −2, 0.5); vol.npy + vol.json the same volume
// and written by numpy:
//   np_u1.npy (2, 3, 4) uint8 (5·i + 1) mod 256; np_i4.npy (4, 5) '<i4' 3·i − 10;
//   np_f4be.npy (3, 5) '>f4' 0.5·i − 2; np_f4.npy (3, 5) '<f4' 0.5·i − 2;
//   np_fortran.npy (3, 4, 5) uint8 Fortran order; np_vol.npy (2, 3, 4) uint8 (z + 2y + 3x) mod 7
//   with np_vol.json, voxel (0.25, 0.5, 0.125)

fn write_interop_inputs(dir: &Path) {
    let u8_data: Vec<u8> = (0..60).map(|i| ((7 * i + 3) % 256) as u8).collect();
    write_array(&dir.join("u8.npy"), &[3, 4, 5], &u8_data).unwrap();
    let i32_data: Vec<i32> = (0..120).map(|i| 1000 * i - 60000).collect();
    write_array(&dir.join("i32.npy"), &[2, 3, 4, 5], &i32_data).unwrap();
    let f32_data: Vec<f32> = (0..42).map(|i| 0.25 * i as f32 - 5.0).collect();
    write_array(&dir.join("f32.npy"), &[6, 7], &f32_data).unwrap();
    write_array(&dir.join("f32_rank1.npy"), &[11], &f32_data[..11]).unwrap();
    let mut v = Volume::new(SHAPE_ZYX, formula_labels(SHAPE_ZYX), VOXEL_XYZ);
    v.bbox_min_xyz = MIN_XYZ;
    v.bbox_max_xyz = MAX_XYZ;
    v.save(&dir.join("vol_discrete_volume.gz"), None).unwrap();
    v.save(&dir.join("vol.npy"), None).unwrap();
}

fn check_numpy_outputs(dir: &Path) {
    let u1 = read_array::<u8>(&dir.join("np_u1.npy")).unwrap();
    assert_eq!(u1.shape, vec![2, 3, 4]);
    assert_eq!(u1.data, (0..24).map(|i| ((5 * i + 1) % 256) as u8).collect::<Vec<_>>());
    let i4 = read_array::<i32>(&dir.join("np_i4.npy")).unwrap();
    assert_eq!(i4.shape, vec![4, 5]);
    assert_eq!(i4.data, (0..20).map(|i| 3 * i - 10).collect::<Vec<_>>());
    let want_f4: Vec<f32> = (0..15).map(|i| 0.5 * i as f32 - 2.0).collect();
    for name in ["np_f4.npy", "np_f4be.npy"] {
        let f4 = read_array::<f32>(&dir.join(name)).unwrap();
        assert_eq!(f4.shape, vec![3, 5], "{name}");
        assert_eq!(f4.data, want_f4, "{name}: values (big-endian must be byte-swapped)");
    }
    let be = read_file(&dir.join("np_f4be.npy"));
    assert!(npy_header(&be).0.contains("'>f4'"), "numpy really wrote a big-endian file");
    let fortran = dir.join("np_fortran.npy");
    expect_err(read_array::<u8>(&fortran), &fortran, &["Fortran order"]);
    expect_err(Volume::load(&fortran), &fortran, &["Fortran order"]);
    let v = Volume::load(&dir.join("np_vol.npy")).unwrap();
    assert_eq!(v.shape, [2, 3, 4]);
    assert_eq!(v.labels, formula_labels([2, 3, 4]));
    assert_eq!(v.voxel_size_xyz(), VOXEL_XYZ);
}

#[test]
fn numpy_interop() {
    let dir = tempfile::tempdir().unwrap();
    write_interop_inputs(dir.path());
    // The inputs at least read back here (so the Rust half is exercised without Python too).
    assert_eq!(read_array::<i32>(&dir.path().join("i32.npy")).unwrap().data[0], -60000);
    assert_eq!(
        Volume::load(&dir.path().join("vol.npy")).unwrap(),
        Volume::load(&dir.path().join("vol_discrete_volume.gz")).unwrap()
    );

    let Some(python) = std::env::var_os("PRINTVOL_PYTHON").filter(|p| !p.is_empty()) else {
        println!("skipped: PRINTVOL_PYTHON not set");
        return;
    };
    let script = common::repo_root().join("tests/python/check_formats.py");
    let out = std::process::Command::new(&python)
        .arg(&script)
        .arg(dir.path())
        .output()
        .unwrap_or_else(|e| panic!("cannot run {} {}: {e}", python.to_string_lossy(), script.display()));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stdout}");
    assert!(out.status.success(), "check_formats.py failed ({}):\n{stdout}\n{stderr}", out.status);
    assert!(stdout.contains("check_formats: OK"), "unexpected summary: {stdout}");
    check_numpy_outputs(dir.path());
}
