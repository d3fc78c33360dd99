//! Per-feature statistics, computed per episode and aggregated over the dataset, as LeRobot's
//! `src/lerobot/datasets/compute_stats.py` (`compute_episode_stats`, `aggregate_stats`) does.
//!
//! Numeric features get per-entry statistics (shape `[width]`); images get per-channel
//! statistics of pixel values scaled to `[0, 1]` (stored with shape `[3, 1, 1]`). Unlike LeRobot,
//! which samples up to a few hundred (downscaled) frames and estimates quantiles from histograms,
//! every frame and pixel is used and per-episode quantiles are exact (numpy's "linear" method);
//! aggregation follows LeRobot exactly (count-weighted means, pooled variance, count-weighted
//! quantiles).

use std::collections::BTreeMap;

use serde_json::{json, Value};

use super::episode::ColumnData;
use super::error::{DatasetError, Result};
use super::image::decode_png_rgb;
use super::info::FeatureSpec;

/// The quantile statistics LeRobot records, with their probabilities (`DEFAULT_QUANTILES`).
pub const QUANTILES: [(&str, f64); 5] = [
    ("q01", 0.01),
    ("q10", 0.10),
    ("q50", 0.50),
    ("q90", 0.90),
    ("q99", 0.99),
];

/// Statistics of one feature over some frames; each vector has one entry per feature entry
/// (or per image channel).
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureStats {
    /// Smallest value.
    pub min: Vec<f64>,
    /// Largest value.
    pub max: Vec<f64>,
    /// Mean.
    pub mean: Vec<f64>,
    /// Population standard deviation.
    pub std: Vec<f64>,
    /// The number of frames.
    pub count: u64,
    /// Quantiles by name (`"q01"` ... `"q99"`); may be empty for datasets written without them.
    pub quantiles: BTreeMap<String, Vec<f64>>,
}

impl FeatureStats {
    /// The statistics as named vectors in LeRobot's order: min, max, mean, std, then quantiles
    /// (`count` is separate because it is an integer).
    pub fn named_vectors(&self) -> Vec<(&str, &[f64])> {
        let mut named = vec![
            ("min", &self.min[..]),
            ("max", &self.max[..]),
            ("mean", &self.mean[..]),
            ("std", &self.std[..]),
        ];
        named.extend(self.quantiles.iter().map(|(k, v)| (k.as_str(), &v[..])));
        named
    }

    /// Builds statistics from named vectors (the inverse of [`FeatureStats::named_vectors`]).
    pub(crate) fn from_named(count: u64, mut named: BTreeMap<String, Vec<f64>>) -> Option<Self> {
        let mut take = |key: &str| named.remove(key);
        let (min, max, mean, std) = (take("min")?, take("max")?, take("mean")?, take("std")?);
        Some(FeatureStats {
            min,
            max,
            mean,
            std,
            count,
            quantiles: named,
        })
    }

    /// No entry yet, over `count` frames.
    fn empty(count: u64) -> Self {
        FeatureStats {
            min: Vec::new(),
            max: Vec::new(),
            mean: Vec::new(),
            std: Vec::new(),
            count,
            quantiles: QUANTILES
                .iter()
                .map(|(k, _)| (k.to_string(), Vec::new()))
                .collect(),
        }
    }

    /// Adds one entry (a vector entry, an image channel) of `n` values with
    /// this `mean` and variance `var`, given the value at each rank of the
    /// sorted values.
    fn push_entry(&mut self, n: usize, mean: f64, var: f64, at_rank: impl Fn(usize) -> f64) {
        self.min.push(at_rank(0));
        self.max.push(at_rank(n - 1));
        self.mean.push(mean);
        self.std.push(var.sqrt());
        for (key, q) in QUANTILES {
            let value = quantile(n, q, &at_rank);
            self.quantiles
                .get_mut(key)
                .expect("all keys inserted")
                .push(value);
        }
    }

    /// Statistics of per-entry samples; `samples[d]` holds every frame's value of entry `d`.
    fn of_samples(mut samples: Vec<Vec<f64>>, count: u64) -> Self {
        let mut stats = FeatureStats::empty(count);
        for entry in &mut samples {
            entry.sort_by(f64::total_cmp);
            let n = entry.len() as f64;
            let mean = entry.iter().sum::<f64>() / n;
            let var = entry.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
            stats.push_entry(entry.len(), mean, var, |i| entry[i]);
        }
        stats
    }

