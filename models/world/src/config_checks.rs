//! The checks every world config's `validate` makes (deck, vehicle, wind, IMU, barometer,
//! cameras, clutter, render, scenario) and the error they give.

/// A configuration value outside its valid range. Shared by the world models.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("invalid config: `{field}` = {value}: {problem}")]
pub struct ConfigError {
    /// Dotted name of the offending key.
    pub field: &'static str,
    pub value: f64,
    pub problem: &'static str,
}

/// `Ok` when `ok`, else the error naming `field`.
pub(crate) fn check(
    ok: bool,
    field: &'static str,
    value: f64,
    problem: &'static str,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError {
            field,
            value,
            problem,
        })
    }
}

pub(crate) fn check_finite(field: &'static str, values: &[f64]) -> Result<(), ConfigError> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(&v) => check(false, field, v, "must be finite"),
        None => Ok(()),
    }
}

/// Each `(field, value)` must be finite and ≥ 0; the first that is not is the error.
pub(crate) fn check_non_negative(fields: &[(&'static str, f64)]) -> Result<(), ConfigError> {
    for &(field, v) in fields {
        check(
            v.is_finite() && v >= 0.0,
            field,
            v,
            "must be non-negative and finite",
        )?;
    }
    Ok(())
}

pub(crate) fn check_positive(field: &'static str, value: f64) -> Result<(), ConfigError> {
    check(
        value.is_finite() && value > 0.0,
        field,
        value,
        "must be positive and finite",
    )
}
