//! `meta/info.json`: the dataset schema (features, fps, robot type) and totals.
//!
//! The on-disk form follows `create_empty_dataset_info` and `LeRobotDatasetMetadata.save_episode`
//! in LeRobot's `src/lerobot/datasets/utils.py` / `feature_utils.py` / `dataset_metadata.py`.

use std::fmt;
use std::path::Path;

use serde::de::{MapAccess, Visitor};
use serde::ser::SerializeMap;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::error::{DatasetError, Result};

/// The LeRobot dataset format version this module writes (and reads, besides [`READ_VERSIONS`]).
pub const CODEBASE_VERSION: &str = "v3.0";
/// Every LeRobot format version [`super::LeRobotDataset::open`] reads.
pub const READ_VERSIONS: [&str; 3] = ["v2.0", "v2.1", "v3.0"];
/// LeRobot's `DEFAULT_CHUNK_SIZE`: the most files in one `chunk-XXX` folder.
pub(crate) const DEFAULT_CHUNK_SIZE: u64 = 1000;
/// LeRobot's `DEFAULT_DATA_FILE_SIZE_IN_MB` (recorded in info.json; see the module docs).
pub(crate) const DEFAULT_DATA_FILE_SIZE_IN_MB: u64 = 100;
/// LeRobot's `DEFAULT_VIDEO_FILE_SIZE_IN_MB` (recorded in info.json; no videos are written).
pub(crate) const DEFAULT_VIDEO_FILE_SIZE_IN_MB: u64 = 200;
/// LeRobot's `DEFAULT_DATA_PATH` template.
pub(crate) const DATA_PATH_TEMPLATE: &str =
    "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
/// The names LeRobot gives the three axes of an image feature of shape `[height, width, 3]`.
pub const IMAGE_AXIS_NAMES: [&str; 3] = ["height", "width", "channels"];

/// The per-frame bookkeeping columns every LeRobot dataset has (LeRobot's `DEFAULT_FEATURES`),
/// in the order LeRobot lists them after the dataset's own features.
pub const DEFAULT_FEATURE_NAMES: [&str; 5] = [
    "timestamp",
    "frame_index",
    "episode_index",
    "index",
    "task_index",
];

/// The element type of a feature, spelled as in LeRobot's `info.json`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Dtype {
    /// 32-bit floats.
    Float32,
    /// 64-bit floats.
    Float64,
    /// 64-bit signed integers.
    Int64,
    /// Booleans.
    Bool,
    /// An RGB image stored in the parquet file as PNG bytes.
    Image,
    /// Frames stored in MP4 files beside the parquet data; listed when reading LeRobot datasets,
    /// but neither written nor decoded here.
    Video,
}

impl fmt::Display for Dtype {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = match self {
            Dtype::Float32 => "float32",
            Dtype::Float64 => "float64",
            Dtype::Int64 => "int64",
            Dtype::Bool => "bool",
            Dtype::Image => "image",
            Dtype::Video => "video",
        };
        f.write_str(name)
    }
}

/// One feature (column) of a dataset: its name, element type, shape and optional axis names.
///
/// Numeric features have shape `[width]` (`[1]` for a scalar); image features have shape
/// `[height, width, 3]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FeatureSpec {
    /// The column name, e.g. `"observation.state"`; must not contain `/`.
    pub name: String,
    /// The element type.
    pub dtype: Dtype,
    /// The shape of one frame's value.
    pub shape: Vec<usize>,
    /// Names of the vector's entries (or of the image axes), if any.
    pub names: Option<Vec<String>>,
}

impl FeatureSpec {
    /// A numeric feature holding `width` values per frame (`width == 1` for a scalar).
    pub fn vector(name: impl Into<String>, dtype: Dtype, width: usize) -> Self {
        FeatureSpec {
            name: name.into(),
            dtype,
            shape: vec![width],
            names: None,
        }
    }

    /// A numeric feature holding one value per frame (shape `[1]`).
    pub fn scalar(name: impl Into<String>, dtype: Dtype) -> Self {
        Self::vector(name, dtype, 1)
    }

