//! Task names: the 50 Meta-World v3 tasks and the named task sets of
//! PROTOCOL.md section 2.

use crate::error::SimError;
use std::fmt;

/// The 50 Meta-World v3 tasks, without the `-v3` suffix, in the order of
/// `metaworld.env_dict.ALL_V3_ENVIRONMENTS` (a test checks this against the
/// installed package).
pub const ALL_TASKS: [&str; 50] = [
    "assembly",
    "basketball",
    "bin-picking",
    "box-close",
    "button-press-topdown",
    "button-press-topdown-wall",
    "button-press",
    "button-press-wall",
    "coffee-button",
    "coffee-pull",
    "coffee-push",
    "dial-turn",
    "disassemble",
    "door-close",
    "door-lock",
    "door-open",
    "door-unlock",
    "hand-insert",
    "drawer-close",
    "drawer-open",
    "faucet-open",
    "faucet-close",
    "hammer",
    "handle-press-side",
    "handle-press",
    "handle-pull-side",
    "handle-pull",
    "lever-pull",
    "pick-place-wall",
    "pick-out-of-hole",
    "pick-place",
    "plate-slide",
    "plate-slide-side",
    "plate-slide-back",
    "plate-slide-back-side",
    "peg-insert-side",
    "peg-unplug-side",
    "soccer",
    "stick-push",
    "stick-pull",
    "push",
    "push-wall",
    "push-back",
    "reach",
    "reach-wall",
    "shelf-place",
    "sweep-into",
    "sweep",
    "window-open",
    "window-close",
];

/// The thirteen training tasks.
pub const TRAIN13: [&str; 13] = [
    "assembly",
    "button-press-topdown",
    "coffee-button",
    "dial-turn",
    "door-close",
    "door-open",
    "drawer-close",
    "drawer-open",
    "faucet-open",
    "handle-press",
    "pick-place",
    "plate-slide",
    "reach",
];
/// The three held-out tasks of the main evaluation.
pub const HELDOUT3: [&str; 3] = ["window-open", "handle-pull", "push"];
/// The diagnostic set for the aggregate plannable range.
pub const DIAGNOSTIC4: [&str; 4] = ["door-open", "door-close", "drawer-open", "drawer-close"];
/// Near variants of training tasks (never trained on).
pub const NEAR4: [&str; 4] = [
    "faucet-close",
    "plate-slide-side",
    "handle-press-side",
    "button-press",
];
/// New tasks (never trained on).
pub const NEW4: [&str; 4] = ["soccer", "lever-pull", "hammer", "basketball"];

/// The named task sets a user may pass wherever a task list is expected.
pub const TASK_SETS: [(&str, &str); 8] = [
    ("train13", "the thirteen training tasks"),
    ("heldout3", "the three held-out tasks"),
    (
        "diagnostic4",
        "door-open, door-close, drawer-open, drawer-close",
    ),
    ("near4", "near variants of training tasks"),
    ("new4", "new tasks"),
    ("main16", "train13 + heldout3"),
    ("protocol24", "every task of PROTOCOL.md section 2"),
    ("all50", "all 50 Meta-World v3 tasks"),
];

/// Where a task stands in PROTOCOL.md's grouping; used to split summaries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum TaskGroup {
    /// One of the thirteen training tasks.
    Train,
    /// One of the three held-out tasks.
    HeldOut,
    /// A near variant of a training task.
    Near,
    /// A new task.
    New,
    /// Any other Meta-World task.
    Other,
}

impl TaskGroup {
    /// The group's name as written in tables.
    pub fn name(self) -> &'static str {
        match self {
            TaskGroup::Train => "train",
            TaskGroup::HeldOut => "held-out",
            TaskGroup::Near => "near",
            TaskGroup::New => "new",
            TaskGroup::Other => "other",
        }
    }
}

/// One Meta-World v3 task, by its canonical name (no `-v3` suffix).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Task(&'static str);

impl Task {
    /// Parses one task name, with or without the `-v3` suffix.
    pub fn parse(name: &str) -> Result<Task, SimError> {
        let bare = name.trim().strip_suffix("-v3").unwrap_or(name.trim());
        ALL_TASKS
            .iter()
            .find(|t| **t == bare)
            .map(|t| Task(t))
            .ok_or_else(|| SimError::UnknownTask {
                name: name.to_string(),
                suggestions: close_matches(bare),
            })
    }

