//! `query-stencils`: box stencils against brute-force means on random volumes (boxes reaching
//! outside the volume included), Gaussian stencils against an independent sampler, the three-file
//! output, a golden file, and clean failures on bad input.

mod common;

use common::{assert_close, assert_fails_cleanly, golden_dir, run_ok, s, update_golden};
use printvol::filters::pyramid::LEVELS;
use printvol::io::npy;
use printvol::materials::{AIR, CHANNELS, Materials};
use printvol::rng::Pcg32;
use printvol::stencil::{
    BoxStencils, GaussStencils, PATCH, StencilFiles, VALUES_PER_VOXEL, compute_stencils, stencils_shape,
};
use printvol::volume::{PRINTER_VOXEL_MM_XYZ, Volume};
use std::path::Path;

const EXE: &str = env!("CARGO_BIN_EXE_query-stencils");

/// A volume of random labels among `labels`, air with probability `air`.
fn random_volume(rng: &mut Pcg32, shape: [usize; 3], labels: &[u8], air: f64) -> Volume {
    let n = shape.iter().product();
    let data = (0..n)
        .map(|_| if rng.uniform() < air { AIR } else { labels[(rng.next_u32() as usize) % labels.len()] })
        .collect();
    Volume::new(shape, data, PRINTER_VOXEL_MM_XYZ)
}

/// Index of a value in the file's (channel, level, z, y, x, v) order, written out independently.
fn index(channel: usize, level: usize, z: usize, y: usize, x: usize, v: usize) -> usize {
    let per_level = 9 * 3 * 6 * 2;
    channel * LEVELS * per_level + level * per_level + ((z * 3 + y) * 6 + x) * 2 + v
}

/// Box means by brute force: every voxel of the volume is assigned to the cell containing it
/// (if any) and its σ is summed in f64; the sums are divided by the full k³.
fn brute_force_box(volume: &Volume, materials: &Materials, c: [usize; 3]) -> Vec<f32> {
    let mut sums = vec![0f64; VALUES_PER_VOXEL];
    let [nz, ny, nx] = volume.shape;
    for level in 0..LEVELS {
        let k = 1i64 << level;
        let patch = [9i64, 3, 6];
        let start: Vec<i64> = (0..3).map(|a| c[a] as i64 - patch[a] * k / 2).collect();
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let v = [z as i64, y as i64, x as i64];
                    let cell: Vec<i64> = (0..3).map(|a| (v[a] - start[a]).div_euclid(k)).collect();
                    if (0..3).any(|a| cell[a] < 0 || cell[a] >= patch[a]) {
                        continue;
                    }
                    let label = volume.get(z, y, x);
                    for ch in 0..CHANNELS {
                        let (s, a) = materials.coefficients(label, ch);
                        let (cz, cy, cx) = (cell[0] as usize, cell[1] as usize, cell[2] as usize);
                        sums[index(ch, level, cz, cy, cx, 0)] += s;
                        sums[index(ch, level, cz, cy, cx, 1)] += a;
                    }
                }
            }
        }
        for ch in 0..CHANNELS {
            for i in 0..9 * 3 * 6 * 2 {
                sums[index(ch, level, 0, 0, 0, 0) + i] /= (k * k * k) as f64;
            }
        }
    }
    sums.into_iter().map(|v| v as f32).collect()
}

