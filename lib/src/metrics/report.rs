//! The report of a comparison as JSON (keys: the metric names in lower case) and as a markdown
//! table. Metrics that do not apply are absent; an infinite PSNR (identical data) is JSON `null`.

use super::stats::GroupMetrics;
use super::{ColourDifference, RangeSource, Report};
use serde_json::{Map, Value, json};

/// JSON number, or `null` for a non-finite value (JSON has no infinity).
fn number(x: f64) -> Value {
    if x.is_finite() { json!(x) } else { Value::Null }
}

fn group_json(g: &GroupMetrics) -> Map<String, Value> {
    let mut m = Map::new();
    m.insert("elements".into(), json!(g.elements));
    m.insert("rmse".into(), number(g.rmse));
    let optional = [
        ("rmse_srgb", g.rmse_srgb),
        ("nrmse", g.nrmse),
        ("psnr", g.psnr),
        ("psnr_srgb", g.psnr_srgb),
        ("mape", g.mape),
    ];
    for (key, value) in optional {
        if let Some(v) = value {
            m.insert(key.into(), number(v));
        }
    }
    m.insert("mape_zero_reference".into(), json!(g.zero_reference));
    m
}

fn difference_json(d: &ColourDifference) -> Value {
    json!({"mean": d.mean, "max": d.max})
}

impl Report {
    pub fn range_description(&self) -> &'static str {
        match self.range_source {
            RangeSource::Given => "given",
            RangeSource::ColourData => "1 (colour data)",
            RangeSource::ReferenceMax => "the reference maximum",
            RangeSource::Undefined => "undefined (reference maximum ≤ 0; give a range)",
        }
    }

    pub fn to_json(&self) -> Value {
        let mut m = Map::new();
        m.insert("reference".into(), json!(self.reference));
        m.insert("prediction".into(), json!(self.prediction));
        m.insert("kind".into(), json!(self.kind.name()));
        m.insert("shape".into(), json!(self.shape));
        if !self.axes.is_empty() {
            m.insert("axes".into(), json!(self.axes));
        }
        if let Some((sites, elements)) = self.excluded {
            m.insert("excluded_empty".into(), json!({"sites": sites, "elements": elements}));
        }
        m.insert("reference_max".into(), number(self.scale.reference_max));
        if let Some(range) = self.scale.psnr_range {
            m.insert("psnr_range".into(), number(range));
        }
        m.insert("psnr_range_source".into(), json!(self.range_description()));
        m.extend(group_json(&self.overall));
        if let Some(d) = &self.de2000 {
            m.insert("de2000".into(), difference_json(d));
        }
        if let Some(f) = &self.flip {
            let mut v = difference_json(f);
            v["pixels_per_degree"] = json!(super::flip::PIXELS_PER_DEGREE);
            m.insert("flip".into(), v);
        }
        let breakdowns = [
            ("per_channel", &self.per_channel),
            ("per_level", &self.per_level),
            ("per_coefficient", &self.per_coefficient),
        ];
        for (key, groups) in breakdowns {
            if !groups.is_empty() {
                let inner: Map<String, Value> =
                    groups.iter().map(|(name, g)| (name.clone(), Value::Object(group_json(g)))).collect();
                m.insert(key.into(), Value::Object(inner));
            }
        }
        Value::Object(m)
    }

    pub fn to_markdown(&self) -> String {
        let mut out = format!("## `{}` against `{}`\n\n", self.prediction, self.reference);
        let shape: Vec<String> = self.shape.iter().map(|d| d.to_string()).collect();
        out +=
            &format!("{}, shape ({}); {} elements compared", self.kind.name(), shape.join(", "), self.overall.elements);
        if let Some((sites, elements)) = self.excluded {
            out += &format!("; {sites} empty sites ({elements} elements) excluded");
        }
        out +=
            &format!(".\nReference maximum {}; PSNR range {}", sig(self.scale.reference_max), self.range_description());
        if let Some(r) = self.scale.psnr_range {
            out += &format!(" = {}", sig(r));
        }
        out += ". MAPE in percent over non-zero reference elements.\n\n";

        let colour = self.kind.is_colour();
        let mut header = vec!["part", "elements", "RMSE"];
        if colour {
            header.push("RMSE sRGB");
        }
        header.extend(["nRMSE", "PSNR (dB)"]);
        if colour {
            header.push("PSNR sRGB (dB)");
        }
        header.extend(["MAPE (%)", "zero ref."]);
        out += &format!("| {} |\n|{}\n", header.join(" | "), "---|".repeat(header.len()));
        let mut rows = vec![("all".to_string(), &self.overall)];
        rows.extend(self.per_channel.iter().map(|(n, g)| (format!("channel {n}"), g)));
        rows.extend(self.per_level.iter().map(|(n, g)| (format!("level {n}"), g)));
        rows.extend(self.per_coefficient.iter().map(|(n, g)| (n.clone(), g)));
        for (name, g) in rows {
            let mut cells = vec![name, g.elements.to_string(), sig(g.rmse)];
            if colour {
                cells.push(opt(g.rmse_srgb));
            }
            cells.extend([opt(g.nrmse), opt(g.psnr)]);
            if colour {
                cells.push(opt(g.psnr_srgb));
            }
            cells.extend([opt(g.mape), g.zero_reference.to_string()]);
            out += &format!("| {} |\n", cells.join(" | "));
        }
        if self.de2000.is_some() || self.flip.is_some() {
            out += "\n| colour difference | mean | max |\n|---|---|---|\n";
            if let Some(d) = &self.de2000 {
                out += &format!("| ΔE2000 (linear RGB → XYZ D65 → CIELAB) | {} | {} |\n", sig(d.mean), sig(d.max));
            }
            if let Some(f) = &self.flip {
                out += &format!(
                    "| FLIP (LDR, {:.2} px/°) | {} | {} |\n",
                    super::flip::PIXELS_PER_DEGREE,
                    sig(f.mean),
                    sig(f.max)
                );
            }
        }
        out
    }
}

fn opt(x: Option<f64>) -> String {
    x.map_or("–".into(), sig)
}

/// Six significant digits, fixed-point where that stays short.
fn sig(x: f64) -> String {
    if x.is_infinite() {
        return if x > 0.0 { "∞".into() } else { "−∞".into() };
    }
    if x == 0.0 {
        return "0".into();
    }
    let magnitude = x.abs().log10().floor() as i32;
    if (-4..6).contains(&magnitude) { format!("{:.*}", (5 - magnitude).max(0) as usize, x) } else { format!("{x:.5e}") }
}

#[cfg(test)]
mod tests {
    #[test]
    fn significant_digits() {
        assert_eq!(super::sig(0.0123456789), "0.0123457");
        assert_eq!(super::sig(33.8), "33.8000");
        assert_eq!(super::sig(1.5e-7), "1.50000e-7");
        assert_eq!(super::sig(f64::INFINITY), "∞");
    }
}
