//! The paper's reference values that tests and examples of every crate share.

use nalgebra::Vector3;

/// The paper's marker layout, Table 3, deck axes, m.
pub fn table3_markers() -> Vec<Vector3<f64>> {
    vec![
        Vector3::new(-0.128, 0.0, 0.0),
        Vector3::new(0.052, 0.0, 0.0),
        Vector3::new(0.0, 0.102, 0.0),
        Vector3::new(0.0, -0.102, 0.0),
    ]
}
