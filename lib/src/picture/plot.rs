//! Plot axes: a frame with tick marks at round numbers, tick labels, axis labels and a title, and
//! the mapping from data to pixels; lines and dots.

use super::colormap::{GRID, INK};
use super::font::{GLYPH_HEIGHT, draw_text, text_width};
use crate::io::png::Rgb8;

/// Room around the plot area inside one panel, in pixels.
pub const MARGIN_LEFT: i64 = 64;
pub const MARGIN_RIGHT: i64 = 20;
pub const MARGIN_TOP: i64 = 44;
pub const MARGIN_BOTTOM: i64 = 48;

/// One panel's plot area and data ranges. With `log_y` the y range is in log10 units.
#[derive(Debug, Clone, Copy)]
pub struct Axes {
    pub left: i64,
    pub top: i64,
    pub width: i64,
    pub height: i64,
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub log_y: bool,
}

impl Axes {
    /// The plot area of a panel of `panel_width` × `panel_height` at (x0, y0).
    pub fn in_panel(
        x0: i64,
        y0: i64,
        panel_width: i64,
        panel_height: i64,
        x: (f64, f64),
        y: (f64, f64),
        log_y: bool,
    ) -> Axes {
        Axes {
            left: x0 + MARGIN_LEFT,
            top: y0 + MARGIN_TOP,
            width: panel_width - MARGIN_LEFT - MARGIN_RIGHT,
            height: panel_height - MARGIN_TOP - MARGIN_BOTTOM,
            x,
            y,
            log_y,
        }
    }

    /// Pixel of a data point (`y` in data units; its log is taken here when `log_y`).
    pub fn px(&self, x: f64, y: f64) -> (i64, i64) {
        let y = if self.log_y { y.log10() } else { y };
        let fx = (x - self.x.0) / (self.x.1 - self.x.0);
        let fy = (y - self.y.0) / (self.y.1 - self.y.0);
        let col = self.left as f64 + fx * (self.width - 1) as f64;
        let row = (self.top + self.height - 1) as f64 - fy * (self.height - 1) as f64;
        (col.round() as i64, row.round() as i64)
    }

    /// Frame, grid, ticks and labels. `y_label` is written above the y axis, horizontally.
    pub fn draw(&self, image: &mut Rgb8, title: &str, x_label: &str, y_label: &str) {
        let (l, t, w, h) = (self.left, self.top, self.width, self.height);
        let bottom = t + h - 1;
        let x_ticks = nice_ticks(self.x.0, self.x.1, 5);
        let y_ticks: Vec<(f64, String)> = if self.log_y {
            decade_ticks(self.y.0, self.y.1)
                .into_iter()
                .map(|e| (e, format_number(10f64.powf(e), 10f64.powf(e))))
                .collect()
        } else {
            let ticks = nice_ticks(self.y.0, self.y.1, 5);
            let step = tick_step(&ticks);
            ticks.into_iter().map(|v| (v, format_number(v, step))).collect()
        };
        let x_step = tick_step(&x_ticks);
        for &v in &x_ticks {
            let frac = (v - self.x.0) / (self.x.1 - self.x.0);
            let c = (l as f64 + frac * (w - 1) as f64).round() as i64;
            image.fill_rect(c, t, 1, h, GRID);
            image.fill_rect(c, bottom + 1, 1, 5, INK);
            let label = format_number(v, x_step);
            draw_text(image, c - text_width(&label, 1) as i64 / 2, bottom + 9, &label, 1, INK);
        }
        for (v, label) in &y_ticks {
            let frac = (v - self.y.0) / (self.y.1 - self.y.0);
            let r = (bottom as f64 - frac * (h - 1) as f64).round() as i64;
            image.fill_rect(l, r, w, 1, GRID);
            image.fill_rect(l - 5, r, 5, 1, INK);
            draw_text(image, l - 8 - text_width(label, 1) as i64, r - GLYPH_HEIGHT as i64 / 2, label, 1, INK);
        }
        // The frame last, over the grid.
        image.fill_rect(l - 1, t - 1, w + 2, 1, INK);
        image.fill_rect(l - 1, bottom + 1, w + 2, 1, INK);
        image.fill_rect(l - 1, t - 1, 1, h + 2, INK);
        image.fill_rect(l + w, t - 1, 1, h + 2, INK);
        draw_text(image, l + (w - text_width(x_label, 2) as i64) / 2, bottom + 24, x_label, 2, INK);
        draw_text(image, l - MARGIN_LEFT + 6, t - 16, y_label, 1, INK);
        draw_text(image, l + (w - text_width(title, 2) as i64) / 2, t - 38, title, 2, INK);
    }
}

