//! Random training volumes for the appearance network (RPNN), in the spirit of the reference
//! dataset "3D + thin, generated" (346 volumes, 5 materials; docs/rpnn.md §5), widened to
//! cover what prints contain (issue 11 item 1).
//!
//! Volume `index` of a seed is drawn from its own keyed random stream, so it does not depend on how
//! many volumes are drawn, nor in which order. Four kinds, each a variant of [`Colour`] (with its
//! [`Form`]) in the volume's sidecar, so that it records what was drawn:
//!
//! - **shells** (what the other shares leave: 35 % by default): a sphere, box, cylinder, thin slab
//!   or torus of 1–5 mm (each drawn dimension), rotated at random or axis-aligned, with a white core
//!   and a halftoned colour shell of 0.1–1 mm (at most 0.4 of the form's inner radius; depth
//!   measured with the form's exact signed distance). The shell's colour is either a smooth random
//!   CMYK field over position (a light base tint, low-frequency waves and spots, saturated spots in
//!   some volumes) or, in `image_share` of the shells, a random colour image (a mosaic of random
//!   tints in Voronoi cells, or a sum of waves at 0.2–5 cycles/mm) mapped onto the surface by
//!   projection along a random axis. The coverage is halftoned to C, M, Y, K, W by the vector error
//!   diffusion of `make-volumes`, depth layer by depth layer;
//! - **textured slabs** (`textured_slab_share`, 30 %): an axis-aligned slab 0.3–3 mm thin across
//!   any of the three array axes, sides 1–5 mm, whose face carries a 2D [`Design`]: a sharp edge
//!   (half-plane at a random orientation), a checker or stripes of random orientation and period
//!   (0.1–2 mm), colour patches (rectangles and discs), a linear or radial gradient, text-like
//!   strokes and glyphs 1–3 voxels wide, a random colour image, or a flat tint. Each point of the
//!   face gets a material (hard edges are not halftoned) or a CMYK coverage (halftoned), through a
//!   top layer 0.05 mm deep to the full thickness, over a backing (white mostly);
//! - **thin walls** (`wall_share`, 15 %): a wall 0.2–2 mm thick, coloured through its whole
//!   thickness (mostly halftoned tints, images and gradients), backed, touching, by a block of
//!   black, white or a full ink, so that light through the wall meets the backing; in
//!   1 − `wall_backing_share` of the walls free-standing, seen from both sides;
//! - **prints** (`print_share`, 0 % by default; the set's `prints` parts): the face of a print as
//!   `optimize-print` prepares it. A white slab 1.5–3.5 mm thick with sides of 4–10 mm (the size of
//!   the tile the optimiser is judged on), whose low face carries a colour layer 0.1–1.5 mm deep:
//!   a design's coverage (an image, a gradient, patches, a tint, …; materials become their own
//!   coverage), which in `PRINT_GRADED_SHARE` of them changes linearly with depth into a second
//!   design's, halftoned depth layer by depth layer by the error diffusion that also makes the
//!   optimiser's prints. Mostly across z (a print's top face, where the optimiser works by
//!   default);
//! - **patterns** (`pattern_share`, 20 %): an axis-aligned box whose 2D pattern of the five
//!   materials (random stripes, checkers or Voronoi blobs) runs through the whole depth along one
//!   axis, like the thesis's slabs.
//!
//! Every volume is cropped to its form and given an air border of `border` voxels, at the
//! printer's voxel size; a draw of more than `max_voxels` voxels (a large rotated form) is drawn
//! again from the same stream. **The five test volumes never come out**: a draw whose array shape
//! equals one of theirs ([`test_shapes`]) is redrawn (the next `attempt`), so no training volume
//! can equal a test volume. No image, target or print of `optimize-print`'s is drawn either:
//! prints' designs are the generator's own random ones. A draw that shows a single material (a
//! textured slab or a print: on its coloured face) is redrawn too. Only +, −, ×, ÷ and √ are used (waves are the piecewise-polynomial
//! `wave`, no `sin`), which are correctly rounded everywhere, so a seed gives the same volumes on
//! every platform.

use super::halftone::{coverage_of, depth_layers, error_diffuse};
use super::{Generator, check_length};
use super::{dot, smoothstep, unit2, wave};
use crate::materials::{AIR, BLACK, CYAN, MAGENTA, WHITE, YELLOW};
use crate::rng::{Pcg32, splitmix64};
use crate::volume::{PRINTER_VOXEL_MM_XYZ, Volume};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// The five printing materials, in label order.
pub const PRINTING: [u8; 5] = [CYAN, MAGENTA, YELLOW, BLACK, WHITE];

/// Key of the training volumes' random streams (distinct from every other generator's).
const STREAM: u64 = 0x7452_4149_4e49_4e47;

/// Redraws allowed before giving up on a volume whose shape keeps matching a test volume's.
const MAX_ATTEMPTS: u32 = 64;

/// Draws of one attempt allowed before giving up on a volume that keeps exceeding `max_voxels`.
const MAX_SIZE_DRAWS: u32 = 100;

/// Share of textured slabs whose design runs through the whole thickness (no backing shows).
const FULL_LAYER_SHARE: f64 = 0.2;

/// Share of textured slabs with a white backing (the others: C, M, Y or K).
const WHITE_BACKING_SHARE: f64 = 0.7;

/// Share of the inks of hard-edged designs that are materials (the others are halftoned tints).
const MATERIAL_INK_SHARE: f64 = 0.6;

/// Relative frequencies of a textured face's designs.
const FACE_DESIGNS: [(&str, f64); 8] = [
    ("edge", 1.0),
    ("checker", 1.0),
    ("stripes", 1.0),
    ("patches", 1.0),
    ("gradient", 1.0),
    ("strokes", 1.0),
    ("image", 1.0),
    ("tint", 0.5),
];

/// Relative frequencies of a thin wall's designs: mostly halftoned, so that its translucency varies.
const WALL_DESIGNS: [(&str, f64); 8] = [
    ("tint", 3.0),
    ("image", 3.0),
    ("gradient", 1.5),
    ("edge", 0.5),
    ("checker", 0.5),
    ("stripes", 0.5),
    ("patches", 0.5),
    ("strokes", 0.5),
];

/// Relative frequencies of a print's designs: mostly the smooth and photographic kinds a target
/// image has.
const PRINT_DESIGNS: [(&str, f64); 8] = [
    ("image", 4.0),
    ("gradient", 1.5),
    ("tint", 1.0),
    ("patches", 1.0),
    ("edge", 0.5),
    ("checker", 0.5),
    ("stripes", 0.5),
    ("strokes", 0.5),
];

/// Share of prints whose coverage changes with depth (the optimiser's prints do).
const PRINT_GRADED_SHARE: f64 = 0.5;

/// Options of the training-set generator; serialised into each volume's sidecar `generator` field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainingOptions {
    /// Seed of the whole set; volume i is drawn from the stream keyed by (seed, i).
    pub seed: u64,
    /// Air voxels on every side of the form's tight bounding box (at least 1).
    pub border: usize,
    /// Range of a form's dimensions in mm (sphere and torus diameter, box sides, cylinder
    /// diameter and height, the two long sides of a slab or wall, a pattern box's sides).
    pub size_mm: [f64; 2],
    /// Range of a shell slab's thickness in mm.
    pub thin_mm: [f64; 2],
    /// Range of the colour shell's thickness in mm (at most 0.4 of the form's inner radius); voxels
    /// with a face on the air are always in the shell.
    pub shell_mm: [f64; 2],
    /// Range of a pattern's stripe width, checker cell or blob size in mm.
    pub cell_mm: [f64; 2],
    /// Range of a textured slab's thickness in mm.
    pub slab_mm: [f64; 2],
    /// Range of the depth of a textured slab's top layer in mm, capped at the slab's thickness
    /// (thin layers more often); in a fifth of the slabs the design runs through it all.
    pub layer_mm: [f64; 2],
    /// Range of the period of a textured face's checkers and stripes in mm (at most the face's
    /// shorter side).
    pub period_mm: [f64; 2],
    /// Range of a thin wall's thickness in mm.
    pub wall_mm: [f64; 2],
    /// Range of the thickness of the block behind a thin wall in mm.
    pub backing_mm: [f64; 2],
    /// Range of the spatial frequencies of a random colour image in cycles per mm (its waves; a
    /// mosaic's cells are one period wide).
    pub image_frequency: [f64; 2],
    /// Range of a print's two long sides in mm.
    pub print_mm: [f64; 2],
    /// Range of a print's thickness in mm.
    pub print_thickness_mm: [f64; 2],
    /// Range of the depth of a print's colour layer in mm (capped at its thickness).
    pub print_layer_mm: [f64; 2],
    /// Share of full-depth pattern volumes.
    pub pattern_share: f64,
    /// Share of textured slabs.
    pub textured_slab_share: f64,
    /// Share of thin walls.
    pub wall_share: f64,
    /// Share of prints; the share the four leave is that of the shells.
    pub print_share: f64,
    /// Share of thin walls with a backing block (the others are free-standing).
    pub wall_backing_share: f64,
    /// Share of shell volumes coloured with a random colour image (the others: a smooth field).
    pub image_share: f64,
    /// Share of shell volumes rotated at random (the others are axis-aligned).
    pub rotated_share: f64,
    /// Share of shell volumes with saturated colour (the others are light tints).
    pub saturated_share: f64,
    /// Most voxels of a volume's array, border included; larger draws are drawn again.
    pub max_voxels: usize,
}

impl Default for TrainingOptions {
    fn default() -> Self {
        TrainingOptions {
            seed: 0,
            border: 2,
            size_mm: [1.0, 5.0],
            thin_mm: [0.3, 1.0],
            shell_mm: [0.1, 1.0],
            cell_mm: [0.15, 1.5],
            slab_mm: [0.3, 3.0],
            layer_mm: [0.05, 3.0],
            period_mm: [0.1, 2.0],
            wall_mm: [0.2, 2.0],
            backing_mm: [0.3, 2.0],
            image_frequency: [0.2, 5.0],
            print_mm: [4.0, 10.0],
            print_thickness_mm: [1.5, 3.5],
            print_layer_mm: [0.1, 1.5],
            pattern_share: 0.2,
            textured_slab_share: 0.3,
            wall_share: 0.15,
            print_share: 0.0,
            wall_backing_share: 0.75,
            image_share: 0.5,
            rotated_share: 0.5,
            saturated_share: 0.3,
            max_voxels: 2_500_000,
        }
    }
}

