//! Reading and writing whole parquet files, and typed access to Arrow columns.

use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, Int32Type, Int64Type};
use arrow_array::{Array, ArrayRef, RecordBatch};
use arrow_schema::{DataType, Schema};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::metadata::{KeyValue, ParquetMetaData, RowGroupMetaData};
use parquet::file::properties::WriterProperties;
use parquet::file::statistics::Statistics;

use super::error::{io_err, DatasetError, Result};
use super::layout::replace_file;

/// A parquet file read into memory: its schema, key-value metadata and record batches.
pub(crate) struct ParquetFile {
    /// The Arrow schema of the file.
    pub schema: Arc<Schema>,
    /// The file-level key-value metadata (`huggingface`, `pandas`, ...).
    pub metadata: Vec<(String, String)>,
    /// The data.
    pub batches: Vec<RecordBatch>,
}

impl ParquetFile {
    /// The value of a key-value metadata entry.
    pub fn metadata_value(&self, key: &str) -> Option<&str> {
        self.metadata
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// The column `name` of every batch, or a [`DatasetError::MissingColumn`] naming `path`.
    pub fn column(&self, path: &Path, name: &str) -> Result<Vec<ArrayRef>> {
        if self.schema.index_of(name).is_err() {
            return Err(DatasetError::MissingColumn {
                path: path.to_path_buf(),
                column: name.to_string(),
            });
        }
        let column =
            |batch: &RecordBatch| Arc::clone(batch.column_by_name(name).expect("in schema"));
        Ok(self.batches.iter().map(column).collect())
    }
}

/// Reads a whole parquet file; a truncated or corrupt file is a [`DatasetError::Parquet`].
pub(crate) fn read_parquet(path: &Path) -> Result<ParquetFile> {
    read_parquet_where(path, None)
}

/// Reads a parquet file, skipping the row groups whose statistics show that the int64 column
/// `filter.0` never equals `filter.1` (LeRobot packs many episodes per data file).
pub(crate) fn read_parquet_where(path: &Path, filter: Option<(&str, i64)>) -> Result<ParquetFile> {
    let file = File::open(path).map_err(io_err("open", path))?;
    let file_len = file.metadata().map_err(io_err("read", path))?.len();
    // The parquet crate asserts on some corrupt metadata; a file that still
    // gets past `check_column_chunks` and panics it is an error, not a crash.
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        read_parquet_file(path, file, file_len, filter)
    }))
    .unwrap_or_else(|panic| {
        let reason = panic
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "the parquet reader failed".into());
        Err(DatasetError::Parquet {
            path: path.to_path_buf(),
            source: parquet::errors::ParquetError::General(reason),
        })
    })
}

/// Checks that every column chunk lies inside the file before the reader
/// seeks to it: the parquet crate panics on a negative offset or length and
/// would reserve whatever length a chunk claims.
fn check_column_chunks(path: &Path, metadata: &ParquetMetaData, file_len: u64) -> Result<()> {
    for (g, row_group) in metadata.row_groups().iter().enumerate() {
        for chunk in row_group.columns() {
            let start = chunk
                .dictionary_page_offset()
                .unwrap_or(chunk.data_page_offset());
            let len = chunk.compressed_size();
            let inside = start >= 0
                && chunk.data_page_offset() >= 0
                && len >= 0
                && (start as u64)
                    .checked_add(len as u64)
                    .is_some_and(|end| end <= file_len);
            if !inside {
                return Err(DatasetError::Parquet {
                    path: path.to_path_buf(),
                    source: parquet::errors::ParquetError::General(format!(
                        "row group {g}, column `{}`: its {len} bytes at offset {start} are not inside the {file_len}-byte file",
                        chunk.column_path().string()
                    )),
                });
            }
        }
    }
    Ok(())
}

fn read_parquet_file(
    path: &Path,
    file: File,
    file_len: u64,
    filter: Option<(&str, i64)>,
) -> Result<ParquetFile> {
    let parquet_err = |source| DatasetError::Parquet {
        path: path.to_path_buf(),
        source,
    };
    let mut builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(parquet_err)?;
    check_column_chunks(path, builder.metadata(), file_len)?;
    if let Some((column, value)) = filter {
        let row_groups = builder.metadata().row_groups().iter().enumerate();
        let keep = row_groups
            .filter(|(_, rg)| may_hold(rg, column, value))
            .map(|(i, _)| i)
            .collect();
        builder = builder.with_row_groups(keep);
    }
    let metadata = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .map(|kvs| {
            kvs.iter()
                .map(|kv| (kv.key.clone(), kv.value.clone().unwrap_or_default()))
                .collect()
        })
        .unwrap_or_default();
    let schema = Arc::clone(builder.schema());
    let reader = builder.build().map_err(parquet_err)?;
    let batches = reader
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| parquet_err(parquet::errors::ParquetError::ArrowError(e.to_string())))?;
    Ok(ParquetFile {
        schema,
        metadata,
        batches,
    })
}

