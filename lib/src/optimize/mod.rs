//! Print preparation: choose the materials under one face of a print so that, after light has
//! scattered through them, the face shows a target texture (docs/optimize.md).
//!
//! The appearance of every surface voxel of the face is predicted as Config A predicts it: box
//! stencils, then m34. Both are differentiable in the voxels' coefficients, so the materials are
//! found by gradient descent on a continuous relaxation (Rittig et al. 2021, §6; Sumin et al.
//! 2019 drove the same optimisation with Monte Carlo):
//!
//! 1. [`Layout`]: the surface voxels with the chosen face exposed carry the target; the variables
//!    are the material voxels within a depth below each of them, along the face's axis;
//! 2. [`target_appearance`]: the sRGB image stretched over the face's extent, bilinear in linear
//!    RGB, then mapped into what the printer can show ([`media_relative`]);
//! 3. [`Problem`] (`problem.rs`): per variable voxel a softmax over the five printing materials
//!    gives fractions; the expected (σs, σa) per channel feed the box stencils of a continuous
//!    field ([`field`]); m34 predicts; the loss is the mean squared CIELAB difference (ΔE76²) to
//!    the target. Its exact gradient runs back through m34 (its input gradient), the adjoint of
//!    the box filter and the softmax, and Adam follows it;
//! 4. [`discretize`]: one material per voxel again, by the vector error diffusion the test
//!    volumes are halftoned with, so the print keeps each region's mean fractions; then, if
//!    asked, [`refine`]: rounds of single-voxel swaps that m34's gradient at the print proposes
//!    and its prediction of the print keeps where they helped;
//! 5. the baseline ([`naive_fractions`]): each column gets the mixture whose measured appearance
//!    ([`mixtures`]: thick homogeneous slabs rendered by Monte Carlo), interpolated on a finer
//!    grid ([`MixtureTable::refined`]), is nearest the target, without any compensation for the
//!    light that scatters sideways.
//!
//! Monte Carlo (mc-render) then judges both prints; `optimize-print report` compares them.

pub mod field;
pub mod mixtures;
mod problem;
pub mod refine;
pub mod report;

pub use mixtures::{INKS, Interpolation, Mixture, MixtureTable};
pub use problem::{Evaluation, Problem, Relaxation, Settings, logits_of, optimize, softmax, softmax_backward};
pub use refine::{RefineSettings, Round, refine};

use crate::generate::halftone::error_diffuse;
use crate::io::png::Rgb8;
use crate::materials::{AIR, CHANNELS};
use crate::metrics::color::srgb_to_linear;
use crate::picture::view::{Projection, Side, voxel_size_along};
use crate::surface::{Face, FaceSet, exposed_by_flood};
use crate::volume::Volume;
use crate::{Error, Result};
use std::path::Path;

/// Where the optimisation acts on a volume.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    pub shape: [usize; 3],
    pub face: Face,
    /// The surface voxels with `face` exposed, which carry the target, in z-y-x raster order.
    pub positions: Vec<[usize; 3]>,
    /// The variable voxels (flat indices, ascending).
    pub variables: Vec<usize>,
    /// For each variable, the index in `positions` of the surface voxel whose column it is in.
    pub column: Vec<u32>,
}

impl Layout {
    /// The layout of `face` of `volume` (loaded from `path`, named in errors), with the variables
    /// the material voxels whose centres lie within `depth_mm` of the face along its axis, in
    /// each target voxel's column and not past the first air voxel.
    pub fn new(volume: &Volume, path: &Path, face: Face, depth_mm: f64) -> Result<Layout> {
        let shape = volume.shape;
        let axis = face.axis();
        let voxel = volume.voxel_size_zyx()[axis];
        if !(depth_mm.is_finite() && depth_mm > 0.0) {
            return Err(Error::setting("depth", format!("must be a positive number of mm, not {depth_mm}")));
        }
        // Voxel i below the surface (i = 0 the surface voxel) has its centre at (i + ½)·voxel.
        let layers = (depth_mm / voxel - 0.5).floor() + 1.0;
        if layers < 1.0 {
            return Err(Error::setting(
                "depth",
                format!(
                    "{depth_mm} mm reaches no voxel: the first voxel's centre lies {:.4} mm below the {} face",
                    voxel / 2.0,
                    face.name()
                ),
            ));
        }
        let layers = layers.min(shape[axis] as f64) as usize;
        let masks = exposed_by_flood(volume, FaceSet(face.bit()));
        let [_, ny, nx] = shape;
        let positions: Vec<[usize; 3]> = masks
            .iter()
            .enumerate()
            .filter(|&(_, &m)| m != 0)
            .map(|(i, _)| [i / (ny * nx), i / nx % ny, i % nx])
            .collect();
        if positions.is_empty() {
            return Err(Error::format(path, format!("no surface voxel has its {} face exposed", face.name())));
        }
        // Inward is against the face's normal.
        let step: i64 = if face.positive() { -1 } else { 1 };
        let mut owner = vec![u32::MAX; volume.len()];
        for (p, &position) in positions.iter().enumerate() {
            let mut v = position;
            for _ in 0..layers {
                let i = volume.index(v[0], v[1], v[2]);
                if volume.labels[i] == AIR {
                    break;
                }
                if owner[i] == u32::MAX {
                    owner[i] = p as u32;
                }
                let next = v[axis] as i64 + step;
                if next < 0 || next >= shape[axis] as i64 {
                    break;
                }
                v[axis] = next as usize;
            }
        }
        let (variables, column) =
            owner.iter().enumerate().filter(|&(_, &p)| p != u32::MAX).map(|(i, &p)| (i, p)).unzip();
        Ok(Layout { shape, face, positions, variables, column })
    }