impl TrainingOptions {
    pub fn check(&self) -> Result<()> {
        if self.border == 0 {
            return Err(Error::invalid("training volumes need an air border of at least 1 voxel"));
        }
        for (what, [lo, hi]) in [
            ("size_mm", self.size_mm),
            ("thin_mm", self.thin_mm),
            ("shell_mm", self.shell_mm),
            ("cell_mm", self.cell_mm),
            ("slab_mm", self.slab_mm),
            ("layer_mm", self.layer_mm),
            ("period_mm", self.period_mm),
            ("wall_mm", self.wall_mm),
            ("backing_mm", self.backing_mm),
            ("print_mm", self.print_mm),
            ("print_thickness_mm", self.print_thickness_mm),
            ("print_layer_mm", self.print_layer_mm),
        ] {
            check_length(&format!("training {what}[0]"), lo)?;
            check_length(&format!("training {what}[1]"), hi)?;
            if lo > hi {
                return Err(Error::invalid(format!("training {what} is [{lo}, {hi}]: the low end exceeds the high")));
            }
        }
        let [lo, hi] = self.image_frequency;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
            return Err(Error::invalid(format!(
                "training image_frequency is [{lo}, {hi}]: give two positive frequencies (cycles/mm), low first"
            )));
        }
        for (what, [_, hi]) in [("size_mm", self.size_mm), ("print_mm", self.print_mm)] {
            if hi > 20.0 {
                return Err(Error::invalid(format!("training {what} up to {hi} mm is too large (at most 20)")));
            }
        }
        for (what, share) in [
            ("pattern_share", self.pattern_share),
            ("textured_slab_share", self.textured_slab_share),
            ("wall_share", self.wall_share),
            ("print_share", self.print_share),
            ("wall_backing_share", self.wall_backing_share),
            ("image_share", self.image_share),
            ("rotated_share", self.rotated_share),
            ("saturated_share", self.saturated_share),
        ] {
            if !(0.0..=1.0).contains(&share) {
                return Err(Error::invalid(format!("training {what} must lie in [0, 1], got {share}")));
            }
        }
        let kinds = self.pattern_share + self.textured_slab_share + self.wall_share + self.print_share;
        if kinds > 1.0 {
            return Err(Error::invalid(format!(
                "training pattern_share + textured_slab_share + wall_share + print_share is {kinds}: at most 1 \
                 (shells take the rest)"
            )));
        }
        if self.max_voxels == 0 {
            return Err(Error::invalid("training max_voxels must be at least 1"));
        }
        Ok(())
    }
}

/// A form in its own frame, coordinates (z, y, x) in mm about its centre; local axis 0 is the
/// axis of a cylinder or torus and the thin axis of a slab or wall.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "form", rename_all = "lowercase")]
pub enum Form {
    Sphere {
        diameter_mm: f64,
    },
    Box {
        sides_mm: [f64; 3],
    },
    Cylinder {
        diameter_mm: f64,
        height_mm: f64,
    },
    /// A thin box: sides_mm[0] is the thickness.
    Slab {
        sides_mm: [f64; 3],
    },
    /// Ring of centre-line radius `major_mm` and tube radius `minor_mm`.
    Torus {
        major_mm: f64,
        minor_mm: f64,
    },
    /// A wall `wall_mm` thick across local axis 0, on its low side, and behind it, touching, a
    /// backing block `backing_mm` thick (0: none, a free-standing wall), both of sides `sides_mm`
    /// along local axes 1 and 2: one box, `wall_mm + backing_mm` thick.
    Wall {
        wall_mm: f64,
        backing_mm: f64,
        sides_mm: [f64; 2],
    },
}

impl Form {
    pub fn name(&self) -> &'static str {
        match self {
            Form::Sphere { .. } => "sphere",
            Form::Box { .. } => "box",
            Form::Cylinder { .. } => "cylinder",
            Form::Slab { .. } => "slab",
            Form::Torus { .. } => "torus",
            Form::Wall { .. } => "wall",
        }
    }

    /// Exact signed distance in mm (negative inside) at local point `p`.
    pub fn sdf(&self, p: [f64; 3]) -> f64 {
        match *self {
            Form::Sphere { diameter_mm } => norm(p) - diameter_mm / 2.0,
            Form::Box { .. } | Form::Slab { .. } | Form::Wall { .. } => {
                let h = self.half_extent();
                let q: [f64; 3] = std::array::from_fn(|a| p[a].abs() - h[a]);
                norm(q.map(|c| c.max(0.0))) + q[0].max(q[1]).max(q[2]).min(0.0)
            }
            Form::Cylinder { diameter_mm, height_mm } => {
                let d = [(p[1] * p[1] + p[2] * p[2]).sqrt() - diameter_mm / 2.0, p[0].abs() - height_mm / 2.0];
                d[0].max(d[1]).min(0.0) + (d[0].max(0.0).powi(2) + d[1].max(0.0).powi(2)).sqrt()
            }
            Form::Torus { major_mm, minor_mm } => {
                let radial = (p[1] * p[1] + p[2] * p[2]).sqrt() - major_mm;
                (radial * radial + p[0] * p[0]).sqrt() - minor_mm
            }
        }
    }

    /// Half extents (z, y, x) of the local bounding box in mm.
    pub fn half_extent(&self) -> [f64; 3] {
        match *self {
            Form::Sphere { diameter_mm } => [diameter_mm / 2.0; 3],
            Form::Box { sides_mm } | Form::Slab { sides_mm } => sides_mm.map(|s| s / 2.0),
            Form::Cylinder { diameter_mm, height_mm } => [height_mm / 2.0, diameter_mm / 2.0, diameter_mm / 2.0],
            Form::Torus { major_mm, minor_mm } => [minor_mm, major_mm + minor_mm, major_mm + minor_mm],
            Form::Wall { wall_mm, backing_mm, sides_mm } => {
                [(wall_mm + backing_mm) / 2.0, sides_mm[0] / 2.0, sides_mm[1] / 2.0]
            }
        }
    }

    /// Largest distance from the surface to the inside's deepest point (inscribed radius), in mm.
    pub fn inner_radius(&self) -> f64 {
        let h = self.half_extent();
        match *self {
            Form::Torus { minor_mm, .. } => minor_mm,
            _ => h[0].min(h[1]).min(h[2]),
        }
    }
}

/// A full-depth pattern of the five materials in the plane across `axis`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pattern {
    /// "stripes", "checker" or "blobs".
    pub kind: String,
    /// The array axis (0 z, 1 y, 2 x) the pattern runs through unchanged.
    pub axis: usize,
    /// Stripe width range (stripes: each stripe's width is drawn in it), cell sides (checker) or
    /// mean blob spacing (blobs), along the two other axes in array order.
    pub cell_mm: [f64; 2],
    /// Stripes: along which of the two in-plane axes (0 or 1) the stripes follow one another.
    pub across: usize,
    /// The materials used (labels).
    pub palette: Vec<u8>,
    /// Seed of the per-stripe, per-cell or per-blob draws.
    pub seed: u64,
}

/// A textured slab's colour: its local low face (local axis 0) carries `design` through a top
/// layer `depth_mm` deep (at least the outermost voxel layer) over the `backing` material; no
/// backing when the design runs through the whole thickness.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Face {
    pub depth_mm: f64,
    pub backing: Option<u8>,
    pub design: Design,
}

/// A thin wall's colour ([`Form::Wall`]): `design` through the wall's whole thickness, and the
/// block behind it of the `backing` material (none for a free-standing wall).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Wall {
    pub backing: Option<u8>,
    pub design: Design,
}

/// A print's colour ([`Form::Slab`], axis-aligned, white): the coverage of `face` at its local
/// low face, changing linearly with depth into that of `deep` (none: `face`'s throughout) at
/// `depth_mm`, the bottom of the colour layer; halftoned, with white below.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Print {
    pub depth_mm: f64,
    pub face: Design,
    pub deep: Option<Design>,
}

/// How the volume is coloured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "colour", rename_all = "lowercase")]
pub enum Colour {
    /// White core, halftoned shell of `shell_mm` (signed distance above −shell_mm, and every voxel
    /// with a face on the air).
    Shell {
        shell_mm: f64,
        saturated: bool,
        texture: ShellTexture,
    },
    Pattern(Pattern),
    /// A textured slab ([`Form::Slab`], axis-aligned).
    Face(Face),
    /// A thin wall, with or without a backing block ([`Form::Wall`], axis-aligned).
    Wall(Wall),
    Print(Print),
}

impl Colour {
    /// A short name of the kind and its design, for logs and manifests: "shell", "shell:mosaic",
    /// "pattern:stripes", "face:edge", "wall:tint", …
    pub fn label(&self) -> String {
        match self {
            Colour::Shell { texture: ShellTexture::Smooth(_), .. } => "shell".to_string(),
            Colour::Shell { texture: ShellTexture::Image { image, .. }, .. } => format!("shell:{}", image.name()),
            Colour::Pattern(p) => format!("pattern:{}", p.kind),
            Colour::Face(f) => format!("face:{}", f.design.name()),
            Colour::Wall(w) => format!("wall:{}", w.design.name()),
            Colour::Print(Print { face, deep: None, .. }) => format!("print:{}", face.name()),
            Colour::Print(Print { face, deep: Some(deep), .. }) => format!("print:{}>{}", face.name(), deep.name()),
        }
    }
}

/// What a point of a design shows: a material as it is, or a CMYK coverage to halftone.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Ink {
    Material(u8),
    Coverage([f64; 4]),
}

/// A 2D design over a face, coordinates (u, v) in mm about the face's centre (the form's local
/// axes 1 and 2). Directions are unit vectors; the first of two inks lies on the low side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "design", rename_all = "lowercase")]
pub enum Design {
    /// A sharp edge: `inks[0]` where normal · (u, v) < offset_mm, `inks[1]` beyond.
    Edge {
        normal: [f64; 2],
        offset_mm: f64,
        inks: [Ink; 2],
    },
    /// Square cells of half the period along `direction` and across it, shifted by `offset_mm`.
    Checker {
        direction: [f64; 2],
        period_mm: f64,
        offset_mm: [f64; 2],
        inks: [Ink; 2],
    },
    /// Stripes across `direction`: `inks[0]` over the fraction `duty` of each period.
    Stripes {
        direction: [f64; 2],
        period_mm: f64,
        offset_mm: f64,
        duty: f64,
        inks: [Ink; 2],
    },
    /// Rectangles and discs over a background; later patches lie on top.
    Patches {
        background: Ink,
        patches: Vec<Patch>,
    },
    /// Coverage from `from` to `to`: linear across `length_mm` along `direction`, centred on
    /// `centre_mm`, or radial out to `length_mm` from it.
    Gradient {
        radial: bool,
        centre_mm: [f64; 2],
        direction: [f64; 2],
        length_mm: f64,
        from: [f64; 4],
        to: [f64; 4],
    },
    /// Text-like detail: rows of small glyphs made of strokes, and a few free strokes, in `ink`.
    Strokes {
        background: Ink,
        ink: Ink,
        strokes: Vec<Stroke>,
    },
    Image(Image),
    /// One coverage everywhere.
    Tint {
        coverage: [f64; 4],
    },
}

/// A rectangle of half sides `half_mm` (along `direction` and across it) or an ellipse of those
/// half axes (`disc`), centred on `centre_mm`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Patch {
    pub disc: bool,
    pub centre_mm: [f64; 2],
    pub half_mm: [f64; 2],
    pub direction: [f64; 2],
    pub ink: Ink,
}

/// A straight stroke with square ends: the rectangle `width_mm` wide around the segment, its ends
/// extended by half the width (a zero-length stroke is a square dot).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stroke {
    pub from_mm: [f64; 2],
    pub to_mm: [f64; 2],
    pub width_mm: f64,
}

/// A random colour image over the plane (u, v in mm), CMYK coverage in the simplex.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "image", rename_all = "lowercase")]
pub enum Image {
    /// Random tints in the Voronoi cells of a jittered grid of `cell_mm` over [−half_mm, half_mm]²
    /// (a fraction `saturated_share` of them saturated, some white), drawn from `seed`.
    Mosaic { cell_mm: f64, half_mm: f64, saturated_share: f64, seed: u64 },
    /// A base tint plus waves at several frequencies, clipped to the simplex.
    Waves { base: [f64; 4], waves: Vec<ImageWave> },
}

