//! Contact: where the landing gear meets the deck, the touchdown it makes, and whether it is
//! inside the scenario's safe criteria.

use nalgebra::Vector3;
use serde::Serialize;

use deckland_flight::frames::quat_to_r;

use super::deck::DeckState;
use super::scenario::{Criteria, Scenario};
use super::vehicle::VehicleState;

/// Contact: the bottom of the landing gear meets the deck plane (on the deck, or half a metre
/// below its plane outside it). The touchdown, and whether it landed or crashed.
pub fn contact(
    sc: &Scenario,
    vs: &VehicleState,
    deck: &DeckState,
    t: f64,
) -> Option<(Touchdown, Outcome)> {
    let r_ih = quat_to_r(&vs.attitude);
    let gear = vs.position + r_ih * Vector3::new(0.0, 0.0, sc.vehicle.gear_height);
    let gear_d = deck.r_id.transpose() * (gear - deck.position);
    if gear_d.z < 0.0 {
        return None;
    }
    let on_deck = gear_d.x.abs() <= sc.deck_half_size[0] && gear_d.y.abs() <= sc.deck_half_size[1];
    if !(on_deck || gear_d.z > 0.5) {
        return None;
    }
    let target_td = Vector3::from(sc.guidance.touchdown_point);
    let v_rel = deck.r_id.transpose() * (vs.velocity - deck.point_velocity(&gear_d));
    let cg_d = deck.r_id.transpose() * (vs.position - deck.position) - target_td;
    let z_h: Vector3<f64> = r_ih.column(2).into();
    let z_d: Vector3<f64> = deck.r_id.column(2).into();
    let td = Touchdown {
        t,
        rel_velocity: v_rel.into(),
        miss: cg_d.xy().norm(),
        tilt: z_h.dot(&z_d).clamp(-1.0, 1.0).acos(),
        on_deck,
    };
    let c = &sc.criteria;
    let crashed = !td.on_deck
        || td.rel_velocity[2].abs() > c.crash_vertical_speed
        || td.tilt > c.crash_tilt_deg.to_radians();
    Some((
        td,
        if crashed {
            Outcome::Crashed
        } else {
            Outcome::Landed
        },
    ))
}

/// The touchdown as the contact model saw it.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Touchdown {
    pub t: f64,
    /// Vehicle velocity relative to the deck point it touches, deck axes, m/s.
    pub rel_velocity: [f64; 3],
    /// Horizontal distance of the CG from the touchdown point, deck axes, m.
    pub miss: f64,
    /// Angle between the vehicle's and the deck's z axes, rad.
    pub tilt: f64,
    /// Within the deck's extent.
    pub on_deck: bool,
}

impl Criteria {
    /// A touchdown within the safe limits (the outcome must also be a landing).
    pub fn is_safe(&self, td: &Touchdown) -> bool {
        let v = td.rel_velocity;
        v[2].abs() <= self.max_vertical_speed
            && (v[0] * v[0] + v[1] * v[1]).sqrt() <= self.max_horizontal_speed
            && td.miss <= self.max_miss
            && td.tilt <= self.max_tilt_deg.to_radians()
    }
}

/// How a flight ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Outcome {
    Landed,
    Aborted,
    Crashed,
    Timeout,
}