    /// Each position's pixel (column, row) in the view of the face, from the top-left of the
    /// positions' extent.
    pub fn pixels(&self) -> Vec<(usize, usize)> {
        face_pixels(self.shape, self.face, &self.positions)
    }

    /// The positions Monte Carlo judges: those at the centre of every `stride` × `stride` block
    /// of the face's pixels (indices into `positions`, ascending), a stratified sample of about
    /// 1/stride² of them.
    pub fn judged(&self, stride: usize) -> Vec<usize> {
        let stride = stride.max(1);
        let mid = stride / 2;
        self.pixels()
            .iter()
            .enumerate()
            .filter(|(_, (c, r))| c % stride == mid && r % stride == mid)
            .map(|(i, _)| i)
            .collect()
    }
}

/// Each of `positions`' pixel (column, row) in the view of `face` from outside (the pictures'
/// projection), from the top-left of their extent.
pub fn face_pixels(shape: [usize; 3], face: Face, positions: &[[usize; 3]]) -> Vec<(usize, usize)> {
    let projection = face_projection(face);
    let pixels: Vec<(usize, usize)> = positions.iter().map(|&p| projection.pixel(shape, p)).collect();
    let c0 = pixels.iter().map(|p| p.0).min().unwrap_or(0);
    let r0 = pixels.iter().map(|p| p.1).min().unwrap_or(0);
    pixels.iter().map(|&(c, r)| (c - c0, r - r0)).collect()
}

/// The size in mm of one of [`face_pixels`]' pixels (column, row) for voxels of `voxel_mm_zyx`.
pub fn face_pixel_mm(face: Face, voxel_mm_zyx: [f64; 3]) -> (f64, f64) {
    voxel_size_along(&face_projection(face), voxel_mm_zyx)
}

/// The pictures' projection of `face` seen from outside.
fn face_projection(face: Face) -> Projection {
    Projection::seen_from(Side { axis: face.axis(), positive: face.positive() })
}

/// The target's linear RGB at every position of `layout`: `image` (sRGB) stretched over the
/// positions' extent as seen from outside the face (x right and y up from +z, as the pictures
/// draw it), sampled bilinearly in linear RGB at each voxel's centre, edges clamped.
pub fn target_appearance(image: &Rgb8, layout: &Layout) -> Vec<[f64; CHANNELS]> {
    let pixels = layout.pixels();
    let columns = pixels.iter().map(|p| p.0).max().unwrap_or(0) + 1;
    let rows = pixels.iter().map(|p| p.1).max().unwrap_or(0) + 1;
    let linear = |x: usize, y: usize| image.get(x, y).map(|v| srgb_to_linear(v as f64 / 255.0));
    let (w, h) = (image.width as f64, image.height as f64);
    pixels
        .iter()
        .map(|&(col, row)| {
            // The voxel's centre in the image's continuous coordinates (pixel centres at i + ½).
            let x = ((col as f64 + 0.5) / columns as f64 * w - 0.5).clamp(0.0, w - 1.0);
            let y = ((row as f64 + 0.5) / rows as f64 * h - 0.5).clamp(0.0, h - 1.0);
            let (x0, y0) = (x.floor() as usize, y.floor() as usize);
            let (x1, y1) = ((x0 + 1).min(image.width - 1), (y0 + 1).min(image.height - 1));
            let (fx, fy) = (x - x0 as f64, y - y0 as f64);
            let (a, b, c, d) = (linear(x0, y0), linear(x1, y0), linear(x0, y1), linear(x1, y1));
            std::array::from_fn(|i| (1.0 - fy) * ((1.0 - fx) * a[i] + fx * b[i]) + fy * ((1.0 - fx) * c[i] + fx * d[i]))
        })
        .collect()
}

/// The media-relative mapping of printing: the image's black and white become the printer's
/// (the measured appearance of solid black and solid white), per channel, linearly in between,
/// so that a target is one the materials can show.
pub fn media_relative(
    target: &[[f64; CHANNELS]],
    black: [f64; CHANNELS],
    white: [f64; CHANNELS],
) -> Vec<[f64; CHANNELS]> {
    target.iter().map(|t| std::array::from_fn(|c| black[c] + (white[c] - black[c]) * t[c])).collect()
}

/// The baseline: every variable voxel gets the fractions of the mixture nearest (ΔE2000) its
/// column's target.
pub fn naive_fractions(layout: &Layout, target: &[[f64; CHANNELS]], table: &MixtureTable) -> Vec<[f64; INKS.len()]> {
    let per_column = table.nearest(target);
    layout.column.iter().map(|&p| table.mixtures[per_column[p as usize]].fractions).collect()
}

/// `volume` with each variable voxel of `layout` set to one material, by vector error diffusion
/// of its fractions (`fractions[i]` for `layout.variables[i]`, in [`INKS`] order); the other
/// voxels stay as they are.
pub fn discretize(volume: &Volume, layout: &Layout, fractions: &[[f64; INKS.len()]]) -> Volume {
    assert_eq!(fractions.len(), layout.variables.len(), "discretize: one fraction vector per variable");
    let mut group = vec![0u8; volume.len()];
    let mut slot = vec![u32::MAX; volume.len()];
    for (i, &v) in layout.variables.iter().enumerate() {
        group[v] = 1;
        slot[v] = i as u32;
    }
    let [_, ny, nx] = volume.shape;
    let mut out = volume.clone();
    error_diffuse(
        volume.shape,
        &group,
        |z, y, x| mixtures::coverage(&fractions[slot[(z * ny + y) * nx + x] as usize]),
        &mut out.labels,
    );
    out
}

#[cfg(test)]
mod tests;
