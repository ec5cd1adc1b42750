//! The campaign as a conversation (docs/campaign.md, "Across the process set"): the state
//! machine the rover-drive process runs, while the rover's plans (rover-nav), the policy's
//! decisions (copter-sched) and the fused measurements (map-fusion) come in as calls.
//!
//! A [`Progress`] is in one [`Phase`] at a time and says what it waits for:
//! - [`Phase::Plan`]: the rover's plan from its cell on the belief of `belief_version`
//!   measurements ([`Progress::on_plan`], with [`crate::plan_rover`]'s path and `J`);
//! - [`Phase::Decide`]: the policy's decision for the sol ([`Progress::on_decision`], with
//!   [`crate::Campaign::decide`]'s sortie);
//! - [`Phase::Fly`]: the sortie's images, one measurement each, fused in flight order
//!   ([`Progress::measurement`] gives the next one's readings and seq,
//!   [`Progress::on_fused`] takes its answer);
//! - [`Phase::Drive`]: the belief of `belief_version` measurements, to drive on
//!   ([`Progress::drive`]);
//! - [`Phase::Odometry`]: the rover's own readings of the cells it drove, one measurement;
//! - [`Phase::Done`].
//!
//! The calls make the library's own steps in [`crate::Campaign::sol`]'s order, so a
//! campaign run through a `Progress` ends in the very state [`crate::Campaign::run`] ends
//! in. A `Progress` is plain data ([`Progress::to_json`], [`Progress::from_json`], exact for
//! every float): rover-drive keeps it on disk after every call and carries on from it after a
//! crash, and a measurement it sends again has the same seq and the same readings.
//!
//! Measurement seqs are those of a fresh map-fusion journal: the measurement that makes the
//! belief's version `v + 1` has seq `v + 1`.

use serde::{Deserialize, Serialize};
use wtm_belief::{BeliefCell, CellReading};
use wtm_mission::MissionSetup;
use wtm_planner::copter::Observation;

use crate::campaign::{
    CampaignError, CampaignSettings, CampaignState, SolDay, SortieRecord, adopt_plan, drive_plan, end_sol,
    has_rover_readings, image_readings_of, plan_cost, rover_readings_of, sortie_flown,
};
use crate::energy::Energy;
use crate::policy::Policy;

/// What a [`Progress`] waits for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// The rover's plan from its cell (rover-nav).
    Plan,
    /// The policy's decision (copter-sched).
    Decide,
    /// The answers to the sortie's images (map-fusion).
    Fly,
    /// The belief to drive on.
    Drive,
    /// The answer to the rover's own readings (map-fusion).
    Odometry,
    /// Nothing: the campaign is over.
    Done,
}

impl Phase {
    /// The phase's name, as logs and the status print it.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Plan => "plan",
            Phase::Decide => "decide",
            Phase::Fly => "fly",
            Phase::Drive => "drive",
            Phase::Odometry => "odometry",
            Phase::Done => "done",
        }
    }
}

/// A sortie the policy decided to fly: its record and its energy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecidedSortie {
    /// The sortie as it will be recorded.
    pub record: SortieRecord,
    /// Its energy (exact, in quanta).
    pub energy: Energy,
}

/// What the next measurement is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MeasurementKind {
    /// Image `index` (from 0) of today's sortie, taken at `observation`.
    Image {
        /// Its position in the sortie.
        index: usize,
        /// Where it was taken.
        observation: Observation,
    },
    /// The rover's readings of the cells it drove today (in the order it drove them).
    Odometry,
}

/// The next measurement to send: its seq and what it is; its readings are in the buffer
/// [`Progress::measurement`] filled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PendingMeasurement {
    /// Its seq (the belief's version once it is fused).
    pub seq: u64,
    /// What it is.
    pub kind: MeasurementKind,
}

/// Why a call was refused. A refused call changes nothing.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    /// The call does not belong to the phase.
    #[error("{call} in phase {phase}")]
    WrongPhase {
        /// The call.
        call: &'static str,
        /// The phase it came in.
        phase: &'static str,
    },
    /// A plan that does not go from the rover's cell to the goal.
    #[error(
        "a rover plan from cell {first} to cell {last} ({len} cells); the rover is at {rover}, the goal {goal}"
    )]
    BadPlan {
        /// The plan's first cell (`u32::MAX` for an empty one).
        first: u32,
        /// Its last cell.
        last: u32,
        /// Its length.
        len: usize,
        /// The rover's cell.
        rover: u32,
        /// The goal.
        goal: u32,
    },
    /// A decision to fly a sortie that has no image or more energy than the battery holds
    /// above the reserve.
    #[error(
        "a sortie of {images} image(s) and {energy_wh} Wh on a charge of {battery_wh} Wh (reserve {reserve_wh} Wh)"
    )]
    BadSortie {
        /// Its images.
        images: usize,
        /// Its energy, Wh.
        energy_wh: f64,
        /// The charge, Wh.
        battery_wh: f64,
        /// The reserve, Wh.
        reserve_wh: f64,
    },
    /// A fused measurement that is not the one pending.
    #[error("measurement {got} answered, {expected} pending")]
    UnexpectedSeq {
        /// The pending seq (0: none).
        expected: u64,
        /// The seq answered.
        got: u64,
    },
    /// A campaign step failed.
    #[error(transparent)]
    Campaign(#[from] CampaignError),
    /// A saved progress could not be read.
    #[error("saved campaign progress: {0}")]
    Json(String),
}

