//! A procedural city in a local East-North-Up frame (metres, z up from the ground): a square
//! grid of streets (centrelines at multiples of the pitch), blocks cut into lots carrying
//! box-shaped buildings, and rows of trees along the sidewalks. Ray casting for line of sight,
//! foliage path length, knife-edge diffraction over roofs, and single-bounce facade reflections
//! by the image method.

use host_gnss::rng::Rng;
use shared_model::Vec3;

/// A box building `[x0, x1] × [y0, y1] × [0, height]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Building {
    /// West edge (m).
    pub x0: f64,
    /// East edge (m).
    pub x1: f64,
    /// South edge (m).
    pub y0: f64,
    /// North edge (m).
    pub y1: f64,
    /// Roof height (m).
    pub height: f64,
    /// Power lost in a reflection off its facades (dB).
    pub reflection_loss_db: f64,
}

/// A row of tree crowns, a box `[x0, x1] × [y0, y1] × [z0, z1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trees {
    /// West edge (m).
    pub x0: f64,
    /// East edge (m).
    pub x1: f64,
    /// South edge (m).
    pub y0: f64,
    /// North edge (m).
    pub y1: f64,
    /// Crown bottom (m).
    pub z0: f64,
    /// Crown top (m).
    pub z1: f64,
}

/// Parameters of a city.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CityParams {
    /// Blocks per side of the square grid.
    pub blocks: usize,
    /// Block side (m).
    pub block_m: f64,
    /// Street width between blocks (m).
    pub street_m: f64,
    /// Probability that a lot (a quarter of a block) carries a building.
    pub fill: f64,
    /// Building heights are uniform in this range (m).
    pub height_m: (f64, f64),
    /// Probability of a row of trees along each side of each street segment.
    pub tree_probability: f64,
    /// Share of buildings with glass facades: strong specular reflections, 0.5-2 dB lost
    /// instead of 3-9 dB (0: no draw is made, the city of a seed is as without the field).
    pub glass_share: f64,
}

/// A generated city.
#[derive(Debug, Clone)]
pub struct City {
    /// Its parameters.
    pub params: CityParams,
    /// Buildings.
    pub buildings: Vec<Building>,
    /// Tree rows.
    pub trees: Vec<Trees>,
    /// Tallest roof (m).
    pub max_height: f64,
    /// Building indices per block (row-major `i · blocks + j`), the spatial index of ray casts.
    cells: Vec<Vec<usize>>,
}

/// A valid single-bounce reflection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reflection {
    /// Extra path length against the direct path (m): `2 d (u·n)`.
    pub delay_m: f64,
    /// Unit facade normal (pointing to the receiver's side).
    pub normal: Vec3,
    /// Reflection loss of the facade (dB).
    pub loss_db: f64,
}

/// Horizontal reach of reflections considered (m).
const REFLECTION_RANGE_M: f64 = 400.0;
/// Longest horizontal distance a blocking ray is followed (m).
const MAX_RAY_M: f64 = 1500.0;

/// Entry and exit distance of a ray through an axis-aligned box, if it crosses it ahead.
fn ray_box(o: &Vec3, d: &Vec3, lo: [f64; 3], hi: [f64; 3]) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for k in 0..3 {
        if d[k].abs() < 1e-12 {
            if o[k] < lo[k] || o[k] > hi[k] {
                return None;
            }
            continue;
        }
        let (a, b) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
        let (a, b) = if a < b { (a, b) } else { (b, a) };
        t0 = t0.max(a);
        t1 = t1.min(b);
        if t0 > t1 {
            return None;
        }
    }
    Some((t0, t1))
}

impl City {
    /// Street pitch: block + street (m). Street centrelines lie at multiples of it.
    pub fn pitch(&self) -> f64 {
        self.params.block_m + self.params.street_m
    }