/// Round-number ticks (1, 2 or 5 × 10^k apart) inside [lo, hi], about `target` of them.
pub fn nice_ticks(lo: f64, hi: f64, target: usize) -> Vec<f64> {
    if !lo.is_finite() || !hi.is_finite() || hi <= lo {
        return vec![lo];
    }
    let raw = (hi - lo) / target as f64;
    let power = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0].into_iter().map(|m| m * power).find(|&s| s >= raw).unwrap_or(10.0 * power);
    // A little slack so that an end which is a multiple of the step, up to rounding, gets its tick.
    let first = (lo / step - 1e-9).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

fn tick_step(ticks: &[f64]) -> f64 {
    if ticks.len() >= 2 { ticks[1] - ticks[0] } else { ticks.first().map_or(1.0, |v| v.abs().max(1e-300)) }
}

/// Ticks of a log axis, in log10 units inside [lo, hi]: the decades, and 2 and 5 times them
/// when the axis spans less than two decades; at least the two ends.
fn decade_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let multiples: &[f64] = if hi - lo < 2.0 { &[1.0, 2.0, 5.0] } else { &[1.0] };
    let ticks: Vec<f64> = ((lo.floor() as i64)..=(hi.ceil() as i64))
        .flat_map(|e| multiples.iter().map(move |m| (m * 10f64.powi(e as i32)).log10()))
        .filter(|&t| t >= lo - 1e-9 && t <= hi + 1e-9)
        .collect();
    if ticks.is_empty() { vec![lo, hi] } else { ticks }
}

/// A tick label with as many decimals as the step needs; exponent form for very large or small.
pub fn format_number(v: f64, step: f64) -> String {
    let v = if v.abs() < step.abs() * 1e-9 { 0.0 } else { v };
    let magnitude = v.abs().max(step.abs());
    if magnitude >= 1e5 || (magnitude < 1e-3 && magnitude > 0.0) {
        let s = format!("{v:.1e}");
        return s.replace(".0e", "e");
    }
    let decimals = (-step.abs().log10().floor()).max(0.0) as usize;
    format!("{v:.decimals$}")
}

/// Data range padded by 5 % on each side (a flat range gets ±0.5, or ±5 % of its value).
pub fn padded_range(lo: f64, hi: f64) -> (f64, f64) {
    if hi <= lo {
        let pad = if lo == 0.0 { 0.5 } else { lo.abs() * 0.05 };
        return (lo - pad, hi + pad);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// A straight line (Bresenham).
pub fn draw_line(image: &mut Rgb8, from: (i64, i64), to: (i64, i64), rgb: [u8; 3]) {
    let (mut x, mut y) = from;
    let (dx, dy) = ((to.0 - x).abs(), -(to.1 - y).abs());
    let (sx, sy) = (if x < to.0 { 1 } else { -1 }, if y < to.1 { 1 } else { -1 });
    let mut err = dx + dy;
    loop {
        image.put(x, y, rgb);
        if (x, y) == to {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round() {
        assert_eq!(nice_ticks(0.0, 10.0, 5), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        assert_eq!(nice_ticks(-0.03, 0.26, 5), vec![0.0, 0.1, 0.2]);
        assert_eq!(nice_ticks(0.0, 0.3, 5).len(), 4);
        assert_eq!(format_number(0.15000000000000002, 0.05), "0.15");
        assert_eq!(format_number(250000.0, 50000.0), "2.5e5");
        assert_eq!(format_number(3.0, 1.0), "3");
    }

    #[test]
    fn lines_reach_both_ends() {
        let mut img = Rgb8::new(10, 10, [255; 3]);
        draw_line(&mut img, (1, 8), (7, 2), [0; 3]);
        assert_eq!((img.get(1, 8), img.get(7, 2), img.get(4, 5)), ([0; 3], [0; 3], [0; 3]));
    }
}
