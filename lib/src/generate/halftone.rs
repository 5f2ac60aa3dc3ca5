//! Vector error diffusion of a CMYK coverage field onto the five printing materials, in 3D.

use crate::materials::{AIR, BLACK, CYAN, MAGENTA, WHITE, YELLOW};

/// Each printing material as a point in CMYK-coverage space; white is no ink. The desired
/// coverages lie in the simplex these span (c ≥ 0, sum ≤ 1), which keeps the diffused error bounded.
const PALETTE: [(u8, [f64; 4]); 5] = [
    (WHITE, [0.0, 0.0, 0.0, 0.0]),
    (CYAN, [1.0, 0.0, 0.0, 0.0]),
    (MAGENTA, [0.0, 1.0, 0.0, 0.0]),
    (YELLOW, [0.0, 0.0, 1.0, 0.0]),
    (BLACK, [0.0, 0.0, 0.0, 1.0]),
];

/// The coverage that halftones to `material` alone (white: none), if it is a printing material.
pub fn coverage_of(material: u8) -> Option<[f64; 4]> {
    PALETTE.iter().find(|entry| entry.0 == material).map(|entry| entry.1)
}

/// Half of the error goes to the voxels after this one in its z layer: Floyd–Steinberg,
/// (dy, dx) in scan direction with weights out of 16.
const FLOYD_STEINBERG: [([isize; 2], f64); 4] = [([0, 1], 7.0), ([1, -1], 3.0), ([1, 0], 5.0), ([1, 1], 1.0)];

/// The other half is shared equally by the next z layer's voxels within ±(y, x) of this one:
/// ±0.17 mm, twice the largest voxel side. Printer layers are thin (0.027 mm), so a sloping surface
/// moves by several voxels from one layer to the next; a narrower window leaves the layers of a
/// surface unconnected, and the ink drifts from the faces that the scan meets first to the last.
const NEXT_LAYER_HALF_WIDTH: [isize; 2] = [2, 4];

/// The forward neighbours (dz, dy, dx), in scan direction, with their weights (summing to 1).
fn spread() -> Vec<([isize; 3], f64)> {
    let [hy, hx] = NEXT_LAYER_HALF_WIDTH;
    let next_layer = ((2 * hy + 1) * (2 * hx + 1)) as f64;
    let same_layer = FLOYD_STEINBERG.iter().map(|&([dy, dx], w)| ([0, dy, dx], 0.5 * w / 16.0));
    let below = (-hy..=hy).flat_map(|dy| (-hx..=hx).map(move |dx| ([1, dy, dx], 0.5 / next_layer)));
    same_layer.chain(below).collect()
}

/// Writes into `labels`, at each voxel of a nonzero `group`, the material nearest to its
/// `desired` coverage plus the error carried to it, and passes the remaining error on to the
/// not yet visited neighbours of [`spread`] in the same group, renormalising the weights over
/// those that exist (and dropping it where none does). Voxels of group 0 are left as they are.
///
/// The scan is raster order, z slowest, made serpentine (y reversed on every other layer, x on
/// every other row) so that no side of a surface is always the one met first. Groups keep the
/// error on one surface: diffused through a thick shell, it would move the ink away from the faces
/// the scan meets first, where the later voxels lie deeper.
pub fn error_diffuse(
    shape: [usize; 3],
    group: &[u8],
    desired: impl Fn(usize, usize, usize) -> [f64; 4],
    labels: &mut [u8],
) {
    let [nz, ny, nx] = shape;
    let layer = ny * nx;
    let spread = spread();
    // The error only ever reaches the next layer, so two layers of it are kept, used in turn.
    let mut carried = vec![[0.0f64; 4]; 2 * layer];
    let slot = |z: usize, y: usize, x: usize| (z % 2) * layer + y * nx + x;
    let index = |z: usize, y: usize, x: usize| (z * ny + y) * nx + x;
    let mut targets = Vec::with_capacity(spread.len());
    for z in 0..nz {
        let y_back = z % 2 == 1;
        for row in 0..ny {
            let y = if y_back { ny - 1 - row } else { row };
            let x_back = (z + row) % 2 == 1;
            for column in 0..nx {
                let x = if x_back { nx - 1 - column } else { column };
                let own = group[index(z, y, x)];
                if own == 0 {
                    continue;
                }
                let want = add(desired(z, y, x), carried[slot(z, y, x)]);
                let (label, coverage) = nearest(want);
                labels[index(z, y, x)] = label;
                let error = add(want, coverage.map(|c| -c));

                targets.clear();
                for &([dz, dy, dx], w) in &spread {
                    let step = [dz, if y_back { -dy } else { dy }, if x_back { -dx } else { dx }];
                    let from = [z, y, x];
                    let to: [Option<usize>; 3] =
                        std::array::from_fn(|a| from[a].checked_add_signed(step[a]).filter(|&j| j < shape[a]));
                    if let [Some(tz), Some(ty), Some(tx)] = to
                        && group[index(tz, ty, tx)] == own
                    {
                        targets.push((slot(tz, ty, tx), w));
                    }
                }
                let total: f64 = targets.iter().map(|t| t.1).sum();
                for &(target, w) in &targets {
                    carried[target] = add(carried[target], error.map(|e| e * w / total));
                }
            }
        }
        // Layer z is done; its half of the buffer becomes layer z + 2's.
        let done = slot(z, 0, 0);
        carried[done..done + layer].fill([0.0; 4]);
    }
}

