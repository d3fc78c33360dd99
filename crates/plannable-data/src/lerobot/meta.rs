//! Episode metadata (`meta/episodes/chunk-XXX/file-YYY.parquet`) and the task table
//! (`meta/tasks.parquet`).
//!
//! The episodes files have the columns LeRobot's `LeRobotDatasetMetadata.save_episode` and
//! `_save_episode_metadata` (`dataset_metadata.py`) write through `pa.Table.from_pydict`, in
//! that order: `episode_index`, `tasks` (`list<string>`), `length`, `data/chunk_index`,
//! `data/file_index`, `dataset_from_index`, `dataset_to_index`, `stats/<feature>/<stat>`
//! (`list<double>`, `list<list<list<double>>>` for images, `count` as `list<int64>`),
//! `meta/episodes/chunk_index`, `meta/episodes/file_index`; then this crate's extra columns.
//! There is no `huggingface` metadata in these files (LeRobot writes none either).
//!
//! The task table is what `pandas.DataFrame({"task_index": ...}, index=tasks).to_parquet()`
//! produces (LeRobot's `write_tasks`), with the index named `task`: columns `task_index`
//! (int64) and `task` (string) plus `pandas` metadata marking `task` as the index, so that
//! `pd.read_parquet` gives LeRobot a frame indexed by task string (`load_tasks`).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type};
use arrow_array::{
    Array, ArrayRef, BooleanArray, Float64Array, Int64Array, ListArray, RecordBatch, StringArray,
};
use arrow_buffer::OffsetBuffer;
use arrow_schema::{DataType, Field, Schema};

use super::episode::ExtraValue;
use super::error::{DatasetError, Result};
use super::parquet_io::{
    flat_numbers_at, int_at, read_parquet, str_at, write_parquet, ParquetFile,
};
use super::stats::FeatureStats;

/// What the dataset records about one complete episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeMeta {
    /// The episode's index: the number of episodes before it.
    pub episode_index: u64,
    /// The tasks performed (one for episodes written here).
    pub tasks: Vec<String>,
    /// The number of frames.
    pub length: u64,
    /// The chunk of the data file holding the episode's frames.
    pub data_chunk_index: u64,
    /// The data file (within its chunk) holding the episode's frames.
    pub data_file_index: u64,
    /// Global `index` of the first frame.
    pub dataset_from_index: u64,
    /// One past the global `index` of the last frame.
    pub dataset_to_index: u64,
    /// The chunk of the episodes-metadata file holding this record.
    pub meta_chunk_index: u64,
    /// The episodes-metadata file (within its chunk) holding this record.
    pub meta_file_index: u64,
    /// Per-feature statistics of the episode, including the bookkeeping columns.
    pub stats: BTreeMap<String, FeatureStats>,
    /// Extra episode-level columns (e.g. `"plannable/seed"`).
    pub extras: BTreeMap<String, ExtraValue>,
}

/// The required integer columns of an episodes file, in LeRobot's order.
const INDEX_COLUMNS: [&str; 6] = [
    "episode_index",
    "length",
    "data/chunk_index",
    "data/file_index",
    "dataset_from_index",
    "dataset_to_index",
];

/// The columns locating an episode's own metadata record.
const META_LOCATION_COLUMNS: [&str; 2] = ["meta/episodes/chunk_index", "meta/episodes/file_index"];

/// A column of `list<item>` built from one flat value array and per-row lengths.
fn list_array(item: ArrayRef, lengths: impl IntoIterator<Item = usize>) -> ArrayRef {
    let field = Arc::new(Field::new_list_field(item.data_type().clone(), true));
    Arc::new(ListArray::new(
        field,
        OffsetBuffer::from_lengths(lengths),
        item,
        None,
    ))
}

/// A stats column: one vector per row, nested `[n, 1, 1]` when `image`.
fn stats_array(rows: &[&[f64]], image: bool) -> ArrayRef {
    let flat: Vec<f64> = rows.iter().flat_map(|r| r.iter().copied()).collect();
    let total = flat.len();
    let values: ArrayRef = Arc::new(Float64Array::from(flat));
    let lengths = rows.iter().map(|r| r.len());
    if !image {
        return list_array(values, lengths);
    }
    let innermost = list_array(values, std::iter::repeat_n(1, total));
    let middle = list_array(innermost, std::iter::repeat_n(1, total));
    list_array(middle, lengths)
}