/// One component of [`Image::Waves`]: `amplitude` · (2 wave(frequency · direction · (u, v) +
/// phase) − 1) added to ink `ink`'s coverage, `wave` being the smooth periodic profile of
/// `generate`'s helpers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageWave {
    pub ink: usize,
    pub direction: [f64; 2],
    /// Cycles per mm.
    pub frequency: f64,
    pub phase: f64,
    pub amplitude: f64,
}

/// A shell's colour field over position (mm, array axes, about the form's centre).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "texture", rename_all = "lowercase")]
pub enum ShellTexture {
    Smooth(SmoothTexture),
    /// A colour image projected along `axis` (planar mapping): point p shows image(p · u, p · v),
    /// (u, v, axis) orthonormal.
    Image {
        axis: [f64; 3],
        u: [f64; 3],
        v: [f64; 3],
        image: Image,
    },
}

/// What was drawn for one training volume: enough to make it again, and to check it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Item {
    /// 0 unless earlier draws had a test volume's shape (or a single material) and were redrawn.
    pub attempt: u32,
    pub form: Form,
    /// Whether the form was rotated at random (else its axes are array axes, possibly reversed).
    pub rotated: bool,
    /// Maps local (z, y, x) to array (z, y, x): p_array = rotation · p_local.
    pub rotation: [[f64; 3]; 3],
    /// The form's centre, (z, y, x) mm from the array's lower corner (voxel i spans [i, i + 1)·voxel).
    pub centre_mm: [f64; 3],
    pub colour: Colour,
}

impl Item {
    /// The form's signed distance in mm at the centre of voxel (z, y, x).
    pub fn sdf_at_voxel(&self, at: [usize; 3]) -> f64 {
        self.form.sdf(self.local_at_voxel(at))
    }

    /// The centre of voxel (z, y, x) in the form's frame, mm.
    pub fn local_at_voxel(&self, at: [usize; 3]) -> [f64; 3] {
        let v = voxel_zyx();
        let p: [f64; 3] = std::array::from_fn(|a| (at[a] as f64 + 0.5) * v[a] - self.centre_mm[a]);
        to_local(&self.rotation, p)
    }
}

/// One generated training volume.
#[derive(Debug, Clone)]
pub struct TrainingVolume {
    /// Position in the set.
    pub index: u64,
    /// File stem, `train-<index>` with five digits.
    pub id: String,
    pub item: Item,
    pub volume: Volume,
}

impl TrainingVolume {
    /// The sidecar's `generator` field: the options, the index and what was drawn.
    pub fn generator_json(&self, options: &TrainingOptions) -> serde_json::Value {
        serde_json::json!({"name": "training", "options": options, "index": self.index, "item": self.item})
    }
}

/// The file stem of volume `index`.
pub fn id(index: u64) -> String {
    format!("train-{index:05}")
}

/// The array shapes (z, y, x) of the five test volumes, which no training volume has.
pub fn test_shapes() -> Vec<[usize; 3]> {
    Generator::all().iter().map(Generator::shape).collect()
}

/// Volume `index` of the set `options` describes.
pub fn build(options: &TrainingOptions, index: u64) -> Result<TrainingVolume> {
    build_avoiding(options, index, &test_shapes())
}

/// [`build`], redrawing any volume whose array shape is in `excluded`.
fn build_avoiding(options: &TrainingOptions, index: u64, excluded: &[[usize; 3]]) -> Result<TrainingVolume> {
    options.check()?;
    for attempt in 0..MAX_ATTEMPTS {
        let mut rng = Pcg32::keyed(options.seed, [STREAM, index, u64::from(attempt)]);
        let (item, volume, shown) = draw(options, &mut rng, attempt)?;
        // A draw that shows a single material teaches nothing of edges or mixtures: drawn again.
        if !excluded.contains(&volume.shape) && shown >= 2 {
            return Ok(TrainingVolume { index, id: id(index), item, volume });
        }
    }
    Err(Error::invalid(format!(
        "training volume {index}: {MAX_ATTEMPTS} draws all had the shape of a test volume or a single material; \
         widen size_mm"
    )))
}

fn voxel_zyx() -> [f64; 3] {
    let [vx, vy, vz] = PRINTER_VOXEL_MM_XYZ;
    [vz, vy, vx]
}

/// A drawn form, its placement and its colour, before voxelising.
struct Plan {
    form: Form,
    rotated: bool,
    rotation: [[f64; 3]; 3],
    colour: Colour,
}

/// Draws a volume of at most `max_voxels` voxels and voxelises it; also returns how many materials
/// it shows (on a textured slab's face: its outermost voxel layer).
fn draw(o: &TrainingOptions, rng: &mut Pcg32, attempt: u32) -> Result<(Item, Volume, usize)> {
    for _ in 0..MAX_SIZE_DRAWS {
        let plan = draw_plan(o, rng);
        if array_voxels_bound(o, &plan) <= o.max_voxels {
            return Ok(voxelise(o, plan, attempt));
        }
    }
    Err(Error::invalid(format!(
        "training: {MAX_SIZE_DRAWS} draws all exceeded max_voxels = {}; lower size_mm or raise max_voxels",
        o.max_voxels
    )))
}

/// At least the voxels of the array [`voxelise`] makes of `plan`.
fn array_voxels_bound(o: &TrainingOptions, plan: &Plan) -> usize {
    let v = voxel_zyx();
    let e = bounding_half_extent(&plan.rotation, plan.form.half_extent());
    (0..3).map(|a| (2.0 * e[a] / v[a]).ceil() as usize + 1 + 2 * o.border).product()
}

fn draw_plan(o: &TrainingOptions, rng: &mut Pcg32) -> Plan {
    let kind = rng.uniform();
    if kind < o.pattern_share {
        let form = Form::Box { sides_mm: [0; 3].map(|_| rng.range(o.size_mm[0], o.size_mm[1])) };
        let axis = (rng.next_u32() % 3) as usize;
        let pattern = draw_pattern(o, rng, axis, form.half_extent().map(|h| 2.0 * h));
        Plan { form, rotated: false, rotation: IDENTITY, colour: Colour::Pattern(pattern) }
    } else if kind < o.pattern_share + o.textured_slab_share {
        draw_textured_slab(o, rng)
    } else if kind < o.pattern_share + o.textured_slab_share + o.wall_share {
        draw_wall(o, rng)
    } else if kind < o.pattern_share + o.textured_slab_share + o.wall_share + o.print_share {
        draw_print(o, rng)
    } else {
        draw_shell(o, rng)
    }
}

fn draw_shell(o: &TrainingOptions, rng: &mut Pcg32) -> Plan {
    let size = |rng: &mut Pcg32| rng.range(o.size_mm[0], o.size_mm[1]);
    let form = match rng.next_u32() % 5 {
        0 => Form::Sphere { diameter_mm: size(rng) },
        1 => Form::Box { sides_mm: [0; 3].map(|_| size(rng)) },
        2 => Form::Cylinder { diameter_mm: size(rng), height_mm: size(rng) },
        3 => Form::Slab { sides_mm: [rng.range(o.thin_mm[0], o.thin_mm[1]), size(rng), size(rng)] },
        _ => {
            let outer = size(rng) / 2.0;
            let ratio = rng.range(0.2, 0.5);
            let minor = outer * ratio / (1.0 + ratio);
            Form::Torus { major_mm: outer - minor, minor_mm: minor }
        }
    };
    let rotated = rng.uniform() < o.rotated_share;
    let rotation = if rotated { random_rotation(rng) } else { axis_permutation((rng.next_u32() % 3) as usize) };
    let most = 0.4 * form.inner_radius();
    let shell_mm = rng.range(o.shell_mm[0], o.shell_mm[1]).min(most);
    let saturated = rng.uniform() < o.saturated_share;
    let e = bounding_half_extent(&rotation, form.half_extent());
    let texture = if rng.uniform() < o.image_share {
        draw_projected_image(o, rng, e, saturated)
    } else {
        ShellTexture::Smooth(SmoothTexture::new(rng, e, saturated))
    };
    Plan { form, rotated, rotation, colour: Colour::Shell { shell_mm, saturated, texture } }
}

/// An axis-aligned slab with a design on its local low face, which lies on either side of any
/// array axis.
fn draw_textured_slab(o: &TrainingOptions, rng: &mut Pcg32) -> Plan {
    let thickness = rng.range(o.slab_mm[0], o.slab_mm[1]);
    let sides_mm = [thickness, rng.range(o.size_mm[0], o.size_mm[1]), rng.range(o.size_mm[0], o.size_mm[1])];
    let axis = (rng.next_u32() % 3) as usize;
    let rotation = axis_permutation_reversed(axis, rng.uniform() < 0.5);
    let full = rng.uniform() < FULL_LAYER_SHARE;
    let depth_mm = if full {
        thickness
    } else {
        // Thin layers more often: they are where the backing shows through.
        let top = o.layer_mm[1].min(thickness);
        let low = o.layer_mm[0].min(top);
        let u = rng.uniform();
        low + (top - low) * u * u
    };
    let backing = (!full)
        .then(|| if rng.uniform() < WHITE_BACKING_SHARE { WHITE } else { PRINTING[(rng.next_u32() % 4) as usize] });
    let kind = pick(rng, &FACE_DESIGNS);
    let design = draw_design(o, rng, kind, [sides_mm[1] / 2.0, sides_mm[2] / 2.0], coarse_voxel_across(axis));
    Plan {
        form: Form::Slab { sides_mm },
        rotated: false,
        rotation,
        colour: Colour::Face(Face { depth_mm, backing, design }),
    }
}

/// A thin axis-aligned wall, on either side of a backing block or alone.
fn draw_wall(o: &TrainingOptions, rng: &mut Pcg32) -> Plan {
    let wall_mm = rng.range(o.wall_mm[0], o.wall_mm[1]);
    let backed = rng.uniform() < o.wall_backing_share;
    let backing_mm = if backed { rng.range(o.backing_mm[0], o.backing_mm[1]) } else { 0.0 };
    let sides_mm = [rng.range(o.size_mm[0], o.size_mm[1]), rng.range(o.size_mm[0], o.size_mm[1])];
    let axis = (rng.next_u32() % 3) as usize;
    let rotation = axis_permutation_reversed(axis, rng.uniform() < 0.5);
    // Black, white or a full ink, a third each.
    let backing = backed
        .then(|| [BLACK, BLACK, BLACK, WHITE, WHITE, WHITE, CYAN, MAGENTA, YELLOW][(rng.next_u32() % 9) as usize]);
    let kind = pick(rng, &WALL_DESIGNS);
    let design = draw_design(o, rng, kind, sides_mm.map(|s| s / 2.0), coarse_voxel_across(axis));
    Plan {
        form: Form::Wall { wall_mm, backing_mm, sides_mm },
        rotated: false,
        rotation,
        colour: Colour::Wall(Wall { backing, design }),
    }
}

/// A print's face: a white slab whose low face carries a colour layer, mostly across z.
fn draw_print(o: &TrainingOptions, rng: &mut Pcg32) -> Plan {
    let thickness = rng.range(o.print_thickness_mm[0], o.print_thickness_mm[1]);
    let sides_mm = [thickness, rng.range(o.print_mm[0], o.print_mm[1]), rng.range(o.print_mm[0], o.print_mm[1])];
    let axis = [0, 0, 1, 2][(rng.next_u32() % 4) as usize];
    let rotation = axis_permutation_reversed(axis, rng.uniform() < 0.5);
    let top = o.print_layer_mm[1].min(thickness);
    let low = o.print_layer_mm[0].min(top);
    let depth_mm = rng.range(low, top);
    let half = [sides_mm[1] / 2.0, sides_mm[2] / 2.0];
    let stroke_mm = coarse_voxel_across(axis);
    let kind = pick(rng, &PRINT_DESIGNS);
    let face = draw_design(o, rng, kind, half, stroke_mm);
    let deep = if rng.uniform() < PRINT_GRADED_SHARE {
        let kind = pick(rng, &PRINT_DESIGNS);
        Some(draw_design(o, rng, kind, half, stroke_mm))
    } else {
        None
    };
    Plan {
        form: Form::Slab { sides_mm },
        rotated: false,
        rotation,
        colour: Colour::Print(Print { depth_mm, face, deep }),
    }
}

