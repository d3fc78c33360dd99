//! Frame data files (`data/chunk-XXX/file-YYY.parquet`): one row per frame.
//!
//! Column types follow what LeRobot writes through Hugging Face `datasets`
//! (`get_hf_features_from_features` in LeRobot's `feature_utils.py`/`utils.py`): shape `[1]`
//! features are plain scalars (`Value`), shape `[n]` features are `fixed_size_list<item>[n]`
//! (`Sequence(length=n)`), and images are `struct<bytes: binary, path: string>` (`Image()`,
//! bytes embedded). The `huggingface` key-value metadata holds the serialised `Features`, so
//! `datasets` (and the Hub viewer) decode images without LeRobot's feature list.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::{ArrowPrimitiveType, Float32Type, Float64Type, Int64Type};
use arrow_array::{
    Array, ArrayRef, BinaryArray, BooleanArray, FixedSizeListArray, Float32Array, Float64Array,
    Int64Array, RecordBatch, StringArray, StructArray,
};
use arrow_schema::{DataType, Field, Fields, Schema};

use super::episode::ColumnData;
use super::error::{DatasetError, Result};
use super::info::{Dtype, FeatureSpec};
use super::parquet_io::{int_at, read_parquet_where, type_error, write_parquet, ParquetFile};

/// The per-frame bookkeeping values LeRobot stores with every frame.
pub(crate) struct FrameIndices {
    /// `episode_index` of every row.
    pub episode_index: u64,
    /// `task_index` of every row.
    pub task_index: u64,
    /// Global `index` of the first frame.
    pub first_index: u64,
    /// Frames per second, for `timestamp = frame_index / fps`.
    pub fps: u32,
}

impl FrameIndices {
    /// The five bookkeeping columns for `length` frames, in LeRobot's order
    /// (timestamp, frame_index, episode_index, index, task_index).
    pub(crate) fn columns(&self, length: usize) -> Vec<ColumnData> {
        let int = |values: Vec<i64>| ColumnData::Int64 { width: 1, values };
        let frames = 0..length as i64;
        let timestamp = frames
            .clone()
            .map(|t| (t as f64 / f64::from(self.fps)) as f32)
            .collect();
        vec![
            ColumnData::Float32 {
                width: 1,
                values: timestamp,
            },
            int(frames.clone().collect()),
            int(vec![self.episode_index as i64; length]),
            int(frames.map(|t| self.first_index as i64 + t).collect()),
            int(vec![self.task_index as i64; length]),
        ]
    }
}

/// The Arrow element type of a numeric dtype (bool; images and videos never get here).
fn element_type(dtype: Dtype) -> DataType {
    match dtype {
        Dtype::Float32 => DataType::Float32,
        Dtype::Float64 => DataType::Float64,
        Dtype::Int64 => DataType::Int64,
        Dtype::Bool | Dtype::Image | Dtype::Video => DataType::Boolean,
    }
}

/// The fields of the Hugging Face `Image()` struct.
fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

/// The Arrow type LeRobot (through `datasets`) uses for a feature.
pub(crate) fn arrow_type(feature: &FeatureSpec) -> DataType {
    match (feature.dtype, feature.width()) {
        (Dtype::Image, _) => DataType::Struct(image_fields()),
        (dtype, 1) => element_type(dtype),
        (dtype, width) => DataType::FixedSizeList(
            Arc::new(Field::new_list_field(element_type(dtype), true)),
            width as i32,
        ),
    }
}

/// The serialised `datasets` feature of one column (`Value`, `Sequence` or `Image`).
fn hf_feature_json(feature: &FeatureSpec) -> serde_json::Value {
    let value = |dtype: Dtype| serde_json::json!({"dtype": dtype.to_string(), "_type": "Value"});
    match (feature.dtype, feature.width()) {
        (Dtype::Image, _) => serde_json::json!({"_type": "Image"}),
        (dtype, 1) => value(dtype),
        (dtype, width) => {
            serde_json::json!({"feature": value(dtype), "length": width, "_type": "Sequence"})
        }
    }
}

/// The `huggingface` schema metadata: `{"info": {"features": {...}}}` with features in column order.
pub(crate) fn hf_metadata(features: &[FeatureSpec]) -> String {
    let entries: Vec<String> = features
        .iter()
        .map(|f| {
            format!(
                "{}: {}",
                serde_json::Value::from(f.name.as_str()),
                hf_feature_json(f)
            )
        })
        .collect();
    format!("{{\"info\": {{\"features\": {{{}}}}}}}", entries.join(", "))
}