/// The extra columns of `episodes`: name -> one value (or null) per row; a name must keep one type.
fn extra_arrays(episodes: &[EpisodeMeta]) -> Result<Vec<(String, ArrayRef)>> {
    let mut names: Vec<&String> = episodes.iter().flat_map(|e| e.extras.keys()).collect();
    names.sort();
    names.dedup();
    names
        .into_iter()
        .map(|name| {
            let values: Vec<Option<&ExtraValue>> =
                episodes.iter().map(|e| e.extras.get(name)).collect();
            extra_array(name, &values).map(|array| (name.clone(), array))
        })
        .collect()
}

/// One extra column; all non-null values must have the type of the first one.
fn extra_array(name: &str, values: &[Option<&ExtraValue>]) -> Result<ArrayRef> {
    let first = values
        .iter()
        .flatten()
        .next()
        .expect("a name comes from some row");
    let conflict = values
        .iter()
        .flatten()
        .find(|v| v.type_name() != first.type_name());
    if let Some(other) = conflict {
        return Err(DatasetError::EpisodeMismatch {
            reason: format!(
                "extra {name:?} is {} in one episode and {} in another",
                first.type_name(),
                other.type_name()
            ),
        });
    }
    let array: ArrayRef = match first {
        ExtraValue::String(_) => Arc::new(StringArray::from_iter(values.iter().map(|v| match v {
            Some(ExtraValue::String(s)) => Some(s.as_str()),
            _ => None,
        }))),
        ExtraValue::Int64(_) => Arc::new(Int64Array::from_iter(values.iter().map(|v| match v {
            Some(ExtraValue::Int64(i)) => Some(*i),
            _ => None,
        }))),
        ExtraValue::Bool(_) => Arc::new(BooleanArray::from_iter(values.iter().map(|v| match v {
            Some(ExtraValue::Bool(b)) => Some(*b),
            _ => None,
        }))),
        ExtraValue::Float64(_) => {
            Arc::new(Float64Array::from_iter(values.iter().map(|v| match v {
                Some(ExtraValue::Float64(f)) => Some(*f),
                _ => None,
            })))
        }
    };
    Ok(array)
}

/// The stats columns of `episodes`, for features in `feature_order` (image features nested).
fn stats_arrays(
    path: &Path,
    episodes: &[EpisodeMeta],
    feature_order: &[(String, bool)],
) -> Result<Vec<(String, ArrayRef)>> {
    let mut columns = Vec::new();
    for (feature, image) in feature_order {
        let per_row: Vec<&FeatureStats> = episodes
            .iter()
            .map(|e| {
                e.stats
                    .get(feature)
                    .ok_or_else(|| DatasetError::Inconsistent {
                        path: path.to_path_buf(),
                        reason: format!(
                            "episode {} has no statistics of {feature:?}",
                            e.episode_index
                        ),
                    })
            })
            .collect::<Result<_>>()?;
        for (name, _) in per_row[0].named_vectors() {
            let rows: Vec<&[f64]> = per_row
                .iter()
                .map(|s| {
                    s.named_vectors()
                        .into_iter()
                        .find(|(n, _)| *n == name)
                        .map_or(&[][..], |(_, v)| v)
                })
                .collect();
            columns.push((
                format!("stats/{feature}/{name}"),
                stats_array(&rows, *image),
            ));
            if name == "std" {
                let counts: ArrayRef = Arc::new(Int64Array::from_iter_values(
                    per_row.iter().map(|s| s.count as i64),
                ));
                columns.push((
                    format!("stats/{feature}/count"),
                    list_array(counts, vec![1; per_row.len()]),
                ));
            }
        }
    }
    Ok(columns)
}