/// The larger voxel side in the plane across array `axis`, mm: a stroke this wide covers a voxel
/// centre across it in every direction.
fn coarse_voxel_across(axis: usize) -> f64 {
    let v = voxel_zyx();
    in_plane(axis).map(|a| v[a]).into_iter().fold(0.0, f64::max)
}

/// One name of `table`, with the probabilities of its weights.
fn pick<'a>(rng: &mut Pcg32, table: &[(&'a str, f64)]) -> &'a str {
    let total: f64 = table.iter().map(|t| t.1).sum();
    let mut u = rng.uniform() * total;
    for &(name, weight) in table {
        if u < weight {
            return name;
        }
        u -= weight;
    }
    table[table.len() - 1].0
}

/// Local axis 0 onto array axis `a` and the others cyclically, then, if `reversed`, local axes 0
/// and 1 turned round (a half turn about local axis 2: still a proper rotation), so that a slab's
/// local low face lies on the high side of array axis `a`.
fn axis_permutation_reversed(a: usize, reversed: bool) -> [[f64; 3]; 3] {
    let mut r = axis_permutation(a);
    if reversed {
        for row in &mut r {
            row[0] = -row[0];
            row[1] = -row[1];
        }
    }
    r
}

/// A random CMYK coverage in the simplex: one main ink (strong when `saturated`, else light) and
/// some of a second.
fn random_tint(rng: &mut Pcg32, saturated: bool) -> [f64; 4] {
    let main = (rng.next_u32() % 4) as usize;
    let second = (main + 1 + (rng.next_u32() % 3) as usize) % 4;
    let mut c = [0.0; 4];
    c[main] = if saturated { rng.range(0.5, 1.0) } else { rng.range(0.05, 0.45) };
    c[second] = rng.range(0.0, 1.0 - c[main]) * if saturated { 1.0 } else { 0.4 };
    c
}

/// A material (`MATERIAL_INK_SHARE` of the time) or a tint to halftone.
fn random_ink(rng: &mut Pcg32, saturated: bool) -> Ink {
    if rng.uniform() < MATERIAL_INK_SHARE {
        Ink::Material(PRINTING[(rng.next_u32() % 5) as usize])
    } else {
        Ink::Coverage(random_tint(rng, saturated))
    }
}

/// A random ink other than `other`, so that both sides of an edge differ.
fn other_ink(rng: &mut Pcg32, saturated: bool, other: Ink) -> Ink {
    loop {
        let ink = random_ink(rng, saturated);
        if ink != other {
            return ink;
        }
    }
}

/// A spatial frequency in `range` (cycles/mm), spread evenly over its octaves: one of four bands
/// of equal ratio (two square roots), uniform inside it; no logarithm or exponential.
fn random_frequency(rng: &mut Pcg32, [lo, hi]: [f64; 2]) -> f64 {
    let ratio = (hi / lo).sqrt().sqrt();
    let mut f = lo;
    for _ in 0..rng.next_u32() % 4 {
        f *= ratio;
    }
    (f * rng.range(1.0, ratio)).min(hi)
}

/// A design named `kind` over a face of half sides `half` (mm); `stroke_mm` is the voxel side a
/// thin stroke must cover.
fn draw_design(o: &TrainingOptions, rng: &mut Pcg32, kind: &str, half: [f64; 2], stroke_mm: f64) -> Design {
    let saturated = rng.uniform() < 0.5;
    let reach = |n: [f64; 2]| n[0].abs() * half[0] + n[1].abs() * half[1];
    let shorter_side = 2.0 * half[0].min(half[1]);
    let inks = |rng: &mut Pcg32| {
        let first = random_ink(rng, saturated);
        [first, other_ink(rng, saturated, first)]
    };
    let point = |rng: &mut Pcg32| [rng.range(-half[0], half[0]), rng.range(-half[1], half[1])];
    match kind {
        "edge" => {
            let normal = unit2(rng);
            // Through the face's middle, so that both sides show.
            let offset_mm = rng.range(-0.6, 0.6) * reach(normal);
            Design::Edge { normal, offset_mm, inks: inks(rng) }
        }
        "checker" | "stripes" => {
            let direction = unit2(rng);
            let period_mm = rng.range(o.period_mm[0], o.period_mm[1]).min(shorter_side);
            let shift = |rng: &mut Pcg32| rng.range(0.0, period_mm);
            if kind == "checker" {
                Design::Checker { direction, period_mm, offset_mm: [shift(rng), shift(rng)], inks: inks(rng) }
            } else {
                let offset_mm = shift(rng);
                Design::Stripes { direction, period_mm, offset_mm, duty: rng.range(0.2, 0.8), inks: inks(rng) }
            }
        }
        "patches" => {
            let background = random_ink(rng, saturated);
            let count = 1 + rng.next_u32() % 10;
            let patches = (0..count)
                .map(|_| {
                    let disc = rng.uniform() < 0.4;
                    let a = rng.range(0.05, 1.0);
                    let half_mm = if disc { [a, a] } else { [a, rng.range(0.05, 1.0)] };
                    Patch {
                        disc,
                        centre_mm: point(rng),
                        half_mm,
                        direction: unit2(rng),
                        ink: other_ink(rng, saturated, background),
                    }
                })
                .collect();
            Design::Patches { background, patches }
        }
        "gradient" => {
            let radial = rng.uniform() < 0.4;
            let centre_mm = point(rng);
            let direction = unit2(rng);
            let length_mm = rng.range(0.3, 2.0 * half[0].max(half[1]));
            let from = if rng.uniform() < 0.3 { [0.0; 4] } else { random_tint(rng, saturated) };
            Design::Gradient { radial, centre_mm, direction, length_mm, from, to: random_tint(rng, saturated) }
        }
        "strokes" => draw_strokes(rng, half, stroke_mm, saturated),
        "image" => Design::Image(draw_image(o, rng, half[0].max(half[1]), saturated)),
        _ => Design::Tint { coverage: random_tint(rng, saturated) },
    }
}

/// Rows of glyphs (2–4 strokes between the nodes of a 3 × 4 grid, or a dot) along a random
/// direction, and a few free strokes, 1–3 `stroke_mm` wide.
fn draw_strokes(rng: &mut Pcg32, half: [f64; 2], stroke_mm: f64, saturated: bool) -> Design {
    let background = random_ink(rng, saturated);
    let ink = other_ink(rng, saturated, background);
    let width_mm = rng.range(1.0, 3.0) * stroke_mm;
    let height = width_mm * rng.range(4.0, 8.0);
    let glyph = 0.7 * height;
    let d = unit2(rng);
    let e = [-d[1], d[0]];
    let reach = |n: [f64; 2]| n[0].abs() * half[0] + n[1].abs() * half[1];
    let rows = ((2.0 * reach(e) / (1.5 * height)) as usize).clamp(1, 6);
    let line = 2.0 * reach(d) * rng.range(0.5, 1.0);
    let per_row = ((line / (1.3 * glyph)) as usize).clamp(1, 30);
    let at = |s: f64, t: f64| [s * d[0] + t * e[0], s * d[1] + t * e[1]];
    let mut strokes = Vec::new();
    for row in 0..rows {
        let t0 = (row as f64 - (rows - 1) as f64 / 2.0) * 1.5 * height - height / 2.0;
        for g in 0..per_row {
            // Some glyphs left out: the spaces between words.
            if rng.uniform() < 0.15 {
                continue;
            }
            let s0 = -line / 2.0 + g as f64 * 1.3 * glyph;
            let node = |rng: &mut Pcg32| {
                let (i, j) = (rng.next_u32() % 3, rng.next_u32() % 4);
                at(s0 + f64::from(i) * glyph / 2.0, t0 + f64::from(j) * height / 3.0)
            };
            for _ in 0..2 + rng.next_u32() % 3 {
                let from_mm = node(rng);
                let to_mm = if rng.uniform() < 0.1 { from_mm } else { node(rng) };
                strokes.push(Stroke { from_mm, to_mm, width_mm });
            }
        }
    }
    for _ in 0..rng.next_u32() % 5 {
        let from_mm = [rng.range(-half[0], half[0]), rng.range(-half[1], half[1])];
        let (dir, length) = (unit2(rng), rng.range(0.3, 2.0));
        let to_mm = [from_mm[0] + length * dir[0], from_mm[1] + length * dir[1]];
        strokes.push(Stroke { from_mm, to_mm, width_mm });
    }
    Design::Strokes { background, ink, strokes }
}

/// A random colour image over [−half_mm, half_mm]²: a mosaic or waves, half the time each.
fn draw_image(o: &TrainingOptions, rng: &mut Pcg32, half_mm: f64, saturated: bool) -> Image {
    if rng.uniform() < 0.5 {
        let cell_mm = (1.0 / random_frequency(rng, o.image_frequency)).min(half_mm);
        let saturated_share = if saturated { 0.6 } else { 0.1 };
        Image::Mosaic {
            cell_mm,
            half_mm,
            saturated_share,
            seed: u64::from(rng.next_u32()) << 32 | u64::from(rng.next_u32()),
        }
    } else {
        let base = [0; 4].map(|_| if saturated { rng.range(0.0, 0.35) } else { 0.1 * rng.uniform() * rng.uniform() });
        let count = 3 + rng.next_u32() % 6;
        let waves = (0..count)
            .map(|_| {
                let ink = (rng.next_u32() % 4) as usize;
                let strength = if saturated { rng.range(0.2, 0.7) } else { rng.range(0.03, 0.2) };
                ImageWave {
                    ink,
                    direction: unit2(rng),
                    frequency: random_frequency(rng, o.image_frequency),
                    phase: rng.uniform(),
                    // Black darkens most: half the amplitude.
                    amplitude: if ink == 3 { strength / 2.0 } else { strength },
                }
            })
            .collect();
        Image::Waves { base, waves }
    }
}

/// A shell texture: an image projected along a random axis onto a shell of array half extents `e`.
fn draw_projected_image(o: &TrainingOptions, rng: &mut Pcg32, e: [f64; 3], saturated: bool) -> ShellTexture {
    let axis = rng.unit_vector();
    // The array axis least along `axis`, made orthogonal to it, is the image's u direction.
    let least = (0..3).fold(0, |best, a| if axis[a].abs() < axis[best].abs() { a } else { best });
    let mut u = [0.0; 3];
    u[least] = 1.0;
    let along = dot(u, axis);
    let u = std::array::from_fn(|a| u[a] - along * axis[a]);
    let u = {
        let n = norm(u);
        u.map(|c| c / n)
    };
    let v = [axis[1] * u[2] - axis[2] * u[1], axis[2] * u[0] - axis[0] * u[2], axis[0] * u[1] - axis[1] * u[0]];
    // A point of the bounding box projects within its half diagonal of the centre.
    let image = draw_image(o, rng, norm(e), saturated);
    ShellTexture::Image { axis, u, v, image }
}

