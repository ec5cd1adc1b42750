//! The scenario reader's integration tests: validation of every key (the `[campaign]` table's
//! too), the synthetic site, the rasters, and property tests of both. One test binary for all
//! (the raster property test with the counting allocator is a binary of its own).

mod campaign_config;
mod prop_scenario;
mod raster;
mod scenario;
mod site;