#[test]
fn box_stencils_equal_brute_force_means_on_random_volumes() {
    let materials = Materials::thesis_table();
    let mut rng = Pcg32::new(61, 3);
    for (trial, shape) in [[11, 7, 13], [20, 9, 5], [3, 4, 30], [40, 12, 17]].into_iter().enumerate() {
        let volume = random_volume(&mut rng, shape, &[0, 1, 2, 3, 4, 6], 0.3);
        let source = BoxStencils::new(&volume, &materials).unwrap();
        // Corners and faces (boxes reaching outside on every side) and random interior voxels.
        let mut centres = vec![[0, 0, 0], [shape[0] - 1, shape[1] - 1, shape[2] - 1], [0, shape[1] - 1, 0]];
        for _ in 0..4 {
            centres.push(std::array::from_fn(|a| rng.next_u32() as usize % shape[a]));
        }
        let got = compute_stencils(&centres, &source);
        for (i, &c) in centres.iter().enumerate() {
            let want = brute_force_box(&volume, &materials, c);
            assert!(want.iter().any(|&v| v > 0.0), "trial {trial}: an all-zero reference proves nothing");
            assert_close(
                &format!("trial {trial} shape {shape:?} centre {c:?}"),
                &got[i * VALUES_PER_VOXEL..(i + 1) * VALUES_PER_VOXEL],
                &want,
                1e-12,
                1e-6,
            );
        }
    }
}

#[test]
fn box_stencils_of_a_homogeneous_block_count_the_overlap() {
    // A 4³ block of white in air: at the coarsest level the cell holding the whole block has
    // 64/256³ of white's σ, everything else is zero, so the divisor is the full k³.
    let mut volume = Volume::filled([4, 4, 4], printvol::materials::WHITE, [1.0; 3]);
    volume.labels.iter_mut().for_each(|l| *l = printvol::materials::WHITE);
    let materials = Materials::thesis_table();
    let got = compute_stencils(&[[1, 2, 3]], &BoxStencils::new(&volume, &materials).unwrap());
    let (s, a) = materials.coefficients(printvol::materials::WHITE, 0);
    // Level 8: z starts at 1 − 1152 → cell 4 covers [−127, 129); y: 2 − 384 → cell 1 = [−126, 130);
    // x: 3 − 768 → cell 3 = [3, 259) holds only x = 3, cell 2 = [−253, 3) holds x = 0…2.
    let k3 = 256f64.powi(3);
    assert_eq!(got[index(0, 8, 4, 1, 3, 0)], (16.0 * s / k3) as f32);
    assert_eq!(got[index(0, 8, 4, 1, 2, 1)], (48.0 * a / k3) as f32);
    let nonzero = (0..9 * 3 * 6 * 2).filter(|&i| got[index(0, 8, 0, 0, 0, 0) + i] != 0.0).count();
    assert_eq!(nonzero, 4, "only the two cells holding the block are non-zero at level 8");
}

/// The Gaussian sample of one cell, written independently: the cell [s, s + k) has its centre
/// on the voxel boundary s + k/2 (k ≥ 2), between voxels s + k/2 − 1 and s + k/2, so the
/// trilinear sample is the mean of the 2 × 2 × 2 voxels around it, each clamped to the volume;
/// at k = 1 it is voxel s itself, clamped.
fn independent_gauss(data: &[f32], shape: [usize; 3], c: [usize; 3]) -> Vec<f32> {
    let mut out = vec![0f32; VALUES_PER_VOXEL];
    let voxels: usize = shape.iter().product();
    for ch in 0..CHANNELS {
        for level in 0..LEVELS {
            let k = 1i64 << level;
            let block = &data[(ch * LEVELS + level) * voxels * 2..];
            for z in 0..9 {
                for y in 0..3 {
                    for x in 0..6 {
                        let cell = [z, y, x];
                        let neighbours: Vec<Vec<usize>> = (0..3)
                            .map(|a| {
                                let s = c[a] as i64 - (PATCH[a] as i64 * k) / 2 + cell[a] as i64 * k;
                                let clamp = |v: i64| v.clamp(0, shape[a] as i64 - 1) as usize;
                                if k == 1 { vec![clamp(s)] } else { vec![clamp(s + k / 2 - 1), clamp(s + k / 2)] }
                            })
                            .collect();
                        for v in 0..2 {
                            let mut sum = 0f64;
                            let mut count = 0;
                            for &iz in &neighbours[0] {
                                for &iy in &neighbours[1] {
                                    for &ix in &neighbours[2] {
                                        sum += block[((iz * shape[1] + iy) * shape[2] + ix) * 2 + v] as f64;
                                        count += 1;
                                    }
                                }
                            }
                            out[index(ch, level, z, y, x, v)] = (sum / count as f64) as f32;
                        }
                    }
                }
            }
        }
    }
    out
}