/// Converts one column to an Arrow array of the feature's Arrow type.
fn to_array(column: &ColumnData) -> ArrayRef {
    let width = column.width();
    let flat: ArrayRef = match column {
        ColumnData::Float32 { values, .. } => Arc::new(Float32Array::from(values.clone())),
        ColumnData::Float64 { values, .. } => Arc::new(Float64Array::from(values.clone())),
        ColumnData::Int64 { values, .. } => Arc::new(Int64Array::from(values.clone())),
        ColumnData::Bool { values, .. } => Arc::new(BooleanArray::from(values.clone())),
        ColumnData::Image(images) => {
            let bytes = BinaryArray::from_iter_values(images.iter());
            let paths = StringArray::new_null(images.len());
            let arrays: Vec<ArrayRef> = vec![Arc::new(bytes), Arc::new(paths)];
            return Arc::new(StructArray::new(image_fields(), arrays, None));
        }
    };
    if width == 1 {
        return flat;
    }
    let item = Arc::new(Field::new_list_field(flat.data_type().clone(), true));
    Arc::new(FixedSizeListArray::new(item, width as i32, flat, None))
}

/// Writes one episode's frames to `path`: every feature (the dataset's own, then the
/// bookkeeping columns) with its column, in column order.
pub(crate) fn write_data_file(path: &Path, columns: &[(&FeatureSpec, &ColumnData)]) -> Result<()> {
    let fields: Vec<Field> = columns
        .iter()
        .map(|(f, _)| Field::new(f.name.as_str(), arrow_type(f), true))
        .collect();
    let arrays: Vec<ArrayRef> = columns.iter().map(|(_, c)| to_array(c)).collect();
    let batch = RecordBatch::try_new(Arc::new(Schema::new(fields)), arrays).map_err(|source| {
        DatasetError::Arrow {
            path: path.to_path_buf(),
            source,
        }
    })?;
    let features: Vec<FeatureSpec> = columns.iter().map(|(f, _)| (*f).clone()).collect();
    let metadata = vec![("huggingface".to_string(), hf_metadata(&features))];
    write_parquet(path, &batch, metadata)
}

/// Reads the rows of episode `episode_index` from a data file: every stored feature of
/// `features` (videos, which live in MP4 files, are skipped), checking `length` rows were found.
pub(crate) fn read_episode_rows(
    path: &Path,
    features: &[FeatureSpec],
    episode_index: u64,
    length: u64,
) -> Result<BTreeMap<String, ColumnData>> {
    let file = read_parquet_where(path, Some(("episode_index", episode_index as i64)))?;
    let stored: Vec<&FeatureSpec> = features
        .iter()
        .filter(|f| f.dtype != Dtype::Video)
        .collect();
    let (start, rows) = episode_rows(path, &file, episode_index)?;
    if rows as u64 != length {
        return Err(DatasetError::Inconsistent {
            path: path.to_path_buf(),
            reason: format!(
                "it holds {rows} frames of episode {episode_index}, but its metadata says {length}"
            ),
        });
    }
    let mut out = BTreeMap::new();
    for feature in stored {
        let mut column = ColumnData::empty_for(feature);
        let mut batch_start = 0;
        for array in file.column(path, &feature.name)? {
            let (offset, len) = overlap(start, rows, batch_start, array.len());
            if len > 0 {
                append(
                    &mut column,
                    array.slice(offset, len).as_ref(),
                    feature,
                    path,
                )?;
            }
            batch_start += array.len();
        }
        out.insert(feature.name.clone(), column);
    }
    Ok(out)
}

/// The first row and the number of rows of one episode in a data file; LeRobot stores an
/// episode's rows contiguously.
fn episode_rows(path: &Path, file: &ParquetFile, episode_index: u64) -> Result<(usize, usize)> {
    let mut found: Option<(usize, usize)> = None;
    let mut rows = 0;
    let mut row = 0;
    for array in file.column(path, "episode_index")? {
        for i in 0..array.len() {
            if int_at(array.as_ref(), i) == Some(episode_index as i64) {
                let (first, _) = found.unwrap_or((row, row));
                found = Some((first, row));
                rows += 1;
            }
            row += 1;
        }
    }
    match found {
        None => Ok((0, 0)),
        Some((first, last)) if last - first + 1 == rows => Ok((first, rows)),
        Some(_) => Err(DatasetError::Inconsistent {
            path: path.to_path_buf(),
            reason: format!("the rows of episode {episode_index} are not contiguous"),
        }),
    }
}

/// The part of rows `[start, start + rows)` inside a batch of `batch_len` rows starting at
/// `batch_start`, as an offset into the batch and a length (zero if they do not overlap).
fn overlap(start: usize, rows: usize, batch_start: usize, batch_len: usize) -> (usize, usize) {
    let low = start.max(batch_start);
    let high = (start + rows).min(batch_start + batch_len);
    match high > low {
        true => (low - batch_start, high - low),
        false => (0, 0),
    }
}

