//! Figures made of surface views: the comparison of configs (each config's appearance, and its
//! CIEDE2000 map against the reference with a colour bar) and one volume seen from several sides.
//!
//! Both are drawn large enough to look at: a view is enlarged by an integer factor so that its
//! long side is at least `min_size` pixels, and labels use the 5 × 7 font at scale 2 or 3.

use super::colormap::{GREY, INK, PAPER, viridis};
use super::font::{GLYPH_HEIGHT, draw_text, text_width};
use super::plot::{format_number, nice_ticks};
use super::view::{Side, SurfaceVoxels, default_pixel_mm, srgb_of, to_square_pixels};
use crate::io::png::Rgb8;
use crate::metrics::color::delta_e2000_linear_rgb;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// The default long side of one view, in pixels.
pub const MIN_SIZE: usize = 400;
/// The default top of the ΔE2000 scale: larger differences are drawn in its colour.
pub const DE_MAX: f64 = 10.0;

/// Space around the figure, between columns, and between rows.
pub const MARGIN: usize = 20;
pub const COLUMN_GAP: usize = 24;
pub const ROW_GAP: usize = 20;
/// Font scales of the title and of captions and notes.
pub const TITLE_SCALE: usize = 3;
pub const CAPTION_SCALE: usize = 2;
/// Height of a title line and of a caption line above a view, gap included.
pub const TITLE_ROOM: usize = GLYPH_HEIGHT * TITLE_SCALE + 16;
pub const CAPTION_ROOM: usize = GLYPH_HEIGHT * CAPTION_SCALE + 10;
/// Height of one note line under the figure.
pub const NOTE_LINE: usize = GLYPH_HEIGHT * CAPTION_SCALE + 8;
/// The colour bar: its width and the room to the right of it for ticks and labels.
pub const BAR_WIDTH: usize = 32;
pub const BAR_LABEL_ROOM: usize = 70;

/// A label and the file it names, given on the command line as `LABEL=PATH`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Labelled {
    pub label: String,
    pub path: PathBuf,
}

impl Labelled {
    /// Parses `LABEL=PATH` (split at the first `=`); the label may not be empty.
    pub fn parse(spec: &str) -> Result<Labelled> {
        match spec.split_once('=') {
            Some((label, path)) if !label.trim().is_empty() && !path.is_empty() => {
                Ok(Labelled { label: label.trim().to_string(), path: PathBuf::from(path) })
            }
            _ => {
                Err(Error::invalid(format!("{spec:?}: give LABEL=PATH, e.g. \"A box=out/v/config-a/appearance.npy\"")))
            }
        }
    }
}

/// The integer factor that makes the long side of a `width` × `height` view at least `min_size`.
pub fn enlargement(width: usize, height: usize, min_size: usize) -> usize {
    let long = width.max(height).max(1);
    min_size.div_ceil(long).max(1)
}

/// `image` enlarged `factor` times, nearest neighbour (each pixel becomes factor × factor).
pub fn upscale(image: &Rgb8, factor: usize) -> Rgb8 {
    let factor = factor.max(1);
    let mut out = Rgb8::new(image.width * factor, image.height * factor, GREY);
    for y in 0..out.height {
        for x in 0..out.width {
            out.set(x, y, image.get(x / factor, y / factor));
        }
    }
    out
}

/// The colour of a ΔE2000 value on a scale from 0 to `max` (viridis; values above `max` take its
/// colour).
pub fn de_colour(de: f64, max: f64) -> [u8; 3] {
    viridis(de / max)
}

/// ΔE2000 of every voxel between `reference` and `prediction`, (N, 3) linear RGB each, through
/// the metrics' colour code (linear sRGB → CIELAB D65 → CIEDE2000).
pub fn delta_e_per_voxel(reference: &[f32], prediction: &[f32]) -> Vec<f64> {
    let rgb = |v: &[f32]| -> [f64; 3] { [v[0] as f64, v[1] as f64, v[2] as f64] };
    reference
        .chunks_exact(3)
        .zip(prediction.chunks_exact(3))
        .map(|(r, p)| delta_e2000_linear_rgb(rgb(r), rgb(p)))
        .collect()
}

/// A rectangle of a figure, in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    pub x: usize,
    pub y: usize,
    pub width: usize,
    pub height: usize,
}

