//! Random target images for print preparation (`make-targets`). The optimiser's own prints, made
//! for the appearance network's training (docs/optimize.md §8), need targets other than the test
//! image, so that no print the network learns from was aimed at the image it is judged on.
//!
//! Each image is drawn from (seed, index) in sRGB: a smooth colour field of a few waves, then, each
//! with its own chance, a mosaic of flat colour cells over part of the image, strokes (lines of a
//! random colour and width), a fine texture and a vignette. That gives what a photograph has, only
//! roughly: smooth regions, sharp edges, detail at many scales, light and dark, saturated and grey.
//! Only +, −, ×, ÷ and √ are used ([`super::wave`]), so every platform draws the same bytes.

use super::{smoothstep, unit2, wave};
use crate::io::png::Rgb8;
use crate::rng::Pcg32;

/// Key of the images' random streams.
const TARGET_STREAM: u64 = 0x5441_5247_4554;

/// The target image `index` of the series `seed`, `size` × `size` pixels.
pub fn target_image(seed: u64, index: u64, size: usize) -> Rgb8 {
    let mut rng = Pcg32::keyed(seed, [TARGET_STREAM, index, 0]);
    let layers = Layers::draw(&mut rng);
    let mut image = Rgb8::new(size, size, [0; 3]);
    let scale = 1.0 / size.max(1) as f64;
    for y in 0..size {
        for x in 0..size {
            // (u, v) in [0, 1)², the pixel's centre.
            let uv = [(x as f64 + 0.5) * scale, (y as f64 + 0.5) * scale];
            let rgb = layers.colour(uv);
            image.set(x, y, rgb.map(|c| (c.clamp(0.0, 1.0) * 255.0 + 0.5) as u8));
        }
    }
    image
}

/// One periodic component: `amplitude` · (2 wave(frequency · direction · uv + phase) − 1).
struct Wave {
    direction: [f64; 2],
    frequency: f64,
    phase: f64,
    amplitude: [f64; 3],
}

impl Wave {
    /// Mostly lightness (the same amplitude in R, G and B), some colour: photographs' channels
    /// vary together.
    fn draw(rng: &mut Pcg32, frequency: [f64; 2], lightness: f64, chroma: f64) -> Self {
        let l = lightness * rng.range(-1.0, 1.0);
        Wave {
            direction: unit2(rng),
            // u² puts more of them at the coarse end (no powf: it is the platform's libm).
            frequency: frequency[0] + (frequency[1] - frequency[0]) * rng.uniform() * rng.uniform(),
            phase: rng.uniform(),
            amplitude: [0; 3].map(|_| l + chroma * rng.range(-1.0, 1.0)),
        }
    }

    fn at(&self, uv: [f64; 2]) -> [f64; 3] {
        let s = self.frequency * (self.direction[0] * uv[0] + self.direction[1] * uv[1]) + self.phase;
        let w = 2.0 * wave(s) - 1.0;
        self.amplitude.map(|a| a * w)
    }
}

/// A line segment of the image, in image units.
struct Stroke {
    from: [f64; 2],
    to: [f64; 2],
    half_width: f64,
    colour: [f64; 3],
}

impl Stroke {
    /// Coverage at uv: 1 on the segment, falling to 0 over a thousandth of the image at its edge.
    fn cover(&self, uv: [f64; 2]) -> f64 {
        let d = [self.to[0] - self.from[0], self.to[1] - self.from[1]];
        let p = [uv[0] - self.from[0], uv[1] - self.from[1]];
        let len2 = (d[0] * d[0] + d[1] * d[1]).max(1e-12);
        let t = ((p[0] * d[0] + p[1] * d[1]) / len2).clamp(0.0, 1.0);
        let e = [p[0] - t * d[0], p[1] - t * d[1]];
        let distance = (e[0] * e[0] + e[1] * e[1]).sqrt();
        1.0 - smoothstep((distance - self.half_width) / 1e-3)
    }
}

/// The cells of a jittered grid over [0, 1)², each with a colour (Voronoi mosaic).
struct Mosaic {
    cells: usize,
    centres: Vec<[f64; 2]>,
    colours: Vec<[f64; 3]>,
    /// The mosaic shows where this wave is above 0.5: over part of the image only.
    mask: Wave,
}

impl Mosaic {
    fn colour(&self, uv: [f64; 2]) -> Option<[f64; 3]> {
        if 0.5 + self.mask.at(uv)[0] < 0.5 {
            return None;
        }
        let n = self.cells as i64;
        let cell = uv.map(|c| ((c * n as f64) as i64).clamp(0, n - 1));
        let mut best = (f64::INFINITY, 0);
        for dy in -1..=1 {
            for dx in -1..=1 {
                let (cy, cx) = (cell[1] + dy, cell[0] + dx);
                if cy < 0 || cx < 0 || cy >= n || cx >= n {
                    continue;
                }
                let i = (cy * n + cx) as usize;
                let c = self.centres[i];
                let d2 = (c[0] - uv[0]).powi(2) + (c[1] - uv[1]).powi(2);
                if d2 < best.0 {
                    best = (d2, i);
                }
            }
        }
        Some(self.colours[best.1])
    }
}