    /// An RGB image feature of `height` x `width` pixels, stored as PNG.
    pub fn image(name: impl Into<String>, height: usize, width: usize) -> Self {
        FeatureSpec {
            name: name.into(),
            dtype: Dtype::Image,
            shape: vec![height, width, 3],
            names: Some(IMAGE_AXIS_NAMES.iter().map(|s| s.to_string()).collect()),
        }
    }

    /// The same feature with entry names (one per vector entry).
    pub fn with_names<S: Into<String>>(mut self, names: impl IntoIterator<Item = S>) -> Self {
        self.names = Some(names.into_iter().map(Into::into).collect());
        self
    }

    /// The number of values one frame holds: the product of the shape.
    pub fn width(&self) -> usize {
        self.shape.iter().product()
    }

    /// Checks that the writer supports this feature.
    fn validate(&self) -> Result<()> {
        let fail = |reason: String| DatasetError::InvalidFeature {
            name: self.name.clone(),
            reason,
        };
        if self.name.is_empty() || self.name.contains('/') {
            return Err(fail(
                "a feature name must be non-empty and must not contain '/'".into(),
            ));
        }
        if DEFAULT_FEATURE_NAMES.contains(&self.name.as_str()) {
            return Err(fail(
                "this name is reserved for LeRobot's bookkeeping columns".into(),
            ));
        }
        let expected_names = match self.dtype {
            Dtype::Video => {
                return Err(fail(
                    "video features cannot be written; use dtype image".into(),
                ))
            }
            Dtype::Image if self.shape.len() != 3 || self.shape[2] != 3 || self.width() == 0 => {
                return Err(fail(format!(
                    "an image must have shape [height, width, 3], not {:?}",
                    self.shape
                )));
            }
            Dtype::Image => 3,
            _ if self.shape.len() != 1 || self.shape[0] == 0 => {
                return Err(fail(format!(
                    "a numeric feature must have shape [width >= 1], not {:?}",
                    self.shape
                )));
            }
            _ => self.shape[0],
        };
        match &self.names {
            Some(names) if names.len() != expected_names => Err(fail(format!(
                "it has {} names but {expected_names} entries",
                names.len()
            ))),
            Some(names) if self.dtype == Dtype::Image && names != &IMAGE_AXIS_NAMES => Err(fail(
                "image axis names must be [height, width, channels] (LeRobot reads the shape as HWC)".into(),
            )),
            _ => Ok(()),
        }
    }

    /// The feature with LeRobot's default axis names filled in for images.
    fn normalized(mut self) -> Self {
        if self.dtype == Dtype::Image && self.names.is_none() {
            self.names = Some(IMAGE_AXIS_NAMES.iter().map(|s| s.to_string()).collect());
        }
        self
    }
}

/// What a dataset holds and how it was collected: fps, robot type, the dataset's own features
/// (not LeRobot's bookkeeping columns) and free-form collection settings.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetInfo {
    /// Frames per second; `timestamp = frame_index / fps`.
    pub fps: u32,
    /// The robot, e.g. `"sawyer"`; LeRobot allows none.
    pub robot_type: Option<String>,
    /// The dataset's own features in column order.
    pub features: Vec<FeatureSpec>,
    /// Collection settings (render settings, seeds, versions...), stored in `meta/plannable.json`.
    pub plannable: serde_json::Value,
}

impl DatasetInfo {
    /// An info with the given fps and robot type, no features and no collection settings.
    pub fn new(fps: u32, robot_type: Option<String>) -> Self {
        DatasetInfo {
            fps,
            robot_type,
            features: Vec::new(),
            plannable: serde_json::Value::Null,
        }
    }

    /// The same info with one more feature.
    pub fn with_feature(mut self, feature: FeatureSpec) -> Self {
        self.features.push(feature);
        self
    }

    /// The same info with the given collection settings.
    pub fn with_plannable(mut self, plannable: serde_json::Value) -> Self {
        self.plannable = plannable;
        self
    }