impl Ink {
    fn coverage(self) -> Option<[f64; 4]> {
        match self {
            Ink::Material(_) => None,
            Ink::Coverage(c) => Some(c),
        }
    }
}

impl Design {
    pub fn name(&self) -> &'static str {
        match self {
            Design::Edge { .. } => "edge",
            Design::Checker { .. } => "checker",
            Design::Stripes { .. } => "stripes",
            Design::Patches { .. } => "patches",
            Design::Gradient { .. } => "gradient",
            Design::Strokes { .. } => "strokes",
            Design::Image(image) => image.name(),
            Design::Tint { .. } => "tint",
        }
    }

    /// The design made ready for lookups: the ink at (u, v) mm.
    fn painter(&self) -> Box<dyn Fn([f64; 2]) -> Ink + '_> {
        match self {
            Design::Image(image) => {
                let image = image.painter();
                Box::new(move |uv| Ink::Coverage(image(uv)))
            }
            design => Box::new(move |uv| design.ink(uv)),
        }
    }

    /// The ink at (u, v) mm; an image rebuilds its mosaic on every call, so lookups go through
    /// [`Design::painter`].
    fn ink(&self, p: [f64; 2]) -> Ink {
        let dot2 = |a: [f64; 2], b: [f64; 2]| a[0] * b[0] + a[1] * b[1];
        let across = |d: [f64; 2], q: [f64; 2]| d[0] * q[1] - d[1] * q[0];
        match self {
            Design::Edge { normal, offset_mm, inks } => inks[usize::from(dot2(*normal, p) >= *offset_mm)],
            Design::Checker { direction, period_mm, offset_mm, inks } => {
                let cell = period_mm / 2.0;
                let a = ((dot2(*direction, p) + offset_mm[0]) / cell).floor() as i64;
                let b = ((across(*direction, p) + offset_mm[1]) / cell).floor() as i64;
                inks[(a + b).rem_euclid(2) as usize]
            }
            Design::Stripes { direction, period_mm, offset_mm, duty, inks } => {
                let s = (dot2(*direction, p) + offset_mm) / period_mm;
                inks[usize::from(s - s.floor() >= *duty)]
            }
            Design::Patches { background, patches } => {
                patches.iter().rev().find(|patch| patch.contains(p)).map_or(*background, |patch| patch.ink)
            }
            Design::Gradient { radial, centre_mm, direction, length_mm, from, to } => {
                let q = [p[0] - centre_mm[0], p[1] - centre_mm[1]];
                let t = if *radial { dot2(q, q).sqrt() / length_mm } else { 0.5 + dot2(q, *direction) / length_mm };
                let t = t.clamp(0.0, 1.0);
                Ink::Coverage(std::array::from_fn(|i| from[i] + (to[i] - from[i]) * t))
            }
            Design::Strokes { background, ink, strokes } => {
                if strokes.iter().any(|s| s.contains(p)) {
                    *ink
                } else {
                    *background
                }
            }
            Design::Image(image) => Ink::Coverage(image.painter()(p)),
            Design::Tint { coverage } => Ink::Coverage(*coverage),
        }
    }
}

impl Patch {
    fn contains(&self, p: [f64; 2]) -> bool {
        let q = [p[0] - self.centre_mm[0], p[1] - self.centre_mm[1]];
        let d = self.direction;
        let a = (d[0] * q[0] + d[1] * q[1]) / self.half_mm[0];
        let b = (d[0] * q[1] - d[1] * q[0]) / self.half_mm[1];
        if self.disc { a * a + b * b <= 1.0 } else { a.abs() <= 1.0 && b.abs() <= 1.0 }
    }
}

impl Stroke {
    fn contains(&self, p: [f64; 2]) -> bool {
        let dir = [self.to_mm[0] - self.from_mm[0], self.to_mm[1] - self.from_mm[1]];
        let length = (dir[0] * dir[0] + dir[1] * dir[1]).sqrt();
        let d = if length > 0.0 { dir.map(|c| c / length) } else { [1.0, 0.0] };
        let q = [p[0] - self.from_mm[0], p[1] - self.from_mm[1]];
        let (along, across) = (d[0] * q[0] + d[1] * q[1], d[0] * q[1] - d[1] * q[0]);
        let h = self.width_mm / 2.0;
        along >= -h && along <= length + h && across.abs() <= h
    }
}

impl Image {
    pub fn name(&self) -> &'static str {
        match self {
            Image::Mosaic { .. } => "mosaic",
            Image::Waves { .. } => "waves",
        }
    }

    /// The image made ready for lookups: the coverage at (u, v) mm.
    fn painter(&self) -> Box<dyn Fn([f64; 2]) -> [f64; 4] + '_> {
        match *self {
            Image::Mosaic { cell_mm, half_mm, saturated_share, seed } => {
                let mosaic = Mosaic::new(cell_mm, half_mm, saturated_share, seed);
                Box::new(move |uv| mosaic.coverage(uv))
            }
            Image::Waves { base, ref waves } => Box::new(move |uv| {
                let mut c = base;
                for w in waves {
                    let s = w.frequency * (w.direction[0] * uv[0] + w.direction[1] * uv[1]) + w.phase;
                    c[w.ink] += w.amplitude * (2.0 * wave(s) - 1.0);
                }
                to_simplex(c)
            }),
        }
    }
}

/// A mosaic's cells: one centre per cell of an n × n grid, jittered inside its cell, with its tint.
struct Mosaic {
    cell_mm: f64,
    half_mm: f64,
    n: usize,
    cells: Vec<([f64; 2], [f64; 4])>,
}

impl Mosaic {
    fn new(cell_mm: f64, half_mm: f64, saturated_share: f64, seed: u64) -> Self {
        let n = ((2.0 * half_mm / cell_mm).ceil() as usize).max(1);
        let mut rng = Pcg32::keyed(seed, [STREAM, 2, 0]);
        let cells = (0..n * n)
            .map(|k| {
                let corner = [(k / n) as f64, (k % n) as f64].map(|i| -half_mm + i * cell_mm);
                let centre = corner.map(|c| c + rng.uniform() * cell_mm);
                let tint = if rng.uniform() < 0.15 {
                    [0.0; 4]
                } else {
                    let saturated = rng.uniform() < saturated_share;
                    random_tint(&mut rng, saturated)
                };
                (centre, tint)
            })
            .collect();
        Mosaic { cell_mm, half_mm, n, cells }
    }

    /// The tint of the nearest centre: with one centre per grid cell, it lies within two cells of
    /// the point's (any farther one is more than 2 cells away, the own cell's within √2).
    fn coverage(&self, uv: [f64; 2]) -> [f64; 4] {
        let last = self.n - 1;
        let cell = |c: f64| (((c + self.half_mm) / self.cell_mm).floor().max(0.0) as usize).min(last);
        let [i0, j0] = uv.map(cell);
        let mut best = (f64::INFINITY, [0.0; 4]);
        for i in i0.saturating_sub(2)..=(i0 + 2).min(last) {
            for j in j0.saturating_sub(2)..=(j0 + 2).min(last) {
                let (centre, tint) = self.cells[i * self.n + j];
                let d = (centre[0] - uv[0]).powi(2) + (centre[1] - uv[1]).powi(2);
                if d < best.0 {
                    best = (d, tint);
                }
            }
        }
        best.1
    }
}

/// Coverage clipped to [0, 1] per ink and scaled into the simplex (sum ≤ 1).
fn to_simplex(c: [f64; 4]) -> [f64; 4] {
    let c = c.map(|v| v.clamp(0.0, 1.0));
    let sum: f64 = c.iter().sum();
    if sum > 1.0 { c.map(|v| v / sum) } else { c }
}

impl ShellTexture {
    /// The texture made ready for lookups: the coverage at p (z, y, x) mm about the form's centre.
    fn painter(&self) -> Box<dyn Fn([f64; 3]) -> [f64; 4] + '_> {
        match self {
            ShellTexture::Smooth(texture) => Box::new(move |p| texture.coverage(p)),
            ShellTexture::Image { u, v, image, .. } => {
                let image = image.painter();
                let (u, v) = (*u, *v);
                Box::new(move |p| image([dot(p, u), dot(p, v)]))
            }
        }
    }
}

const IDENTITY: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// Local axis 0 onto array axis `a`, the others cyclically (a proper rotation).
fn axis_permutation(a: usize) -> [[f64; 3]; 3] {
    let mut r = [[0.0; 3]; 3];
    for local in 0..3 {
        r[(a + local) % 3][local] = 1.0;
    }
    r
}

/// A uniformly distributed rotation: a unit quaternion by rejection from the 4-cube.
fn random_rotation(rng: &mut Pcg32) -> [[f64; 3]; 3] {
    let q = loop {
        let q = [0; 4].map(|_| rng.range(-1.0, 1.0));
        let n2: f64 = q.iter().map(|c| c * c).sum();
        if n2 > 1e-4 && n2 <= 1.0 {
            break q.map(|c| c / n2.sqrt());
        }
    };
    let [w, x, y, z] = q;
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

fn to_local(r: &[[f64; 3]; 3], p: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|b| r[0][b] * p[0] + r[1][b] * p[1] + r[2][b] * p[2])
}

/// Half extents in array axes of a rotated local box of half extents `h`.
fn bounding_half_extent(r: &[[f64; 3]; 3], h: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|a| (0..3).map(|b| r[a][b].abs() * h[b]).sum())
}