/// Each shell voxel's depth below the air in steps between face neighbours: 1 for the exposed
/// voxels, 0 off the shell (and for any voxel deeper than 255 steps, which stays white), in a
/// volume of any `shape` (z, y, x) whose `labels` tell the air; `shell` holds the indices of the
/// voxels to group. It is the `group` of [`error_diffuse`] for a coloured shell of any form.
/// Halftoning each depth on its own gives every depth, the visible one included, the texture's ink;
/// diffused through the whole shell, the error would carry the ink away from the faces that the
/// scan meets first, where the later voxels lie deeper.
pub fn depth_layers(shape: [usize; 3], labels: &[u8], shell: &[usize]) -> Vec<u8> {
    let [_, ny, nx] = shape;
    let steps = [ny * nx, nx, 1];
    let face_neighbours = |i: usize| {
        let at = [i / (ny * nx), i / nx % ny, i % nx];
        (0..3).flat_map(move |a| {
            let low = (at[a] > 0).then(|| i - steps[a]);
            let high = (at[a] + 1 < shape[a]).then(|| i + steps[a]);
            [low, high]
        })
    };
    let mut depth = vec![0u8; labels.len()];
    let mut left = shell.to_vec();
    for k in 1..=u8::MAX {
        // Touching the air (k = 1) or the previous depth; the volume's outside counts as air.
        let touches = |i: usize| {
            face_neighbours(i).any(|n| n.is_none_or(|n| if k == 1 { labels[n] == AIR } else { depth[n] == k - 1 }))
        };
        let (this, deeper): (Vec<usize>, Vec<usize>) = left.iter().partition(|&&i| touches(i));
        for &i in &this {
            depth[i] = k;
        }
        left = deeper;
        if left.is_empty() || this.is_empty() {
            break;
        }
    }
    depth
}

/// The palette entry nearest (Euclidean) to `want`; ties go to the earlier entry, white first.
fn nearest(want: [f64; 4]) -> (u8, [f64; 4]) {
    let distance = |c: &[f64; 4]| c.iter().zip(want).map(|(c, w)| (c - w) * (c - w)).sum::<f64>();
    PALETTE.iter().fold(PALETTE[0], |best, entry| if distance(&entry.1) < distance(&best.1) { *entry } else { best })
}

fn add(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    std::array::from_fn(|i| a[i] + b[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fractions(labels: &[u8]) -> [f64; 5] {
        PALETTE.map(|(l, _)| labels.iter().filter(|&&m| m == l).count() as f64 / labels.len() as f64)
    }

    #[test]
    fn keeps_the_mean_coverage() {
        let shape = [20, 20, 20];
        let mut labels = vec![255u8; 8000];
        error_diffuse(shape, &[1; 8000], |_, _, _| [0.1, 0.05, 0.2, 0.02], &mut labels);
        let [w, c, m, y, k] = fractions(&labels);
        for (got, want) in [(c, 0.1), (m, 0.05), (y, 0.2), (k, 0.02), (w, 0.63)] {
            assert!((got - want).abs() < 0.005, "fraction {got} for coverage {want}");
        }
    }

    #[test]
    fn leaves_group_zero_alone() {
        let shape = [4, 5, 6];
        let group: Vec<u8> = (0..120).map(|i| (i % 3 == 0) as u8).collect();
        let mut labels = vec![77u8; 120];
        error_diffuse(shape, &group, |_, _, _| [0.3, 0.0, 0.0, 0.0], &mut labels);
        for (g, l) in group.iter().zip(&labels) {
            assert_eq!(*l == 77, *g == 0);
        }
        assert!(labels.contains(&CYAN) && labels.contains(&WHITE));
    }

    #[test]
    fn error_stays_within_its_group() {
        // Alternate x columns in two groups: group 2 wants no ink, so it must stay white.
        let shape = [6, 6, 6];
        let group: Vec<u8> = (0..216).map(|i| 1 + (i % 2) as u8).collect();
        let mut labels = vec![0u8; 216];
        error_diffuse(
            shape,
            &group,
            |_, _, x| {
                if x % 2 == 0 { [0.4, 0.0, 0.0, 0.0] } else { [0.0; 4] }
            },
            &mut labels,
        );
        assert!(labels.iter().skip(1).step_by(2).all(|&l| l == WHITE));
        assert!(labels.iter().step_by(2).any(|&l| l == CYAN));
    }

    #[test]
    fn full_coverage_gives_the_ink() {
        assert_eq!(nearest([0.0, 0.0, 0.0, 1.0]).0, BLACK);
        assert_eq!(nearest([0.2, 0.1, 0.0, 0.0]).0, WHITE);
        assert_eq!(nearest([0.2, 0.7, 0.0, 0.0]).0, MAGENTA);
    }
}
