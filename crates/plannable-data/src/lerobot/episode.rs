//! Episodes in memory: per-feature column data, episode-level extra metadata, and a buffer that
//! collects an episode frame by frame.

use std::collections::BTreeMap;

use super::error::{DatasetError, Result};
use super::info::{DatasetInfo, Dtype, FeatureSpec};

/// The values of one feature over all frames of an episode, frame-major.
///
/// Numeric columns hold `frames * width` values: frame `t` is `values[t * width..(t + 1) * width]`.
#[derive(Debug, Clone, PartialEq)]
pub enum ColumnData {
    /// 32-bit floats.
    Float32 {
        /// Values per frame.
        width: usize,
        /// All values, frame-major.
        values: Vec<f32>,
    },
    /// 64-bit floats.
    Float64 {
        /// Values per frame.
        width: usize,
        /// All values, frame-major.
        values: Vec<f64>,
    },
    /// 64-bit integers.
    Int64 {
        /// Values per frame.
        width: usize,
        /// All values, frame-major.
        values: Vec<i64>,
    },
    /// Booleans.
    Bool {
        /// Values per frame.
        width: usize,
        /// All values, frame-major.
        values: Vec<bool>,
    },
    /// One already-encoded PNG image per frame.
    Image(Vec<Vec<u8>>),
}

impl ColumnData {
    /// An empty column for `feature`.
    pub fn empty_for(feature: &FeatureSpec) -> Self {
        let width = feature.width();
        match feature.dtype {
            Dtype::Float32 => ColumnData::Float32 {
                width,
                values: Vec::new(),
            },
            Dtype::Float64 => ColumnData::Float64 {
                width,
                values: Vec::new(),
            },
            Dtype::Int64 => ColumnData::Int64 {
                width,
                values: Vec::new(),
            },
            Dtype::Bool => ColumnData::Bool {
                width,
                values: Vec::new(),
            },
            Dtype::Image | Dtype::Video => ColumnData::Image(Vec::new()),
        }
    }

    /// The element type of the column.
    pub fn dtype(&self) -> Dtype {
        match self {
            ColumnData::Float32 { .. } => Dtype::Float32,
            ColumnData::Float64 { .. } => Dtype::Float64,
            ColumnData::Int64 { .. } => Dtype::Int64,
            ColumnData::Bool { .. } => Dtype::Bool,
            ColumnData::Image(_) => Dtype::Image,
        }
    }

    /// Values per frame (1 for images: one PNG per frame).
    pub fn width(&self) -> usize {
        match self {
            ColumnData::Float32 { width, .. }
            | ColumnData::Float64 { width, .. }
            | ColumnData::Int64 { width, .. }
            | ColumnData::Bool { width, .. } => *width,
            ColumnData::Image(_) => 1,
        }
    }

    /// The number of frames the column holds.
    pub fn frames(&self) -> usize {
        self.len_values().checked_div(self.width()).unwrap_or(0)
    }

    /// The values if this is a float32 column.
    pub fn as_f32(&self) -> Option<&[f32]> {
        match self {
            ColumnData::Float32 { values, .. } => Some(values),
            _ => None,
        }
    }

    /// The values if this is a float64 column.
    pub fn as_f64(&self) -> Option<&[f64]> {
        match self {
            ColumnData::Float64 { values, .. } => Some(values),
            _ => None,
        }
    }

    /// The values if this is an int64 column.
    pub fn as_i64(&self) -> Option<&[i64]> {
        match self {
            ColumnData::Int64 { values, .. } => Some(values),
            _ => None,
        }
    }

    /// The values if this is a bool column.
    pub fn as_bool(&self) -> Option<&[bool]> {
        match self {
            ColumnData::Bool { values, .. } => Some(values),
            _ => None,
        }
    }

    /// The PNG bytes of each frame if this is an image column.
    pub fn as_images(&self) -> Option<&[Vec<u8>]> {
        match self {
            ColumnData::Image(images) => Some(images),
            _ => None,
        }
    }

