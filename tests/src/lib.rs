//! What the system tests share: the workspace's binaries built from the current sources, test
//! domains, a guard for a launched set ([`common`]), and a supervised set on a thread of the
//! test with measurement streams and watchers of its outputs ([`stream`]).
//!
//! The tests themselves are the harnesses `system/` (every test that starts processes) and
//! `planner_properties.rs`.

pub mod common;
pub mod stream;
