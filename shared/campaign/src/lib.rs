//! The multi-sol campaign (docs/campaign.md): the rover drives its path a stretch per sol
//! and learns the cells it crosses, the copter flies at most one sortie a sol on a battery,
//! and a policy decides when to map as well as where.
//!
//! No I/O here: the command line (`wheretomap campaign`) and the onboard processes
//! (rover-drive, rover-nav, copter-sched) call the same steps ([`Campaign`]) in the same
//! order, so they give the same bytes.
#![deny(missing_docs)]

pub mod args;
mod campaign;
pub mod drive;
pub mod driver;
pub mod energy;
#[cfg(feature = "ipc")]
pub mod ipc;
pub mod policy;
pub mod readings;
#[cfg(feature = "ipc")]
pub mod requests;

pub use args::{CampaignArgs, CampaignArgsError};
pub use campaign::{
    Campaign, CampaignError, CampaignSettings, CampaignState, Decision, SolDay, SolRecord, SortiePlan,
    SortieRecord, adopt_plan, campaign_mask, continued_model, covariance_along, drive_plan, end_sol,
    has_rover_readings, image_readings_of, plan_cost, plan_rover, rover_position_m, rover_readings_of,
    sortie_flown, truth_for,
};
pub use drive::RoverTrack;
pub use driver::{DecidedSortie, DriverError, MeasurementKind, PendingMeasurement, Phase, Progress};
pub use energy::{ENERGY_QUANTUM_WH, Energy, EnergyModel};
pub use policy::{DpChoice, OracleTable, Policy, SortieOption, WhenToMapDp};