/// Where everything of a comparison figure lies.
#[derive(Debug, Clone, PartialEq)]
pub struct CompareLayout {
    pub width: usize,
    pub height: usize,
    /// Enlargement of each view (pixels per square pixel of the appearance picture).
    pub factor: usize,
    /// Row 0: each config's appearance, the reference last. Row 1 (with a reference and at
    /// least one config): each config's ΔE2000 map against the reference.
    pub appearance: Vec<Rect>,
    pub delta_e: Vec<Rect>,
    /// The colour bar (under the reference, beside the last map), and the top of its scale.
    pub bar: Option<Rect>,
    pub de_max: f64,
}

impl CompareLayout {
    /// The pixel row of the colour bar at ΔE `de` (clamped to the scale).
    pub fn bar_row(&self, de: f64) -> Option<usize> {
        let bar = self.bar?;
        let t = (de / self.de_max).clamp(0.0, 1.0);
        Some(bar.y + ((1.0 - t) * (bar.height - 1) as f64).round() as usize)
    }
}

/// What the comparison figure shows.
#[derive(Debug, Clone)]
pub struct CompareOptions {
    pub side: Side,
    pub min_size: usize,
    pub de_max: f64,
    pub title: Option<String>,
}

impl Default for CompareOptions {
    fn default() -> Self {
        CompareOptions { side: "+z".parse().unwrap(), min_size: MIN_SIZE, de_max: DE_MAX, title: None }
    }
}

/// A finished figure and its layout.
#[derive(Debug, Clone)]
pub struct Figure<L> {
    pub image: Rgb8,
    pub layout: L,
}

fn check_min_size(min_size: usize) -> Result<()> {
    if min_size == 0 || min_size > 8192 {
        return Err(Error::setting("minimum panel size", format!("must be 1 to 8192 pixels, got {min_size}")));
    }
    Ok(())
}

/// The comparison figure of `configs` against `reference` (if any): the top row shows each
/// config's appearance and the reference's, seen from `options.side` as `picture surface` draws
/// it (nearest surface voxel per pixel, square pixels of the finer in-plane voxel size) and
/// enlarged by an integer factor; the row below shows each config's ΔE2000 against the reference
/// per surface voxel in the same projection, with the colour bar under the reference.
pub fn compare(
    positions: &Path,
    volume: &Path,
    reference: Option<&Labelled>,
    configs: &[Labelled],
    options: &CompareOptions,
) -> Result<Figure<CompareLayout>> {
    if configs.is_empty() && reference.is_none() {
        return Err(Error::setting("configs", "nothing to draw: give at least one config (and the reference)"));
    }
    if !(options.de_max.is_finite() && options.de_max > 0.0) {
        return Err(Error::setting("ΔE2000 scale", format!("its top must be positive, got {}", options.de_max)));
    }
    check_min_size(options.min_size)?;
    let voxels = SurfaceVoxels::load(positions, volume)?;
    let mut shown: Vec<(&Labelled, Vec<f32>)> = Vec::new();
    for item in configs.iter().chain(reference) {
        shown.push((item, voxels.read_rgb(&item.path)?));
    }
    let view = voxels.seen_from(options.side);
    let pixel_mm = default_pixel_mm(view.voxel_mm);
    let square = |colour: &dyn Fn(usize) -> [u8; 3]| to_square_pixels(&view.paint(colour), view.voxel_mm, pixel_mm);
    let first = square(&|_| GREY);
    let factor = enlargement(first.width, first.height, options.min_size);
    let (pw, ph) = (first.width * factor, first.height * factor);

    let appearance: Vec<(String, Rgb8)> = shown
        .iter()
        .map(|(item, rgb)| (item.label.clone(), upscale(&square(&|row| srgb_of(rgb, row)), factor)))
        .collect();
    let maps: Vec<(String, Rgb8)> = match reference {
        Some(reference_item) => {
            let reference_rgb = &shown.last().expect("the reference is shown").1;
            shown[..configs.len()]
                .iter()
                .map(|(item, rgb)| {
                    let de = delta_e_per_voxel(reference_rgb, rgb);
                    let mean = de.iter().sum::<f64>() / de.len().max(1) as f64;
                    let picture = square(&|row| de_colour(de[row], options.de_max));
                    let caption =
                        format!("{}: ΔE2000 vs {}, mean {mean:.2}", short_label(item), short_label(reference_item));
                    (caption, upscale(&picture, factor))
                })
                .collect()
        }
        None => Vec::new(),
    };
    let with_bar = !maps.is_empty();

    let bar_caption = "ΔE2000 scale";
    let captions = appearance.iter().chain(&maps).map(|(c, _)| text_width(c, CAPTION_SCALE));
    let column =
        captions.chain([text_width(bar_caption, CAPTION_SCALE), BAR_WIDTH + BAR_LABEL_ROOM]).fold(pw, usize::max);
    let columns = appearance.len();
    let notes = compare_notes(options, factor, with_bar);
    let grid_width = 2 * MARGIN + columns * column + (columns - 1) * COLUMN_GAP;
    let widest_text = notes
        .iter()
        .map(|n| text_width(n, CAPTION_SCALE))
        .chain(options.title.iter().map(|t| text_width(t, TITLE_SCALE)))
        .max()
        .unwrap_or(0);
    let width = grid_width.max(2 * MARGIN + widest_text);
    let top = MARGIN + options.title.as_ref().map_or(0, |_| TITLE_ROOM);
    let row_height = CAPTION_ROOM + ph;
    let rows = if with_bar { 2 } else { 1 };
    let height = top + rows * row_height + (rows - 1) * ROW_GAP + ROW_GAP + notes.len() * NOTE_LINE + MARGIN;
    let cell = |row: usize, col: usize| Rect {
        x: MARGIN + col * (column + COLUMN_GAP) + (column - pw) / 2,
        y: top + row * (row_height + ROW_GAP) + CAPTION_ROOM,
        width: pw,
        height: ph,
    };
    let layout = CompareLayout {
        width,
        height,
        factor,
        appearance: (0..columns).map(|c| cell(0, c)).collect(),
        delta_e: (0..maps.len()).map(|c| cell(1, c)).collect(),
        bar: with_bar.then(|| {
            let c = cell(1, columns - 1);
            Rect { x: MARGIN + (columns - 1) * (column + COLUMN_GAP), y: c.y, width: BAR_WIDTH, height: ph }
        }),
        de_max: options.de_max,
    };

    let mut canvas = Rgb8::new(width, height, PAPER);
    if let Some(title) = &options.title {
        draw_text(&mut canvas, MARGIN as i64, MARGIN as i64, title, TITLE_SCALE, INK);
    }
    for (items, rects) in [(&appearance, &layout.appearance), (&maps, &layout.delta_e)] {
        for ((caption, picture), rect) in items.iter().zip(rects) {
            caption_above(&mut canvas, rect, column, caption);
            canvas.blit(picture, rect.x as i64, rect.y as i64);
        }
    }
    if let Some(bar) = layout.bar {
        draw_text(&mut canvas, bar.x as i64, (bar.y - CAPTION_ROOM) as i64, bar_caption, CAPTION_SCALE, INK);
        draw_colour_bar(&mut canvas, &layout, bar);
    }
    let mut y = top + rows * row_height + (rows - 1) * ROW_GAP + ROW_GAP;
    for note in &notes {
        draw_text(&mut canvas, MARGIN as i64, y as i64, note, CAPTION_SCALE, INK);
        y += NOTE_LINE;
    }
    Ok(Figure { image: canvas, layout })
}