fn random_pyramid(rng: &mut Pcg32, shape: [usize; 3]) -> Vec<f32> {
    (0..CHANNELS * LEVELS * shape.iter().product::<usize>() * 2).map(|_| rng.range(0.0, 5.0) as f32).collect()
}

#[test]
fn gauss_stencils_sample_the_pyramid_at_the_cell_centres() {
    let mut rng = Pcg32::new(62, 1);
    let shape = [30, 12, 20];
    let data = random_pyramid(&mut rng, shape);
    let source = GaussStencils::new(shape, data.clone()).unwrap();
    let centres = [[0, 0, 0], [15, 6, 10], [29, 11, 19], [3, 10, 17]];
    let got = compute_stencils(&centres, &source);
    for (i, &c) in centres.iter().enumerate() {
        let want = independent_gauss(&data, shape, c);
        assert_close(
            &format!("centre {c:?}"),
            &got[i * VALUES_PER_VOXEL..(i + 1) * VALUES_PER_VOXEL],
            &want,
            1e-6,
            1e-6,
        );
    }
}

/// Writes a random volume and positions into `dir`; returns (volume path, positions path, centres).
fn write_inputs(dir: &Path, rng: &mut Pcg32, shape: [usize; 3]) -> (Volume, Vec<[usize; 3]>) {
    let volume = random_volume(rng, shape, &[0, 1, 2, 3, 4], 0.4);
    volume.save(&dir.join("v.npy"), None).unwrap();
    let centres: Vec<[usize; 3]> =
        (0..37).map(|_| std::array::from_fn(|a| rng.next_u32() as usize % shape[a])).collect();
    let flat: Vec<i32> = centres.iter().flat_map(|p| p.map(|v| v as i32)).collect();
    npy::write_array(&dir.join("p.npy"), &[centres.len(), 3], &flat).unwrap();
    (volume, centres)
}

#[test]
fn cli_writes_the_three_files_for_box_and_gauss() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut rng = Pcg32::new(63, 0);
    let shape = [14, 9, 11];
    let (volume, centres) = write_inputs(d, &mut rng, shape);
    let materials = Materials::thesis_table();

    let prefix = d.join("out/box");
    std::fs::create_dir(d.join("out")).unwrap();
    run_ok(
        EXE,
        &[
            "--source",
            "box",
            "--volume",
            s(&d.join("v.npy")),
            "--positions",
            s(&d.join("p.npy")),
            "--quiet",
            "-o",
            s(&prefix),
        ],
    );
    let files = StencilFiles::new(&prefix);
    let stencils = npy::read_array::<f32>(&files.stencils).unwrap();
    assert_eq!(stencils.shape, stencils_shape(centres.len()).to_vec());
    assert_eq!(stencils.shape, vec![37, 3, 9, 9, 3, 6, 2]);
    let want = compute_stencils(&centres, &BoxStencils::new(&volume, &materials).unwrap());
    assert_eq!(stencils.data, want);
    // Spot-check against brute force through the file too.
    assert_close(
        "file vs brute force",
        &stencils.data[..VALUES_PER_VOXEL],
        &brute_force_box(&volume, &materials, centres[0]),
        1e-12,
        1e-6,
    );
    let positions = npy::read_array::<i32>(&files.positions).unwrap();
    assert_eq!(positions.shape, vec![37, 3]);
    assert_eq!(positions.data, npy::read_array::<i32>(&d.join("p.npy")).unwrap().data);
    let out_shape = npy::read_array::<i64>(&files.out_shape).unwrap();
    assert_eq!(out_shape.shape, vec![3]);
    assert_eq!(out_shape.data, vec![14, 9, 11]);

    // Gauss: a random pyramid of the volume's shape.
    let data = random_pyramid(&mut rng, shape);
    npy::write_array(&d.join("pyr.npy"), &[3, 9, 14, 9, 11, 2], &data).unwrap();
    let prefix = d.join("gauss");
    run_ok(
        EXE,
        &[
            "--source",
            "gauss",
            "--volume",
            s(&d.join("v.npy")),
            "--positions",
            s(&d.join("p.npy")),
            "--pyramid",
            s(&d.join("pyr.npy")),
            "--quiet",
            "-o",
            s(&prefix),
        ],
    );
    let got = npy::read_array::<f32>(&StencilFiles::new(&prefix).stencils).unwrap();
    assert_eq!(got.shape, vec![37, 3, 9, 9, 3, 6, 2]);
    for (i, &c) in centres.iter().enumerate().step_by(6) {
        assert_close(
            "gauss file",
            &got.data[i * VALUES_PER_VOXEL..(i + 1) * VALUES_PER_VOXEL],
            &independent_gauss(&data, shape, c),
            1e-6,
            1e-6,
        );
    }
}