/// Voxelises the form on a generous grid, crops it to its tight bounding box plus the air border,
/// and colours it; also returns how many materials it shows (a textured slab: on its face).
fn voxelise(o: &TrainingOptions, plan: Plan, attempt: u32) -> (Item, Volume, usize) {
    const CORE: u8 = 1;
    const SHELL: u8 = 2;
    let Plan { form, rotated, rotation, colour } = plan;
    let shell_mm = match colour {
        Colour::Shell { shell_mm, .. } => Some(shell_mm),
        _ => None,
    };
    let v = voxel_zyx();
    let e = bounding_half_extent(&rotation, form.half_extent());
    let loose: [usize; 3] = std::array::from_fn(|a| (2.0 * e[a] / v[a]).ceil() as usize + 2);
    let centre: [f64; 3] = std::array::from_fn(|a| loose[a] as f64 * v[a] / 2.0);
    let offsets: [Vec<f64>; 3] =
        std::array::from_fn(|a| (0..loose[a]).map(|i| (i as f64 + 0.5) * v[a] - centre[a]).collect());
    let [lz, ly, lx] = loose;
    let mut occupancy = vec![0u8; lz * ly * lx];
    let (mut lo, mut hi) = ([usize::MAX; 3], [0usize; 3]);
    for z in 0..lz {
        for y in 0..ly {
            for x in 0..lx {
                let d = form.sdf(to_local(&rotation, [offsets[0][z], offsets[1][y], offsets[2][x]]));
                if d <= 0.0 {
                    occupancy[(z * ly + y) * lx + x] = if shell_mm.is_some_and(|s| d > -s) { SHELL } else { CORE };
                    for (a, i) in [z, y, x].into_iter().enumerate() {
                        lo[a] = lo[a].min(i);
                        hi[a] = hi[a].max(i);
                    }
                }
            }
        }
    }
    assert!(lo[0] <= hi[0], "a form of at least the voxel size covers a voxel centre");
    // A voxel that shows (a face on the air) belongs to the shell even where it lies deeper than
    // `shell_mm` (a y voxel is 0.085 mm): the visible surface is always coloured.
    let steps = [ly * lx, lx, 1];
    if shell_mm.is_some() {
        for i in 0..occupancy.len() {
            if occupancy[i] == CORE {
                let at = [i / (ly * lx), i / lx % ly, i % lx];
                let open = (0..3).any(|a| {
                    at[a] == 0 || at[a] + 1 == loose[a] || occupancy[i - steps[a]] == 0 || occupancy[i + steps[a]] == 0
                });
                if open {
                    occupancy[i] = SHELL;
                }
            }
        }
    }
    let b = o.border;
    let shape: [usize; 3] = std::array::from_fn(|a| hi[a] - lo[a] + 1 + 2 * b);
    let centre_mm: [f64; 3] = std::array::from_fn(|a| centre[a] - (lo[a] as f64 - b as f64) * v[a]);
    let [nz, ny, nx] = shape;
    let mut labels = vec![AIR; nz * ny * nx];
    let mut shell = Vec::new();
    for z in 0..hi[0] - lo[0] + 1 {
        for y in 0..hi[1] - lo[1] + 1 {
            for x in 0..hi[2] - lo[2] + 1 {
                let occ = occupancy[((z + lo[0]) * ly + y + lo[1]) * lx + x + lo[2]];
                let i = ((z + b) * ny + y + b) * nx + x + b;
                if occ != 0 {
                    labels[i] = WHITE;
                }
                if occ == SHELL {
                    shell.push(i);
                }
            }
        }
    }
    drop(occupancy);
    let position = |[z, y, x]: [usize; 3]| {
        [
            (z as f64 + 0.5) * v[0] - centre_mm[0],
            (y as f64 + 0.5) * v[1] - centre_mm[1],
            (x as f64 + 0.5) * v[2] - centre_mm[2],
        ]
    };
    let unravel = |i: usize| [i / (ny * nx), i / nx % ny, i % nx];
    let face_materials = match &colour {
        Colour::Shell { texture, .. } => {
            let coverage = texture.painter();
            let groups = depth_layers(shape, &labels, &shell);
            error_diffuse(shape, &groups, |z, y, x| coverage(position([z, y, x])), &mut labels);
            None
        }
        Colour::Pattern(pattern) => {
            let h = form.half_extent();
            let plan = PatternPlan::new(pattern, [0, 1, 2].map(|a| 2.0 * h[a]));
            for (i, label) in labels.iter_mut().enumerate() {
                if *label != AIR {
                    let p = position(unravel(i));
                    *label = plan.label(std::array::from_fn(|a| p[a] + h[a]));
                }
            }
            None
        }
        Colour::Face(face) => {
            let layer =
                Layer { rotation: &rotation, thickness_mm: 2.0 * form.half_extent()[0], depth_mm: face.depth_mm };
            Some(paint_layer(shape, &mut labels, &layer, face.backing, &face.design, &position))
        }
        Colour::Print(print) => {
            let layer =
                Layer { rotation: &rotation, thickness_mm: 2.0 * form.half_extent()[0], depth_mm: print.depth_mm };
            Some(paint_print(shape, &mut labels, &layer, print, &position))
        }
        Colour::Wall(wall) => {
            let Form::Wall { wall_mm, .. } = form else { unreachable!("walls are drawn with their form") };
            let layer = Layer { rotation: &rotation, thickness_mm: 2.0 * form.half_extent()[0], depth_mm: wall_mm };
            paint_layer(shape, &mut labels, &layer, wall.backing, &wall.design, &position);
            None
        }
    };
    let volume = Volume::new(shape, labels, PRINTER_VOXEL_MM_XYZ);
    let shown = face_materials.unwrap_or_else(|| volume.labels_present().iter().filter(|&&p| p).count() - 1);
    let item = Item { attempt, form, rotated, rotation, centre_mm, colour };
    (item, volume, shown)
}

/// The coloured layer of an axis-aligned slab or wall: `depth_mm` from its local low face across
/// local axis 0, in a form `thickness_mm` thick.
struct Layer<'a> {
    rotation: &'a [[f64; 3]; 3],
    thickness_mm: f64,
    depth_mm: f64,
}

impl Layer<'_> {
    /// The array axis along local axis 0.
    fn array_axis(&self) -> usize {
        (0..3).find(|&a| self.rotation[a][0] != 0.0).expect("slabs and walls are axis-aligned")
    }

    /// Depth in mm below the local low face of a point `p` (array axes, mm about the centre).
    fn depth(&self, p: [f64; 3]) -> f64 {
        to_local(self.rotation, p)[0] + self.thickness_mm / 2.0
    }

    /// Index of the column across the layer through voxel `at`, in an array of `shape`.
    fn column(&self, shape: [usize; 3], at: [usize; 3]) -> usize {
        let plane = in_plane(self.array_axis());
        at[plane[0]] * shape[plane[1]] + at[plane[1]]
    }

    /// `design`'s ink on every column across the layer (a design depends on the position in the
    /// plane only: one lookup per column), indexed by [`Layer::column`].
    fn column_inks(&self, shape: [usize; 3], design: &Design, position: &dyn Fn([usize; 3]) -> [f64; 3]) -> Vec<Ink> {
        let plane = in_plane(self.array_axis());
        let width = shape[plane[1]];
        let paint = design.painter();
        (0..shape[plane[0]] * width)
            .map(|c| {
                let mut at = [0; 3];
                at[plane[0]] = c / width;
                at[plane[1]] = c % width;
                let p = to_local(self.rotation, position(at));
                paint([p[1], p[2]])
            })
            .collect()
    }

    /// The number of materials on the outermost voxel layer of the face.
    fn materials_shown(&self, shape: [usize; 3], labels: &[u8], position: &dyn Fn([usize; 3]) -> [f64; 3]) -> usize {
        let [_, ny, nx] = shape;
        let outermost = voxel_zyx()[self.array_axis()];
        let mut shown = [false; 256];
        for (i, &label) in labels.iter().enumerate() {
            if label != AIR && self.depth(position([i / (ny * nx), i / nx % ny, i % nx])) < outermost {
                shown[label as usize] = true;
            }
        }
        shown.iter().filter(|&&s| s).count()
    }
}

/// Colours the solid voxels of an axis-aligned slab or wall: those of `layer` (and at least the
/// outermost voxel layer on its face) show `design`, materials as they are and coverage halftoned
/// depth layer by depth layer; the others are `backing` (none: the layer is the whole form).
/// Returns the number of materials on the outermost voxel layer of the face.
fn paint_layer(
    shape: [usize; 3],
    labels: &mut [u8],
    layer: &Layer,
    backing: Option<u8>,
    design: &Design,
    position: &dyn Fn([usize; 3]) -> [f64; 3],
) -> usize {
    let [_, ny, nx] = shape;
    let unravel = |i: usize| [i / (ny * nx), i / nx % ny, i % nx];
    let inks = layer.column_inks(shape, design, position);
    // A voxel centre lies less than one voxel below the face exactly in the outermost layer.
    let outermost = voxel_zyx()[layer.array_axis()];
    let deepest = layer.depth_mm.max(outermost);
    let mut halftoned = Vec::new();
    for (i, label) in labels.iter_mut().enumerate() {
        if *label == AIR {
            continue;
        }
        let at = unravel(i);
        match backing {
            Some(m) if layer.depth(position(at)) >= deepest => *label = m,
            _ => match inks[layer.column(shape, at)] {
                Ink::Material(m) => *label = m,
                Ink::Coverage(_) => halftoned.push(i),
            },
        }
    }
    let groups = depth_layers(shape, labels, &halftoned);
    let desired = |z, y, x| inks[layer.column(shape, [z, y, x])].coverage().expect("only coverage voxels are grouped");
    error_diffuse(shape, &groups, desired, labels);
    layer.materials_shown(shape, labels, position)
}

/// Colours a print's layer (`layer`, at least the outermost voxel layer): each voxel's coverage
/// goes linearly from the face design's to the deep design's over the layer's depth, halftoned
/// depth layer by depth layer; the voxels below stay white. Returns the number of materials on the
/// outermost voxel layer.
fn paint_print(
    shape: [usize; 3],
    labels: &mut [u8],
    layer: &Layer,
    print: &Print,
    position: &dyn Fn([usize; 3]) -> [f64; 3],
) -> usize {
    let [_, ny, nx] = shape;
    let unravel = |i: usize| [i / (ny * nx), i / nx % ny, i % nx];
    let coverage = |ink: Ink| match ink {
        Ink::Coverage(c) => c,
        Ink::Material(m) => coverage_of(m).expect("designs ink with printing materials"),
    };
    let columns = |design: &Design| -> Vec<[f64; 4]> {
        layer.column_inks(shape, design, position).into_iter().map(coverage).collect()
    };
    let face = columns(&print.face);
    let deep = print.deep.as_ref().map(columns);
    let deepest = layer.depth_mm.max(voxel_zyx()[layer.array_axis()]);
    let coloured: Vec<usize> =
        (0..labels.len()).filter(|&i| labels[i] != AIR && layer.depth(position(unravel(i))) < deepest).collect();
    let groups = depth_layers(shape, labels, &coloured);
    let desired = |z, y, x| {
        let c = layer.column(shape, [z, y, x]);
        match &deep {
            None => face[c],
            Some(deep) => {
                let s = (layer.depth(position([z, y, x])) / deepest).clamp(0.0, 1.0);
                std::array::from_fn(|k| (1.0 - s) * face[c][k] + s * deep[c][k])
            }
        }
    };
    error_diffuse(shape, &groups, desired, labels);
    layer.materials_shown(shape, labels, position)
}

/// A pattern across `axis` of a box of `sides_mm`; cells are at most half the box's sides, so that
/// each pattern shows at least two of them along each in-plane axis.
fn draw_pattern(o: &TrainingOptions, rng: &mut Pcg32, axis: usize, sides_mm: [f64; 3]) -> Pattern {
    let plane = in_plane(axis);
    let widest = sides_mm[plane[0]].min(sides_mm[plane[1]]) / 2.0;
    let cell = |rng: &mut Pcg32| rng.range(o.cell_mm[0], o.cell_mm[1]).min(widest);
    let kind = ["stripes", "checker", "blobs"][(rng.next_u32() % 3) as usize];
    // Two to five distinct materials, in random order.
    let mut palette = PRINTING.to_vec();
    for i in (1..palette.len()).rev() {
        palette.swap(i, (rng.next_u32() as usize) % (i + 1));
    }
    palette.truncate(2 + (rng.next_u32() % 4) as usize);
    let cell_mm = match kind {
        "stripes" => {
            let [a, b] = [cell(rng), cell(rng)];
            [a.min(b), a.max(b)]
        }
        _ => [cell(rng), cell(rng)],
    };
    Pattern {
        kind: kind.to_string(),
        axis,
        cell_mm,
        across: (rng.next_u32() % 2) as usize,
        palette,
        seed: u64::from(rng.next_u32()) << 32 | u64::from(rng.next_u32()),
    }
}

/// The two array axes across `axis`, in array order.
fn in_plane(axis: usize) -> [usize; 2] {
    match axis {
        0 => [1, 2],
        1 => [0, 2],
        _ => [0, 1],
    }
}

/// A pattern made ready for lookups over a box of `sides_mm` (z, y, x).
struct PatternPlan<'a> {
    pattern: &'a Pattern,
    /// The two in-plane axes, in array order.
    plane: [usize; 2],
    /// Stripes: upper edges (mm) and materials of the stripes in order.
    stripes: Vec<(f64, u8)>,
    /// Blobs: centres (u, v) in mm and materials.
    blobs: Vec<([f64; 2], u8)>,
}

