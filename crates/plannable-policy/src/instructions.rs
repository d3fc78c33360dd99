//! The task instruction a policy is prompted with, one line per Meta-World
//! v3 task: the one table both the openpi client (the `prompt` it sends) and
//! the built-in policy's server (which reads the task back from the prompt)
//! use. The wording follows each task's description in the Meta-World
//! paper's task list, in the imperative.

/// `(task, instruction)` for the 50 Meta-World v3 tasks (names without `-v3`).
pub const INSTRUCTIONS: [(&str, &str); 50] = [
    ("assembly", "pick up the nut and place it onto the peg"),
    ("basketball", "dunk the basketball into the basket"),
    (
        "bin-picking",
        "grasp the puck from one bin and place it into the other bin",
    ),
    ("box-close", "grasp the cover and close the box with it"),
    ("button-press-topdown", "press the button from the top"),
    (
        "button-press-topdown-wall",
        "press the button from the top, behind the wall",
    ),
    ("button-press", "press the button"),
    ("button-press-wall", "press the button behind the wall"),
    ("coffee-button", "push the button on the coffee machine"),
    ("coffee-pull", "pull the mug from the coffee machine"),
    ("coffee-push", "push the mug under the coffee machine"),
    ("dial-turn", "rotate the dial 180 degrees"),
    ("disassemble", "pick the nut out of the peg"),
    ("door-close", "close the door"),
    ("door-lock", "lock the door by rotating the lock clockwise"),
    ("door-open", "open the door"),
    (
        "door-unlock",
        "unlock the door by rotating the lock counter-clockwise",
    ),
    ("hand-insert", "insert the gripper into the hole"),
    ("drawer-close", "push and close the drawer"),
    ("drawer-open", "open the drawer"),
    ("faucet-open", "rotate the faucet counter-clockwise"),
    ("faucet-close", "rotate the faucet clockwise"),
    ("hammer", "hammer the screw on the wall"),
    ("handle-press-side", "press the handle down sideways"),
    ("handle-press", "press the handle down"),
    ("handle-pull-side", "pull the handle up sideways"),
    ("handle-pull", "pull the handle up"),
    ("lever-pull", "pull the lever up 90 degrees"),
    (
        "pick-place-wall",
        "pick up the puck, go over the wall and place it at the goal",
    ),
    ("pick-out-of-hole", "pick up the puck out of the hole"),
    ("pick-place", "pick up the puck and place it at the goal"),
    ("plate-slide", "slide the plate into the cabinet"),
    (
        "plate-slide-side",
        "slide the plate into the cabinet sideways",
    ),
    ("plate-slide-back", "get the plate out of the cabinet"),
    (
        "plate-slide-back-side",
        "get the plate out of the cabinet sideways",
    ),
    ("peg-insert-side", "insert the peg sideways into the hole"),
    ("peg-unplug-side", "unplug the peg sideways"),
    ("soccer", "kick the soccer ball into the goal"),
    ("stick-push", "grasp the stick and push the box with it"),
    ("stick-pull", "grasp the stick and pull the box with it"),
    ("push", "push the puck to the goal"),
    ("push-wall", "push the puck around the wall to the goal"),
    ("push-back", "push the puck back to the goal"),
    ("reach", "reach the goal position"),
    ("reach-wall", "reach the goal position behind the wall"),
    (
        "shelf-place",
        "pick up the puck and place it onto the shelf",
    ),
    ("sweep-into", "sweep the puck into the hole"),
    ("sweep", "sweep the puck off the table"),
    ("window-open", "push and open the window"),
    ("window-close", "push and close the window"),
];

/// The instruction of `task` (a canonical task name), if it has one.
pub fn instruction(task: &str) -> Option<&'static str> {
    INSTRUCTIONS
        .iter()
        .find(|(t, _)| *t == task)
        .map(|(_, text)| *text)
}

/// The task whose instruction is `prompt` (exactly, ignoring surrounding
/// white space and case).
pub fn task_of(prompt: &str) -> Option<&'static str> {
    let prompt = prompt.trim();
    INSTRUCTIONS
        .iter()
        .find(|(_, text)| text.eq_ignore_ascii_case(prompt))
        .map(|(t, _)| *t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    #[test]
    fn every_task_has_one_distinct_instruction_and_reads_back() {
        let tasks: BTreeSet<&str> = INSTRUCTIONS.iter().map(|(t, _)| *t).collect();
        let texts: BTreeSet<&str> = INSTRUCTIONS.iter().map(|(_, s)| *s).collect();
        assert_eq!(tasks.len(), 50);
        assert_eq!(texts.len(), 50, "two tasks share an instruction");
        for (task, text) in INSTRUCTIONS {
            assert_eq!(instruction(task), Some(text));
            assert_eq!(task_of(&format!(" {} ", text.to_uppercase())), Some(task));
        }
        let names: BTreeSet<&str> = plannable_sim::tasks::ALL_TASKS.into_iter().collect();
        assert_eq!(
            tasks, names,
            "one instruction per Meta-World task, by its name"
        );
        assert_eq!(instruction("fly"), None);
        assert_eq!(task_of("open the door please"), None);
    }
}