/// Writes the episodes-metadata file `path` holding `episodes` (in order); `feature_order`
/// lists every feature with statistics and whether it is an image.
pub(crate) fn write_episodes_file(
    path: &Path,
    episodes: &[EpisodeMeta],
    feature_order: &[(String, bool)],
) -> Result<()> {
    let int_column = |get: &dyn Fn(&EpisodeMeta) -> u64| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values(
            episodes.iter().map(|e| get(e) as i64),
        ))
    };
    let tasks = StringArray::from_iter_values(episodes.iter().flat_map(|e| e.tasks.iter()));
    let mut columns: Vec<(String, ArrayRef)> = vec![
        ("episode_index".into(), int_column(&|e| e.episode_index)),
        (
            "tasks".into(),
            list_array(Arc::new(tasks), episodes.iter().map(|e| e.tasks.len())),
        ),
        ("length".into(), int_column(&|e| e.length)),
        (
            "data/chunk_index".into(),
            int_column(&|e| e.data_chunk_index),
        ),
        ("data/file_index".into(), int_column(&|e| e.data_file_index)),
        (
            "dataset_from_index".into(),
            int_column(&|e| e.dataset_from_index),
        ),
        (
            "dataset_to_index".into(),
            int_column(&|e| e.dataset_to_index),
        ),
    ];
    columns.extend(stats_arrays(path, episodes, feature_order)?);
    columns.push((
        META_LOCATION_COLUMNS[0].into(),
        int_column(&|e| e.meta_chunk_index),
    ));
    columns.push((
        META_LOCATION_COLUMNS[1].into(),
        int_column(&|e| e.meta_file_index),
    ));
    columns.extend(extra_arrays(episodes)?);
    write_table(path, columns, Vec::new())
}

/// Writes named columns as one parquet file with the given key-value metadata.
fn write_table(
    path: &Path,
    columns: Vec<(String, ArrayRef)>,
    metadata: Vec<(String, String)>,
) -> Result<()> {
    let fields: Vec<Field> = columns
        .iter()
        .map(|(name, array)| Field::new(name.as_str(), array.data_type().clone(), true))
        .collect();
    let arrays = columns.into_iter().map(|(_, array)| array).collect();
    let batch = RecordBatch::try_new(Arc::new(Schema::new(fields)), arrays).map_err(|source| {
        DatasetError::Arrow {
            path: path.to_path_buf(),
            source,
        }
    })?;
    write_parquet(path, &batch, metadata)
}

/// Reads every episode record of an episodes-metadata file at `meta/episodes/chunk-C/file-F.parquet`.
pub(crate) fn read_episodes_file(
    path: &Path,
    chunk_index: u64,
    file_index: u64,
) -> Result<Vec<EpisodeMeta>> {
    let file = read_parquet(path)?;
    let mut integer_columns = Vec::new();
    for name in INDEX_COLUMNS {
        integer_columns.push(file.column(path, name)?);
    }
    let tasks = file.column(path, "tasks")?;
    let mut episodes = Vec::new();
    for (b, batch) in file.batches.iter().enumerate() {
        for row in 0..batch.num_rows() {
            let get =
                |c: usize| integer_at(path, INDEX_COLUMNS[c], integer_columns[c][b].as_ref(), row);
            let location = |c: &str| {
                batch
                    .column_by_name(c)
                    .and_then(|a| int_at(a.as_ref(), row))
            };
            episodes.push(EpisodeMeta {
                episode_index: get(0)?,
                tasks: tasks_at(path, tasks[b].as_ref(), row)?,
                length: get(1)?,
                data_chunk_index: get(2)?,
                data_file_index: get(3)?,
                dataset_from_index: get(4)?,
                dataset_to_index: get(5)?,
                meta_chunk_index: location(META_LOCATION_COLUMNS[0])
                    .map_or(chunk_index, |v| v as u64),
                meta_file_index: location(META_LOCATION_COLUMNS[1])
                    .map_or(file_index, |v| v as u64),
                stats: stats_at(batch, row),
                extras: extras_at(batch, row),
            });
        }
    }
    Ok(episodes)
}

/// A non-negative integer cell, or an error naming the file and column.
fn integer_at(path: &Path, column: &str, array: &dyn Array, row: usize) -> Result<u64> {
    match int_at(array, row) {
        Some(v) if v >= 0 => Ok(v as u64),
        _ => Err(DatasetError::ColumnType {
            path: path.to_path_buf(),
            column: column.to_string(),
            expected: "non-null, non-negative int64".into(),
            found: format!("{} (value in row {row} unusable)", array.data_type()),
        }),
    }
}