impl<'a> PatternPlan<'a> {
    fn new(pattern: &'a Pattern, sides_mm: [f64; 3]) -> Self {
        let plane = in_plane(pattern.axis);
        let mut rng = Pcg32::keyed(pattern.seed, [STREAM, 1, 0]);
        let n = pattern.palette.len();
        let mut plan = PatternPlan { pattern, plane, stripes: Vec::new(), blobs: Vec::new() };
        match pattern.kind.as_str() {
            "stripes" => {
                let length = sides_mm[plane[pattern.across]];
                let (mut edge, mut last) = (0.0, usize::MAX);
                while edge < length {
                    edge += rng.range(pattern.cell_mm[0], pattern.cell_mm[1]);
                    // Never the same material twice in a row, so every stripe is visible.
                    let mut m = (rng.next_u32() as usize) % n;
                    if m == last {
                        m = (m + 1) % n;
                    }
                    plan.stripes.push((edge, pattern.palette[m]));
                    last = m;
                }
            }
            "blobs" => {
                let [su, sv] = [sides_mm[plane[0]], sides_mm[plane[1]]];
                let spacing = pattern.cell_mm[0] * pattern.cell_mm[1];
                let count = ((su * sv / spacing).ceil() as usize).clamp(2, 4000);
                plan.blobs = (0..count)
                    .map(|i| {
                        let m = if i < n { i } else { (rng.next_u32() as usize) % n };
                        ([rng.range(0.0, su), rng.range(0.0, sv)], pattern.palette[m])
                    })
                    .collect();
            }
            _ => {}
        }
        plan
    }

    /// The material at `p` (z, y, x) mm from the box's lower corner.
    fn label(&self, p: [f64; 3]) -> u8 {
        let uv = [p[self.plane[0]], p[self.plane[1]]];
        let pattern = self.pattern;
        match pattern.kind.as_str() {
            "stripes" => {
                let s = uv[pattern.across];
                self.stripes.iter().find(|(edge, _)| s < *edge).or(self.stripes.last()).map_or(WHITE, |e| e.1)
            }
            "blobs" => {
                let d2 = |c: &[f64; 2]| (c[0] - uv[0]).powi(2) + (c[1] - uv[1]).powi(2);
                let mut best = (f64::INFINITY, WHITE);
                for (c, m) in &self.blobs {
                    let d = d2(c);
                    if d < best.0 {
                        best = (d, *m);
                    }
                }
                best.1
            }
            _ => {
                let cell = [0, 1].map(|a| (uv[a] / pattern.cell_mm[a]).floor().max(0.0) as u64);
                let n = pattern.palette.len() as u64;
                if n == 2 {
                    pattern.palette[((cell[0] + cell[1]) % 2) as usize]
                } else {
                    let h = splitmix64(pattern.seed ^ splitmix64(cell[0] ^ splitmix64(cell[1])));
                    pattern.palette[(h % n) as usize]
                }
            }
        }
    }
}