/// Everything drawn for one image.
struct Layers {
    base: [f64; 3],
    smooth: Vec<Wave>,
    mosaic: Option<Mosaic>,
    texture: Vec<Wave>,
    strokes: Vec<Stroke>,
    /// Darkening towards the corners, 0 for none.
    vignette: f64,
}

impl Layers {
    fn draw(rng: &mut Pcg32) -> Self {
        let base = random_colour(rng);
        let smooth = (0..3 + rng.next_u32() % 4).map(|_| Wave::draw(rng, [0.5, 3.0], 0.25, 0.1)).collect();
        let mosaic = (rng.uniform() < 0.5).then(|| {
            let cells = 2 + (rng.next_u32() % 9) as usize;
            let jitter = |rng: &mut Pcg32, i: usize| (i as f64 + rng.range(0.1, 0.9)) / cells as f64;
            let centres = (0..cells * cells).map(|i| [jitter(rng, i % cells), jitter(rng, i / cells)]).collect();
            let colours = (0..cells * cells).map(|_| random_colour(rng)).collect();
            let mut mask = Wave::draw(rng, [0.3, 1.5], 0.0, 0.0);
            mask.amplitude = [rng.range(0.4, 1.0); 3];
            Mosaic { cells, centres, colours, mask }
        });
        let texture_amplitude = if rng.uniform() < 0.5 { rng.range(0.02, 0.12) } else { 0.0 };
        let texture =
            (0..4).map(|_| Wave::draw(rng, [6.0, 40.0], texture_amplitude, texture_amplitude / 3.0)).collect();
        let strokes = (0..rng.next_u32() % 7)
            .map(|_| Stroke {
                from: [rng.uniform(), rng.uniform()],
                to: [rng.uniform(), rng.uniform()],
                half_width: 0.5 * rng.range(0.005, 0.05),
                colour: random_colour(rng),
            })
            .collect();
        let vignette = if rng.uniform() < 0.3 { rng.range(0.2, 0.6) } else { 0.0 };
        Layers { base, smooth, mosaic, texture, strokes, vignette }
    }

    fn colour(&self, uv: [f64; 2]) -> [f64; 3] {
        let mut c = self.base;
        for w in &self.smooth {
            add(&mut c, w.at(uv));
        }
        if let Some(m) = self.mosaic.as_ref().and_then(|m| m.colour(uv)) {
            c = m;
        }
        for w in &self.texture {
            add(&mut c, w.at(uv));
        }
        for s in &self.strokes {
            let a = s.cover(uv);
            c = std::array::from_fn(|i| c[i] * (1.0 - a) + s.colour[i] * a);
        }
        let r2 = (uv[0] - 0.5).powi(2) + (uv[1] - 0.5).powi(2);
        c.map(|v| v * (1.0 - self.vignette * 2.0 * r2))
    }
}

/// A random sRGB colour: a lightness (mostly light, as prints' images are) and a saturation.
fn random_colour(rng: &mut Pcg32) -> [f64; 3] {
    let lightness = 1.0 - rng.uniform() * rng.uniform();
    let saturation = rng.uniform() * rng.uniform();
    let hue = [0; 3].map(|_| rng.uniform());
    let mean = (hue[0] + hue[1] + hue[2]) / 3.0;
    hue.map(|h| lightness * (1.0 - saturation + saturation * (0.5 + h - mean)))
}

fn add(c: &mut [f64; 3], d: [f64; 3]) {
    for (c, d) in c.iter_mut().zip(d) {
        *c += d;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_seed_and_index_give_one_image_and_others_differ() {
        let a = target_image(5, 3, 48);
        assert_eq!(a, target_image(5, 3, 48));
        assert_eq!((a.width, a.height, a.data.len()), (48, 48, 48 * 48 * 3));
        assert_ne!(a, target_image(5, 4, 48));
        assert_ne!(a, target_image(6, 3, 48));
    }

    #[test]
    fn images_span_light_dark_and_detail() {
        // Over a series: mean pixel values from dark to light, and within images both flat areas
        // and edges (neighbouring pixels 64 levels apart or more).
        let means: Vec<f64> = (0..40)
            .map(|i| {
                let im = target_image(1, i, 48);
                im.data.iter().map(|&b| b as f64).sum::<f64>() / im.data.len() as f64
            })
            .collect();
        let (lo, hi) = means.iter().fold((f64::INFINITY, 0.0f64), |(l, h), &m| (l.min(m), h.max(m)));
        assert!(lo < 90.0 && hi > 170.0, "means from {lo} to {hi}");
        let edged = (0..40)
            .filter(|&i| {
                let im = target_image(1, i, 48);
                (1..48).any(|x| (0..48).any(|y| (im.get(x, y)[1] as i32 - im.get(x - 1, y)[1] as i32).abs() >= 64))
            })
            .count();
        assert!((10..40).contains(&edged), "{edged} of 40 images with sharp edges");
    }
}