#[test]
fn cli_gauss_on_a_real_pyramid_matches_the_box_at_level_zero() {
    // On blur-pyramid's own output level 0 is unblurred, so Gaussian and box stencils agree
    // there, except on the array's faces, which blur-pyramid resets to air.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut rng = Pcg32::new(64, 0);
    let (_, centres) = write_inputs(d, &mut rng, [16, 10, 12]);
    run_ok(
        env!("CARGO_BIN_EXE_blur-pyramid"),
        &["--volume", s(&d.join("v.npy")), "--kernel", "gauss", "--quiet", "-o", s(&d.join("pyr.npy"))],
    );
    for source in ["box", "gauss"] {
        let (volume, positions, pyramid, prefix) =
            (d.join("v.npy"), d.join("p.npy"), d.join("pyr.npy"), d.join(source));
        let mut args =
            vec!["--source", source, "--volume", s(&volume), "--positions", s(&positions), "--quiet", "-o", s(&prefix)];
        if source == "gauss" {
            args.extend(["--pyramid", s(&pyramid)]);
        }
        run_ok(EXE, &args);
    }
    let b = npy::read_array::<f32>(&StencilFiles::new(&d.join("box")).stencils).unwrap().data;
    let g = npy::read_array::<f32>(&StencilFiles::new(&d.join("gauss")).stencils).unwrap().data;
    let mut compared = 0;
    for (i, c) in centres.iter().enumerate() {
        for ch in 0..CHANNELS {
            for z in 0..9 {
                for y in 0..3 {
                    for x in 0..6 {
                        let v = [c[0] as i64 + z as i64 - 4, c[1] as i64 + y as i64 - 1, c[2] as i64 + x as i64 - 3];
                        let interior = (0..3).all(|a| v[a] >= 1 && v[a] < [16, 10, 12][a] - 1);
                        if interior {
                            let at = i * VALUES_PER_VOXEL + index(ch, 0, z, y, x, 0);
                            assert!(
                                (b[at] - g[at]).abs() <= 1e-6 * b[at].abs(),
                                "centre {c:?} cell {z} {y} {x}: {} vs {}",
                                b[at],
                                g[at]
                            );
                            compared += 1;
                        }
                    }
                }
            }
        }
    }
    assert!(compared > 1000, "only {compared} cells compared");
}