    /// The feature called `name`, if any.
    pub fn feature(&self, name: &str) -> Option<&FeatureSpec> {
        self.features.iter().find(|f| f.name == name)
    }

    /// Checks that the writer supports every feature and fps.
    pub(crate) fn validate(&self) -> Result<()> {
        if self.fps == 0 {
            return Err(DatasetError::InvalidFeature {
                name: "timestamp".into(),
                reason: "fps must be at least 1".into(),
            });
        }
        for (i, feature) in self.features.iter().enumerate() {
            feature.validate()?;
            if self.features[..i].iter().any(|f| f.name == feature.name) {
                return Err(DatasetError::InvalidFeature {
                    name: feature.name.clone(),
                    reason: "it is declared twice".into(),
                });
            }
        }
        Ok(())
    }

    /// The info with LeRobot's defaults filled in (image axis names), as it is stored.
    pub(crate) fn normalized(mut self) -> Self {
        self.features = self
            .features
            .into_iter()
            .map(FeatureSpec::normalized)
            .collect();
        self
    }

    /// Describes how `self` (found on disk) differs from `expected`, or `None` if it does not.
    pub(crate) fn difference(&self, expected: &DatasetInfo) -> Option<String> {
        if self.fps != expected.fps {
            return Some(format!(
                "fps (found {}, expected {})",
                self.fps, expected.fps
            ));
        }
        if self.robot_type != expected.robot_type {
            return Some(format!(
                "robot_type (found {:?}, expected {:?})",
                self.robot_type, expected.robot_type
            ));
        }
        if self.features != expected.features {
            return Some(format!(
                "features (found {}, expected {})",
                describe_features(&self.features),
                describe_features(&expected.features)
            ));
        }
        if self.plannable != expected.plannable {
            return Some(format!(
                "plannable settings in meta/plannable.json (found {}, expected {})",
                self.plannable, expected.plannable
            ));
        }
        None
    }
}

/// A compact listing of features for error messages: `name:dtype[shape]`.
fn describe_features(features: &[FeatureSpec]) -> String {
    let parts: Vec<String> = features
        .iter()
        .map(|f| format!("{}:{}{:?}", f.name, f.dtype, f.shape))
        .collect();
    format!("[{}]", parts.join(", "))
}

/// One feature as LeRobot writes it in `info.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct FeatureJson {
    dtype: Dtype,
    shape: Vec<usize>,
    #[serde(default, deserialize_with = "lenient_names")]
    names: Option<Vec<String>>,
    /// Video features: `{"video.codec": ..., "video.pix_fmt": ..., ...}` (never written here).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    info: Option<serde_json::Value>,
    /// The v2.0 spelling of `info`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    video_info: Option<serde_json::Value>,
}

/// What `info.json` says about the encoding of a video feature (its `info` or, in v2.0,
/// `video_info` entry); every field is optional since datasets in the wild differ.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct VideoInfo {
    /// `video.codec`, e.g. `"av1"`.
    pub codec: Option<String>,
    /// `video.pix_fmt`, e.g. `"yuv420p"`.
    pub pix_fmt: Option<String>,
    /// `video.height` in pixels.
    pub height: Option<u64>,
    /// `video.width` in pixels.
    pub width: Option<u64>,
    /// `video.fps`.
    pub fps: Option<f64>,
}

impl VideoInfo {
    /// Reads the `info`/`video_info` object (keys with or without the `video.` prefix).
    fn from_json(value: &serde_json::Value) -> Self {
        let get = |key: &str| value.get(format!("video.{key}")).or_else(|| value.get(key));
        let text = |key: &str| get(key).and_then(|v| v.as_str()).map(str::to_string);
        let int = |key: &str| get(key).and_then(|v| v.as_u64());
        VideoInfo {
            codec: text("codec"),
            pix_fmt: text("pix_fmt"),
            height: int("height"),
            width: int("width"),
            fps: get("fps").and_then(|v| v.as_f64()),
        }
    }
}

