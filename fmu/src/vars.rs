//! The one table of each FMU's variables: names (a public contract, documented in
//! `fmu/README.md`), value references, causality and start values. `modelDescription.xml` is
//! generated from it ([`crate::xml`]) and the model reads and writes through it. This module
//! holds the flight FMU's table; the world FMUs' are in [`crate::world`].

use deckland_flight::FlightConfig;

/// FMI base types.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Real,
    Integer,
    Boolean,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Causality {
    Parameter,
    Input,
    Output,
}

/// One variable; `vr` indexes the value array of its kind.
#[derive(Clone, Debug, PartialEq)]
pub struct Var {
    pub name: String,
    pub kind: Kind,
    pub vr: u32,
    pub causality: Causality,
    pub start: Option<f64>,
    pub description: String,
}

/// A model's variable values, one array per kind, indexed by value reference.
#[derive(Clone, Debug, PartialEq)]
pub struct Values {
    pub reals: Vec<f64>,
    pub ints: Vec<i32>,
    pub bools: Vec<bool>,
}

/// Most detections per frame.
pub const MAX_DETECTIONS: usize = 8;
/// Most markers in the layout.
pub const MAX_MARKERS: usize = deckland_flight::types::MAX_MARKERS;
pub use deckland_flight::types::STATE_NAMES;

/// Builds the table in a fixed order, from the default configuration's values.
pub struct Table {
    pub vars: Vec<Var>,
    counts: [u32; 3],
}

impl Table {
    /// An empty table.
    pub fn empty() -> Self {
        Table {
            vars: Vec::new(),
            counts: [0; 3],
        }
    }

    /// Appends a variable; its value reference is the next of its kind.
    pub fn add(
        &mut self,
        name: &str,
        kind: Kind,
        causality: Causality,
        start: Option<f64>,
        d: &str,
    ) {
        let i = kind as usize;
        let vr = self.counts[i];
        self.counts[i] += 1;
        self.vars.push(Var {
            name: name.into(),
            kind,
            vr,
            causality,
            start,
            description: d.into(),
        });
    }

    pub fn count(&self, kind: Kind) -> usize {
        self.counts[kind as usize] as usize
    }

    /// The value reference of a variable by name.
    pub fn vr(&self, name: &str) -> u32 {
        self.vars
            .iter()
            .find(|v| v.name == name)
            .unwrap_or_else(|| panic!("no variable {name}"))
            .vr
    }

    /// The value arrays with every variable at its start value (0 without one).
    pub fn values(&self) -> Values {
        let mut v = Values {
            reals: vec![0.0; self.count(Kind::Real)],
            ints: vec![0; self.count(Kind::Integer)],
            bools: vec![false; self.count(Kind::Boolean)],
        };
        for var in &self.vars {
            let s = var.start.unwrap_or(0.0);
            match var.kind {
                Kind::Real => v.reals[var.vr as usize] = s,
                Kind::Integer => v.ints[var.vr as usize] = s as i32,
                Kind::Boolean => v.bools[var.vr as usize] = s != 0.0,
            }
        }
        v
    }

