//! The figures with axes or a scale: a coefficient field with a colour bar, (σs, σa) scatter
//! plots per level, training curves, and labelled panels side by side.

use super::colormap::{INK, LINE, PAPER, RED, viridis};
use super::font::{GLYPH_HEIGHT, LINE_HEIGHT, draw_text, text_width};
use super::plot::{Axes, draw_line, format_number, nice_ticks, padded_range};
use super::view::{Projection, check_index, check_pixel_mm, field_slice, to_square_pixels, voxel_size_along};
use crate::io::json::read_json;
use crate::io::png::Rgb8;
use crate::metrics::input::load_pair;
use crate::metrics::layout::{COEFFICIENT_NAMES, Kind, Layout};
use crate::{Error, Result};
use std::path::Path;

/// Size of one plot panel (scatter, curves), in pixels.
pub const PANEL_WIDTH: usize = 420;
pub const PANEL_HEIGHT: usize = 360;
/// Scatter plots put at most this many levels in a row.
pub const SCATTER_COLUMNS: usize = 3;

/// Layout of a field picture with its colour bar.
const PAD: usize = 10;
const TITLE_ROOM: usize = 24;
const BAR_GAP: usize = 16;
const BAR_WIDTH: usize = 18;
const BAR_LABEL_ROOM: usize = 70;
const MIN_BAR_HEIGHT: usize = 120;

/// Canvas size of a field picture of `width` × `height` pixels with its colour bar and `title`.
pub fn colour_bar_canvas(width: usize, height: usize, title: &str) -> (usize, usize) {
    let w = PAD + width + BAR_GAP + BAR_WIDTH + BAR_LABEL_ROOM;
    (w.max(2 * PAD + text_width(title, 1)), TITLE_ROOM + height.max(MIN_BAR_HEIGHT) + PAD)
}

/// What to cut out of a pyramid.
#[derive(Debug, Clone, Copy)]
pub struct FieldSelection {
    pub channel: usize,
    pub level: usize,
    /// 0 σs, 1 σa.
    pub coefficient: usize,
    pub axis: usize,
    pub index: usize,
    /// Top of the colour scale; default the field's maximum (over the whole volume, so that
    /// slices of one field share a scale).
    pub max: Option<f64>,
    pub pixel_mm: Option<f64>,
}

/// The voxel size (z, y, x) in mm for a pyramid: from `shape_like` (a volume), else from the
/// pyramid's sidecar (blur-pyramid's [`PyramidSidecar`](crate::filters::pyramid::PyramidSidecar)),
/// else cubic.
fn pyramid_voxel_size(pyramid: &Path, shape_like: Option<&Path>, shape: [usize; 3]) -> Result<[f64; 3]> {
    if let Some(path) = shape_like {
        let volume = super::view::load_volume(path)?;
        if volume.shape != shape {
            return Err(Error::format(
                path,
                format!("shape {:?} differs from the pyramid {}'s {shape:?}", volume.shape, pyramid.display()),
            ));
        }
        return Ok(volume.voxel_size_zyx());
    }
    let settings = pyramid.with_extension("json");
    if settings.exists() {
        let [x, y, z] = read_json::<crate::filters::pyramid::PyramidSidecar>(&settings)?.voxel_size_mm_xyz;
        return Ok([z, y, x]);
    }
    Ok([1.0; 3])
}

