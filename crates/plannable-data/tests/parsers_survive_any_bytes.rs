//! Every file of a LeRobot dataset and of a latent cache comes from outside
//! (another machine, another tool, a disk that filled up): opening a dataset
//! or a cache, and reading its episodes, returns an error or data for any
//! bytes in any one of its files, and never panics, hangs or allocates more
//! than the bytes warrant. Each property replaces one file of a valid folder,
//! written by the crate's own writers, with arbitrary bytes, a truncation or
//! an edit of it, or (for JSON) valid JSON of the wrong shape. Cases per
//! property: `PROPTEST_CASES` or 2,000 (docs/architecture.md, "Parsers of
//! outside bytes").

#[path = "../../plannable-core/tests/support/outside_bytes.rs"]
mod outside_bytes;
#[path = "../../plannable-core/tests/support/wrong_json.rs"]
mod wrong_json;

use plannable_data::latents::{
    CacheManifest, EpisodeEntry, LatentCache, LatentCacheWriter, LatentDtype, LatentEpisode, Split,
    INDEX_FILE, MANIFEST_FILE, STATS_FILE,
};
use plannable_data::lerobot::{
    decode_png_rgb, encode_png_rgb, DatasetInfo, Dtype, EpisodeBuffer, FeatureSpec, LeRobotDataset,
    LeRobotWriter,
};
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A valid folder, written once, and the bytes of each of its files.
struct Example {
    _dir: tempfile::TempDir,
    root: PathBuf,
}

impl Example {
    fn bytes(&self, file: &str) -> Vec<u8> {
        std::fs::read(self.root.join(file)).unwrap()
    }

    fn json(&self, file: &str) -> serde_json::Value {
        serde_json::from_slice(&self.bytes(file)).unwrap()
    }
}

/// Copies every file under `from` into `to`.
fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_tree(&entry.path(), &target);
        } else if !entry.file_name().to_string_lossy().ends_with(".lock") {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

thread_local! {
    /// Per test thread: a scratch folder for copies of the examples.
    static SCRATCH: tempfile::TempDir = outside_bytes::scratch_dir();
}

/// A fresh copy of `example` (named `name` in this thread's scratch folder)
/// with `file` replaced by `bytes`.
fn copy_with(example: &Example, name: &str, file: &str, bytes: &[u8]) -> PathBuf {
    let root = SCRATCH.with(|d| d.path().join(name));
    if !root.exists() {
        copy_tree(&example.root, &root);
    }
    for f in LEROBOT_FILES.iter().chain(CACHE_FILES) {
        let (from, to) = (example.root.join(f), root.join(f));
        if from.exists() {
            std::fs::copy(from, to).unwrap();
        }
    }
    std::fs::write(root.join(file), bytes).unwrap();
    root
}

// --- LeRobot datasets ------------------------------------------------------

const INFO: &str = "meta/info.json";
const STATS: &str = "meta/stats.json";
const TASKS: &str = "meta/tasks.parquet";
const EPISODES: &str = "meta/episodes/chunk-000/file-000.parquet";
const PLANNABLE: &str = "meta/plannable.json";
const DATA: &str = "data/chunk-000/file-001.parquet";
const LEROBOT_FILES: &[&str] = &[INFO, STATS, TASKS, EPISODES, PLANNABLE, DATA];

fn lerobot_info() -> DatasetInfo {
    DatasetInfo::new(10, Some("sawyer".into()))
        .with_feature(FeatureSpec::image("observation.image", 2, 2))
        .with_feature(FeatureSpec::vector("observation.state", Dtype::Float32, 3))
        .with_feature(FeatureSpec::vector("action", Dtype::Float32, 2))
        .with_feature(FeatureSpec::scalar("next.success", Dtype::Bool))
        .with_plannable(serde_json::json!({"render": {"size": 2}, "seed_base": 10000}))
}

/// A dataset of two episodes (three frames each) of two tasks.
fn lerobot() -> &'static Example {
    static EXAMPLE: OnceLock<Example> = OnceLock::new();
    EXAMPLE.get_or_init(|| {
        let dir = outside_bytes::scratch_dir();
        let root = dir.path().join("dataset");
        let info = lerobot_info();
        let mut writer = LeRobotWriter::create(&root, info.clone()).unwrap();
        for (e, task) in ["reach", "push"].into_iter().enumerate() {
            let mut buffer = EpisodeBuffer::new(&info, task);
            for t in 0..3 {
                let rgb: Vec<u8> = (0..12).map(|i| (i * 20 + t * 7 + e) as u8).collect();
                buffer
                    .push_image("observation.image", encode_png_rgb(2, 2, &rgb).unwrap())
                    .unwrap();
                buffer
                    .push_f32("observation.state", &[t as f32, 0.5, -1.0])
                    .unwrap();
                buffer.push_f32("action", &[0.25, e as f32]).unwrap();
                buffer.push_bool("next.success", &[t == 2]).unwrap();
                buffer.end_frame().unwrap();
            }
            writer.write_episode(&buffer.finish().unwrap()).unwrap();
        }
        drop(writer);
        let example = Example { _dir: dir, root };
        for f in LEROBOT_FILES {
            assert!(example.root.join(f).is_file(), "the example has {f}");
        }
        example
    })
}