    /// Checks that the column has the feature's type and width and holds `frames` frames.
    fn check(&self, feature: &FeatureSpec, frames: usize) -> Result<()> {
        let expected_width = if feature.dtype == Dtype::Image {
            1
        } else {
            feature.width()
        };
        if self.dtype() != feature.dtype || self.width() != expected_width {
            return Err(mismatch(format!(
                "column {:?} holds {} x {}, but the feature is {} x {}",
                feature.name,
                self.dtype(),
                self.width(),
                feature.dtype,
                expected_width
            )));
        }
        if self.frames() * self.width() != self.len_values() || self.frames() != frames {
            return Err(mismatch(format!(
                "column {:?} holds {} values, expected {frames} frames of {}",
                feature.name,
                self.len_values(),
                self.width()
            )));
        }
        Ok(())
    }

    /// The number of stored values (images count one each).
    fn len_values(&self) -> usize {
        match self {
            ColumnData::Float32 { values, .. } => values.len(),
            ColumnData::Float64 { values, .. } => values.len(),
            ColumnData::Int64 { values, .. } => values.len(),
            ColumnData::Bool { values, .. } => values.len(),
            ColumnData::Image(images) => images.len(),
        }
    }
}

/// An episode-level metadata value, stored as an extra column of `meta/episodes` parquet files.
#[derive(Debug, Clone, PartialEq)]
pub enum ExtraValue {
    /// A string (parquet `string`).
    String(String),
    /// An integer (parquet `int64`).
    Int64(i64),
    /// A boolean (parquet `bool`).
    Bool(bool),
    /// A float (parquet `double`).
    Float64(f64),
}

impl ExtraValue {
    /// The string, if this is a string value.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            ExtraValue::String(s) => Some(s),
            _ => None,
        }
    }

    /// The integer, if this is an int64 value.
    pub fn as_i64(&self) -> Option<i64> {
        match self {
            ExtraValue::Int64(i) => Some(*i),
            _ => None,
        }
    }

    /// The boolean, if this is a bool value.
    pub fn as_bool(&self) -> Option<bool> {
        match self {
            ExtraValue::Bool(b) => Some(*b),
            _ => None,
        }
    }

    /// The parquet type name of the value, for messages.
    pub fn type_name(&self) -> &'static str {
        match self {
            ExtraValue::String(_) => "string",
            ExtraValue::Int64(_) => "int64",
            ExtraValue::Bool(_) => "bool",
            ExtraValue::Float64(_) => "double",
        }
    }
}

impl From<&str> for ExtraValue {
    fn from(value: &str) -> Self {
        ExtraValue::String(value.to_string())
    }
}

impl From<String> for ExtraValue {
    fn from(value: String) -> Self {
        ExtraValue::String(value)
    }
}

impl From<i64> for ExtraValue {
    fn from(value: i64) -> Self {
        ExtraValue::Int64(value)
    }
}

impl From<bool> for ExtraValue {
    fn from(value: bool) -> Self {
        ExtraValue::Bool(value)
    }
}

impl From<f64> for ExtraValue {
    fn from(value: f64) -> Self {
        ExtraValue::Float64(value)
    }
}

/// One complete episode, ready for [`super::LeRobotWriter::write_episode`].
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// The natural-language task of every frame.
    pub task: String,
    /// The number of frames.
    pub length: usize,
    /// One column per dataset feature (LeRobot's bookkeeping columns are added by the writer).
    pub columns: BTreeMap<String, ColumnData>,
    /// Episode-level metadata, e.g. `"plannable/seed"`; written to the episodes parquet.
    pub extras: BTreeMap<String, ExtraValue>,
}

impl Episode {
    /// Checks that the episode has exactly the dataset's features with the right types and lengths.
    pub(crate) fn check(&self, info: &DatasetInfo) -> Result<()> {
        if self.length == 0 {
            return Err(mismatch("it has no frames".into()));
        }
        for feature in &info.features {
            let column = self
                .columns
                .get(&feature.name)
                .ok_or_else(|| mismatch(format!("it has no column {:?}", feature.name)))?;
            column.check(feature, self.length)?;
        }
        if let Some(extra) = self
            .columns
            .keys()
            .find(|name| info.feature(name).is_none())
        {
            return Err(mismatch(format!(
                "column {extra:?} is not a feature of the dataset"
            )));
        }
        Ok(())
    }
}

