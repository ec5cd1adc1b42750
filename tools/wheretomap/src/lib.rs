//! The `wheretomap` command's library: everything the subcommands do, so integration tests
//! can call it without a shell.
#![deny(missing_docs)]

pub mod calibrate;
pub mod campaign;
pub mod campaign_render;
pub mod campaign_set;
pub mod inject;
pub mod mission_day;
pub mod plan;
pub mod render;
pub mod report;
pub mod tables;