/// The task strings of one row of the `tasks` column.
fn tasks_at(path: &Path, array: &dyn Array, row: usize) -> Result<Vec<String>> {
    let wrong = || DatasetError::ColumnType {
        path: path.to_path_buf(),
        column: "tasks".into(),
        expected: "list<string>".into(),
        found: array.data_type().to_string(),
    };
    let values = match array.data_type() {
        DataType::List(_) => array.as_list::<i32>().value(row),
        DataType::LargeList(_) => array.as_list::<i64>().value(row),
        _ => return Err(wrong()),
    };
    (0..values.len())
        .map(|i| {
            str_at(values.as_ref(), i)
                .map(str::to_string)
                .ok_or_else(wrong)
        })
        .collect()
}

/// The `stats/<feature>/<stat>` cells of one row, grouped per feature.
fn stats_at(batch: &RecordBatch, row: usize) -> BTreeMap<String, FeatureStats> {
    let mut named: BTreeMap<String, (u64, BTreeMap<String, Vec<f64>>)> = BTreeMap::new();
    for (field, array) in batch.schema().fields().iter().zip(batch.columns()) {
        let Some((feature, stat)) = field
            .name()
            .strip_prefix("stats/")
            .and_then(|s| s.rsplit_once('/'))
        else {
            continue;
        };
        let Some(values) = flat_numbers_at(array.as_ref(), row) else {
            continue;
        };
        let entry = named.entry(feature.to_string()).or_default();
        match stat {
            "count" => entry.0 = values.first().map_or(0, |&c| c as u64),
            _ => {
                entry.1.insert(stat.to_string(), values);
            }
        }
    }
    named
        .into_iter()
        .filter_map(|(feature, (count, stats))| {
            FeatureStats::from_named(count, stats).map(|s| (feature, s))
        })
        .collect()
}

/// The extra cells of one row: every column that is not standard, not a statistic, and has a
/// scalar type (string, integer, boolean or float); nulls are left out.
fn extras_at(batch: &RecordBatch, row: usize) -> BTreeMap<String, ExtraValue> {
    let standard = |name: &str| {
        INDEX_COLUMNS.contains(&name)
            || META_LOCATION_COLUMNS.contains(&name)
            || name == "tasks"
            || name.starts_with("stats/")
    };
    let mut extras = BTreeMap::new();
    for (field, array) in batch.schema().fields().iter().zip(batch.columns()) {
        if standard(field.name()) || array.is_null(row) {
            continue;
        }
        let value = match array.data_type() {
            DataType::Boolean => Some(ExtraValue::Bool(array.as_boolean().value(row))),
            DataType::Float64 => Some(ExtraValue::Float64(
                array.as_primitive::<Float64Type>().value(row),
            )),
            DataType::Float32 => Some(ExtraValue::Float64(f64::from(
                array.as_primitive::<Float32Type>().value(row),
            ))),
            _ => int_at(array.as_ref(), row)
                .map(ExtraValue::Int64)
                .or_else(|| str_at(array.as_ref(), row).map(|s| ExtraValue::String(s.to_string()))),
        };
        if let Some(value) = value {
            extras.insert(field.name().clone(), value);
        }
    }
    extras
}

/// The `pandas` metadata marking the `task` column as the frame's index (as pandas 2 writes it).
const TASKS_PANDAS_METADATA: &str = r#"{"index_columns": ["task"], "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}], "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null}, {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}], "creator": {"library": "plannable", "version": "0.1"}}"#;

/// Writes `meta/tasks.parquet`: task `i` of `tasks` has `task_index == i`.
pub(crate) fn write_tasks_file(path: &Path, tasks: &[String]) -> Result<()> {
    let columns: Vec<(String, ArrayRef)> = vec![
        (
            "task_index".into(),
            Arc::new(Int64Array::from_iter_values(0..tasks.len() as i64)),
        ),
        (
            "task".into(),
            Arc::new(StringArray::from_iter_values(tasks)),
        ),
    ];
    let metadata = vec![("pandas".to_string(), TASKS_PANDAS_METADATA.to_string())];
    write_table(path, columns, metadata)
}

