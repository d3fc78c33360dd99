//! Paths from data stay inside their folder: a data file reached through a
//! symlink that leads out of the dataset is refused, naming the field.

use plannable_data::lerobot::{
    DatasetError, DatasetInfo, Dtype, EpisodeBuffer, FeatureSpec, LeRobotDataset, LeRobotWriter,
};

#[test]
fn a_data_file_symlinked_out_of_the_dataset_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let info = DatasetInfo::new(10, None).with_feature(FeatureSpec::scalar("x", Dtype::Float32));
    let mut writer = LeRobotWriter::create(&root, info.clone()).unwrap();
    let mut buffer = EpisodeBuffer::new(&info, "t");
    for t in 0..3 {
        buffer.push_f32("x", &[t as f32]).unwrap();
        buffer.end_frame().unwrap();
    }
    writer.write_episode(&buffer.finish().unwrap()).unwrap();
    drop(writer);
    assert!(LeRobotDataset::open(&root).unwrap().read_episode(0).is_ok());

    // Move the data file out of the folder and leave a symlink to it.
    let inside = root.join("data/chunk-000/file-000.parquet");
    let outside = dir.path().join("elsewhere.parquet");
    std::fs::rename(&inside, &outside).unwrap();
    std::os::unix::fs::symlink(&outside, &inside).unwrap();
    let err = LeRobotDataset::open(&root)
        .unwrap()
        .read_episode(0)
        .unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::PathOutside {
                field: "data_path",
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("elsewhere.parquet"), "{err}");
}
