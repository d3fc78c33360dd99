//! `plannable tasks`.

use crate::exit::CliResult;
use plannable_sim::tasks::{ALL_TASKS, TASK_SETS};
use plannable_sim::{parse_task_list, Task};

/// Prints every task with its PROTOCOL.md group, then the named sets.
pub fn run() -> CliResult {
    println!("Meta-World v3 tasks (the `-v3` suffix is optional):");
    for name in ALL_TASKS {
        let task = Task::parse(name)?;
        println!("  {:<28} {}", name, task.group().name());
    }
    println!("\nNamed task sets:");
    for (set, about) in TASK_SETS {
        let n = parse_task_list(set)?.len();
        println!("  {set:<12} {n:>2} tasks  {about}");
    }
    Ok(())
}