    /// Per-channel statistics of pixel values / 255 from one 256-bin histogram per channel.
    fn of_histograms(histograms: &[[u64; 256]; 3], frames: u64) -> Self {
        let mut stats = FeatureStats::empty(frames);
        for histogram in histograms {
            let level = |v: usize| v as f64 / 255.0;
            let n: u64 = histogram.iter().sum();
            let mean = histogram
                .iter()
                .enumerate()
                .map(|(v, &c)| level(v) * c as f64)
                .sum::<f64>()
                / n as f64;
            let var = histogram
                .iter()
                .enumerate()
                .map(|(v, &c)| (level(v) - mean).powi(2) * c as f64)
                .sum::<f64>()
                / n as f64;
            let cumulative: Vec<u64> = histogram
                .iter()
                .scan(0, |total, &c| {
                    *total += c;
                    Some(*total)
                })
                .collect();
            let at_rank = |rank: usize| level(cumulative.partition_point(|&c| c <= rank as u64));
            stats.push_entry(n as usize, mean, var, at_rank);
        }
        stats
    }
}

/// numpy's default ("linear") quantile of `n` sorted values, given the value at each rank.
fn quantile(n: usize, q: f64, at_rank: impl Fn(usize) -> f64) -> f64 {
    let position = q * (n - 1) as f64;
    let below = position.floor() as usize;
    let above = (below + 1).min(n - 1);
    let (a, b) = (at_rank(below), at_rank(above));
    a + (b - a) * (position - below as f64)
}

/// Statistics of one episode's column of `feature`; images are decoded to compute them.
pub(crate) fn column_stats(feature: &FeatureSpec, column: &ColumnData) -> Result<FeatureStats> {
    let frames = column.frames() as u64;
    let width = column.width();
    let samples = |get: &dyn Fn(usize) -> f64| -> Vec<Vec<f64>> {
        (0..width)
            .map(|d| (0..frames as usize).map(|t| get(t * width + d)).collect())
            .collect()
    };
    let stats = match column {
        ColumnData::Float32 { values, .. } => {
            FeatureStats::of_samples(samples(&|i| f64::from(values[i])), frames)
        }
        ColumnData::Float64 { values, .. } => {
            FeatureStats::of_samples(samples(&|i| values[i]), frames)
        }
        ColumnData::Int64 { values, .. } => {
            FeatureStats::of_samples(samples(&|i| values[i] as f64), frames)
        }
        ColumnData::Bool { values, .. } => {
            FeatureStats::of_samples(samples(&|i| f64::from(u8::from(values[i]))), frames)
        }
        ColumnData::Image(images) => {
            FeatureStats::of_histograms(&image_histograms(feature, images)?, frames)
        }
    };
    Ok(stats)
}

/// Decodes every frame of an image column and counts pixel values per channel, checking sizes.
fn image_histograms(feature: &FeatureSpec, images: &[Vec<u8>]) -> Result<[[u64; 256]; 3]> {
    let (height, width) = (feature.shape[0], feature.shape[1]);
    let mut histograms = [[0u64; 256]; 3];
    for (t, png) in images.iter().enumerate() {
        let what = || format!("frame {t} of feature {:?}", feature.name);
        let image = decode_png_rgb(png).map_err(|e| match e {
            DatasetError::Png { reason, .. } => DatasetError::Png {
                what: what(),
                reason,
            },
            other => other,
        })?;
        if (image.height as usize, image.width as usize) != (height, width) {
            return Err(DatasetError::EpisodeMismatch {
                reason: format!(
                    "{} is {}x{} pixels, expected {height}x{width} (height x width)",
                    what(),
                    image.height,
                    image.width
                ),
            });
        }
        for pixel in image.data.chunks_exact(3) {
            for (channel, &value) in pixel.iter().enumerate() {
                histograms[channel][value as usize] += 1;
            }
        }
    }
    Ok(histograms)
}