/// A label as the map captions name it: its first word ("D" of "D Monte Carlo").
fn short_label(item: &Labelled) -> &str {
    item.label.split_whitespace().next().unwrap_or(&item.label)
}

fn compare_notes(options: &CompareOptions, factor: usize, with_bar: bool) -> Vec<String> {
    let mut notes = vec![format!(
        "Seen from {}: the nearest surface voxel per pixel, enlarged {factor}× (nearest neighbour); grey: no voxel.",
        options.side
    )];
    if with_bar {
        notes.push(format!(
            "ΔE2000 (CIEDE2000, linear RGB → CIELAB D65) per surface voxel, scale 0 to {}, ≥{} drawn as {}.",
            format_number(options.de_max, 1.0),
            format_number(options.de_max, 1.0),
            format_number(options.de_max, 1.0)
        ));
    }
    notes
}

/// `caption` centred over `rect` within a column of `column` pixels.
fn caption_above(canvas: &mut Rgb8, rect: &Rect, column: usize, caption: &str) {
    let column_x = rect.x - (column - rect.width) / 2;
    let w = text_width(caption, CAPTION_SCALE);
    let x = column_x + column.saturating_sub(w) / 2;
    draw_text(canvas, x as i64, (rect.y - CAPTION_ROOM) as i64, caption, CAPTION_SCALE, INK);
}

