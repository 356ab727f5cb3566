//! The vehicle FMU's variable table: the flight command and the deck in, the sensors, the truth
//! and the touchdown out, the parameters with their start values from the scenario.

use nalgebra::Vector3;

use deckland_flight::frames::{G0, quat_to_r, r_to_euler};
use deckland_world::runner::start_state;
use deckland_world::scenario::Scenario;
use deckland_world::vehicle::InnerLoop;

use super::common::{DEFAULT_SEED, EULER, XYZ, add_deck_vars, deck_motion};
use crate::vars::{Causality, Kind, MAX_DETECTIONS, MAX_MARKERS, STATE_NAMES, Table};

/// The vehicle FMU's table; start values of the initial state from the scenario's nominal start
/// over the ship's deck ([`DEFAULT_SEED`], no time offset).
pub fn vehicle_table(sc: &Scenario) -> Result<Table, String> {
    use Causality::*;
    use Kind::*;
    let deck = deck_motion(sc, DEFAULT_SEED)?;
    let d0 = deck.state(0.0);
    let v0 = start_state(
        sc,
        &deck,
        0.0,
        &Vector3::from(sc.start.position),
        sc.start.yaw_deg.to_radians(),
    );
    let yaw0 = r_to_euler(&quat_to_r(&v0.attitude)).z;
    let mut t = Table::empty();
    // Inputs: the flight FMU's command, the ship's deck.
    for n in ["thrust", "roll", "pitch", "yaw"] {
        let s = if n == "thrust" {
            sc.vehicle.mass * G0
        } else {
            0.0
        };
        t.add(
            &format!("command.{n}"),
            Real,
            Input,
            Some(s),
            "flight command: thrust N, ZYX Euler attitude rad",
        );
    }
    t.add(
        "command.mode",
        Integer,
        Input,
        Some(0.0),
        "0 hold (the autopilot's position hold at the start point), 1 attitude, 2 idle",
    );
    add_deck_vars(&mut t, Input, true, Some(&d0));
    // Outputs: the IMU and the camera, named as the flight FMU's inputs.
    for a in XYZ {
        let n = format!("imu.specific_force.{a}");
        t.add(&n, Real, Output, None, "IMU specific force, body FRD, m/s2");
    }
    for a in XYZ {
        let n = format!("imu.gyro.{a}");
        t.add(&n, Real, Output, None, "IMU angular rate, body FRD, rad/s");
    }
    for a in ["w", "x", "y", "z"] {
        let n = format!("attitude.q{a}");
        t.add(
            &n,
            Real,
            Output,
            None,
            "attitude from the autopilot (body to NED)",
        );
    }
    t.add(
        "frame.t_capture",
        Real,
        Output,
        None,
        "capture time of the last frame delivered, s",
    );
    t.add(
        "frame.rate_interval",
        Real,
        Output,
        None,
        "interval the frame's bearing rates were differenced over, s (0: no rates)",
    );
    for i in 0..MAX_DETECTIONS {
        for (n, d) in [
            ("azimuth", "bearing (15), rad"),
            ("depression", "bearing (15), rad"),
            ("azimuth_rate", "bearing rate (17), rad/s"),
            ("depression_rate", "bearing rate (17), rad/s"),
        ] {
            t.add(&format!("det{i}.{n}"), Real, Output, None, d);
        }
    }
    t.add("frame.counter", Integer, Output, None, "frames delivered");
    t.add(
        "baro.altitude",
        Real,
        Output,
        None,
        "the barometer's newest pressure altitude, m up (the scenario's [baro])",
    );
    t.add(
        "baro.counter",
        Integer,
        Output,
        None,
        "barometer samples delivered (none without a [baro] rate)",
    );
    for i in 0..MAX_DETECTIONS {
        t.add(
            &format!("det{i}.valid"),
            Boolean,
            Output,
            None,
            "detection present",
        );
        t.add(
            &format!("det{i}.rate_valid"),
            Boolean,
            Output,
            None,
            "rates present",
        );
    }
    t.add(
        "frame.detections",
        Integer,
        Output,
        None,
        "lights detected in the last frame (beyond 8 they are not output)",
    );
    t.add(
        "frame.skipped",
        Integer,
        Output,
        None,
        "frames overwritten before a communication point (steps longer than the frame period)",
    );
    t.add(
        "autonomy.enable",
        Boolean,
        Output,
        None,
        "the operator: true from operator.autonomy_at",
    );
    for (k, d) in [("position", "NED, m"), ("velocity", "NED, m/s")] {
        for a in XYZ {
            t.add(&format!("vehicle.{k}.{a}"), Real, Output, None, d);
        }
    }
    for a in EULER {
        let n = format!("vehicle.attitude.{a}");
        t.add(&n, Real, Output, None, "ZYX Euler (body to NED), rad");
    }
    for n in STATE_NAMES {
        let d = "true relative deck state (1)";
        t.add(&format!("truth.{n}"), Real, Output, None, d);
    }
    t.add(
        "outcome",
        Integer,
        Output,
        None,
        "0 flying, 1 landed, 2 crashed",
    );
    t.add(
        "autopilot.landed",
        Boolean,
        Output,
        None,
        "the autopilot reports contact (the vehicle then rides on the deck)",
    );
    t.add(
        "touchdown.safe",
        Boolean,
        Output,
        None,
        "landed within the scenario's safe limits",
    );
    for (n, d) in [
        ("t", "time of contact, s"),
        ("vertical_speed", "relative to the deck at contact, m/s"),
        ("horizontal_speed", "relative to the deck at contact, m/s"),
        ("miss", "horizontal distance from the touchdown point, m"),
        ("tilt", "between the vehicle's and the deck's z axes, rad"),
    ] {
        t.add(&format!("touchdown.{n}"), Real, Output, None, d);
    }
    t.add(
        "command.rejected",
        Integer,
        Output,
        None,
        "commands the autopilot rejected (non-finite)",
    );
    // Parameters.
    t.add(
        "seed",
        Integer,
        Parameter,
        Some(DEFAULT_SEED as f64),
        "random streams of wind, IMU, camera",
    );
    for (i, a) in XYZ.iter().enumerate() {
        let n = format!("start.position.{a}");
        t.add(
            &n,
            Real,
            Parameter,
            Some(v0.position[i]),
            "initial position, NED, m",
        );
    }
    for (i, a) in XYZ.iter().enumerate() {
        let n = format!("start.velocity.{a}");
        t.add(
            &n,
            Real,
            Parameter,
            Some(v0.velocity[i]),
            "initial velocity (and of the position hold), NED, m/s",
        );
    }
    t.add(
        "start.yaw",
        Real,
        Parameter,
        Some(yaw0),
        "initial heading (and of the hold), rad",
    );
    t.add(
        "operator.autonomy_at",
        Real,
        Parameter,
        Some(sc.sim.autonomy_at),
        "the operator enables autonomy, s",
    );
    t.add("vehicle.mass", Real, Parameter, Some(sc.vehicle.mass), "kg");
    t.add(
        "vehicle.inner_loop",
        Integer,
        Parameter,
        Some(match sc.vehicle.inner_loop {
            InnerLoop::RateLoop => 0.0,
            InnerLoop::AttitudeLag => 1.0,
        }),
        "0 rate loop (body rate lags the desired rate by tau_rate), 1 first-order attitude lag with no rate loop",
    );
    for (n, v, d) in [
        (
            "vehicle.tau_attitude",
            sc.vehicle.tau_attitude,
            "attitude loop time constant, s",
        ),
        (
            "vehicle.tau_rate",
            sc.vehicle.tau_rate,
            "lag of the body rate behind the desired rate (rate loop only), s",
        ),
        (
            "vehicle.command_delay",
            sc.vehicle.command_delay_s,
            "pure delay of the command before the inner loop, s",
        ),
        (
            "vehicle.gyro_vibration",
            sc.vehicle.gyro_vibration,
            "white vibration noise on each gyro sample, rad/s",
        ),
        (
            "vehicle.thrust_scale",
            sc.vehicle.thrust_scale,
            "thrust the rotors give per newton commanded",
        ),
    ] {
        t.add(n, Real, Parameter, Some(v), d);
    }
    for (i, a) in XYZ.iter().enumerate() {
        let n = format!("wind.mean.{a}");
        t.add(
            &n,
            Real,
            Parameter,
            Some(sc.wind.mean[i]),
            "mean wind, NED, m/s",
        );
    }
    t.add(
        "wind.gust_sigma",
        Real,
        Parameter,
        Some(sc.wind.gust_sigma),
        "gust standard deviation, m/s",
    );
    t.add(
        "camera.rate",
        Real,
        Parameter,
        Some(sc.camera.rate_hz),
        "frames per second",
    );
    t.add(
        "camera.latency",
        Real,
        Parameter,
        Some(sc.camera.latency_s),
        "capture to delivery, s",
    );
    t.add(
        "camera.pixel_noise",
        Real,
        Parameter,
        Some(sc.camera.pixel_noise),
        "centroid noise, px (1 sigma)",
    );
    for m in 0..MAX_MARKERS {
        for (i, a) in XYZ.iter().enumerate() {
            let s = sc.markers.get(m).map_or(0.0, |p| p[i]);
            t.add(
                &format!("marker{m}.{a}"),
                Real,
                Parameter,
                Some(s),
                "deck light, deck axes, m",
            );
        }
    }
    t.add(
        "markers.count",
        Integer,
        Parameter,
        Some(sc.markers.len() as f64),
        "deck lights",
    );
    Ok(t)
}