/// Accepts `names` as a list of strings, a legacy `{"axes": [...]}`-style map with one list, or
/// anything else (read as no names), so that published datasets open.
fn lenient_names<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<String>>, D::Error> {
    let value = serde_json::Value::deserialize(d)?;
    let list = match &value {
        serde_json::Value::Object(map) if map.len() == 1 => map.values().next(),
        other => Some(other),
    };
    Ok(list.and_then(|v| serde_json::from_value(v.clone()).ok()))
}

/// The `features` object of `info.json`, keeping the order of its keys (the column order).
#[derive(Debug, Clone, Default)]
struct OrderedFeatures(Vec<(String, FeatureJson)>);

impl Serialize for OrderedFeatures {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(self.0.len()))?;
        for (name, feature) in &self.0 {
            map.serialize_entry(name, feature)?;
        }
        map.end()
    }
}

impl<'de> Deserialize<'de> for OrderedFeatures {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct OrderedVisitor;
        impl<'de> Visitor<'de> for OrderedVisitor {
            type Value = OrderedFeatures;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("an object mapping feature names to {dtype, shape, names}")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
                let mut entries = Vec::new();
                while let Some(entry) = map.next_entry()? {
                    entries.push(entry);
                }
                Ok(OrderedFeatures(entries))
            }
        }
        d.deserialize_map(OrderedVisitor)
    }
}

/// `meta/info.json` as LeRobot writes it (field order as in `create_empty_dataset_info`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct InfoJson {
    codebase_version: String,
    #[serde(default)]
    robot_type: Option<String>,
    pub(crate) total_episodes: u64,
    pub(crate) total_frames: u64,
    pub(crate) total_tasks: u64,
    pub(crate) chunks_size: u64,
    #[serde(default)]
    data_files_size_in_mb: u64,
    #[serde(default)]
    video_files_size_in_mb: u64,
    #[serde(deserialize_with = "integral_fps")]
    fps: u32,
    #[serde(default)]
    splits: std::collections::BTreeMap<String, String>,
    pub(crate) data_path: String,
    #[serde(default)]
    video_path: Option<String>,
    features: OrderedFeatures,
}

/// Accepts fps written as `30` or `30.0` (some converted datasets carry the latter).
fn integral_fps<'de, D: Deserializer<'de>>(d: D) -> Result<u32, D::Error> {
    let fps = f64::deserialize(d)?;
    if fps >= 1.0 && fps.fract() == 0.0 && fps <= f64::from(u32::MAX) {
        Ok(fps as u32)
    } else {
        Err(serde::de::Error::custom(format!(
            "fps must be a positive integer, not {fps}"
        )))
    }
}

impl InfoJson {
    /// The info.json of `info` with the given totals.
    pub(crate) fn new(
        info: &DatasetInfo,
        total_episodes: u64,
        total_frames: u64,
        total_tasks: u64,
    ) -> Self {
        let mut features: Vec<(String, FeatureJson)> = info
            .features
            .iter()
            .map(|f| {
                let json = FeatureJson {
                    dtype: f.dtype,
                    shape: f.shape.clone(),
                    names: f.names.clone(),
                    info: None,
                    video_info: None,
                };
                (f.name.clone(), json)
            })
            .collect();
        features.extend(default_features().into_iter().map(|f| {
            let json = FeatureJson {
                dtype: f.dtype,
                shape: f.shape,
                names: None,
                info: None,
                video_info: None,
            };
            (f.name, json)
        }));
        let splits = match total_episodes {
            0 => Default::default(),
            n => [("train".to_string(), format!("0:{n}"))].into(),
        };
        InfoJson {
            codebase_version: CODEBASE_VERSION.into(),
            robot_type: info.robot_type.clone(),
            total_episodes,
            total_frames,
            total_tasks,
            chunks_size: DEFAULT_CHUNK_SIZE,
            data_files_size_in_mb: DEFAULT_DATA_FILE_SIZE_IN_MB,
            video_files_size_in_mb: DEFAULT_VIDEO_FILE_SIZE_IN_MB,
            fps: info.fps,
            splits,
            data_path: DATA_PATH_TEMPLATE.into(),
            video_path: None,
            features: OrderedFeatures(features),
        }
    }