/// Collects an episode frame by frame: push one value per feature, then [`EpisodeBuffer::end_frame`].
#[derive(Debug, Clone)]
pub struct EpisodeBuffer {
    features: Vec<FeatureSpec>,
    episode: Episode,
}

impl EpisodeBuffer {
    /// An empty episode of the dataset described by `info`, performing `task`.
    pub fn new(info: &DatasetInfo, task: impl Into<String>) -> Self {
        let columns = info
            .features
            .iter()
            .map(|f| (f.name.clone(), ColumnData::empty_for(f)))
            .collect();
        EpisodeBuffer {
            features: info.features.clone(),
            episode: Episode {
                task: task.into(),
                length: 0,
                columns,
                extras: BTreeMap::new(),
            },
        }
    }

    /// The number of finished frames.
    pub fn len(&self) -> usize {
        self.episode.length
    }

    /// Whether no frame has been finished yet.
    pub fn is_empty(&self) -> bool {
        self.episode.length == 0
    }

    /// Adds the current frame's value of a float32 feature.
    pub fn push_f32(&mut self, name: &str, values: &[f32]) -> Result<()> {
        match self.slot(name, Dtype::Float32, values.len())? {
            ColumnData::Float32 { values: column, .. } => column.extend_from_slice(values),
            _ => unreachable!("slot checked the dtype"),
        }
        Ok(())
    }

    /// Adds the current frame's value of a float64 feature.
    pub fn push_f64(&mut self, name: &str, values: &[f64]) -> Result<()> {
        match self.slot(name, Dtype::Float64, values.len())? {
            ColumnData::Float64 { values: column, .. } => column.extend_from_slice(values),
            _ => unreachable!("slot checked the dtype"),
        }
        Ok(())
    }

    /// Adds the current frame's value of an int64 feature.
    pub fn push_i64(&mut self, name: &str, values: &[i64]) -> Result<()> {
        match self.slot(name, Dtype::Int64, values.len())? {
            ColumnData::Int64 { values: column, .. } => column.extend_from_slice(values),
            _ => unreachable!("slot checked the dtype"),
        }
        Ok(())
    }

    /// Adds the current frame's value of a bool feature.
    pub fn push_bool(&mut self, name: &str, values: &[bool]) -> Result<()> {
        match self.slot(name, Dtype::Bool, values.len())? {
            ColumnData::Bool { values: column, .. } => column.extend_from_slice(values),
            _ => unreachable!("slot checked the dtype"),
        }
        Ok(())
    }

    /// Adds the current frame's image of an image feature, as encoded PNG bytes.
    pub fn push_image(&mut self, name: &str, png: Vec<u8>) -> Result<()> {
        match self.slot(name, Dtype::Image, 1)? {
            ColumnData::Image(images) => images.push(png),
            _ => unreachable!("slot checked the dtype"),
        }
        Ok(())
    }

    /// Finishes the current frame; every feature must have received exactly one value.
    pub fn end_frame(&mut self) -> Result<()> {
        let length = self.episode.length;
        if let Some((name, _)) = self
            .episode
            .columns
            .iter()
            .find(|(_, c)| c.frames() != length + 1)
        {
            return Err(mismatch(format!(
                "frame {length} has no value for {name:?}"
            )));
        }
        self.episode.length += 1;
        Ok(())
    }

    /// Sets an episode-level metadata value (an extra column of the episodes parquet).
    pub fn set_extra(&mut self, name: impl Into<String>, value: impl Into<ExtraValue>) {
        self.episode.extras.insert(name.into(), value.into());
    }

    /// The finished episode; fails if a frame was started but not ended.
    pub fn finish(self) -> Result<Episode> {
        let length = self.episode.length;
        if let Some((name, _)) = self
            .episode
            .columns
            .iter()
            .find(|(_, c)| c.frames() != length)
        {
            return Err(mismatch(format!(
                "frame {length} was started ({name:?}) but not ended"
            )));
        }
        Ok(self.episode)
    }

