//! The planners' inputs a scenario describes. The scenario reader knows nothing of the
//! planners; this is where its tables become their types.

use wtm_planner::CostModel;
use wtm_planner::copter::{CandidateLattice, FlightConstraints};
use wtm_scenario::Scenario;

use crate::MissionError;

/// The planners' inputs of a [`Scenario`].
pub trait ScenarioPlanning {
    /// The cost model of `[model]`: `CostModel::new(quantile_p, sigma_unit, weight, p0)`
    /// with the belief's errors correlated over `correlation_m`, tabulated for the site's
    /// resolution.
    fn cost_model(&self) -> Result<CostModel, MissionError>;

    /// The same cost model with another correlation length (`0`: the independent-cells
    /// model, which calibration reports beside the declared one).
    fn cost_model_with_correlation(&self, correlation_m: f64) -> Result<CostModel, MissionError>;

    /// The copter's flight constraints for `images` images (see [`Scenario::check_images`]).
    fn flight_constraints(&self, images: usize) -> Result<FlightConstraints, MissionError>;

    /// The copter candidate lattice of `[planner]`.
    fn lattice(&self) -> CandidateLattice;
}

impl ScenarioPlanning for Scenario {
    fn cost_model(&self) -> Result<CostModel, MissionError> {
        self.cost_model_with_correlation(self.model.correlation_m)
    }

    fn cost_model_with_correlation(&self, correlation_m: f64) -> Result<CostModel, MissionError> {
        let m = &self.model;
        Ok(CostModel::new(m.quantile_p, m.sigma_unit.matrix(), m.weight.matrix(), m.p0.matrix())?
            .with_correlation(correlation_m, self.site.resolution_m)?)
    }

    fn flight_constraints(&self, images: usize) -> Result<FlightConstraints, MissionError> {
        self.check_images(images)?;
        let c = &self.copter;
        Ok(FlightConstraints {
            max_images: images,
            flight_budget_s: c.flight_budget_s,
            speed_mps: c.speed_mps,
            hover_s_per_image: c.hover_s_per_image,
            altitude_min_m: c.altitude_min_m,
            altitude_max_m: c.altitude_max_m,
            safety_distance_m: c.safety_distance_m,
            start: c.start_m,
            goal: c.goal_m,
            rover_start: self.rover.start_m,
        })
    }

    fn lattice(&self) -> CandidateLattice {
        CandidateLattice {
            spacing_m: self.planner.lattice_spacing_m,
            altitudes_m: self.planner.altitudes_m.clone(),
        }
    }
}