#[test]
fn golden_box_stencil_of_a_fixed_volume() {
    // A fixed volume (seeded) and one centre near a corner; the file holds that voxel's stencil.
    let mut rng = Pcg32::new(65, 0);
    let volume = random_volume(&mut rng, [10, 6, 8], &[0, 1, 2, 3, 4], 0.3);
    let got = compute_stencils(&[[2, 4, 1]], &BoxStencils::new(&volume, &Materials::thesis_table()).unwrap());
    let path = golden_dir("stencils").join("box_10x6x8_seed65_centre_2_4_1.npy");
    if update_golden() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        npy::write_array(&path, &[3, 9, 9, 3, 6, 2], &got).unwrap();
    }
    let want = npy::read_array_shaped::<f32>(&path, &[3, 9, 9, 3, 6, 2].map(Some)).unwrap();
    assert_close("golden box stencil", &got, &want.data, 0.0, 0.0);
    // The golden file itself is checked by the independent brute force.
    let brute = brute_force_box(&volume, &Materials::thesis_table(), [2, 4, 1]);
    assert_close("golden vs brute force", &want.data, &brute, 1e-12, 1e-6);
}

#[test]
fn bad_input_fails_cleanly_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut rng = Pcg32::new(66, 0);
    let (_, _) = write_inputs(d, &mut rng, [8, 5, 6]);
    let v = d.join("v.npy");
    let prefix = d.join("o");
    let stencils_file = StencilFiles::new(&prefix).stencils;
    let out_shape_file = StencilFiles::new(&prefix).out_shape;
    let base = |positions: &Path| {
        vec![
            "--source".to_string(),
            "box".into(),
            "--volume".into(),
            s(&v).into(),
            "--positions".into(),
            s(positions).into(),
            "-o".into(),
            s(&prefix).into(),
        ]
    };
    let run = |args: Vec<String>, needle: &str| {
        let args: Vec<&str> = args.iter().map(|a| a.as_str()).collect();
        assert_fails_cleanly(EXE, &args, needle, Some(&stencils_file));
        assert!(!out_shape_file.exists());
    };
    // Missing positions file.
    run(base(&d.join("missing.npy")), "missing.npy");
    // Positions out of range.
    npy::write_array(&d.join("far.npy"), &[2, 3], &[0i32, 0, 0, 3, 5, 0]).unwrap();
    run(base(&d.join("far.npy")), "outside the volume");
    npy::write_array(&d.join("neg.npy"), &[1, 3], &[0i32, -1, 0]).unwrap();
    run(base(&d.join("neg.npy")), "neg.npy");
    // Wrong dtype and shape.
    npy::write_array(&d.join("f.npy"), &[1, 3], &[0f32, 0.0, 0.0]).unwrap();
    run(base(&d.join("f.npy")), "wrong dtype");
    npy::write_array(&d.join("s.npy"), &[1, 2], &[0i32, 0]).unwrap();
    run(base(&d.join("s.npy")), "wrong shape");
    npy::write_array(&d.join("e.npy"), &[0, 3], &[] as &[i32]).unwrap();
    run(base(&d.join("e.npy")), "no positions");
    let p = d.join("p.npy");
    // Missing volume.
    let mut args = base(&p);
    args[3] = s(&d.join("nov.npy")).into();
    run(args, "nov.npy");
    // repnet without a model, or with a folder that holds none.
    let mut args = base(&p);
    args[1] = "repnet".into();
    run(args.clone(), "--model");
    let mut appearance = args.clone();
    args.extend(["--model".into(), s(&d.join("nomodel")).into()]);
    run(args, "nomodel");
    // An appearance network's folder where a representation belongs: named as what it is.
    let rpnn = common::repo_root().join("data/models/m34");
    appearance.extend(["--model".into(), s(&rpnn).into()]);
    run(appearance, "m34/config.json: needs a representation model");
    // gauss without, or with a bad, pyramid.
    let mut args = base(&p);
    args[1] = "gauss".into();
    run(args.clone(), "--pyramid");
    npy::write_array(&d.join("small.npy"), &[3, 9, 8, 5, 5, 2], &vec![0f32; 3 * 9 * 8 * 5 * 5 * 2]).unwrap();
    let mut bad = args.clone();
    bad.extend(["--pyramid".into(), s(&d.join("small.npy")).into()]);
    run(bad, "small.npy");
    let mut nan = vec![0f32; 3 * 9 * 8 * 5 * 6 * 2];
    nan[1234] = f32::NAN;
    common::write_f32_npy_unchecked(&d.join("nan.npy"), &[3, 9, 8, 5, 6, 2], &nan);
    let mut bad = args.clone();
    bad.extend(["--pyramid".into(), s(&d.join("nan.npy")).into()]);
    run(bad, "nan.npy");
    // Output folder missing.
    let mut args = base(&p);
    args[7] = s(&d.join("nodir/o")).into();
    assert_fails_cleanly(EXE, &args.iter().map(|a| a.as_str()).collect::<Vec<_>>(), "nodir", None);
}

