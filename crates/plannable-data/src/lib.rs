//! The data room of plannable: LeRobot v3 datasets ([`lerobot`]), episode
//! collection from an env ([`episode`], [`gate`]), durable file writes
//! ([`fsutil`]: every atomic temp + fsync + rename write in the project goes
//! through it) and deterministic seeding ([`seeding`]).

pub mod episode;
pub mod fsutil;
pub mod gate;
pub mod lerobot;
pub mod seeding;