    /// The flight FMU's table.
    pub fn new(cfg: &FlightConfig) -> Self {
        use Causality::*;
        use Kind::*;
        let mut t = Table::empty();
        // Inputs.
        for a in ["x", "y", "z"] {
            t.add(
                &format!("imu.specific_force.{a}"),
                Real,
                Input,
                Some(if a == "z" { -9.80665 } else { 0.0 }),
                "IMU specific force, body FRD, m/s2",
            );
        }
        for a in ["x", "y", "z"] {
            t.add(
                &format!("imu.gyro.{a}"),
                Real,
                Input,
                Some(0.0),
                "IMU angular rate, body FRD, rad/s",
            );
        }
        for (a, s) in [("w", 1.0), ("x", 0.0), ("y", 0.0), ("z", 0.0)] {
            t.add(
                &format!("attitude.q{a}"),
                Real,
                Input,
                Some(s),
                "vehicle attitude quaternion from the autopilot (body to NED)",
            );
        }
        t.add(
            "frame.t_capture",
            Real,
            Input,
            Some(0.0),
            "capture time of the current frame, s",
        );
        t.add(
            "frame.rate_interval",
            Real,
            Input,
            Some(0.0),
            "interval the frame's bearing rates were differenced over (previous frame to this), s; 0: instantaneous rates",
        );
        for i in 0..MAX_DETECTIONS {
            t.add(
                &format!("det{i}.azimuth"),
                Real,
                Input,
                Some(0.0),
                "bearing azimuth (15), rad",
            );
            t.add(
                &format!("det{i}.depression"),
                Real,
                Input,
                Some(0.0),
                "bearing depression (15), rad",
            );
            t.add(
                &format!("det{i}.azimuth_rate"),
                Real,
                Input,
                Some(0.0),
                "azimuth rate (17), rad/s",
            );
            t.add(
                &format!("det{i}.depression_rate"),
                Real,
                Input,
                Some(0.0),
                "depression rate (17), rad/s",
            );
        }
        t.add(
            "frame.counter",
            Integer,
            Input,
            Some(0.0),
            "changes with each new frame",
        );
        for i in 0..MAX_DETECTIONS {
            t.add(
                &format!("det{i}.valid"),
                Boolean,
                Input,
                Some(0.0),
                "detection present",
            );
            t.add(
                &format!("det{i}.rate_valid"),
                Boolean,
                Input,
                Some(0.0),
                "bearing rates present",
            );
        }
        t.add(
            "autonomy.enable",
            Boolean,
            Input,
            Some(0.0),
            "operator: autonomy on",
        );
        t.add(
            "estimator.reset",
            Boolean,
            Input,
            Some(0.0),
            "operator: reset the estimator (rising edge)",
        );
        t.add(
            "autopilot.landed",
            Boolean,
            Input,
            Some(0.0),
            "the autopilot reports the vehicle landed (ends the touchdown)",
        );
        t.add(
            "baro.altitude",
            Real,
            Input,
            Some(0.0),
            "the barometer's pressure altitude, m up (any reference), for the deck-motion forecast",
        );
        t.add(
            "baro.counter",
            Integer,
            Input,
            Some(0.0),
            "changes with each new barometer sample (taken at the step's time)",
        );
        // Outputs.
        for n in STATE_NAMES {
            t.add(
                &format!("estimate.{n}"),
                Real,
                Output,
                None,
                "relative deck state (1)",
            );
        }
        for n in STATE_NAMES {
            t.add(
                &format!("sigma.{n}"),
                Real,
                Output,
                None,
                "standard deviation of the estimate",
            );
        }
        for n in ["thrust", "roll", "pitch", "yaw"] {
            t.add(
                &format!("command.{n}"),
                Real,
                Output,
                None,
                "command: thrust N, angles rad",
            );
        }
        for k in ["position", "velocity", "acceleration"] {
            for a in ["x", "y", "z"] {
                t.add(
                    &format!("setpoint.{k}.{a}"),
                    Real,
                    Output,
                    None,
                    "trajectory setpoint, deck axes",
                );
            }
        }
        t.add(
            "nis",
            Real,
            Output,
            None,
            "normalised innovation squared of the last fusion",
        );
        t.add(
            "phase",
            Integer,
            Output,
            None,
            "0 idle, 1 tracking, 2 approach, 3 touchdown, 4 landed, 5 abort, 6 waiting",
        );
        t.add(
            "command.mode",
            Integer,
            Output,
            None,
            "0 hold, 1 attitude, 2 idle",
        );
        t.add(
            "estimate.valid",
            Boolean,
            Output,
            None,
            "an estimate exists",
        );
        // Parameters.
        t.add(
            "vehicle.mass",
            Real,
            Parameter,
            Some(cfg.vehicle_mass),
            "kg",
        );
        t.add(
            "guidance.k",
            Real,
            Parameter,
            Some(cfg.guidance.k),
            "tau coupling constant",
        );
        t.add(
            "guidance.t_g",
            Real,
            Parameter,
            Some(cfg.guidance.t_g),
            "time to touchdown, s",
        );
        for (i, a) in ["x", "y", "z"].iter().enumerate() {
            t.add(
                &format!("control.k.{a}"),
                Real,
                Parameter,
                Some(cfg.control.k[i]),
                "PD stiffness",
            );
        }
        for (i, a) in ["x", "y", "z"].iter().enumerate() {
            t.add(
                &format!("control.b.{a}"),
                Real,
                Parameter,
                Some(cfg.control.b[i]),
                "PD damping",
            );
        }
        for (i, a) in ["x", "y", "z"].iter().enumerate() {
            t.add(
                &format!("camera.mount.{a}"),
                Real,
                Parameter,
                Some(cfg.mount.position[i]),
                "camera position, body axes, m",
            );
        }
        for (i, a) in ["roll", "pitch", "yaw"].iter().enumerate() {
            t.add(
                &format!("camera.tilt.{a}"),
                Real,
                Parameter,
                Some(cfg.mount.tilt_deg[i]),
                "camera tilt from straight down, deg",
            );
        }
        for m in 0..MAX_MARKERS {
            for (i, a) in ["x", "y", "z"].iter().enumerate() {
                let v = cfg.markers.get(m).map_or(0.0, |p| p[i]);
                t.add(
                    &format!("marker{m}.{a}"),
                    Real,
                    Parameter,
                    Some(v),
                    "marker, deck axes, m",
                );
            }
        }
        t.add(
            "estimator.sigma_bearing",
            Real,
            Parameter,
            Some(cfg.estimator.sigma_bearing),
            "rad",
        );
        t.add(
            "estimator.sigma_bearing_rate",
            Real,
            Parameter,
            Some(cfg.estimator.sigma_bearing_rate),
            "rad/s",
        );
        t.add(
            "markers.count",
            Integer,
            Parameter,
            Some(cfg.markers.len() as f64),
            "markers used",
        );
        t.add(
            "test.panic_in_do_step",
            Boolean,
            Parameter,
            Some(0.0),
            "test only: panic inside fmi2DoStep (the guard must return fmi2Error)",
        );
        t
    }
}

/// The FMI 3.0 value reference of a table variable: Float64 `1 + vr`, Int32 `1000 + vr`,
/// Boolean `2000 + vr` (FMI 3.0 has one value-reference space; FMI 2.0 one per type).
pub fn vr3(kind: Kind, vr: u32) -> u32 {
    match kind {
        Kind::Real => 1 + vr,
        Kind::Integer => 1000 + vr,
        Kind::Boolean => 2000 + vr,
    }
}