/// Reads `meta/tasks.parquet` into a list indexed by `task_index`; the task text is the pandas
/// index column (`task`, or `__index_level_0__` when LeRobot left the index unnamed).
pub(crate) fn read_tasks_file(path: &Path) -> Result<Vec<String>> {
    let file = read_parquet(path)?;
    let text_column = task_text_column(&file);
    let indices = file.column(path, "task_index")?;
    let texts = file.column(path, &text_column)?;
    let mut tasks: BTreeMap<u64, String> = BTreeMap::new();
    for (index_array, text_array) in indices.iter().zip(&texts) {
        for row in 0..index_array.len() {
            let index = integer_at(path, "task_index", index_array.as_ref(), row)?;
            let text =
                str_at(text_array.as_ref(), row).ok_or_else(|| DatasetError::ColumnType {
                    path: path.to_path_buf(),
                    column: text_column.clone(),
                    expected: "non-null string".into(),
                    found: text_array.data_type().to_string(),
                })?;
            tasks.insert(index, text.to_string());
        }
    }
    if tasks.keys().copied().ne(0..tasks.len() as u64) {
        return Err(DatasetError::Inconsistent {
            path: path.to_path_buf(),
            reason: "task_index values are not 0, 1, 2, ... without gaps".into(),
        });
    }
    Ok(tasks.into_values().collect())
}

/// The name of the column holding task strings: the pandas index column if declared.
fn task_text_column(file: &ParquetFile) -> String {
    let declared = file
        .metadata_value("pandas")
        .and_then(|m| serde_json::from_str::<serde_json::Value>(m).ok())
        .and_then(|m| m["index_columns"][0].as_str().map(str::to_string));
    declared
        .filter(|c| file.schema.index_of(c).is_ok())
        .or_else(|| {
            ["task", "__index_level_0__"]
                .into_iter()
                .find(|c| file.schema.index_of(c).is_ok())
                .map(str::to_string)
        })
        .unwrap_or_else(|| "task".to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(value: f64, width: usize) -> FeatureStats {
        FeatureStats {
            min: vec![value; width],
            max: vec![value + 1.0; width],
            mean: vec![value + 0.5; width],
            std: vec![0.5; width],
            count: 3,
            quantiles: [("q50".to_string(), vec![value; width])].into(),
        }
    }

    fn episode(index: u64, extras: BTreeMap<String, ExtraValue>) -> EpisodeMeta {
        EpisodeMeta {
            episode_index: index,
            tasks: vec![format!("task {index}")],
            length: 3,
            data_chunk_index: 0,
            data_file_index: index,
            dataset_from_index: 3 * index,
            dataset_to_index: 3 * index + 3,
            meta_chunk_index: 0,
            meta_file_index: 0,
            stats: [
                ("cam".to_string(), stats(0.25, 3)),
                ("x".to_string(), stats(index as f64, 2)),
            ]
            .into(),
            extras,
        }
    }

    #[test]
    fn episodes_file_round_trips_with_nullable_extras() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("file-000.parquet");
        let first = episode(
            0,
            [("plannable/seed".to_string(), ExtraValue::Int64(10_000))].into(),
        );
        let second = episode(
            1,
            [("plannable/mode".to_string(), ExtraValue::from("expert"))].into(),
        );
        let order = vec![("x".to_string(), false), ("cam".to_string(), true)];
        write_episodes_file(&path, &[first.clone(), second.clone()], &order).unwrap();
        let read = read_episodes_file(&path, 0, 0).unwrap();
        assert_eq!(read, vec![first, second]);
    }

    #[test]
    fn conflicting_extra_types_are_rejected() {
        let dir = tempfile::tempdir().unwrap();
        let a = episode(0, [("k".to_string(), ExtraValue::Int64(1))].into());
        let b = episode(1, [("k".to_string(), ExtraValue::Bool(true))].into());
        let err = write_episodes_file(&dir.path().join("f.parquet"), &[a, b], &[]).unwrap_err();
        assert!(err.to_string().contains("\"k\""), "{err}");
    }

    #[test]
    fn tasks_file_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("tasks.parquet");
        let tasks = vec!["reach the puck".to_string(), "open the drawer".to_string()];
        write_tasks_file(&path, &tasks).unwrap();
        assert_eq!(read_tasks_file(&path).unwrap(), tasks);
    }
}
