//! Estimator behaviour on bad input and over long runs.

mod common;