/// Everything a campaign carries between the calls of its conversation; see the module docs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// The campaign's state.
    pub state: CampaignState,
    /// What it waits for.
    pub phase: Phase,
    /// The number of the current request (a plan or a decision); it grows by one with each.
    pub request: u64,
    /// Today's morning.
    pub day: SolDay,
    /// Today's sortie, once decided.
    pub sortie: Option<DecidedSortie>,
    /// Today's images fused so far.
    pub images_fused: u32,
    /// Whether the current plan request is the one after today's sortie.
    pub after_sortie: bool,
    /// `J` of the rest as planned when the rover set off today (valid from the drive on).
    pub j_planned: f64,
    /// Metres driven today (valid from the drive on).
    pub driven_m: f64,
    /// Cells entered today (valid from the drive on).
    pub entered: u32,
}

impl Progress {
    /// A campaign of `policy` on truth draw `draw`, before its first request.
    pub fn new(setup: &MissionSetup, settings: &CampaignSettings, policy: Policy, draw: u64) -> Self {
        let state = CampaignState::new(setup, settings, policy, draw);
        let mut p = Self {
            day: SolDay {
                start_cell: state.track.cell(),
                battery_wh: 0.0,
                rover_plans: 0,
                schedule_value: None,
            },
            state,
            phase: Phase::Plan,
            request: 0,
            sortie: None,
            images_fused: 0,
            after_sortie: false,
            j_planned: 0.0,
            driven_m: 0.0,
            entered: 0,
        };
        p.begin_sol();
        p
    }

    /// Whether the campaign is over.
    pub fn is_done(&self) -> bool {
        self.phase == Phase::Done
    }

    fn enter(&mut self, phase: Phase) {
        if matches!(phase, Phase::Plan | Phase::Decide) {
            self.request += 1;
        }
        self.phase = phase;
    }

    /// The morning: the sol's record starts, and the rover plans if its belief changed.
    fn begin_sol(&mut self) {
        if self.state.done {
            self.phase = Phase::Done;
            return;
        }
        self.day = SolDay {
            start_cell: self.state.track.cell(),
            battery_wh: self.state.battery.wh(),
            rover_plans: 0,
            schedule_value: None,
        };
        self.sortie = None;
        self.images_fused = 0;
        self.after_sortie = false;
        self.j_planned = 0.0;
        self.driven_m = 0.0;
        self.entered = 0;
        let next = if self.state.needs_plan() { Phase::Plan } else { Phase::Decide };
        self.enter(next);
    }

    fn expect(&self, phase: Phase, call: &'static str) -> Result<(), DriverError> {
        if self.phase == phase {
            Ok(())
        } else {
            Err(DriverError::WrongPhase { call, phase: self.phase.name() })
        }
    }

    /// [`Phase::Plan`]: the rover's plan `path` (from its cell to the goal, on the belief of
    /// `belief_version` measurements) of cost `j`.
    pub fn on_plan(&mut self, setup: &MissionSetup, path: &[u32], j: f64) -> Result<(), DriverError> {
        self.expect(Phase::Plan, "a rover plan")?;
        let rover = self.state.track.cell();
        let (first, last) = (path.first().copied(), path.last().copied());
        if first != Some(rover)
            || last != Some(setup.rover_goal)
            || path.len() > setup.capacities.max_path_cells
        {
            return Err(DriverError::BadPlan {
                first: first.unwrap_or(u32::MAX),
                last: last.unwrap_or(u32::MAX),
                len: path.len(),
                rover,
                goal: setup.rover_goal,
            });
        }
        adopt_plan(&mut self.state, path, j);
        self.day.rover_plans += 1;
        self.enter(if self.after_sortie { Phase::Drive } else { Phase::Decide });
        Ok(())
    }

    /// [`Phase::Decide`]: the policy's decision, a sortie or none, and the when-to-map
    /// programme's value when that policy decided.
    pub fn on_decision(
        &mut self,
        settings: &CampaignSettings,
        sortie: Option<DecidedSortie>,
        schedule_value: Option<f64>,
    ) -> Result<(), DriverError> {
        self.expect(Phase::Decide, "a decision")?;
        if let Some(s) = &sortie {
            let e = &settings.energy;
            if s.record.observations.is_empty() || !e.can_fly(self.state.battery, s.energy) {
                return Err(DriverError::BadSortie {
                    images: s.record.observations.len(),
                    energy_wh: s.energy.wh(),
                    battery_wh: self.state.battery.wh(),
                    reserve_wh: e.reserve.wh(),
                });
            }
        }
        self.day.schedule_value = schedule_value;
        let next = if sortie.is_some() { Phase::Fly } else { Phase::Drive };
        self.sortie = sortie;
        self.enter(next);
        Ok(())
    }