/// A cut through one (channel, level, coefficient) field of a pyramid, in the viridis map, with a
/// colour bar.
pub fn pyramid_slice(path: &Path, shape_like: Option<&Path>, sel: &FieldSelection) -> Result<Rgb8> {
    let array = crate::io::npy::read_array::<f32>(path)?;
    let layout = Layout::of_npy(&array.shape);
    if layout.kind != Kind::Pyramid {
        return Err(Error::format(
            path,
            format!("expected a pyramid (channels, levels, z, y, x, 2), found shape {:?}", array.shape),
        ));
    }
    let shape = [array.shape[2], array.shape[3], array.shape[4]];
    let bad = array.data.iter().filter(|v| !v.is_finite()).count();
    if let Some(first) = array.data.iter().position(|v| !v.is_finite()) {
        let mut rest = first;
        let mut index = [0usize; 6];
        for a in (0..6).rev() {
            index[a] = rest % array.shape[a];
            rest /= array.shape[a];
        }
        return Err(Error::format(
            path,
            format!(
                "{bad} non-finite values (NaN or infinite) in the pyramid; the first, {}, at element {first} \
                 = (channel, level, z, y, x, coefficient) {index:?}",
                array.data[first]
            ),
        ));
    }
    check_selection(path, &layout, sel.channel, Some(sel.level))?;
    check_index(path, shape, sel.axis, sel.index)?;
    let field: Vec<f32> = (0..layout.inner)
        .map(|v| array.data[layout.index(0, sel.channel, sel.level * layout.inner + v, sel.coefficient)])
        .collect();
    if let Some(i) = field.iter().position(|v| !v.is_finite()) {
        return Err(Error::format(path, format!("non-finite value in the selected field at voxel {i}")));
    }
    let lo = field.iter().fold(0.0f64, |m, &v| m.min(v as f64));
    let hi = sel.max.unwrap_or_else(|| field.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v as f64)));
    let hi = if hi > lo { hi } else { lo + 1.0 };

    let (values, w, h) = field_slice(&field, shape, sel.axis, sel.index);
    let mut native = Rgb8::new(w, h, PAPER);
    for (i, &v) in values.iter().enumerate() {
        native.set(i % w, i / w, viridis((v as f64 - lo) / (hi - lo)));
    }
    let projection = Projection::slice(sel.axis);
    let voxel_mm = voxel_size_along(&projection, pyramid_voxel_size(path, shape_like, shape)?);
    let picture = to_square_pixels(&native, voxel_mm, check_pixel_mm(sel.pixel_mm, voxel_mm, (w, h))?);

    let symbol = ["σs", "σa"][sel.coefficient];
    let title = format!(
        "{symbol} {}, level {}, {} = {}",
        layout.channel_name(sel.channel),
        sel.level,
        ["z", "y", "x"][sel.axis],
        sel.index
    );
    let (cw, ch) = colour_bar_canvas(picture.width, picture.height, &title);
    let mut canvas = Rgb8::new(cw, ch, PAPER);
    draw_text(&mut canvas, PAD as i64, 8, &title, 1, INK);
    canvas.blit(&picture, PAD as i64, TITLE_ROOM as i64);
    let bar_h = picture.height.max(MIN_BAR_HEIGHT);
    let bar_x = (PAD + picture.width + BAR_GAP) as i64;
    let top = TITLE_ROOM as i64;
    for r in 0..bar_h {
        let t = 1.0 - r as f64 / (bar_h - 1).max(1) as f64;
        canvas.fill_rect(bar_x, top + r as i64, BAR_WIDTH as i64, 1, viridis(t));
    }
    let ticks = nice_ticks(lo, hi, 4);
    let step = if ticks.len() >= 2 { ticks[1] - ticks[0] } else { hi - lo };
    for v in ticks {
        let r = top + ((1.0 - (v - lo) / (hi - lo)) * (bar_h - 1) as f64).round() as i64;
        canvas.fill_rect(bar_x + BAR_WIDTH as i64, r, 4, 1, INK);
        let label = format_number(v, step);
        draw_text(&mut canvas, bar_x + BAR_WIDTH as i64 + 7, r - GLYPH_HEIGHT as i64 / 2, &label, 1, INK);
    }
    draw_text(&mut canvas, bar_x, top + bar_h as i64 + 1, "1/mm", 1, INK);
    Ok(canvas)
}

fn check_selection(path: &Path, layout: &Layout, channel: usize, level: Option<usize>) -> Result<()> {
    if channel >= layout.channels {
        return Err(Error::format(
            path,
            format!("channel {channel} does not exist (the data has {})", layout.channels),
        ));
    }
    if let Some(l) = level
        && l >= layout.levels
    {
        return Err(Error::format(path, format!("level {l} does not exist (the data has {})", layout.levels)));
    }
    Ok(())
}

