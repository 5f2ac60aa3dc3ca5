//! The report of a comparison as JSON ([`MetricsRecord`]; keys: the metric names in lower case) and
//! as a markdown table. Metrics that do not apply are absent; an infinite PSNR (identical data) is
//! JSON `null`.

use super::stats::GroupMetrics;
use super::{ColourDifference, RangeSource, Report};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A colour difference's mean and largest value over the compared pixels or voxels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DifferenceRecord {
    pub mean: f64,
    pub max: f64,
    /// FLIP only: the observer's pixels per degree.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pixels_per_degree: Option<f64>,
}

/// Sites and elements that `exclude_empty` dropped.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExcludedRecord {
    pub sites: u64,
    pub elements: u64,
}

/// The JSON of one comparison (`metrics --json`; Config C's `representation.json`): what was
/// compared, the overall metrics at the top level, and the breakdowns by channel, level and
/// coefficient. Metrics that do not apply are absent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricsRecord {
    pub reference: String,
    pub prediction: String,
    pub kind: String,
    pub shape: Vec<usize>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub axes: Vec<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub excluded_empty: Option<ExcludedRecord>,
    /// `null` where the reference holds no finite maximum.
    pub reference_max: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub psnr_range: Option<f64>,
    pub psnr_range_source: String,
    #[serde(flatten)]
    pub overall: GroupMetrics,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub de2000: Option<DifferenceRecord>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flip: Option<DifferenceRecord>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub per_channel: BTreeMap<String, GroupMetrics>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub per_level: BTreeMap<String, GroupMetrics>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub per_coefficient: BTreeMap<String, GroupMetrics>,
}

fn difference(d: &ColourDifference, pixels_per_degree: Option<f64>) -> DifferenceRecord {
    DifferenceRecord { mean: d.mean, max: d.max, pixels_per_degree }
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

    pub fn to_record(&self) -> MetricsRecord {
        let breakdown = |groups: &[(String, GroupMetrics)]| groups.iter().cloned().collect::<BTreeMap<_, _>>();
        MetricsRecord {
            reference: self.reference.clone(),
            prediction: self.prediction.clone(),
            kind: self.kind.name().to_string(),
            shape: self.shape.clone(),
            axes: self.axes.iter().map(|a| a.to_string()).collect(),
            excluded_empty: self.excluded.map(|(sites, elements)| ExcludedRecord { sites, elements }),
            reference_max: Some(self.scale.reference_max),
            psnr_range: self.scale.psnr_range,
            psnr_range_source: self.range_description().to_string(),
            overall: self.overall,
            de2000: self.de2000.as_ref().map(|d| difference(d, None)),
            flip: self.flip.as_ref().map(|f| difference(f, Some(super::flip::PIXELS_PER_DEGREE as f64))),
            per_channel: breakdown(&self.per_channel),
            per_level: breakdown(&self.per_level),
            per_coefficient: breakdown(&self.per_coefficient),
        }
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

#[cfg(test)]
mod record_tests {
    use super::*;

    #[test]
    fn the_record_reads_back_as_written_with_an_infinite_psnr_as_null() {
        let group = GroupMetrics {
            elements: 6,
            rmse: 0.0,
            rmse_srgb: Some(0.0),
            nrmse: Some(0.0),
            psnr: Some(f64::INFINITY),
            psnr_srgb: None,
            mape: None,
            zero_reference: 6,
            mean_error: Some(-0.5),
        };
        let record = MetricsRecord {
            reference: "a.npy".into(),
            prediction: "b.npy".into(),
            kind: "appearance".into(),
            shape: vec![2, 3],
            axes: vec![],
            excluded_empty: Some(ExcludedRecord { sites: 1, elements: 3 }),
            reference_max: Some(0.5),
            psnr_range: Some(1.0),
            psnr_range_source: "1 (colour data)".into(),
            overall: group,
            de2000: Some(DifferenceRecord { mean: 0.0, max: 0.0, pixels_per_degree: None }),
            flip: None,
            per_channel: [("R".to_string(), group)].into(),
            per_level: BTreeMap::new(),
            per_coefficient: BTreeMap::new(),
        };
        let text = serde_json::to_string(&record).unwrap();
        assert!(text.contains("\"psnr\":null") && !text.contains("psnr_srgb") && !text.contains("per_level"), "{text}");
        assert!(text.contains("\"mape_zero_reference\":6"), "{text}");
        assert_eq!(serde_json::from_str::<MetricsRecord>(&text).unwrap(), record);
    }
}