/// The ΔE2000 colour bar: 0 at the bottom, `de_max` at the top (labelled "≥max"), a framed strip
/// with ticks at round values.
fn draw_colour_bar(canvas: &mut Rgb8, layout: &CompareLayout, bar: Rect) {
    let max = layout.de_max;
    for r in 0..bar.height {
        let t = 1.0 - r as f64 / (bar.height - 1).max(1) as f64;
        canvas.fill_rect(bar.x as i64, (bar.y + r) as i64, bar.width as i64, 1, de_colour(t * max, max));
    }
    let (x, y, w, h) = (bar.x as i64, bar.y as i64, bar.width as i64, bar.height as i64);
    canvas.fill_rect(x - 1, y - 1, w + 2, 1, INK);
    canvas.fill_rect(x - 1, y + h, w + 2, 1, INK);
    canvas.fill_rect(x - 1, y - 1, 1, h + 2, INK);
    canvas.fill_rect(x + w, y - 1, 1, h + 2, INK);
    let ticks = nice_ticks(0.0, max, 5);
    let step = if ticks.len() >= 2 { ticks[1] - ticks[0] } else { max };
    for v in ticks {
        let r = layout.bar_row(v).expect("a bar") as i64;
        canvas.fill_rect(x + w, r, 6, 1, INK);
        let label = if (v - max).abs() < 1e-9 * max {
            format!("≥{}", format_number(v, step))
        } else {
            format_number(v, step)
        };
        let text_y = (r - (GLYPH_HEIGHT * CAPTION_SCALE) as i64 / 2)
            .clamp(y - 2, y + h - (GLYPH_HEIGHT * CAPTION_SCALE) as i64 + 2);
        draw_text(canvas, x + w + 10, text_y, &label, CAPTION_SCALE, INK);
    }
}

/// Where the views of a sides figure lie: `panels[row][column]`, a row per config, a column per side.
#[derive(Debug, Clone, PartialEq)]
pub struct SidesLayout {
    pub width: usize,
    pub height: usize,
    /// Pixel size of the views in mm (the finest voxel size divided by the enlargement).
    pub pixel_mm: f64,
    pub factor: usize,
    pub panels: Vec<Vec<Rect>>,
}