    /// The column `name`, checked to accept one more frame of `dtype` with `width` values.
    fn slot(&mut self, name: &str, dtype: Dtype, width: usize) -> Result<&mut ColumnData> {
        let feature = self
            .features
            .iter()
            .find(|f| f.name == name)
            .ok_or_else(|| mismatch(format!("{name:?} is not a feature of the dataset")))?;
        let expected_width = if dtype == Dtype::Image {
            1
        } else {
            feature.width()
        };
        if feature.dtype != dtype || width != expected_width {
            return Err(mismatch(format!(
                "{name:?} is {} x {expected_width}, but {dtype} x {width} was pushed",
                feature.dtype
            )));
        }
        let length = self.episode.length;
        let column = self
            .episode
            .columns
            .get_mut(name)
            .expect("one column per feature");
        if column.frames() != length {
            return Err(mismatch(format!(
                "{name:?} was pushed twice in frame {length}"
            )));
        }
        Ok(column)
    }
}

/// An [`DatasetError::EpisodeMismatch`] with the given reason.
fn mismatch(reason: String) -> DatasetError {
    DatasetError::EpisodeMismatch { reason }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info() -> DatasetInfo {
        DatasetInfo::new(10, None)
            .with_feature(FeatureSpec::vector("action", Dtype::Float32, 2))
            .with_feature(FeatureSpec::scalar("done", Dtype::Bool))
            .with_feature(FeatureSpec::image("cam", 2, 2))
    }

    fn push_frame(buffer: &mut EpisodeBuffer, t: usize) {
        buffer.push_f32("action", &[t as f32, -(t as f32)]).unwrap();
        buffer.push_bool("done", &[t == 1]).unwrap();
        buffer.push_image("cam", vec![t as u8]).unwrap();
        buffer.end_frame().unwrap();
    }

    #[test]
    fn buffer_collects_frames_into_columns() {
        let mut buffer = EpisodeBuffer::new(&info(), "reach");
        push_frame(&mut buffer, 0);
        push_frame(&mut buffer, 1);
        buffer.set_extra("plannable/seed", 10_000_i64);
        let episode = buffer.finish().unwrap();
        assert_eq!(episode.length, 2);
        assert_eq!(
            episode.columns["action"].as_f32(),
            Some(&[0.0, -0.0, 1.0, -1.0][..])
        );
        assert_eq!(episode.columns["done"].as_bool(), Some(&[false, true][..]));
        assert_eq!(episode.columns["cam"].frames(), 2);
        assert_eq!(episode.extras["plannable/seed"], ExtraValue::Int64(10_000));
        episode.check(&info()).unwrap();
    }

    #[test]
    fn buffer_rejects_wrong_pushes() {
        let mut buffer = EpisodeBuffer::new(&info(), "reach");
        assert!(buffer.push_f32("action", &[1.0]).is_err(), "wrong width");
        assert!(
            buffer.push_f64("action", &[1.0, 2.0]).is_err(),
            "wrong dtype"
        );
        assert!(buffer.push_f32("nope", &[1.0]).is_err(), "unknown feature");
        buffer.push_f32("action", &[1.0, 2.0]).unwrap();
        assert!(
            buffer.push_f32("action", &[1.0, 2.0]).is_err(),
            "pushed twice"
        );
        assert!(buffer.end_frame().is_err(), "missing values");
        assert!(buffer.finish().is_err(), "unfinished frame");
    }

    #[test]
    fn check_rejects_missing_and_unknown_columns() {
        let mut buffer = EpisodeBuffer::new(&info(), "reach");
        push_frame(&mut buffer, 0);
        let episode = buffer.finish().unwrap();
        let mut missing = episode.clone();
        missing.columns.remove("done");
        assert!(missing.check(&info()).is_err());
        let mut unknown = episode.clone();
        unknown
            .columns
            .insert("extra".into(), ColumnData::Image(vec![vec![]]));
        assert!(unknown.check(&info()).is_err());
        let mut short = episode;
        short.length = 2;
        assert!(short.check(&info()).is_err());
    }
}