/// (σs, σa) of every voxel (or stencil cell) at the levels asked for, target in black over the
/// prediction in red (thesis Figs. 5.10, 5.12–5.16); one panel per level.
pub fn scatter(target: &Path, prediction: &Path, level: Option<usize>, channel: usize) -> Result<Rgb8> {
    let inputs = load_pair(target, prediction)?;
    let l = &inputs.layout;
    if !l.has_coefficients() {
        return Err(Error::format(
            target,
            format!(
                "expected a pyramid (channels, levels, z, y, x, 2) or stencils (N, channels, levels, 9, 3, 6, 2), found shape {:?}",
                l.shape
            ),
        ));
    }
    check_selection(target, l, channel, level)?;
    let levels: Vec<usize> = level.map_or_else(|| (0..l.levels).collect(), |x| vec![x]);
    let columns = levels.len().min(SCATTER_COLUMNS);
    let rows = levels.len().div_ceil(SCATTER_COLUMNS);
    let mut canvas = Rgb8::new(columns * PANEL_WIDTH, rows * PANEL_HEIGHT, PAPER);
    for (n, &lev) in levels.iter().enumerate() {
        let points = |data: &[f32]| -> Vec<(f64, f64)> {
            let mut out = Vec::with_capacity(l.outer * l.inner);
            for o in 0..l.outer {
                for i in 0..l.inner {
                    let m = lev * l.inner + i;
                    out.push((data[l.index(o, channel, m, 0)] as f64, data[l.index(o, channel, m, 1)] as f64));
                }
            }
            out
        };
        let (t, p) = (points(&inputs.reference), points(&inputs.prediction));
        let extent = |f: fn(&(f64, f64)) -> f64| {
            let (lo, hi) =
                t.iter().chain(&p).map(f).fold((0.0f64, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
            padded_range(lo, hi)
        };
        let x0 = ((n % SCATTER_COLUMNS) * PANEL_WIDTH) as i64;
        let y0 = ((n / SCATTER_COLUMNS) * PANEL_HEIGHT) as i64;
        let axes =
            Axes::in_panel(x0, y0, PANEL_WIDTH as i64, PANEL_HEIGHT as i64, extent(|q| q.0), extent(|q| q.1), false);
        let title = format!("level {lev}, channel {}", l.channel_name(channel));
        axes.draw(&mut canvas, &title, "σs [1/mm]", "σa [1/mm]");
        for (points, colour, size) in [(&p, RED, 2), (&t, INK, 3)] {
            for &(x, y) in points {
                let (c, r) = axes.px(x, y);
                canvas.fill_rect(c - size / 2, r - size / 2, size, size, colour);
            }
        }
        let legend_x = axes.left + axes.width - 84;
        canvas.fill_rect(legend_x - 4, axes.top + 2, 84, 26, PAPER);
        for (k, (name, colour)) in [("target", INK), ("prediction", RED)].into_iter().enumerate() {
            let y = axes.top + 6 + 11 * k as i64;
            canvas.fill_rect(legend_x, y + 1, 5, 5, colour);
            draw_text(&mut canvas, legend_x + 9, y, name, 1, INK);
        }
    }
    Ok(canvas)
}

/// A numeric field of a log line: `name` (a number, or an array of one number, as train-repnet
/// logs PSNR per level) or `name[i]` (element i of an array, e.g. `psnr[2]` for level 2).
fn field_value(line: &serde_json::Value, name: &str) -> Option<f64> {
    if let Some((base, index)) = name.strip_suffix(']').and_then(|n| n.split_once('[')) {
        return line.get(base)?.get(index.parse::<usize>().ok()?)?.as_f64();
    }
    match line.get(name)? {
        serde_json::Value::Array(items) if items.len() == 1 => items[0].as_f64(),
        v => v.as_f64(),
    }
}

/// Training curves from a JSON-lines log: one panel per `y` field against `x` (thesis Figs. 5.2,
/// 5.5). Lines without a numeric `x` and field are skipped; `log_y` fields use a log10 axis.
/// Fields may index arrays: `psnr[0]`.
pub fn curves(log: &Path, x: &str, ys: &[String], log_y: &[String]) -> Result<Rgb8> {
    if ys.is_empty() {
        return Err(Error::setting("plotted fields", "name at least one"));
    }
    if let Some(f) = log_y.iter().find(|f| !ys.contains(f)) {
        return Err(Error::setting("logarithmic fields", format!("{f} is not among the plotted fields {ys:?}")));
    }
    let text = std::fs::read_to_string(log).map_err(|e| Error::io(log, e))?;
    let mut series: Vec<Vec<(f64, f64)>> = vec![Vec::new(); ys.len()];
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let value: serde_json::Value =
            serde_json::from_str(line).map_err(|e| Error::format(log, format!("line {}: not JSON: {e}", n + 1)))?;
        let Some(xv) = field_value(&value, x) else {
            continue;
        };
        for (s, y) in series.iter_mut().zip(ys) {
            if let Some(yv) = field_value(&value, y) {
                s.push((xv, yv));
            }
        }
    }
    let mut canvas = Rgb8::new(ys.len() * PANEL_WIDTH, PANEL_HEIGHT, PAPER);
    for (k, (points, name)) in series.iter().zip(ys).enumerate() {
        if points.is_empty() {
            return Err(Error::format(log, format!("no line has numeric fields {x:?} and {name:?}")));
        }
        let log_scale = log_y.contains(name);
        if log_scale && points.iter().any(|p| p.1 <= 0.0) {
            return Err(Error::format(log, format!("{name} has values ≤ 0 and cannot be drawn on a log axis")));
        }
        let y_of = |v: f64| if log_scale { v.log10() } else { v };
        let (xl, xh) = points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.0), b.max(p.0)));
        let (yl, yh) =
            points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(y_of(p.1)), b.max(y_of(p.1))));
        let x_range = if xh > xl { (xl, xh) } else { padded_range(xl, xh) };
        let axes = Axes::in_panel(
            (k * PANEL_WIDTH) as i64,
            0,
            PANEL_WIDTH as i64,
            PANEL_HEIGHT as i64,
            x_range,
            padded_range(yl, yh),
            log_scale,
        );
        let y_label = if log_scale { format!("{name} (log scale)") } else { name.clone() };
        axes.draw(&mut canvas, name, x, &y_label);
        let pixels: Vec<(i64, i64)> = points.iter().map(|&(a, b)| axes.px(a, b)).collect();
        for pair in pixels.windows(2) {
            draw_line(&mut canvas, pair[0], pair[1], LINE);
        }
        if pixels.len() <= 60 {
            for &(c, r) in &pixels {
                canvas.fill_rect(c - 1, r - 1, 3, 3, LINE);
            }
        }
    }
    Ok(canvas)
}