    /// Parses `meta/info.json` text, checking the codebase version before anything else.
    pub(crate) fn parse(path: &Path, text: &str) -> Result<Self> {
        let json_err = |source| DatasetError::Json {
            path: path.to_path_buf(),
            source,
        };
        // Parsed twice: a `Value` would sort the feature keys, which carry the column order.
        let value: serde_json::Value = serde_json::from_str(text).map_err(json_err)?;
        let version = value
            .get("codebase_version")
            .and_then(|v| v.as_str())
            .unwrap_or("");
        if !READ_VERSIONS.contains(&version) {
            return Err(DatasetError::WrongVersion {
                path: path.to_path_buf(),
                found: version.to_string(),
            });
        }
        let info: Self = serde_json::from_str(text).map_err(json_err)?;
        let templates = [
            ("data_path", Some(&info.data_path)),
            ("video_path", info.video_path.as_ref()),
        ];
        for (field, template) in templates {
            if let Some(template) = template.filter(|t| !stays_inside(t)) {
                return Err(DatasetError::PathOutside {
                    path: path.to_path_buf(),
                    field,
                    value: template.clone(),
                });
            }
        }
        Ok(info)
    }

    /// The dataset's own features and settings (without LeRobot's bookkeeping columns).
    pub(crate) fn dataset_info(&self, plannable: serde_json::Value) -> DatasetInfo {
        let features = self
            .features
            .0
            .iter()
            .filter(|(name, _)| !DEFAULT_FEATURE_NAMES.contains(&name.as_str()))
            .map(|(name, f)| FeatureSpec {
                name: name.clone(),
                dtype: f.dtype,
                shape: f.shape.clone(),
                names: f.names.clone(),
            })
            .collect();
        DatasetInfo {
            fps: self.fps,
            robot_type: self.robot_type.clone(),
            features,
            plannable,
        }
    }

    /// Every feature including the bookkeeping columns, in column order.
    pub(crate) fn all_features(&self) -> Vec<FeatureSpec> {
        self.features
            .0
            .iter()
            .map(|(name, f)| FeatureSpec {
                name: name.clone(),
                dtype: f.dtype,
                shape: f.shape.clone(),
                names: f.names.clone(),
            })
            .collect()
    }

    /// The relative path of a data file, from the `data_path` template.
    #[cfg(test)]
    pub(crate) fn data_file(&self, chunk_index: u64, file_index: u64) -> String {
        self.data_path
            .replace("{chunk_index:03d}", &format!("{chunk_index:03}"))
            .replace("{file_index:03d}", &format!("{file_index:03}"))
    }

    /// The declared format version, one of [`READ_VERSIONS`].
    pub(crate) fn codebase_version(&self) -> &str {
        &self.codebase_version
    }

    /// Whether this is a v2.x dataset (one data file and one video per episode, JSON lines metadata).
    pub(crate) fn is_v2(&self) -> bool {
        self.codebase_version.starts_with("v2.")
    }

    /// Frames per second.
    pub(crate) fn fps(&self) -> u32 {
        self.fps
    }

    /// The `video_path` template, if the dataset has one.
    pub(crate) fn video_path(&self) -> Option<&str> {
        self.video_path.as_deref()
    }

    /// The `info`/`video_info` entry of feature `name`, if it has one.
    pub(crate) fn video_info(&self, name: &str) -> Option<VideoInfo> {
        let (_, f) = self.features.0.iter().find(|(n, _)| n == name)?;
        f.info
            .as_ref()
            .or(f.video_info.as_ref())
            .map(VideoInfo::from_json)
    }
}