/// Config C: stencils from three trained representation networks. Level-0 cells are voxel centres,
/// so they must equal `train-repnet query` at those voxels (another code path, through the
/// command line, with cells outside clamped to the edge voxels, as Config B clamps); every level must
/// equal the library's query at the cell centres computed here from docs/rpnn.md §2.2. The pyramid
/// of `blur-pyramid` holds its faces at 0, so the models know them as zero and the stencils follow
/// the pyramid there: 0 on a face voxel, and half the first interior voxel's value half a voxel
/// from it.
#[test]
fn repnet_stencils_query_the_networks_at_the_cell_centres() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut rng = Pcg32::new(66, 0);
    let shape = [12, 8, 10];
    let (_, centres) = write_inputs(d, &mut rng, shape);
    run_ok(
        env!("CARGO_BIN_EXE_blur-pyramid"),
        &["--volume", s(&d.join("v.npy")), "--quiet", "-o", s(&d.join("pyr.npy"))],
    );
    let config = d.join("tiny.json");
    common::write_tiny_repnet_config(&config);
    let models = d.join("models");
    for c in 0..CHANNELS {
        let out = models.join(c.to_string());
        run_ok(
            env!("CARGO_BIN_EXE_train-repnet"),
            &[
                "volume",
                "--pyramid",
                s(&d.join("pyr.npy")),
                "--channel",
                &c.to_string(),
                "--config",
                s(&config),
                "--epochs",
                "1",
                "--quiet",
                "-o",
                s(&out),
            ],
        );
    }
    let model_config = std::fs::read_to_string(models.join("0/config.json")).unwrap();
    assert!(model_config.contains("\"zero_faces\": true"), "{model_config}");
    let prefix = d.join("rep");
    run_ok(
        EXE,
        &[
            "--source",
            "repnet",
            "--volume",
            s(&d.join("v.npy")),
            "--positions",
            s(&d.join("p.npy")),
            "--model",
            s(&models),
            "--quiet",
            "-o",
            s(&prefix),
        ],
    );
    let got = npy::read_array::<f32>(&StencilFiles::new(&prefix).stencils).unwrap();
    assert_eq!(got.shape, vec![centres.len(), CHANNELS, LEVELS, 9, 3, 6, 2]);
    let per_voxel = CHANNELS * LEVELS * 162 * 2;

    // Level 0 against the command line's query at the (clamped) voxels of the cells.
    for c in 0..CHANNELS {
        let mut cells = Vec::new();
        for p in &centres {
            for (z, y, x) in (0..9).flat_map(|z| (0..3).flat_map(move |y| (0..6).map(move |x| (z, y, x)))) {
                let at = [p[0] as i64 - 4 + z, p[1] as i64 - 1 + y, p[2] as i64 - 3 + x];
                cells.extend((0..3).map(|a| at[a].clamp(0, shape[a] as i64 - 1) as i32));
            }
        }
        let cells_path = d.join(format!("cells{c}.npy"));
        npy::write_array(&cells_path, &[cells.len() / 3, 3], &cells).unwrap();
        let q = d.join(format!("q{c}.npy"));
        run_ok(
            env!("CARGO_BIN_EXE_train-repnet"),
            &[
                "query",
                "--model",
                s(&models.join(c.to_string())),
                "--positions",
                s(&cells_path),
                "--level",
                "0",
                "-o",
                s(&q),
            ],
        );
        let want = npy::read_array::<f32>(&q).unwrap().data;
        let on_face = |i: usize| (0..3).any(|a| cells[3 * i + a] == 0 || cells[3 * i + a] as usize + 1 == shape[a]);
        let mut faces = 0;
        for (i, _) in centres.iter().enumerate() {
            for cell in 0..162 {
                faces += on_face(i * 162 + cell) as usize;
                for v in 0..2 {
                    let g = got.data[i * per_voxel + index(c, 0, cell / 18, cell / 6 % 3, cell % 6, v)];
                    let w = if on_face(i * 162 + cell) { 0.0 } else { want[(i * 162 + cell) * 2 + v].max(0.0) };
                    assert!((g - w).abs() <= 1e-5 * w.abs().max(1e-3), "voxel {i} channel {c} cell {cell}: {g} vs {w}");
                }
            }
        }
        assert!(faces > 0, "the test's level-0 cells reach no face");
    }

    // The command line queries each distinct centre once (RepnetStencils::prepare); per voxel,
    // without that table, the library must give the same stencils.
    let direct = printvol::repnet::RepnetStencils::load(&models, shape).unwrap();
    for (i, &p) in centres.iter().enumerate() {
        let mut want = vec![0f32; per_voxel];
        printvol::stencil::StencilSource::fill(&direct, p, &mut want);
        assert_close(
            &format!("voxel {i}, per voxel vs prepared"),
            &got.data[i * per_voxel..(i + 1) * per_voxel],
            &want,
            1e-7,
            1e-6,
        );
    }

    // Every level against the library at centres s + i·k + k/2, clamped to the edge voxels' centres;
    // within a voxel of a face, asked at the first interior voxel's centre and weighted by the
    // distance from the face voxel's centre (the pyramid's linear interpolation towards its 0).
    let model = printvol::repnet::Model::load(&models.join("1")).unwrap();
    let (i, p) = (5, centres[5]);
    let mut weights_seen = [0usize; 3]; // 0, strictly between, 1
    for level in 0..LEVELS {
        let k = 1i64 << level;
        let start = |a: usize, cells: i64| p[a] as i64 - (cells * k) / 2;
        let mut positions = Vec::new();
        let mut weights = Vec::new();
        for z in 0..9 {
            for y in 0..3 {
                for x in 0..6 {
                    let mut weight = 1.0f32;
                    let c = [(0, z, 9), (1, y, 3), (2, x, 6)].map(|(a, j, n)| {
                        let len = shape[a] as f64;
                        let centre = ((start(a, n) + j * k) as f64 + 0.5 * k as f64).clamp(0.5, len - 0.5);
                        weight *= (centre - 0.5).min(len - 0.5 - centre).min(1.0) as f32;
                        (centre.clamp(1.5, len - 1.5) / len) as f32
                    });
                    positions.push(c);
                    weights.push(weight);
                    weights_seen[if weight == 0.0 {
                        0
                    } else if weight < 1.0 {
                        1
                    } else {
                        2
                    }] += 1;
                }
            }
        }
        let sigma = model.level_sigma(level);
        let want = model.query(&positions, [sigma[0], sigma[1], sigma[2]]);
        for (cell, w) in want.iter().enumerate() {
            for v in 0..2 {
                let g = got.data[i * per_voxel + index(1, level, cell / 18, cell / 6 % 3, cell % 6, v)];
                let w = weights[cell] * w[v].max(0.0);
                assert!((g - w).abs() <= 1e-6 * w.abs().max(1e-3), "level {level} cell {cell}: {g} vs {w}");
            }
        }
    }
    assert!(weights_seen.iter().all(|&n| n > 0), "cells on, beside and off the faces: {weights_seen:?}");
}
