//! Measures the box-sum tables: bytes per voxel and build time, per tile edge, for the volumes
//! given on the command line and a synthetic 12.5 mm halftoned sphere (--big).
use printvol::filters::box_sum::LabelBoxSums;
use printvol::materials::{self, CHANNELS, Materials};
use printvol::volume::Volume;
use std::time::Instant;

fn report(name: &str, volume: &Volume) {
    let m = Materials::thesis_table();
    let present = volume.labels_present();
    let labels: Vec<u8> = (0..=255u8)
        .filter(|&l| present[l as usize] && (0..CHANNELS).any(|c| m.coefficients(l, c) != (0.0, 0.0)))
        .collect();
    let [nz, ny, nx] = volume.shape;
    let voxels = volume.len() as f64;
    let old = labels.len() * (nz + 1) * (ny + 1) * (nx + 1) * 4;
    print!("{name} {:?} {} labels: untiled {:.2} B/voxel", volume.shape, labels.len(), old as f64 / voxels);
    for shift in [3, 4, 5] {
        let mut best = f64::MAX;
        let mut sums = None;
        for _ in 0..3 {
            let t = Instant::now();
            let s = LabelBoxSums::with_tile_shift(volume, &labels, shift).unwrap();
            best = best.min(t.elapsed().as_secs_f64());
            sums = Some(s);
        }
        let s = sums.unwrap();
        print!(
            " | T={} {:.3} B/voxel ({} mixed) {:.1} ms",
            1 << shift,
            s.bytes() as f64 / voxels,
            s.mixed_tiles().unwrap_or(0),
            best * 1e3
        );
    }
    println!();
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    for a in &args {
        if a == "--big" {
            // 12.5 mm sphere at the sphere's voxel size, 0.15 mm shell of random C/M/Y/K/W voxels.
            let size: [f64; 3] = [0.042333, 0.084667, 0.027];
            let d: f64 = 12.5;
            let shape: [usize; 3] = std::array::from_fn(|a| (d / size[a]).ceil() as usize + 4);
            let mut labels = vec![materials::AIR; shape.iter().product()];
            let mut seed = 9u64;
            for z in 0..shape[0] {
                for y in 0..shape[1] {
                    for x in 0..shape[2] {
                        let p = [z, y, x];
                        let r = (0..3)
                            .map(|a| ((p[a] as f64 + 0.5) * size[a] - shape[a] as f64 * size[a] / 2.0).powi(2))
                            .sum::<f64>()
                            .sqrt();
                        let i = (z * shape[1] + y) * shape[2] + x;
                        if r < d / 2.0 - 0.15 {
                            labels[i] = materials::WHITE;
                        } else if r < d / 2.0 {
                            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                            labels[i] = match (seed >> 33) % 100 {
                                0..=3 => materials::BLACK,
                                4..=20 => materials::CYAN,
                                21..=37 => materials::MAGENTA,
                                38..=55 => materials::YELLOW,
                                _ => materials::WHITE,
                            };
                        }
                    }
                }
            }
            report("sphere12.5mm", &Volume::new(shape, labels, [size[2], size[1], size[0]]));
        } else {
            report(a, &Volume::load(std::path::Path::new(a)).unwrap());
        }
    }
}