    /// Generates a city.
    pub fn generate(params: CityParams, rng: &mut Rng) -> City {
        let pitch = params.block_m + params.street_m;
        let half_street = params.street_m / 2.0;
        let mut buildings = Vec::new();
        let mut trees = Vec::new();
        for i in 0..params.blocks {
            for j in 0..params.blocks {
                let (bx, by) = (i as f64 * pitch + half_street, j as f64 * pitch + half_street);
                let lot = params.block_m / 2.0;
                for (li, lj) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    if !rng.chance(params.fill) {
                        continue;
                    }
                    let (x, y) = (bx + f64::from(li) * lot, by + f64::from(lj) * lot);
                    let s = [rng.range(0.0, 4.0), rng.range(0.0, 4.0), rng.range(0.0, 4.0), rng.range(0.0, 4.0)];
                    let height = rng.range(params.height_m.0, params.height_m.1);
                    let masonry_loss_db = rng.range(3.0, 9.0);
                    let glass = params.glass_share > 0.0 && rng.chance(params.glass_share);
                    let reflection_loss_db = if glass { rng.range(0.5, 2.0) } else { masonry_loss_db };
                    buildings.push(Building { x0: x + s[0], x1: x + lot - s[1], y0: y + s[2], y1: y + lot - s[3], height, reflection_loss_db });
                }
                // Tree rows on the south and west sides of the block's streets.
                if rng.chance(params.tree_probability) {
                    trees.push(Trees { x0: bx, x1: bx + params.block_m, y0: by - 4.5, y1: by - 0.5, z0: 3.0, z1: 9.0 });
                }
                if rng.chance(params.tree_probability) {
                    trees.push(Trees { x0: bx - 4.5, x1: bx - 0.5, y0: by, y1: by + params.block_m, z0: 3.0, z1: 9.0 });
                }
            }
        }
        City::from_parts(params, buildings, trees)
    }

    /// A city of given buildings and trees (each building inside one block of the grid).
    pub fn from_parts(params: CityParams, buildings: Vec<Building>, trees: Vec<Trees>) -> City {
        let pitch = params.block_m + params.street_m;
        let n = params.blocks.max(1);
        let mut cells = vec![Vec::new(); n * n];
        for (k, b) in buildings.iter().enumerate() {
            let cell = |v: f64| ((v / pitch).floor().max(0.0) as usize).min(n - 1);
            let (i, j) = (cell((b.x0 + b.x1) / 2.0), cell((b.y0 + b.y1) / 2.0));
            cells[i * n + j].push(k);
        }
        let max_height = buildings.iter().map(|b| b.height).fold(0.0, f64::max);
        City { params, buildings, trees, max_height, cells }
    }

    /// Buildings whose footprint comes within `reach` (horizontal metres) of `p`, found
    /// through the block grid (a building lies within one block plus its setback).
    fn near(&self, p: &Vec3, reach: f64) -> impl Iterator<Item = &Building> {
        let (px, py) = (p.x, p.y);
        let pitch = self.pitch();
        let n = self.params.blocks.max(1) as i64;
        let span = |c: f64| {
            let lo = (((c - reach) / pitch).floor() as i64 - 1).clamp(0, n - 1);
            let hi = (((c + reach) / pitch).floor() as i64 + 1).clamp(0, n - 1);
            lo..=hi
        };
        let (xs, ys) = (span(px), span(py));
        xs.flat_map(move |i| ys.clone().map(move |j| (i * n + j) as usize)).flat_map(move |c| self.cells[c].iter().map(move |&k| &self.buildings[k])).filter(
            move |b| {
                let dx = (b.x0 - px).max(px - b.x1).max(0.0);
                let dy = (b.y0 - py).max(py - b.y1).max(0.0);
                dx * dx + dy * dy <= reach * reach
            },
        )
    }

    /// Horizontal distance a ray from `from` in direction `dir` (unit) travels before it is
    /// above every roof.
    fn reach(&self, from: &Vec3, dir: &Vec3) -> f64 {
        let horizontal = (dir.x * dir.x + dir.y * dir.y).sqrt();
        if dir.z <= 1e-9 {
            return MAX_RAY_M;
        }
        ((self.max_height - from.z).max(0.0) / dir.z * horizontal).min(MAX_RAY_M)
    }

    /// The first building the ray `from + t·dir` (t in `]0, max_t]`) enters, with the
    /// distance at which it enters.
    pub fn first_blocking(&self, from: &Vec3, dir: &Vec3, max_t: f64) -> Option<(&Building, f64)> {
        let reach = self.reach(from, dir);
        self.near(from, reach)
            .filter_map(|b| {
                let (t0, t1) = ray_box(from, dir, [b.x0, b.y0, 0.0], [b.x1, b.y1, b.height])?;
                (t1 > 1e-6 && t0 <= max_t).then_some((b, t0))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// Whether the direct path toward a satellite in direction `dir` is free.
    pub fn line_of_sight(&self, from: &Vec3, dir: &Vec3) -> bool {
        self.first_blocking(from, dir, f64::INFINITY).is_none()
    }

    /// Metres of tree crown the ray crosses.
    pub fn foliage_m(&self, from: &Vec3, dir: &Vec3) -> f64 {
        self.trees.iter().filter_map(|t| ray_box(from, dir, [t.x0, t.y0, t.z0], [t.x1, t.y1, t.z1])).map(|(t0, t1)| (t1 - t0).max(0.0)).sum()
    }

    /// Knife-edge clearance of a blocked ray over the roof of the first building it enters:
    /// (height of the roof above the ray at that point (m), distance to it (m)).
    pub fn roof_clearance(&self, from: &Vec3, dir: &Vec3) -> Option<(f64, f64)> {
        let (b, t0) = self.first_blocking(from, dir, f64::INFINITY)?;
        // Where the ray leaves the building's column is where it passes the far roof edge.
        let (_, t1) = ray_box(from, dir, [b.x0, b.y0, -1e9], [b.x1, b.y1, 1e9])?;
        let t = t1.max(t0);
        Some((b.height - (from.z + t * dir.z), t))
    }

    /// Valid single-bounce reflections off facades within reach, for a satellite in
    /// direction `dir` (unit, from the receiver): the facade faces both the receiver and the
    /// satellite, the bounce point lies on the facade, and the receiver-to-facade leg is free.
    pub fn reflections(&self, from: &Vec3, dir: &Vec3) -> Vec<Reflection> {
        let mut out = Vec::new();
        for b in self.near(from, REFLECTION_RANGE_M) {
            let facades = [
                (Vec3::new(-1.0, 0.0, 0.0), b.x0 - from.x),
                (Vec3::new(1.0, 0.0, 0.0), from.x - b.x1),
                (Vec3::new(0.0, -1.0, 0.0), b.y0 - from.y),
                (Vec3::new(0.0, 1.0, 0.0), from.y - b.y1),
            ];
            for (n, d) in facades {
                let cos = dir.dot(&n);
                if d <= 0.0 || cos <= 1e-6 {
                    continue;
                }
                let mirrored = dir - n * (2.0 * cos);
                let t = d / cos;
                let p = from + mirrored * t;
                let on_facade = p.z >= 0.0 && p.z <= b.height && if n.x != 0.0 { p.y >= b.y0 && p.y <= b.y1 } else { p.x >= b.x0 && p.x <= b.x1 };
                if !on_facade {
                    continue;
                }
                let leg_blocked = self.first_blocking(from, &mirrored, t * (1.0 - 1e-6)).is_some_and(|(o, _)| o != b);
                if !leg_blocked {
                    out.push(Reflection { delay_m: 2.0 * d * cos, normal: n, loss_db: b.reflection_loss_db });
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_building() -> City {
        let b = Building { x0: 10.0, x1: 30.0, y0: -50.0, y1: 50.0, height: 40.0, reflection_loss_db: 6.0 };
        let params = CityParams { blocks: 1, block_m: 100.0, street_m: 20.0, fill: 1.0, height_m: (40.0, 40.0), tree_probability: 0.0, glass_share: 0.0 };
        City::from_parts(params, vec![b], vec![])
    }

    fn direction(az_deg: f64, el_deg: f64) -> Vec3 {
        let (az, el) = (az_deg.to_radians(), el_deg.to_radians());
        Vec3::new(el.cos() * az.sin(), el.cos() * az.cos(), el.sin())
    }

    #[test]
    fn a_satellite_behind_a_block_is_nlos() {
        let city = one_building();
        let rx = Vec3::new(0.0, 0.0, 1.5);
        // East at 30°: the ray reaches x = 10 m at height 1.5 + 10·tan 30° = 7.3 m < 40 m.
        assert!(!city.line_of_sight(&rx, &direction(90.0, 30.0)));
        // East at 80°: at x = 10 m the ray is 58 m up, above the roof.
        assert!(city.line_of_sight(&rx, &direction(90.0, 80.0)));
        // West: nothing there.
        assert!(city.line_of_sight(&rx, &direction(270.0, 10.0)));
        let (clearance, dist) = city.roof_clearance(&rx, &direction(90.0, 30.0)).unwrap();
        // The far roof edge is at x = 30 m: ray height 1.5 + 30 tan 30° = 18.82 m, 21.18 m below.
        assert!((clearance - (40.0 - 1.5 - 30.0 * 30f64.to_radians().tan())).abs() < 1e-9);
        assert!((dist - 30.0 / 30f64.to_radians().cos()).abs() < 1e-9);
    }

    #[test]
    fn reflection_delay_matches_the_image_method_by_hand() {
        let city = one_building();
        let rx = Vec3::new(0.0, 0.0, 1.5);
        // Satellite to the west at 20° elevation, azimuth 240°: the facade x = 10 faces west
        // (normal −x), 10 m away. u·n = cos(20°)·sin(60°) = 0.8138, delay = 2·10·0.8138 = 16.28 m.
        let u = direction(240.0, 20.0);
        let r = city.reflections(&rx, &u);
        assert_eq!(r.len(), 1);
        let expected = 2.0 * 10.0 * 20f64.to_radians().cos() * 60f64.to_radians().sin();
        assert!((r[0].delay_m - expected).abs() < 1e-9, "{} vs {expected}", r[0].delay_m);
        assert_eq!(r[0].normal, Vec3::new(-1.0, 0.0, 0.0));
        // A satellite behind the facade (east) cannot reflect off it.
        assert!(city.reflections(&rx, &direction(90.0, 50.0)).is_empty());
        // Too high: the bounce point is above the 40 m roof (10 m away at 80° → ~57 m).
        assert!(city.reflections(&rx, &direction(270.0, 80.0)).is_empty());
    }

    #[test]
    fn foliage_path_length() {
        let mut city = one_building();
        city.trees.push(Trees { x0: -20.0, x1: -16.0, y0: -100.0, y1: 100.0, z0: 0.0, z1: 20.0 });
        // Westward at 0° elevation... at 10°: crosses x ∈ [−20, −16] horizontally: 4 m / cos 10°.
        let m = city.foliage_m(&Vec3::new(0.0, 0.0, 1.5), &direction(270.0, 10.0));
        assert!((m - 4.0 / 10f64.to_radians().cos()).abs() < 1e-9);
    }

    #[test]
    fn generation_is_deterministic_and_respects_streets() {
        let p = CityParams { blocks: 4, block_m: 80.0, street_m: 20.0, fill: 0.9, height_m: (10.0, 50.0), tree_probability: 0.5, glass_share: 0.0 };
        let a = City::generate(p, &mut Rng::new(3));
        let b = City::generate(p, &mut Rng::new(3));
        assert_eq!(a.buildings, b.buildings);
        assert!(!a.buildings.is_empty());
        // No building intrudes on a street centreline.
        let pitch = a.pitch();
        for bl in &a.buildings {
            for k in 0..=4 {
                let c = k as f64 * pitch;
                let crosses = |lo: f64, hi: f64| lo < c && hi > c;
                assert!(!crosses(bl.x0, bl.x1) && !crosses(bl.y0, bl.y1));
            }
        }
    }

    #[test]
    fn glass_facades_reflect_strongly_and_only_where_drawn() {
        let p = CityParams { blocks: 4, block_m: 80.0, street_m: 20.0, fill: 0.9, height_m: (10.0, 50.0), tree_probability: 0.0, glass_share: 0.0 };
        let masonry = City::generate(p, &mut Rng::new(5));
        assert!(masonry.buildings.iter().all(|b| (3.0..9.0).contains(&b.reflection_loss_db)));
        let glass = City::generate(CityParams { glass_share: 1.0, ..p }, &mut Rng::new(5));
        assert!(glass.buildings.iter().all(|b| (0.5..2.0).contains(&b.reflection_loss_db)));
        let half = City::generate(CityParams { glass_share: 0.5, ..p }, &mut Rng::new(5));
        let share = half.buildings.iter().filter(|b| b.reflection_loss_db < 2.0).count() as f64 / half.buildings.len() as f64;
        assert!((0.3..0.7).contains(&share), "{share}");
    }
}