    /// The measurement to send now ([`Phase::Fly`] and [`Phase::Odometry`]), its readings
    /// written into `out` (cleared first); `None` in the other phases.
    pub fn measurement(
        &self,
        setup: &MissionSetup,
        settings: &CampaignSettings,
        truth: &[f32],
        out: &mut Vec<CellReading>,
    ) -> Result<Option<PendingMeasurement>, DriverError> {
        out.clear();
        let seq = self.state.belief_version + 1;
        match (self.phase, &self.sortie) {
            (Phase::Fly, Some(s)) => {
                let k = self.images_fused as usize;
                let Some(&observation) = s.record.observations.get(k) else { return Ok(None) };
                image_readings_of(setup, &self.state, truth, &s.record.observations, k, out)?;
                Ok(Some(PendingMeasurement {
                    seq: seq + k as u64,
                    kind: MeasurementKind::Image { index: k, observation },
                }))
            }
            (Phase::Odometry, _) => {
                rover_readings_of(setup, settings, &self.state, truth, self.entered as usize, out);
                Ok(Some(PendingMeasurement { seq, kind: MeasurementKind::Odometry }))
            }
            _ => Ok(None),
        }
    }

    /// The seq of the measurement to send now, if one is pending.
    pub fn pending_seq(&self) -> Option<u64> {
        let seq = self.state.belief_version + 1;
        match (self.phase, &self.sortie) {
            (Phase::Fly, Some(s)) if (self.images_fused as usize) < s.record.observations.len() => {
                Some(seq + self.images_fused as u64)
            }
            (Phase::Odometry, _) => Some(seq),
            _ => None,
        }
    }

    /// The pending measurement `seq` is fused (answered FUSED, or ALREADY_FUSED when it was
    /// sent again).
    pub fn on_fused(
        &mut self,
        setup: &MissionSetup,
        settings: &CampaignSettings,
        seq: u64,
    ) -> Result<(), DriverError> {
        let expected = self.pending_seq();
        if expected != Some(seq) {
            return Err(DriverError::UnexpectedSeq { expected: expected.unwrap_or(0), got: seq });
        }
        if self.phase == Phase::Odometry {
            self.state.belief_version += 1;
            self.finish_sol(setup, settings);
            return Ok(());
        }
        self.images_fused += 1;
        if let Some(s) = &self.sortie
            && self.images_fused as usize == s.record.observations.len()
        {
            let (record, energy) = (s.record.clone(), s.energy);
            sortie_flown(&mut self.state, &record, energy);
            // The belief changed: the rover plans again before it drives.
            self.after_sortie = true;
            self.enter(Phase::Plan);
        }
        Ok(())
    }

    /// [`Phase::Drive`]: the rover drives its plan for the sol on `truth`, `belief` being the
    /// belief of `belief_version` measurements (`J` of the rest is taken on it first).
    pub fn drive(
        &mut self,
        setup: &MissionSetup,
        settings: &CampaignSettings,
        belief: &[BeliefCell],
        truth: &[f32],
    ) -> Result<(), DriverError> {
        self.expect(Phase::Drive, "the drive")?;
        let cells = setup.grid().cells();
        for (what, got) in [("belief", belief.len()), ("truth", truth.len())] {
            if got != cells {
                return Err(CampaignError::SizeMismatch { what, expected: cells, got }.into());
            }
        }
        let j_planned = plan_cost(setup, &self.state, belief)?.j;
        // Checked before anything changes: a refused drive leaves the progress as it was.
        let mut state = self.state.clone();
        let (driven_m, entered) = drive_plan(setup, settings, &mut state, truth)?;
        self.state = state;
        self.j_planned = j_planned;
        self.driven_m = driven_m;
        self.entered = entered as u32;
        if has_rover_readings(settings, &self.state, entered) {
            self.enter(Phase::Odometry);
        } else {
            self.finish_sol(setup, settings);
        }
        Ok(())
    }

    /// The night, the sol's record, and the next morning.
    fn finish_sol(&mut self, setup: &MissionSetup, settings: &CampaignSettings) {
        let sortie = self.sortie.take().map(|s| s.record);
        let (day, j, m, e) = (self.day, self.j_planned, self.driven_m, self.entered as usize);
        end_sol(setup, settings, &mut self.state, &day, sortie, j, m, e);
        self.begin_sol();
    }

    /// The progress as JSON (every float exact).
    pub fn to_json(&self) -> String {
        // A derived Serialize of plain data with string keys cannot fail.
        serde_json::to_string(self).unwrap_or_default()
    }

    /// A progress saved by [`Progress::to_json`].
    pub fn from_json(text: &str) -> Result<Self, DriverError> {
        serde_json::from_str(text).map_err(|e| DriverError::Json(e.to_string()))
    }
}
