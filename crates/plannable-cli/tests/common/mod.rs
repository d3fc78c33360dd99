//! What the planner's CLI tests (exact and learned critic) share: reading a
//! results file by episode, comparing two runs' outcomes, and the error line
//! of a refused command.

use plannable_results::episodes::{read_records, same_outcome};
use plannable_results::EpisodeRecord;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Output;

/// The records of a results file by (task, episode); no episode may appear twice.
pub fn by_key(path: &Path) -> BTreeMap<(String, u64), EpisodeRecord> {
    let records = read_records(path).unwrap();
    let n = records.len();
    let map: BTreeMap<_, _> = records.into_iter().map(|r| (r.key(), r)).collect();
    assert_eq!(map.len(), n, "{} holds an episode twice", path.display());
    map
}

/// Two results files hold the same episodes with the same outcomes.
pub fn assert_same_outcomes(a: &Path, b: &Path) {
    let (a, b) = (by_key(a), by_key(b));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (k, ra) in &a {
        assert!(same_outcome(ra, &b[k]), "{k:?} differs");
    }
}

/// The `error:` line a refused command printed.
pub fn error_line(out: &Output) -> String {
    let text = String::from_utf8_lossy(&out.stderr).into_owned();
    text.lines()
        .find(|l| l.starts_with("error:"))
        .unwrap_or_else(|| panic!("no error line in:\n{text}"))
        .to_string()
}