/// Aggregates statistics of disjoint sets of frames (LeRobot's `aggregate_feature_stats`).
pub(crate) fn aggregate(parts: &[&FeatureStats]) -> Option<FeatureStats> {
    let first = parts.first()?;
    let total: u64 = parts.iter().map(|s| s.count).sum();
    let weighted = |get: &dyn Fn(&FeatureStats) -> &[f64]| -> Vec<f64> {
        (0..get(first).len())
            .map(|d| {
                parts
                    .iter()
                    .map(|s| get(s)[d] * s.count as f64)
                    .sum::<f64>()
                    / total as f64
            })
            .collect()
    };
    let mean = weighted(&|s| &s.mean);
    let variance: Vec<f64> = (0..mean.len())
        .map(|d| {
            let pooled = |s: &FeatureStats| {
                (s.std[d].powi(2) + (s.mean[d] - mean[d]).powi(2)) * s.count as f64
            };
            parts.iter().map(|s| pooled(s)).sum::<f64>() / total as f64
        })
        .collect();
    let extreme = |get: &dyn Fn(&FeatureStats) -> &[f64], pick: fn(f64, f64) -> f64| -> Vec<f64> {
        (0..get(first).len())
            .map(|d| {
                parts
                    .iter()
                    .map(|s| get(s)[d])
                    .reduce(pick)
                    .expect("non-empty")
            })
            .collect()
    };
    let quantiles = first
        .quantiles
        .keys()
        .filter(|k| parts.iter().all(|s| s.quantiles.contains_key(*k)))
        .map(|k| (k.clone(), weighted(&|s| &s.quantiles[k])))
        .collect();
    Some(FeatureStats {
        min: extreme(&|s| &s.min, f64::min),
        max: extreme(&|s| &s.max, f64::max),
        mean,
        std: variance.iter().map(|v| v.sqrt()).collect(),
        count: total,
        quantiles,
    })
}

/// Aggregates per-episode statistics feature by feature, in the order of `features`.
pub(crate) fn aggregate_episodes<'a>(
    features: &[FeatureSpec],
    episodes: impl Iterator<Item = &'a BTreeMap<String, FeatureStats>> + Clone,
) -> Vec<(String, FeatureStats)> {
    features
        .iter()
        .filter_map(|f| {
            let parts: Vec<&FeatureStats> =
                episodes.clone().filter_map(|e| e.get(&f.name)).collect();
            aggregate(&parts).map(|stats| (f.name.clone(), stats))
        })
        .collect()
}

/// The `stats.json` object: feature -> stat -> list (nested `[3, 1, 1]` for images), as LeRobot's
/// `write_stats` serialises numpy arrays.
pub(crate) fn stats_json(
    stats: &[(String, FeatureStats)],
    is_image: impl Fn(&str) -> bool,
) -> Value {
    let mut object = serde_json::Map::new();
    for (name, feature_stats) in stats {
        let shape = |v: &[f64]| -> Value {
            match is_image(name) {
                true => json!(v.iter().map(|x| json!([[x]])).collect::<Vec<_>>()),
                false => json!(v),
            }
        };
        let mut entry = serde_json::Map::new();
        for (key, values) in feature_stats.named_vectors() {
            entry.insert(key.to_string(), shape(values));
        }
        entry.insert("count".into(), json!([feature_stats.count]));
        object.insert(name.clone(), Value::Object(entry));
    }
    Value::Object(object)
}

/// Parses a `stats.json` object written by [`stats_json`] or by LeRobot.
pub(crate) fn parse_stats_json(value: &Value) -> Option<BTreeMap<String, FeatureStats>> {
    let mut out = BTreeMap::new();
    for (name, entry) in value.as_object()? {
        let mut named = BTreeMap::new();
        let mut count = 0;
        for (key, stat) in entry.as_object()? {
            let flat = flatten_numbers(stat)?;
            match key.as_str() {
                "count" => count = *flat.first()? as u64,
                _ => {
                    named.insert(key.clone(), flat);
                }
            }
        }
        out.insert(name.clone(), FeatureStats::from_named(count, named)?);
    }
    Some(out)
}

