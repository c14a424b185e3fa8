//! A vehicle drive through the street grid: from intersection to intersection (straight,
//! left or right, staying inside the grid), in the right-hand lane, with acceleration limits,
//! slowing for turns and stopping at some intersections (traffic lights).

use crate::city::City;
use host_gnss::rng::Rng;
use shared_model::Vec3;

/// Parameters of the drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveParams {
    /// Cruise speed (m/s).
    pub cruise_mps: f64,
    /// Speed through turns (m/s).
    pub turn_mps: f64,
    /// Acceleration and braking limit (m/s²).
    pub accel_mps2: f64,
    /// Probability of a stop at an intersection.
    pub stop_probability: f64,
    /// Stop duration range (s).
    pub stop_s: (f64, f64),
    /// Lane offset to the right of the centreline (m).
    pub lane_offset_m: f64,
    /// Antenna height above the ground (m).
    pub antenna_m: f64,
}

/// Position and velocity in the city frame at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Seconds since the start.
    pub t: f64,
    /// Antenna position (m, local ENU).
    pub pos: Vec3,
    /// Velocity (m/s, local ENU).
    pub vel: Vec3,
}

const STEP_S: f64 = 0.01;

/// One leg between intersections: start node, unit direction, length, stop at its end.
struct Leg {
    start: (f64, f64),
    dir: (f64, f64),
    length: f64,
    turn_after: bool,
    stop_after: f64,
}

fn plan(city: &City, p: &DriveParams, legs_needed: usize, rng: &mut Rng) -> Vec<Leg> {
    let n = city.params.blocks as i64;
    let pitch = city.pitch();
    let (mut i, mut j) = ((rng.uniform() * (n + 1) as f64) as i64, (rng.uniform() * (n + 1) as f64) as i64);
    let dirs = [(1i64, 0i64), (0, 1), (-1, 0), (0, -1)];
    let mut heading = (rng.uniform() * 4.0) as usize % 4;
    let mut legs = Vec::new();
    let inside = |i: i64, j: i64| (0..=n).contains(&i) && (0..=n).contains(&j);
    while legs.len() < legs_needed {
        // Prefer straight on; turn when the grid ends or at random.
        let r = rng.uniform();
        let mut options = if r < 0.6 {
            vec![0, 1, 3]
        } else if r < 0.8 {
            vec![1, 0, 3]
        } else {
            vec![3, 0, 1]
        };
        options.push(2);
        let turn = options
            .into_iter()
            .find(|t| {
                let (di, dj) = dirs[(heading + t) % 4];
                inside(i + di, j + dj)
            })
            .unwrap_or(2);
        let new_heading = (heading + turn) % 4;
        if let Some(last) = legs.last_mut() {
            let l: &mut Leg = last;
            l.turn_after = turn != 0;
        }
        heading = new_heading;
        let (di, dj) = dirs[heading];
        let stop_after = if rng.chance(p.stop_probability) { rng.range(p.stop_s.0, p.stop_s.1) } else { 0.0 };
        legs.push(Leg { start: (i as f64 * pitch, j as f64 * pitch), dir: (di as f64, dj as f64), length: pitch, turn_after: false, stop_after });
        i += di;
        j += dj;
    }
    legs
}

/// The drive's poses at `rate_hz` for `duration_s`.
pub fn drive(city: &City, p: &DriveParams, duration_s: f64, rate_hz: f64, rng: &mut Rng) -> Vec<Pose> {
    let legs_needed = (duration_s * p.cruise_mps / city.pitch()).ceil() as usize + 4;
    let legs = plan(city, p, legs_needed, rng);
    let samples = (duration_s * rate_hz).floor() as usize;
    let mut poses = Vec::with_capacity(samples);
    let (mut leg, mut s, mut v, mut wait) = (0usize, 0.0f64, 0.0f64, 0.0f64);
    let mut t = 0.0;
    let mut next_sample = 0usize;
    while next_sample < samples {
        let l = &legs[leg.min(legs.len() - 1)];
        let to_end = l.length - s;
        let end_speed = if l.stop_after > 0.0 {
            0.0
        } else if l.turn_after {
            p.turn_mps
        } else {
            p.cruise_mps
        };
        let target = p.cruise_mps.min((end_speed * end_speed + 2.0 * p.accel_mps2 * to_end.max(0.0)).sqrt());
        let moving = wait <= 0.0;
        let accel = if !moving { -v / STEP_S } else { ((target - v) / STEP_S).clamp(-p.accel_mps2, p.accel_mps2) };
        while next_sample < samples && (next_sample as f64) / rate_hz <= t + 1e-9 {
            let (dx, dy) = l.dir;
            // Right-hand lane: offset to the right of the direction of travel.
            let (ox, oy) = (dy * p.lane_offset_m, -dx * p.lane_offset_m);
            let pos = Vec3::new(l.start.0 + dx * s + ox, l.start.1 + dy * s + oy, p.antenna_m);
            poses.push(Pose { t, pos, vel: Vec3::new(dx * v, dy * v, 0.0) });
            next_sample += 1;
        }
        if moving {
            v = (v + accel * STEP_S).max(0.0);
            s += v * STEP_S;
        } else {
            wait -= STEP_S;
            v = 0.0;
        }
        if s >= l.length {
            s -= l.length;
            if l.stop_after > 0.0 {
                wait = l.stop_after;
                s = 0.0;
                v = 0.0;
            }
            leg += 1;
        }
        t += STEP_S;
    }
    poses
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::city::CityParams;

    #[test]
    fn the_drive_stays_on_streets_with_bounded_speed() {
        let params = CityParams { blocks: 5, block_m: 80.0, street_m: 20.0, fill: 0.9, height_m: (10.0, 50.0), tree_probability: 0.0, glass_share: 0.0 };
        let city = City::generate(params, &mut Rng::new(1));
        let p =
            DriveParams { cruise_mps: 12.0, turn_mps: 4.0, accel_mps2: 2.0, stop_probability: 0.3, stop_s: (5.0, 20.0), lane_offset_m: 3.0, antenna_m: 1.5 };
        let poses = drive(&city, &p, 600.0, 1.0, &mut Rng::new(2));
        assert_eq!(poses.len(), 600);
        let pitch = city.pitch();
        let mut stopped = 0;
        for w in poses.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            assert!(b.vel.norm() <= 12.0 + 1e-9);
            // Consecutive samples 1 s apart move at most cruise speed (+ a corner cut).
            assert!((b.pos - a.pos).norm() <= 12.0 + 7.0, "{:?} {:?}", a, b);
            if b.vel.norm() < 0.01 {
                stopped += 1;
            }
        }
        assert!(stopped > 10);
        // Every position is within the lane offset of a street centreline.
        for q in &poses {
            let off = |c: f64| (c - (c / pitch).round() * pitch).abs();
            assert!(off(q.pos.x) <= 3.0 + 1e-6 || off(q.pos.y) <= 3.0 + 1e-6, "{:?}", q.pos);
        }
    }
}
