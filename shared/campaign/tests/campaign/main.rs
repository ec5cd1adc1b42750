//! The campaign's integration tests, one test binary: the campaign against independent
//! computations (`references`) and the campaign as a conversation against the campaign in one
//! call (`driver`), both on the small scenario.

mod driver;
mod references;