/// All numbers of a (possibly nested) JSON list, in order; booleans count as 0 and 1.
fn flatten_numbers(value: &Value) -> Option<Vec<f64>> {
    match value {
        Value::Number(n) => Some(vec![n.as_f64()?]),
        Value::Bool(b) => Some(vec![f64::from(u8::from(*b))]),
        Value::Array(items) => {
            let parts: Option<Vec<Vec<f64>>> = items.iter().map(flatten_numbers).collect();
            Some(parts?.concat())
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lerobot::image::encode_png_rgb;
    use crate::lerobot::info::Dtype;

    fn close(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn numeric_stats_match_numpy() {
        // numpy: x = [[1, 10], [2, 20], [4, 40], [8, 80]]
        let feature = FeatureSpec::vector("v", Dtype::Float32, 2);
        let column = ColumnData::Float32 {
            width: 2,
            values: vec![1.0, 10.0, 2.0, 20.0, 4.0, 40.0, 8.0, 80.0],
        };
        let stats = column_stats(&feature, &column).unwrap();
        assert_eq!(stats.count, 4);
        assert_eq!(stats.min, vec![1.0, 10.0]);
        assert_eq!(stats.max, vec![8.0, 80.0]);
        assert!(close(&stats.mean, &[3.75, 37.5]));
        assert!(close(&stats.std, &[2.680951323690902, 26.80951323690902]));
        // np.quantile([1, 2, 4, 8], [0.01, 0.5, 0.99]) == [1.03, 3.0, 7.88]
        assert!(close(
            &[stats.quantiles["q01"][0], stats.quantiles["q50"][0]],
            &[1.03, 3.0]
        ));
        assert!(close(&[stats.quantiles["q99"][0]], &[7.88]));
    }

    #[test]
    fn image_stats_are_per_channel_in_unit_range() {
        let feature = FeatureSpec::image("cam", 1, 2);
        let frames = [[0, 51, 255, 255, 51, 0], [0, 102, 255, 255, 102, 0]];
        let pngs = frames
            .iter()
            .map(|rgb| encode_png_rgb(2, 1, rgb).unwrap())
            .collect();
        let stats = column_stats(&feature, &ColumnData::Image(pngs)).unwrap();
        assert_eq!(stats.count, 2);
        assert_eq!(stats.min, vec![0.0, 0.2, 0.0]);
        assert_eq!(stats.max, vec![1.0, 0.4, 1.0]);
        assert!(close(&stats.mean, &[0.5, 0.3, 0.5]));
        assert!(close(&stats.quantiles["q50"], &[0.5, 0.3, 0.5]));
        let wrong_size = FeatureSpec::image("cam", 2, 2);
        let pngs = vec![encode_png_rgb(2, 1, &frames[0]).unwrap()];
        assert!(column_stats(&wrong_size, &ColumnData::Image(pngs)).is_err());
    }

    #[test]
    fn aggregation_equals_stats_of_the_union() {
        let feature = FeatureSpec::scalar("x", Dtype::Float64);
        let part = |values: Vec<f64>| {
            column_stats(&feature, &ColumnData::Float64 { width: 1, values }).unwrap()
        };
        let (a, b) = (part(vec![1.0, 2.0, 3.0]), part(vec![10.0, 20.0]));
        let all = part(vec![1.0, 2.0, 3.0, 10.0, 20.0]);
        let merged = aggregate(&[&a, &b]).unwrap();
        assert_eq!(merged.count, 5);
        assert_eq!(
            (merged.min.clone(), merged.max.clone()),
            (all.min.clone(), all.max.clone())
        );
        assert!(close(&merged.mean, &all.mean) && close(&merged.std, &all.std));
        let q50 = (a.quantiles["q50"][0] * 3.0 + b.quantiles["q50"][0] * 2.0) / 5.0;
        assert!(close(&merged.quantiles["q50"], &[q50]));
        assert!(aggregate(&[]).is_none());
    }

    #[test]
    fn stats_json_round_trips_with_image_nesting() {
        let stats = FeatureStats {
            min: vec![0.0, 0.5, 1.0],
            max: vec![1.0; 3],
            mean: vec![0.5; 3],
            std: vec![0.1; 3],
            count: 7,
            quantiles: BTreeMap::new(),
        };
        let value = stats_json(&[("cam".into(), stats.clone())], |_| true);
        assert_eq!(value["cam"]["min"], json!([[[0.0]], [[0.5]], [[1.0]]]));
        assert_eq!(value["cam"]["count"], json!([7]));
        assert_eq!(parse_stats_json(&value).unwrap()["cam"], stats);
    }
}