/// Opens the dataset and reads every episode it lists; any result but a panic passes.
fn read_dataset(root: &Path) {
    if let Ok(dataset) = LeRobotDataset::open(root) {
        for e in 0..dataset.episodes().len() as u64 + 1 {
            if let Ok(data) = dataset.read_episode(e) {
                if let Some(images) = data.column("observation.image").and_then(|c| c.as_images()) {
                    for png in images {
                        let _ = decode_png_rgb(png);
                    }
                }
            }
        }
    }
}

fn lerobot_file_with(file: &'static str) -> impl Strategy<Value = (&'static str, Vec<u8>)> {
    outside_bytes::around(lerobot().bytes(file)).prop_map(move |b| (file, b))
}

fn lerobot_json_with(file: &'static str) -> impl Strategy<Value = (&'static str, Vec<u8>)> {
    wrong_json::wrong_json(lerobot().json(file)).prop_map(move |b| (file, b))
}

// --- Latent caches ---------------------------------------------------------

const EPISODE_0: &str = "episodes/000000.safetensors";
const CACHE_FILES: &[&str] = &[MANIFEST_FILE, INDEX_FILE, STATS_FILE, EPISODE_0];

fn manifest() -> CacheManifest {
    CacheManifest {
        encoder: "pixels".into(),
        pretrained: false,
        weights_sha256: None,
        tokens: "pooled".into(),
        tokens_per_state: 1,
        dim: 2,
        dtype: LatentDtype::F16,
        dataset: "/data".into(),
        dataset_sha256: "abc".into(),
        preprocessing: "none".into(),
        env_steps_per_state: 2,
        action_dim: 4,
        state_dim: 7,
        success_labels: true,
        history_frames: 16,
        plannable_version: "0".into(),
    }
}

/// A finished cache of two episodes of three states.
fn cache() -> &'static Example {
    static EXAMPLE: OnceLock<Example> = OnceLock::new();
    EXAMPLE.get_or_init(|| {
        let dir = outside_bytes::scratch_dir();
        let root = dir.path().join("cache");
        let mut writer = LatentCacheWriter::open(&root, manifest()).unwrap();
        for (i, split) in [Split::Train, Split::Validation].into_iter().enumerate() {
            writer
                .write(&LatentEpisode {
                    entry: EpisodeEntry {
                        episode_index: i as u64,
                        task: "reach".into(),
                        mode: "expert".into(),
                        episode: i as u64,
                        split,
                        states: 3,
                        success: Some(true),
                    },
                    latents: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.5],
                    actions: vec![0.5; 16],
                    state: vec![0.25; 21],
                })
                .unwrap();
        }
        writer.finish().unwrap();
        Example { _dir: dir, root }
    })
}

/// Opens the cache both ways and reads every episode it lists; any result
/// but a panic passes.
fn read_cache(root: &Path) {
    let _ = LatentCacheWriter::open(root, manifest());
    if let Ok(cache) = LatentCache::open(root) {
        for entry in &cache.index {
            let _ = cache.read_episode(entry);
        }
    }
}

fn cache_file_with(file: &'static str) -> impl Strategy<Value = (&'static str, Vec<u8>)> {
    outside_bytes::around(cache().bytes(file)).prop_map(move |b| (file, b))
}

fn cache_json_with(file: &'static str) -> impl Strategy<Value = (&'static str, Vec<u8>)> {
    wrong_json::wrong_json(cache().json(file)).prop_map(move |b| (file, b))
}