/// Fills the placeholders of a LeRobot path template (`{name}` or `{name:03d}`-style, the
/// Python format specs LeRobot uses) from `values`; `None` names a placeholder it lacks or a
/// format spec other than `0Nd`.
pub(crate) fn format_template(
    template: &str,
    values: &[(&str, TemplateValue<'_>)],
) -> std::result::Result<String, String> {
    let mut out = String::new();
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        let close = rest[open..]
            .find('}')
            .ok_or_else(|| format!("an unclosed '{{' in {template:?}"))?
            + open;
        let placeholder = &rest[open + 1..close];
        let (name, spec) = placeholder.split_once(':').unwrap_or((placeholder, ""));
        let value = values
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| v)
            .ok_or_else(|| {
                format!(
                    "the placeholder {{{placeholder}}}, which is not one of {:?}",
                    values.iter().map(|(n, _)| *n).collect::<Vec<_>>()
                )
            })?;
        match (value, spec) {
            (TemplateValue::Text(text), "") => out.push_str(text),
            (TemplateValue::Number(n), "") => out.push_str(&n.to_string()),
            (TemplateValue::Number(n), spec) => {
                let width = spec
                    .strip_prefix('0')
                    .and_then(|w| w.strip_suffix('d'))
                    .and_then(|w| w.parse::<usize>().ok())
                    .ok_or_else(|| format!("the format spec {{{placeholder}}} (only {{name}} and {{name:0Nd}} are understood)"))?;
                out.push_str(&format!("{n:0width$}"));
            }
            (TemplateValue::Text(_), _) => {
                return Err(format!("the format spec {{{placeholder}}} on a text value"))
            }
        }
        rest = &rest[close + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

/// A value for a path-template placeholder.
#[derive(Debug, Clone, Copy)]
pub(crate) enum TemplateValue<'a> {
    /// An index, formatted in decimal (zero-padded under `{name:0Nd}`).
    Number(u64),
    /// A text such as the video key.
    Text(&'a str),
}

/// Whether a relative path from data stays inside its folder: not empty, not
/// absolute, and no `..` (or root, or prefix) component.
pub(crate) fn stays_inside(relative: &str) -> bool {
    !relative.is_empty()
        && Path::new(relative).components().all(|c| {
            matches!(
                c,
                std::path::Component::Normal(_) | std::path::Component::CurDir
            )
        })
}

/// LeRobot's `DEFAULT_FEATURES`: timestamp (float32) and four int64 index columns.
pub(crate) fn default_features() -> Vec<FeatureSpec> {
    DEFAULT_FEATURE_NAMES
        .iter()
        .map(|name| {
            let dtype = if *name == "timestamp" {
                Dtype::Float32
            } else {
                Dtype::Int64
            };
            FeatureSpec::scalar(*name, dtype)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use plannable_core::Classify;

    fn info() -> DatasetInfo {
        DatasetInfo::new(10, Some("sawyer".into()))
            .with_feature(FeatureSpec::image("observation.image", 8, 8))
            .with_feature(
                FeatureSpec::vector("action", Dtype::Float32, 4).with_names(["x", "y", "z", "g"]),
            )
    }

    #[test]
    fn info_json_keeps_feature_order_and_appends_defaults() {
        let json = serde_json::to_string(&InfoJson::new(&info(), 2, 30, 1)).unwrap();
        let order: Vec<usize> = ["observation.image", "action", "timestamp", "task_index"]
            .iter()
            .map(|k| json.find(&format!("\"{k}\"")).unwrap())
            .collect();
        assert!(order.windows(2).all(|w| w[0] < w[1]), "{json}");
        assert!(json.contains("\"splits\":{\"train\":\"0:2\"}"));
        let parsed = InfoJson::parse(Path::new("info.json"), &json).unwrap();
        assert_eq!(parsed.dataset_info(serde_json::Value::Null), info());
    }

    #[test]
    fn wrong_version_is_reported_before_other_fields() {
        let err = InfoJson::parse(
            Path::new("meta/info.json"),
            r#"{"codebase_version": "v1.6"}"#,
        )
        .unwrap_err();
        assert!(matches!(err, DatasetError::WrongVersion { .. }), "{err}");
        assert!(err.to_string().contains("meta/info.json"));
    }

    #[test]
    fn invalid_features_are_rejected() {
        let bad = [
            FeatureSpec::scalar("a/b", Dtype::Float32),
            FeatureSpec::scalar("index", Dtype::Int64),
            FeatureSpec::vector("v", Dtype::Float32, 0),
            FeatureSpec::vector("v", Dtype::Float32, 2).with_names(["only-one"]),
            FeatureSpec {
                shape: vec![8, 8, 4],
                ..FeatureSpec::image("img", 8, 8)
            },
        ];
        for feature in bad {
            let err = DatasetInfo::new(10, None)
                .with_feature(feature.clone())
                .validate();
            assert!(err.is_err(), "{feature:?} was accepted");
        }
        let twice = info().with_feature(FeatureSpec::scalar("action", Dtype::Float32));
        assert!(twice.validate().is_err());
    }

    #[test]
    fn legacy_names_and_float_fps_are_read() {
        let text = r#"{"codebase_version": "v3.0", "robot_type": null, "total_episodes": 0,
            "total_frames": 0, "total_tasks": 0, "chunks_size": 1000, "fps": 30.0,
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "features": {"s": {"dtype": "float32", "shape": [2], "names": {"motors": ["a", "b"]}}}}"#;
        let parsed = InfoJson::parse(Path::new("info.json"), text).unwrap();
        let info = parsed.dataset_info(serde_json::Value::Null);
        assert_eq!(info.fps, 30);
        assert_eq!(info.features[0].names, Some(vec!["a".into(), "b".into()]));
        assert_eq!(parsed.data_file(1, 23), "data/chunk-001/file-023.parquet");
    }

    #[test]
    fn path_templates_that_leave_the_folder_are_refused_naming_the_field() {
        let with = |data_path: &str, video_path: &str| {
            format!(
                r#"{{"codebase_version": "v3.0", "total_episodes": 0, "total_frames": 0,
                "total_tasks": 0, "chunks_size": 1000, "fps": 10, "data_path": {data_path:?},
                "video_path": {video_path}, "features": {{}}}}"#
            )
        };
        let ok = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
        assert!(InfoJson::parse(Path::new("i.json"), &with(ok, "null")).is_ok());
        for (text, field, value) in [
            (
                with("../outside/{file_index:03d}.parquet", "null"),
                "data_path",
                "../outside/{file_index:03d}.parquet",
            ),
            (
                with("/etc/{chunk_index:03d}", "null"),
                "data_path",
                "/etc/{chunk_index:03d}",
            ),
            (
                with("data/../../x.parquet", "null"),
                "data_path",
                "data/../../x.parquet",
            ),
            (with("", "null"), "data_path", ""),
            (
                with(ok, "\"../videos/{video_key}.mp4\""),
                "video_path",
                "../videos/{video_key}.mp4",
            ),
        ] {
            let err = InfoJson::parse(Path::new("i.json"), &text).unwrap_err();
            assert!(err.is_input_error());
            assert_eq!(
                err.to_string(),
                format!("i.json field `{field}` is {value:?}, which leads outside the dataset folder; expected a relative path inside it, such as {ok:?}")
            );
        }
    }
}

#[cfg(test)]
mod template_tests {
    use super::*;

    #[test]
    fn templates_of_every_version_are_formatted() {
        use TemplateValue::{Number, Text};
        let v2 = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4";
        let values = [
            ("episode_chunk", Number(1)),
            ("episode_index", Number(1234)),
            ("video_key", Text("cam")),
        ];
        assert_eq!(
            format_template(v2, &values).unwrap(),
            "videos/chunk-001/cam/episode_001234.mp4"
        );
        let v3 = "data/chunk-{chunk_index:03d}/file_{file_index:03d}.parquet";
        let values = [("chunk_index", Number(0)), ("file_index", Number(7))];
        assert_eq!(
            format_template(v3, &values).unwrap(),
            "data/chunk-000/file_007.parquet"
        );
        assert!(format_template("{other}", &values).is_err());
        assert!(format_template("{file_index:x}", &values).is_err());
        assert!(format_template("data/{chunk_index", &values).is_err());
    }
}