/// A smooth random CMYK coverage field over position (mm, array axes, about the form's centre):
/// a light base tint, one low-frequency wave band per ink and a few spots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SmoothTexture {
    pub base: [f64; 4],
    pub bands: Vec<Band>,
    pub spots: Vec<Spot>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Band {
    pub ink: usize,
    pub axis: [f64; 3],
    /// Periods per mm along `axis`.
    pub frequency: f64,
    pub phase: f64,
    pub amplitude: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Spot {
    pub centre_mm: [f64; 3],
    pub radius_mm: f64,
    /// CMYK coverage at the centre.
    pub tint: [f64; 4],
}

impl SmoothTexture {
    /// A texture for a form of array half extents `e` (mm).
    fn new(rng: &mut Pcg32, e: [f64; 3], saturated: bool) -> Self {
        let base = [0; 4].map(|_| {
            let u = rng.uniform();
            0.06 * u * u
        });
        let bands = (0..4)
            .map(|ink| Band {
                ink,
                axis: rng.unit_vector(),
                frequency: rng.range(0.2, 1.0),
                phase: rng.uniform(),
                amplitude: rng.range(0.0, if ink == 3 { 0.05 } else { 0.12 }),
            })
            .collect();
        let count = 2 + (rng.next_u32() % 5) as usize;
        let largest = e[0].max(e[1]).max(e[2]);
        let spots = (0..count)
            .map(|i| {
                let centre_mm = e.map(|h| rng.range(-h, h));
                let radius_mm = rng.range(0.3, 1.5).min(0.6 * largest);
                let main = (rng.next_u32() % 4) as usize;
                let second = (main + 1 + (rng.next_u32() % 3) as usize) % 4;
                // Saturated volumes: one or two strong spots among light ones.
                let strong = saturated && (i == 0 || (i == 1 && rng.uniform() < 0.5));
                let mut tint = [0.0; 4];
                tint[main] = if strong { rng.range(0.6, 1.0) } else { rng.range(0.1, 0.4) };
                tint[second] += rng.range(0.0, if strong { 0.3 } else { 0.1 });
                Spot { centre_mm, radius_mm, tint }
            })
            .collect();
        SmoothTexture { base, bands, spots }
    }

    /// CMYK coverage at `p` (z, y, x) mm about the form's centre, inside the simplex (sum ≤ 1).
    pub fn coverage(&self, p: [f64; 3]) -> [f64; 4] {
        let mut c = self.base;
        for band in &self.bands {
            c[band.ink] += band.amplitude * wave(band.frequency * dot(band.axis, p) + band.phase);
        }
        for spot in &self.spots {
            let d: [f64; 3] = std::array::from_fn(|a| p[a] - spot.centre_mm[a]);
            let weight = smoothstep(1.0 - dot(d, d) / (spot.radius_mm * spot.radius_mm));
            for (c, tint) in c.iter_mut().zip(spot.tint) {
                *c += tint * weight;
            }
        }
        let sum: f64 = c.iter().sum();
        if sum > 1.0 { c.map(|v| v / sum) } else { c }
    }
}

fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signed_distances_are_exact_on_simple_points() {
        let b = Form::Box { sides_mm: [2.0, 4.0, 6.0] };
        assert!((b.sdf([0.0; 3]) + 1.0).abs() < 1e-12);
        assert!((b.sdf([2.0, 0.0, 0.0]) - 1.0).abs() < 1e-12);
        assert!((b.sdf([2.0, 3.0, 0.0]) - 2f64.sqrt()).abs() < 1e-12);
        let t = Form::Torus { major_mm: 2.0, minor_mm: 0.5 };
        assert!((t.sdf([0.0, 2.0, 0.0]) + 0.5).abs() < 1e-12);
        assert!((t.sdf([0.0; 3]) - 1.5).abs() < 1e-12);
        let c = Form::Cylinder { diameter_mm: 2.0, height_mm: 4.0 };
        assert!((c.sdf([0.0, 0.0, 0.5]) + 0.5).abs() < 1e-12);
        assert!((c.sdf([3.0, 0.0, 0.0]) - 1.0).abs() < 1e-12);
        // A wall and its backing make one box, wall + backing thick.
        let w = Form::Wall { wall_mm: 0.5, backing_mm: 1.5, sides_mm: [3.0, 4.0] };
        assert!((w.sdf([0.0; 3]) + 1.0).abs() < 1e-12);
        assert!((w.sdf([1.5, 0.0, 0.0]) - 0.5).abs() < 1e-12);
        assert!((w.sdf([0.0, 0.0, 2.5]) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn rotations_are_orthonormal() {
        let mut rng = Pcg32::new(3, 4);
        let turned = [axis_permutation_reversed(0, true), axis_permutation_reversed(2, true)];
        for r in [random_rotation(&mut rng), random_rotation(&mut rng), axis_permutation(1), axis_permutation(2)]
            .into_iter()
            .chain(turned)
        {
            for i in 0..3 {
                for j in 0..3 {
                    let d: f64 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
                    assert!((d - f64::from(i == j)).abs() < 1e-12);
                }
            }
            let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
                - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
                + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
            assert!((det - 1.0).abs() < 1e-12, "improper: {r:?}");
        }
    }

    #[test]
    fn bad_options_are_refused() {
        let bad = [
            TrainingOptions { size_mm: [3.0, 1.0], ..Default::default() },
            TrainingOptions { border: 0, ..Default::default() },
            TrainingOptions { pattern_share: 1.5, ..Default::default() },
            TrainingOptions { shell_mm: [0.0, 0.1], ..Default::default() },
            TrainingOptions { wall_mm: [2.0, 0.2], ..Default::default() },
            TrainingOptions { layer_mm: [-0.1, 1.0], ..Default::default() },
            TrainingOptions { image_frequency: [0.0, 5.0], ..Default::default() },
            TrainingOptions { image_share: -0.1, ..Default::default() },
            // The kinds' shares add up to more than 1.
            TrainingOptions { pattern_share: 0.5, textured_slab_share: 0.4, wall_share: 0.2, ..Default::default() },
            TrainingOptions { max_voxels: 0, ..Default::default() },
            TrainingOptions { print_share: 0.4, ..Default::default() },
            TrainingOptions { print_mm: [4.0, 25.0], ..Default::default() },
            TrainingOptions { print_layer_mm: [1.5, 0.1], ..Default::default() },
        ];
        for o in bad {
            assert!(build(&o, 0).is_err(), "{o:?}");
        }
        let o = TrainingOptions::default();
        let kinds = o.pattern_share + o.textured_slab_share + o.wall_share;
        assert!((kinds - 0.65).abs() < 1e-12, "shells should keep 35 %: {kinds}");
    }

    #[test]
    fn an_excluded_shape_is_redrawn() {
        let o = TrainingOptions::default();
        let first = build(&o, 4).unwrap();
        assert_eq!(first.item.attempt, 0);
        let again = build_avoiding(&o, 4, &[first.volume.shape]).unwrap();
        assert_eq!(again.item.attempt, 1);
        assert_ne!(again.volume.shape, first.volume.shape);
        // 1 mm cubes all have one shape: excluding it leaves nothing to draw, which is an error.
        let cube = TrainingOptions {
            size_mm: [1.0, 1.0],
            pattern_share: 1.0,
            textured_slab_share: 0.0,
            wall_share: 0.0,
            ..o.clone()
        };
        let shape = build(&cube, 0).unwrap().volume.shape;
        let err = build_avoiding(&cube, 0, &[shape]).unwrap_err();
        assert!(err.to_string().contains("test volume"), "{err}");
        // Textured slabs alone, then walls alone: an excluded shape is redrawn as well.
        for kind in [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]] {
            let o = TrainingOptions {
                pattern_share: kind[0],
                textured_slab_share: kind[1],
                wall_share: kind[2],
                ..o.clone()
            };
            let first = build(&o, 2).unwrap();
            let again = build_avoiding(&o, 2, &[first.volume.shape]).unwrap();
            assert!(again.item.attempt > first.item.attempt && again.volume.shape != first.volume.shape);
        }
    }

    #[test]
    fn all_forms_and_patterns_occur() {
        let o = TrainingOptions { size_mm: [1.0, 1.6], ..Default::default() };
        let items: Vec<Item> = (0..80).map(|i| build(&o, i).unwrap().item).collect();
        for name in ["sphere", "box", "cylinder", "slab", "torus"] {
            assert!(
                items.iter().any(|it| matches!(it.colour, Colour::Shell { .. }) && it.form.name() == name),
                "{name}"
            );
        }
        for kind in ["stripes", "checker", "blobs"] {
            assert!(items.iter().any(|it| matches!(&it.colour, Colour::Pattern(p) if p.kind == kind)), "{kind}");
        }
    }

    #[test]
    fn every_kind_occurs_with_about_its_share() {
        let o = TrainingOptions { size_mm: [1.0, 1.6], ..Default::default() };
        let items: Vec<Item> = (0..100).map(|i| build(&o, i).unwrap().item).collect();
        let count = |f: &dyn Fn(&Item) -> bool| items.iter().filter(|it| f(it)).count();
        let shells = count(&|it| matches!(it.colour, Colour::Shell { .. }));
        let faces = count(&|it| matches!(it.colour, Colour::Face(_)));
        let walls = count(&|it| matches!(it.colour, Colour::Wall(_)));
        let patterns = count(&|it| matches!(it.colour, Colour::Pattern(_)));
        // Within 12 of the expected count: 2.5 binomial standard deviations of 100 draws or more.
        for (what, n, share) in
            [("shells", shells, 35), ("faces", faces, 30), ("walls", walls, 15), ("patterns", patterns, 20)]
        {
            assert!(n.abs_diff(share) <= 12, "{n} {what} of 100, expected about {share}");
        }
        let image = |it: &Item| matches!(it.colour, Colour::Shell { texture: ShellTexture::Image { .. }, .. });
        let smooth = |it: &Item| matches!(it.colour, Colour::Shell { texture: ShellTexture::Smooth(_), .. });
        assert!(count(&image) >= 8 && count(&smooth) >= 8, "image {} smooth {}", count(&image), count(&smooth));
        for name in ["mosaic", "waves"] {
            let shell = |it: &Item| it.colour.label() == format!("shell:{name}");
            assert!(count(&shell) > 0, "no shell with a {name} image");
        }
        let backed = |it: &Item| matches!(&it.colour, Colour::Wall(w) if w.backing.is_some());
        let free = |it: &Item| matches!(&it.colour, Colour::Wall(w) if w.backing.is_none());
        assert!(count(&backed) > 0 && count(&free) > 0, "backed {} free {}", count(&backed), count(&free));
        let full = |it: &Item| matches!(&it.colour, Colour::Face(f) if f.backing.is_none());
        let layered = |it: &Item| matches!(&it.colour, Colour::Face(f) if f.backing.is_some());
        assert!(count(&full) > 0 && count(&layered) > 0, "full {} layered {}", count(&full), count(&layered));
        // The thin axis of slabs and walls takes all three array axes.
        for axis in 0..3 {
            let across =
                |it: &Item| matches!(it.colour, Colour::Face(_) | Colour::Wall(_)) && it.rotation[axis][0] != 0.0;
            assert!(count(&across) > 0, "no slab or wall across axis {axis}");
        }
    }

    #[test]
    fn every_face_design_occurs() {
        let o = TrainingOptions {
            size_mm: [1.0, 1.6],
            slab_mm: [0.3, 0.6],
            pattern_share: 0.0,
            textured_slab_share: 1.0,
            wall_share: 0.0,
            ..Default::default()
        };
        let labels: Vec<String> = (0..60).map(|i| build(&o, i).unwrap().item.colour.label()).collect();
        for name in ["edge", "checker", "stripes", "patches", "gradient", "strokes", "mosaic", "waves", "tint"] {
            assert!(labels.contains(&format!("face:{name}")), "no face:{name} in {labels:?}");
        }
    }

    #[test]
    fn designs_give_inks_in_the_simplex_and_show_both_sides() {
        let o = TrainingOptions::default();
        let mut rng = Pcg32::new(11, 12);
        for (kind, _) in FACE_DESIGNS {
            for _ in 0..20 {
                let design = draw_design(&o, &mut rng, kind, [1.5, 2.0], 0.085);
                let paint = design.painter();
                let mut seen = Vec::new();
                for i in 0..=30 {
                    for j in 0..=40 {
                        let ink = paint([-1.5 + 0.1 * f64::from(i), -2.0 + 0.1 * f64::from(j)]);
                        if let Ink::Coverage(c) = ink {
                            assert!(c.iter().all(|&v| (0.0..=1.0).contains(&v)), "{kind}: {c:?}");
                            assert!(c.iter().sum::<f64>() <= 1.0 + 1e-12, "{kind}: {c:?}");
                        }
                        if !seen.contains(&ink) {
                            seen.push(ink);
                        }
                    }
                }
                // Hard-edged designs show two inks or more on a 3 × 4 mm face.
                if ["edge", "checker", "stripes"].contains(&kind) {
                    assert!(seen.len() >= 2, "{kind}: one ink only in {design:?}");
                }
            }
        }
    }

    #[test]
    fn the_mosaic_finds_the_nearest_cell() {
        let mosaic = Mosaic::new(0.4, 2.0, 0.5, 9);
        let mut rng = Pcg32::new(5, 6);
        for _ in 0..500 {
            let uv = [rng.range(-2.0, 2.0), rng.range(-2.0, 2.0)];
            let d = |c: &[f64; 2]| (c[0] - uv[0]).powi(2) + (c[1] - uv[1]).powi(2);
            let nearest = mosaic.cells.iter().fold(&mosaic.cells[0], |b, c| if d(&c.0) < d(&b.0) { c } else { b });
            assert_eq!(mosaic.coverage(uv), nearest.1, "{uv:?}");
        }
    }

    #[test]
    fn frequencies_cover_their_range_by_octaves() {
        let mut rng = Pcg32::new(1, 2);
        let f: Vec<f64> = (0..4000).map(|_| random_frequency(&mut rng, [0.2, 5.0])).collect();
        assert!(f.iter().all(|&f| (0.2..=5.0).contains(&f)));
        // Log-uniform: each octave band of the range holds about a quarter.
        let q = (25f64).sqrt().sqrt();
        for band in 0..4 {
            let lo = 0.2 * q.powi(band);
            let share = f.iter().filter(|&&f| f >= lo && f < lo * q).count() as f64 / 4000.0;
            assert!((share - 0.25).abs() < 0.03, "band {band}: {share}");
        }
    }

    fn prints() -> TrainingOptions {
        TrainingOptions {
            print_mm: [1.2, 1.8],
            print_thickness_mm: [0.5, 0.8],
            print_layer_mm: [0.1, 0.4],
            pattern_share: 0.0,
            textured_slab_share: 0.0,
            wall_share: 0.0,
            print_share: 1.0,
            ..Default::default()
        }
    }

    #[test]
    fn prints_are_white_slabs_coloured_down_to_their_layer_depth() {
        let o = prints();
        let (mut graded, mut across_z) = (0, 0);
        for i in 0..16 {
            let tv = build(&o, i).unwrap();
            let Colour::Print(print) = &tv.item.colour else { panic!("{}: not a print", tv.id) };
            let Form::Slab { sides_mm } = tv.item.form else { panic!("{}: not a slab", tv.id) };
            assert!((o.print_thickness_mm[0]..=o.print_thickness_mm[1]).contains(&sides_mm[0]));
            assert!(sides_mm[1..].iter().all(|s| (o.print_mm[0]..=o.print_mm[1]).contains(s)));
            assert!((o.print_layer_mm[0]..=o.print_layer_mm[1]).contains(&print.depth_mm));
            assert!(tv.item.colour.label().starts_with("print:"));
            graded += usize::from(print.deep.is_some());
            across_z += usize::from(tv.item.rotation[0][0] != 0.0);
            let layer = Layer { rotation: &tv.item.rotation, thickness_mm: sides_mm[0], depth_mm: print.depth_mm };
            let deepest = print.depth_mm.max(voxel_zyx()[layer.array_axis()]);
            let (mut inked, mut below) = (0, 0);
            let [_, ny, nx] = tv.volume.shape;
            let v = voxel_zyx();
            for (i, &label) in tv.volume.labels.iter().enumerate() {
                let at = [i / (ny * nx), i / nx % ny, i % nx];
                if label == AIR {
                    continue;
                }
                let p: [f64; 3] = std::array::from_fn(|a| (at[a] as f64 + 0.5) * v[a] - tv.item.centre_mm[a]);
                if layer.depth(p) >= deepest {
                    below += 1;
                    assert_eq!(label, WHITE, "{}: a voxel below the colour layer is not white", tv.id);
                } else if label != WHITE {
                    inked += 1;
                }
            }
            assert!(inked > 0 && below > 0, "{}: inked {inked}, below {below}", tv.id);
        }
        assert!(graded > 0 && graded < 16, "{graded} of 16 prints graded");
        assert!(across_z >= 4, "{across_z} of 16 prints across z");
    }

    #[test]
    fn a_graded_print_keeps_each_depths_mean_coverage() {
        // Cyan at the face turning into magenta at the layer's bottom, 0.5 mm down.
        let (cyan, magenta) = ([1.0, 0.0, 0.0, 0.0], [0.0, 0.6, 0.0, 0.0]);
        let print = Print {
            depth_mm: 0.5,
            face: Design::Tint { coverage: cyan },
            deep: Some(Design::Tint { coverage: magenta }),
        };
        let plan = Plan {
            form: Form::Slab { sides_mm: [1.0, 3.0, 3.0] },
            rotated: false,
            rotation: axis_permutation_reversed(0, false),
            colour: Colour::Print(print),
        };
        let (item, volume, shown) = voxelise(&TrainingOptions::default(), plan, 0);
        assert_eq!(shown, 1, "the face is all cyan");
        let layer = Layer { rotation: &item.rotation, thickness_mm: 1.0, depth_mm: 0.5 };
        let [nz, ny, nx] = volume.shape;
        let v = voxel_zyx();
        let layers: Vec<(f64, Vec<u8>)> = (0..nz)
            .map(|z| {
                let p = [(z as f64 + 0.5) * v[0] - item.centre_mm[0], 0.0, 0.0];
                (layer.depth(p), (0..ny * nx).map(|c| volume.labels[z * ny * nx + c]).filter(|&l| l != AIR).collect())
            })
            .filter(|(_, cells): &(f64, Vec<u8>)| !cells.is_empty())
            .collect();
        let share = |cells: &[u8], m: u8| cells.iter().filter(|&&l| l == m).count() as f64 / cells.len() as f64;
        let coloured = layers.iter().filter(|(_, cells)| share(cells, WHITE) < 1.0).count();
        assert!((17..=20).contains(&coloured), "{coloured} coloured layers of 0.027 mm in a 0.5 mm layer");
        assert!(layers[coloured..].iter().all(|(_, cells)| share(cells, WHITE) == 1.0), "white below the layer");
        // Each layer passes half its error on to the next; under the deepest two the white takes
        // none, so theirs is dropped (as under every halftoned layer) and they are left out.
        for (depth, cells) in &layers[..coloured - 2] {
            let s = (depth / 0.5).clamp(0.0, 1.0);
            for (m, want) in [(CYAN, 1.0 - s), (MAGENTA, 0.6 * s)] {
                // The error diffusion keeps each depth's mean, but for what it carries between layers.
                let got = share(cells, m);
                assert!((got - want).abs() < 0.03, "{depth:.3} mm deep: material {m} {got} against {want}");
            }
        }
    }

    #[test]
    fn items_round_trip_through_json() {
        let o = TrainingOptions { size_mm: [1.0, 1.6], ..Default::default() };
        for i in 0..30 {
            let item = build(&o, i).unwrap().item;
            let json = serde_json::to_value(&item).unwrap();
            let back: Item = serde_json::from_value(json.clone()).unwrap();
            assert_eq!(back, item, "{json}");
        }
    }
}