proptest! {
    #![proptest_config(outside_bytes::config())]

    #[test]
    fn lerobot_info_json_of_any_bytes_is_read_or_refused(
        (file, bytes) in prop_oneof![lerobot_file_with(INFO), lerobot_json_with(INFO)]
    ) {
        read_dataset(&copy_with(lerobot(), "info", file, &bytes));
    }

    #[test]
    fn lerobot_stats_and_plannable_json_of_any_bytes_are_read_or_refused(
        (file, bytes) in prop_oneof![
            lerobot_file_with(STATS),
            lerobot_json_with(STATS),
            lerobot_file_with(PLANNABLE),
        ]
    ) {
        read_dataset(&copy_with(lerobot(), "stats", file, &bytes));
    }

    #[test]
    fn lerobot_episode_metadata_of_any_bytes_is_read_or_refused(
        (file, bytes) in prop_oneof![lerobot_file_with(EPISODES), lerobot_file_with(TASKS)]
    ) {
        read_dataset(&copy_with(lerobot(), "episodes", file, &bytes));
    }

    #[test]
    fn lerobot_data_files_of_any_bytes_are_read_or_refused(bytes in lerobot_file_with(DATA)) {
        read_dataset(&copy_with(lerobot(), "data", bytes.0, &bytes.1));
    }

    #[test]
    fn png_images_of_any_bytes_are_decoded_or_refused(
        bytes in outside_bytes::around(encode_png_rgb(2, 2, &[7; 12]).unwrap())
    ) {
        let _ = decode_png_rgb(&bytes);
    }

    #[test]
    fn latent_cache_manifest_and_index_of_any_bytes_are_read_or_refused(
        (file, bytes) in prop_oneof![
            cache_file_with(MANIFEST_FILE),
            cache_json_with(MANIFEST_FILE),
            cache_file_with(INDEX_FILE),
            cache_json_with(INDEX_FILE),
        ]
    ) {
        read_cache(&copy_with(cache(), "json", file, &bytes));
    }

    #[test]
    fn latent_cache_tensors_of_any_bytes_are_read_or_refused(
        (file, bytes) in prop_oneof![cache_file_with(STATS_FILE), cache_file_with(EPISODE_0)]
    ) {
        read_cache(&copy_with(cache(), "tensors", file, &bytes));
    }
}

#[test]
fn the_examples_are_valid() {
    let dataset = LeRobotDataset::open(&lerobot().root).unwrap();
    assert_eq!(dataset.episodes().len(), 2);
    assert_eq!(dataset.read_episode(1).unwrap().meta.length, 3);
    let cache = LatentCache::open(&cache().root).unwrap();
    assert_eq!(cache.mean.len(), 2);
    assert!(cache.read_episode(&cache.index[0]).is_ok());
}

/// The parquet file at `file` of a copy of the dataset, with the footer's
/// first column chunk changed by `change`.
fn with_column_chunk(
    name: &str,
    file: &str,
    change: impl Fn(
        parquet::file::metadata::ColumnChunkMetaDataBuilder,
    ) -> parquet::file::metadata::ColumnChunkMetaDataBuilder,
) -> PathBuf {
    use parquet::file::metadata::{ParquetMetaDataReader, ParquetMetaDataWriter};
    let bytes = lerobot().bytes(file);
    let metadata = ParquetMetaDataReader::new()
        .parse_and_finish(&std::fs::File::open(lerobot().root.join(file)).unwrap())
        .unwrap();
    let mut row_groups = metadata.row_groups().to_vec();
    let mut columns = row_groups[0].columns().to_vec();
    columns[0] = change(columns[0].clone().into_builder()).build().unwrap();
    row_groups[0] = row_groups[0]
        .clone()
        .into_builder()
        .set_column_metadata(columns)
        .build()
        .unwrap();
    let metadata = metadata.into_builder().set_row_groups(row_groups).build();
    let footer = u32::from_le_bytes(bytes[bytes.len() - 8..bytes.len() - 4].try_into().unwrap());
    let mut corrupt = bytes[..bytes.len() - 8 - footer as usize].to_vec();
    ParquetMetaDataWriter::new(&mut corrupt, &metadata)
        .finish()
        .unwrap();
    copy_with(lerobot(), name, file, &corrupt)
}

/// Found by `lerobot_data_files_of_any_bytes_are_read_or_refused`: a column
/// chunk with a negative offset or length made the parquet crate panic
/// ("column start and length should not be negative"), and one claiming
/// more bytes than the file has would have it reserve them.
#[test]
fn a_column_chunk_outside_its_parquet_file_is_an_error_naming_the_file() {
    for (name, file) in [("negative-data", DATA), ("negative-episodes", EPISODES)] {
        let root = with_column_chunk(name, file, |c| {
            c.set_data_page_offset(-4).set_dictionary_page_offset(None)
        });
        let err = LeRobotDataset::open(&root)
            .and_then(|d| d.read_episode(1).map(|_| ()))
            .unwrap_err();
        let msg = format!("{err}: {}", std::error::Error::source(&err).unwrap());
        assert!(msg.contains(file), "{msg}");
        assert!(msg.contains("not inside"), "{msg}");
    }
    let root = with_column_chunk("too-long", DATA, |c| c.set_total_compressed_size(1 << 40));
    let err = LeRobotDataset::open(&root)
        .unwrap()
        .read_episode(1)
        .unwrap_err();
    let msg = format!("{err}: {}", std::error::Error::source(&err).unwrap());
    assert!(msg.contains("1099511627776 bytes at offset"), "{msg}");
}
