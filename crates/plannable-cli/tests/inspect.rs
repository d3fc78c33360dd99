//! `plannable inspect` on the LeRobot-written Bridge fixtures of plannable-data, and on a
//! folder that is not a dataset.

mod common;

use common::{plannable, refused};
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../plannable-data/tests/fixtures")
        .join(name)
}

#[test]
fn inspect_prints_version_fps_features_and_cameras() {
    for (name, version) in [("bridge-v30", "v3.0"), ("bridge-v21", "v2.1")] {
        let out = plannable()
            .arg("inspect")
            .arg(fixture(name))
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        for line in [
            format!("codebase version {version}"),
            "fps              5".into(),
            "robot type       widowx".into(),
            "episodes         6".into(),
            "frames           100".into(),
            "tasks            3".into(),
            "cameras          2".into(),
        ] {
            assert!(text.contains(&line), "{line:?} not in:\n{text}");
        }
        assert!(
            text.contains("observation.state")
                && text.contains("[8]  [x, y, z, roll, pitch, yaw, pad, gripper]"),
            "{text}"
        );
        assert!(
            text.contains("action") && text.contains("float32  [7]"),
            "{text}"
        );
        assert!(
            text.contains("video  codec av1  pix_fmt yuv420p  256x256"),
            "{text}"
        );
    }
}

#[test]
fn inspect_of_a_folder_without_a_dataset_is_an_input_error() {
    let dir = tempfile::tempdir().unwrap();
    let line = refused(plannable().arg("inspect").arg(dir.path()));
    assert!(line.contains("meta/info.json"), "{line}");
}