/// Whether a row group may hold rows where the int64 column `column` equals `value`
/// (true when the column has no statistics).
fn may_hold(row_group: &RowGroupMetaData, column: &str, value: i64) -> bool {
    let chunk = row_group
        .columns()
        .iter()
        .find(|c| c.column_path().string() == column);
    match chunk.and_then(|c| c.statistics()) {
        Some(Statistics::Int64(stats)) => {
            stats.min_opt().is_none_or(|&min| min <= value)
                && stats.max_opt().is_none_or(|&max| max >= value)
        }
        _ => true,
    }
}

/// Writes `batch` durably (temporary file, fsync, rename) as a snappy-compressed parquet file
/// at `path`, with the given metadata both as parquet key-value metadata and in the embedded
/// Arrow schema (pyarrow takes `schema.metadata` from the latter), as pyarrow writes it.
pub(crate) fn write_parquet(
    path: &Path,
    batch: &RecordBatch,
    metadata: Vec<(String, String)>,
) -> Result<()> {
    let parquet_err = |source| DatasetError::ParquetWrite {
        path: path.to_path_buf(),
        source,
    };
    let schema = batch.schema().as_ref().clone().with_metadata(
        metadata
            .iter()
            .cloned()
            .collect::<std::collections::HashMap<_, _>>(),
    );
    let batch = batch
        .clone()
        .with_schema(Arc::new(schema))
        .map_err(|source| DatasetError::Arrow {
            path: path.to_path_buf(),
            source,
        })?;
    let key_values = metadata
        .into_iter()
        .map(|(k, v)| KeyValue::new(k, v))
        .collect();
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .set_key_value_metadata(Some(key_values))
        .build();
    replace_file(path, |file| {
        let mut writer =
            ArrowWriter::try_new(file, batch.schema(), Some(props)).map_err(parquet_err)?;
        writer.write(&batch).map_err(parquet_err)?;
        writer.close().map_err(parquet_err)?;
        Ok(())
    })
}

/// A [`DatasetError::ColumnType`] for `column` of `path`.
pub(crate) fn type_error(
    path: &Path,
    column: &str,
    expected: &str,
    found: &DataType,
) -> DatasetError {
    DatasetError::ColumnType {
        path: path.to_path_buf(),
        column: column.to_string(),
        expected: expected.to_string(),
        found: found.to_string(),
    }
}

/// Row `row` of an integer column (int64 or int32).
pub(crate) fn int_at(array: &dyn Array, row: usize) -> Option<i64> {
    if array.is_null(row) {
        return None;
    }
    match array.data_type() {
        DataType::Int64 => Some(array.as_primitive::<Int64Type>().value(row)),
        DataType::Int32 => Some(i64::from(array.as_primitive::<Int32Type>().value(row))),
        _ => None,
    }
}

/// Row `row` of a string column (utf8 or large utf8).
pub(crate) fn str_at(array: &dyn Array, row: usize) -> Option<&str> {
    if array.is_null(row) {
        return None;
    }
    match array.data_type() {
        DataType::Utf8 => Some(array.as_string::<i32>().value(row)),
        DataType::LargeUtf8 => Some(array.as_string::<i64>().value(row)),
        DataType::Utf8View => Some(array.as_string_view().value(row)),
        _ => None,
    }
}

/// Every number in row `row` of a (possibly nested) list column, flattened in order; integers
/// and booleans are converted to `f64`. `None` if the row is null or not numeric.
pub(crate) fn flat_numbers_at(array: &dyn Array, row: usize) -> Option<Vec<f64>> {
    if array.is_null(row) {
        return None;
    }
    match array.data_type() {
        DataType::List(_) => flat_numbers(array.as_list::<i32>().value(row).as_ref()),
        DataType::LargeList(_) => flat_numbers(array.as_list::<i64>().value(row).as_ref()),
        DataType::FixedSizeList(_, _) => {
            flat_numbers(array.as_fixed_size_list().value(row).as_ref())
        }
        _ => flat_numbers(array.slice(row, 1).as_ref()),
    }
}

/// Every number of an array, recursing into lists; `None` for other types.
fn flat_numbers(array: &dyn Array) -> Option<Vec<f64>> {
    let rows = 0..array.len();
    match array.data_type() {
        DataType::Float64 => Some(array.as_primitive::<Float64Type>().values().to_vec()),
        DataType::Float32 => Some(
            array
                .as_primitive::<Float32Type>()
                .values()
                .iter()
                .map(|&v| f64::from(v))
                .collect(),
        ),
        DataType::Int64 | DataType::Int32 => {
            rows.map(|r| int_at(array, r).map(|v| v as f64)).collect()
        }
        DataType::Boolean => Some(
            array
                .as_boolean()
                .iter()
                .map(|b| f64::from(u8::from(b.unwrap_or(false))))
                .collect(),
        ),
        DataType::List(_) | DataType::LargeList(_) | DataType::FixedSizeList(_, _) => {
            let parts: Option<Vec<Vec<f64>>> = rows.map(|r| flat_numbers_at(array, r)).collect();
            Some(parts?.concat())
        }
        _ => None,
    }
}