/// Room above each panel image for its label, in pixels.
pub const PANEL_LABEL_ROOM: usize = 2 * LINE_HEIGHT + 8;
/// Space around and between panel images.
pub const PANEL_GAP: usize = 12;

/// Images side by side, each with its label centred above it, tops aligned.
pub fn panel(items: &[(String, Rgb8)]) -> Rgb8 {
    let column = |(label, img): &(String, Rgb8)| img.width.max(text_width(label, 2));
    let width = PANEL_GAP + items.iter().map(|it| column(it) + PANEL_GAP).sum::<usize>();
    let height = PANEL_GAP + PANEL_LABEL_ROOM + items.iter().map(|(_, i)| i.height).max().unwrap_or(0) + PANEL_GAP;
    let mut canvas = Rgb8::new(width, height, PAPER);
    let mut x = PANEL_GAP;
    for item in items {
        let (label, img) = item;
        let w = column(item);
        draw_text(&mut canvas, (x + (w - text_width(label, 2)) / 2) as i64, PANEL_GAP as i64, label, 2, INK);
        canvas.blit(img, (x + (w - img.width) / 2) as i64, (PANEL_GAP + PANEL_LABEL_ROOM) as i64);
        x += w + PANEL_GAP;
    }
    canvas
}

/// [`panel`] of PNG files, `labels[i]` over `images[i]`.
pub fn panel_of_files(labels: &[String], images: &[std::path::PathBuf]) -> Result<Rgb8> {
    if labels.len() != images.len() || images.is_empty() {
        return Err(Error::setting(
            "panel labels",
            format!("{} labels for {} images: give one label per image", labels.len(), images.len()),
        ));
    }
    let items = labels
        .iter()
        .zip(images)
        .map(|(l, p)| Ok((l.clone(), crate::io::png::read_png(p)?)))
        .collect::<Result<Vec<_>>>()?;
    Ok(panel(&items))
}

/// Parses `sigma_s` / `sigma_a` (also `s` / `a`).
pub fn coefficient_index(name: &str) -> std::result::Result<usize, String> {
    match name {
        "sigma_s" | "s" => Ok(0),
        "sigma_a" | "a" => Ok(1),
        _ => Err(format!("unknown coefficient {name:?}: use {} or {}", COEFFICIENT_NAMES[0], COEFFICIENT_NAMES[1])),
    }
}

#[cfg(test)]
mod field_tests {
    use super::field_value;
    use serde_json::json;

    #[test]
    fn fields_index_arrays() {
        let line = json!({"epoch": 3, "psnr": [30.5, 40.0], "loss": [0.25], "mape": 2.0});
        assert_eq!(field_value(&line, "epoch"), Some(3.0));
        assert_eq!(field_value(&line, "psnr[1]"), Some(40.0));
        assert_eq!(field_value(&line, "loss"), Some(0.25));
        assert_eq!(field_value(&line, "psnr"), None, "a many-element array needs an index");
        assert_eq!(field_value(&line, "psnr[2]"), None);
        assert_eq!(field_value(&line, "missing"), None);
    }
}
