//! What is measured and how it is compared with the model: the set-up (fixture), the readings,
//! the weighted residuals and the [`problem::Problem`] that ties them to the unknowns.

pub mod fixture;
pub mod measurement;
pub mod problem;
pub mod residual;
pub mod station_residual;
pub mod stations;
pub mod unknowns;