/// Appends the values of `array` (rows of `feature`) to `column`, checking the Arrow type.
fn append(
    column: &mut ColumnData,
    array: &dyn Array,
    feature: &FeatureSpec,
    path: &Path,
) -> Result<()> {
    let expected = arrow_type(feature).to_string();
    let wrong_type = || type_error(path, &feature.name, &expected, array.data_type());
    let image_bytes = array
        .as_struct_opt()
        .and_then(|s| s.column_by_name("bytes"));
    if array.null_count() > 0 || image_bytes.is_some_and(|b| b.null_count() > 0) {
        return Err(DatasetError::Inconsistent {
            path: path.to_path_buf(),
            reason: format!(
                "column {:?} has missing values (null cells or images without embedded bytes)",
                feature.name
            ),
        });
    }
    match column {
        ColumnData::Float32 { width, values } => extend_float(values, array, *width),
        ColumnData::Float64 { width, values } => extend_float(values, array, *width),
        ColumnData::Int64 { width, values } => extend_primitive::<Int64Type>(values, array, *width),
        ColumnData::Bool { width, values } => extend_bool(values, array, *width),
        ColumnData::Image(images) => extend_images(images, array),
    }
    .ok_or_else(wrong_type)
}

/// The flat child values of a list-like array whose rows all have `width` entries (or the
/// array itself when `width == 1` and it is not a list).
fn list_values(array: &dyn Array, width: usize) -> Option<ArrayRef> {
    match array.data_type() {
        DataType::FixedSizeList(_, size) if *size as usize == width => {
            let list = array.as_fixed_size_list();
            Some(
                list.values()
                    .slice(list.value_offset_at(0), list.len() * width),
            )
        }
        DataType::List(_) => {
            let list = array.as_list::<i32>();
            let offsets = list.value_offsets();
            let (first, last) = (offsets[0] as usize, offsets[list.len()] as usize);
            let uniform = offsets.windows(2).all(|w| (w[1] - w[0]) as usize == width);
            uniform.then(|| list.values().slice(first, last - first))
        }
        _ if width == 1 => Some(array.slice(0, array.len())),
        _ => None,
    }
}

/// Appends a primitive (or list of primitive) array's values.
fn extend_primitive<T: ArrowPrimitiveType>(
    out: &mut Vec<T::Native>,
    array: &dyn Array,
    width: usize,
) -> Option<()> {
    let values = list_values(array, width)?;
    let values = values.as_primitive_opt::<T>()?;
    out.extend_from_slice(values.values());
    Some(())
}

/// Appends a float32 or float64 (or list of them) array's values, converted to `F` (datasets
/// written by others sometimes store float64 where `meta/info.json` declares float32).
fn extend_float<F: FromFloat>(out: &mut Vec<F>, array: &dyn Array, width: usize) -> Option<()> {
    let values = list_values(array, width)?;
    if let Some(v) = values.as_primitive_opt::<Float32Type>() {
        out.extend(v.values().iter().map(|&x| F::from_f32(x)));
    } else {
        let v = values.as_primitive_opt::<Float64Type>()?;
        out.extend(v.values().iter().map(|&x| F::from_f64(x)));
    }
    Some(())
}

/// Conversion of stored float values to a column's element type.
trait FromFloat {
    fn from_f32(x: f32) -> Self;
    fn from_f64(x: f64) -> Self;
}

impl FromFloat for f32 {
    fn from_f32(x: f32) -> Self {
        x
    }
    fn from_f64(x: f64) -> Self {
        x as f32
    }
}

impl FromFloat for f64 {
    fn from_f32(x: f32) -> Self {
        f64::from(x)
    }
    fn from_f64(x: f64) -> Self {
        x
    }
}

/// Appends a boolean (or list of boolean) array's values.
fn extend_bool(out: &mut Vec<bool>, array: &dyn Array, width: usize) -> Option<()> {
    let values = list_values(array, width)?;
    out.extend(values.as_boolean_opt()?.values().iter());
    Some(())
}

/// Appends the PNG bytes of an `Image()` struct array.
fn extend_images(out: &mut Vec<Vec<u8>>, array: &dyn Array) -> Option<()> {
    let bytes = array.as_struct_opt()?.column_by_name("bytes")?;
    match bytes.data_type() {
        DataType::Binary => out.extend(
            bytes
                .as_binary::<i32>()
                .iter()
                .map(|b| b.unwrap_or_default().to_vec()),
        ),
        DataType::LargeBinary => out.extend(
            bytes
                .as_binary::<i64>()
                .iter()
                .map(|b| b.unwrap_or_default().to_vec()),
        ),
        _ => return None,
    }
    Some(())
}