    /// The canonical name, e.g. `door-open`.
    pub fn name(self) -> &'static str {
        self.0
    }

    /// The Meta-World environment name, e.g. `door-open-v3`.
    pub fn env_name(self) -> String {
        format!("{}-v3", self.0)
    }

    /// The PROTOCOL.md group this task belongs to.
    pub fn group(self) -> TaskGroup {
        let n = self.0;
        if TRAIN13.contains(&n) {
            TaskGroup::Train
        } else if HELDOUT3.contains(&n) {
            TaskGroup::HeldOut
        } else if NEAR4.contains(&n) {
            TaskGroup::Near
        } else if NEW4.contains(&n) {
            TaskGroup::New
        } else {
            TaskGroup::Other
        }
    }
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.0)
    }
}

/// The tasks of a named set, or `None` if `name` is not a set.
fn task_set(name: &str) -> Option<Vec<&'static str>> {
    let set: Vec<&'static str> = match name {
        "train13" => TRAIN13.to_vec(),
        "heldout3" => HELDOUT3.to_vec(),
        "diagnostic4" => DIAGNOSTIC4.to_vec(),
        "near4" => NEAR4.to_vec(),
        "new4" => NEW4.to_vec(),
        "main16" => TRAIN13.iter().chain(HELDOUT3.iter()).copied().collect(),
        "protocol24" => TRAIN13
            .iter()
            .chain(HELDOUT3.iter())
            .chain(NEAR4.iter())
            .chain(NEW4.iter())
            .copied()
            .collect(),
        "all50" => ALL_TASKS.to_vec(),
        _ => return None,
    };
    Some(set)
}

/// Parses a comma-separated list of task names and set names (`main16`,
/// `door-open,push`, `train13,soccer`) into distinct tasks, in first-mention
/// order.
pub fn parse_task_list(spec: &str) -> Result<Vec<Task>, SimError> {
    let mut tasks: Vec<Task> = Vec::new();
    for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let names = match task_set(item) {
            Some(set) => set.into_iter().map(Task).collect(),
            None => vec![Task::parse(item)?],
        };
        for t in names {
            if !tasks.contains(&t) {
                tasks.push(t);
            }
        }
    }
    if tasks.is_empty() {
        return Err(SimError::EmptyTaskList(spec.to_string()));
    }
    Ok(tasks)
}

/// Up to three task or set names closest to `name` (Jaro-Winkler similarity).
fn close_matches(name: &str) -> Vec<String> {
    let mut scored: Vec<(f64, &str)> = ALL_TASKS
        .iter()
        .copied()
        .chain(TASK_SETS.iter().map(|(n, _)| *n))
        .map(|t| (strsim::jaro_winkler(name, t), t))
        .filter(|(s, _)| *s > 0.7)
        .collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(b.1)));
    scored
        .into_iter()
        .take(3)
        .map(|(_, t)| t.to_string())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_names_with_and_without_suffix() {
        assert_eq!(Task::parse("door-open").unwrap().name(), "door-open");
        assert_eq!(Task::parse("door-open-v3").unwrap().name(), "door-open");
        assert_eq!(Task::parse("door-open").unwrap().env_name(), "door-open-v3");
    }

    #[test]
    fn unknown_task_lists_close_matches() {
        let err = Task::parse("dor-open").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("dor-open"), "{msg}");
        assert!(msg.contains("door-open"), "{msg}");
    }

    #[test]
    fn named_sets_expand_in_protocol_order() {
        let main = parse_task_list("main16").unwrap();
        assert_eq!(main.len(), 16);
        assert_eq!(main[0].name(), "assembly");
        assert_eq!(main[15].name(), "push");
        assert_eq!(parse_task_list("protocol24").unwrap().len(), 24);
        let mixed = parse_task_list("diagnostic4,door-open,soccer").unwrap();
        assert_eq!(mixed.len(), 5, "duplicates are dropped");
        assert_eq!(mixed[4].name(), "soccer");
    }

    #[test]
    fn every_set_member_is_a_known_task() {
        for (set, _) in TASK_SETS {
            for t in task_set(set).unwrap() {
                assert!(ALL_TASKS.contains(&t), "{set}: {t}");
            }
        }
    }

    #[test]
    fn groups_follow_the_protocol() {
        assert_eq!(Task::parse("push").unwrap().group(), TaskGroup::HeldOut);
        assert_eq!(Task::parse("reach").unwrap().group(), TaskGroup::Train);
        assert_eq!(
            Task::parse("faucet-close").unwrap().group(),
            TaskGroup::Near
        );
        assert_eq!(Task::parse("hammer").unwrap().group(), TaskGroup::New);
        assert_eq!(Task::parse("sweep").unwrap().group(), TaskGroup::Other);
    }

    #[test]
    fn empty_list_is_an_error() {
        assert!(parse_task_list(" , ").is_err());
    }
}