/// One volume's surface seen from several `sides`, a row per config: every view at the same pixel
/// size (the finest voxel size divided by an integer factor that makes the longest view at least
/// `min_size` pixels), so the object has the same size in every view.
pub fn sides(
    positions: &Path,
    volume: &Path,
    configs: &[Labelled],
    sides: &[Side],
    min_size: usize,
    title: Option<&str>,
) -> Result<Figure<SidesLayout>> {
    if configs.is_empty() {
        return Err(Error::setting("configs", "nothing to draw: give at least one config"));
    }
    if sides.is_empty() {
        return Err(Error::setting("sides", "give at least one of +x, -x, +y, -y, +z"));
    }
    check_min_size(min_size)?;
    let voxels = SurfaceVoxels::load(positions, volume)?;
    let appearance = configs.iter().map(|c| voxels.read_rgb(&c.path)).collect::<Result<Vec<_>>>()?;
    let views: Vec<_> = sides.iter().map(|&s| voxels.seen_from(s)).collect();
    let finest = voxels.voxel_zyx.iter().copied().fold(f64::INFINITY, f64::min);
    let size_at = |pixel_mm: f64| -> Vec<(usize, usize)> {
        views
            .iter()
            .map(|v| {
                let w = ((v.width as f64 * v.voxel_mm.0 / pixel_mm).round() as usize).max(1);
                let h = ((v.height as f64 * v.voxel_mm.1 / pixel_mm).round() as usize).max(1);
                (w, h)
            })
            .collect()
    };
    let long = size_at(finest).iter().map(|&(w, h)| w.max(h)).max().unwrap_or(1);
    let factor = enlargement(long, long, min_size);
    let pixel_mm = finest / factor as f64;
    let sizes = size_at(pixel_mm);

    let headers: Vec<String> = sides.iter().map(|s| format!("from {s}")).collect();
    let label_width = configs.iter().map(|c| text_width(&c.label, CAPTION_SCALE)).max().unwrap_or(0) + COLUMN_GAP;
    let column_widths: Vec<usize> =
        sizes.iter().zip(&headers).map(|(&(w, _), h)| w.max(text_width(h, CAPTION_SCALE))).collect();
    let row_height = sizes.iter().map(|&(_, h)| h).max().unwrap_or(1);
    let top = MARGIN + title.map_or(0, |_| TITLE_ROOM) + CAPTION_ROOM;
    let note = format!(
        "Nearest surface voxel per pixel, square pixels of {} mm (finest voxel / {factor}); grey: no voxel.",
        format_number(pixel_mm, pixel_mm / 100.0)
    );
    let grid_width = 2 * MARGIN + label_width + column_widths.iter().sum::<usize>() + (sides.len() - 1) * COLUMN_GAP;
    let width = grid_width
        .max(2 * MARGIN + text_width(&note, CAPTION_SCALE))
        .max(2 * MARGIN + title.map_or(0, |t| text_width(t, TITLE_SCALE)));
    let grid_height = configs.len() * row_height + (configs.len() - 1) * ROW_GAP;
    let height = top + grid_height + ROW_GAP + NOTE_LINE + MARGIN;
    let mut column_x = Vec::with_capacity(sides.len());
    let mut x = MARGIN + label_width;
    for &w in &column_widths {
        column_x.push(x);
        x += w + COLUMN_GAP;
    }
    let panels: Vec<Vec<Rect>> = (0..configs.len())
        .map(|r| {
            sizes
                .iter()
                .enumerate()
                .map(|(c, &(w, h))| Rect {
                    x: column_x[c] + (column_widths[c] - w) / 2,
                    y: top + r * (row_height + ROW_GAP) + (row_height - h) / 2,
                    width: w,
                    height: h,
                })
                .collect()
        })
        .collect();

    let mut canvas = Rgb8::new(width, height, PAPER);
    if let Some(t) = title {
        draw_text(&mut canvas, MARGIN as i64, MARGIN as i64, t, TITLE_SCALE, INK);
    }
    for (c, header) in headers.iter().enumerate() {
        let x = column_x[c] + (column_widths[c] - text_width(header, CAPTION_SCALE)) / 2;
        draw_text(&mut canvas, x as i64, (top - CAPTION_ROOM) as i64, header, CAPTION_SCALE, INK);
    }
    for (r, (config, rgb)) in configs.iter().zip(&appearance).enumerate() {
        let y = top + r * (row_height + ROW_GAP) + (row_height - GLYPH_HEIGHT * CAPTION_SCALE) / 2;
        draw_text(&mut canvas, MARGIN as i64, y as i64, &config.label, CAPTION_SCALE, INK);
        for (view, rect) in views.iter().zip(&panels[r]) {
            let picture = view.picture(Some(pixel_mm), |row| srgb_of(rgb, row))?;
            debug_assert_eq!((picture.width, picture.height), (rect.width, rect.height));
            canvas.blit(&picture, rect.x as i64, rect.y as i64);
        }
    }
    draw_text(&mut canvas, MARGIN as i64, (top + grid_height + ROW_GAP) as i64, &note, CAPTION_SCALE, INK);
    Ok(Figure { image: canvas, layout: SidesLayout { width, height, pixel_mm, factor, panels } })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labelled_inputs_split_at_the_first_equals_sign() {
        let l = Labelled::parse("A box=out/v=1/a.npy").unwrap();
        assert_eq!((l.label.as_str(), l.path.as_path()), ("A box", Path::new("out/v=1/a.npy")));
        assert!(Labelled::parse("a.npy").is_err());
        assert!(Labelled::parse("=a.npy").is_err());
        assert!(Labelled::parse("A=").is_err());
    }

    #[test]
    fn enlargement_reaches_the_minimum_with_an_integer_factor() {
        assert_eq!(enlargement(124, 124, 400), 4);
        assert_eq!(enlargement(136, 118, 400), 3);
        assert_eq!(enlargement(800, 10, 400), 1);
        assert_eq!(enlargement(0, 0, 400), 400);
        let mut img = Rgb8::new(2, 1, [0; 3]);
        img.set(1, 0, [9; 3]);
        let big = upscale(&img, 3);
        assert_eq!((big.width, big.height), (6, 3));
        assert_eq!((big.get(2, 2), big.get(3, 0), big.get(5, 2)), ([0; 3], [9; 3], [9; 3]));
    }

    #[test]
    fn delta_e_uses_the_metrics_colour_code() {
        let r = [0.2f32, 0.3, 0.4, 0.5, 0.5, 0.5];
        let p = [0.25f32, 0.3, 0.35, 0.5, 0.5, 0.5];
        let de = delta_e_per_voxel(&r, &p);
        assert_eq!(
            de[0],
            delta_e2000_linear_rgb(
                [0.2f32 as f64, 0.3f32 as f64, 0.4f32 as f64],
                [0.25f32 as f64, 0.3f32 as f64, 0.35f32 as f64]
            )
        );
        assert_eq!(de[1], 0.0);
        assert_eq!(de_colour(0.0, 10.0), viridis(0.0));
        assert_eq!(de_colour(25.0, 10.0), viridis(1.0));
    }
}
