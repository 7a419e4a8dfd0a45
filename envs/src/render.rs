//! Drawing episodes as animated GIFs: the CtF grid (territories, obstacles, flags, agents,
//! defeated ones in grey) and the parking lot (walls, spots, goal, vehicles as rotated
//! rectangles). Frames are palette-indexed images; [`GifWriter`] encodes them.

use std::io::Write;

use super::Cell;
use super::ctf::CtfEnv;
use super::ctf::map::CellKind;
use super::parking::geometry::Rect;
use super::parking::{ParkingEnv, VEHICLE_LENGTH, VEHICLE_WIDTH};

/// The palette, `[r, g, b]` per index.
pub const PALETTE: [[u8; 3]; 14] = [
    [255, 255, 255], // 0 background
    [190, 215, 255], // 1 blue territory
    [255, 200, 200], // 2 red territory
    [70, 70, 70],    // 3 obstacle / wall
    [30, 90, 220],   // 4 blue agent / ego
    [210, 40, 40],   // 5 red agent
    [150, 150, 150], // 6 defeated agent
    [0, 0, 0],       // 7 outline
    [20, 50, 160],   // 8 blue flag
    [150, 10, 10],   // 9 red flag
    [110, 110, 115], // 10 asphalt
    [240, 240, 240], // 11 spot lines
    [60, 190, 80],   // 12 goal
    [245, 150, 30],  // 13 moving vehicle
];

/// A palette-indexed image.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame {
    /// Width in pixels.
    pub width: u16,
    /// Height in pixels.
    pub height: u16,
    /// One palette index per pixel, row-major.
    pub pixels: Vec<u8>,
}

impl Frame {
    fn new(width: u16, height: u16, fill: u8) -> Frame {
        Frame { width, height, pixels: vec![fill; width as usize * height as usize] }
    }

    fn set(&mut self, x: i64, y: i64, c: u8) {
        if x >= 0 && y >= 0 && x < i64::from(self.width) && y < i64::from(self.height) {
            self.pixels[y as usize * self.width as usize + x as usize] = c;
        }
    }

    fn rect(&mut self, x0: i64, y0: i64, w: i64, h: i64, c: u8) {
        for y in y0..y0 + h {
            for x in x0..x0 + w {
                self.set(x, y, c);
            }
        }
    }

    /// Fills the pixels whose centers lie inside the convex polygon `poly` (pixel units).
    fn polygon(&mut self, poly: &[[f64; 2]], c: u8) {
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in poly {
            (x0, y0, x1, y1) = (x0.min(p[0]), y0.min(p[1]), x1.max(p[0]), y1.max(p[1]));
        }
        for y in y0.floor() as i64..=y1.ceil() as i64 {
            for x in x0.floor() as i64..=x1.ceil() as i64 {
                if inside(poly, [x as f64 + 0.5, y as f64 + 0.5]) {
                    self.set(x, y, c);
                }
            }
        }
    }

    fn disc(&mut self, cx: f64, cy: f64, r: f64, c: u8) {
        for y in (cy - r).floor() as i64..=(cy + r).ceil() as i64 {
            for x in (cx - r).floor() as i64..=(cx + r).ceil() as i64 {
                let (dx, dy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
                if dx * dx + dy * dy <= r * r {
                    self.set(x, y, c);
                }
            }
        }
    }
}

fn inside(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    let n = poly.len();
    let mut sign = 0.0f64;
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        let cross = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]);
        if cross != 0.0 {
            if sign != 0.0 && cross.signum() != sign {
                return false;
            }
            sign = cross.signum();
        }
    }
    true
}

const CELL: i64 = 32;

/// Draws the CtF grid: x to the right, y downward, one 32-pixel square per cell.
pub fn ctf_frame<D: super::draw::DrawSource>(env: &CtfEnv<D>) -> Frame {
    let map = env.map();
    let mut f = Frame::new((i64::from(map.width()) * CELL) as u16, (i64::from(map.height()) * CELL) as u16, 0);
    for i in 0..map.n_cells() {
        let c = map.cell(i);
        let (px, py) = (i64::from(c.x) * CELL, i64::from(c.y) * CELL);
        let fill = match map.kind(c) {
            CellKind::BlueTerritory | CellKind::BlueFlag => 1,
            CellKind::RedTerritory | CellKind::RedFlag => 2,
            CellKind::Obstacle => 3,
        };
        f.rect(px, py, CELL, CELL, 7);
        f.rect(px + 1, py + 1, CELL - 2, CELL - 2, fill);
    }
    for (flag, color) in [(map.blue_flag, 8), (map.red_flag, 9)] {
        let (px, py) = (f64::from(flag.x) * CELL as f64, f64::from(flag.y) * CELL as f64);
        f.rect(px as i64 + 8, py as i64 + 5, 2, 22, 7);
        f.polygon(&[[px + 10.0, py + 5.0], [px + 26.0, py + 10.0], [px + 10.0, py + 15.0]], color);
    }
    let nb = env.num_blue();
    for (i, (c, dead)) in env.positions().iter().zip(env.dead()).enumerate() {
        let color = if *dead {
            6
        } else if i < nb {
            4
        } else {
            5
        };
        let (cx, cy) = center(*c);
        f.disc(cx, cy, 11.0, 7);
        f.disc(cx, cy, 9.5, color);
    }
    f
}

fn center(c: Cell) -> (f64, f64) {
    ((f64::from(c.x) + 0.5) * CELL as f64, (f64::from(c.y) + 0.5) * CELL as f64)
}

const PX_PER_M: f64 = 8.0;

/// Draws the parking lot from above (x to the right, y downward as in highway-env's view).
pub fn parking_frame<D: super::draw::DrawSource>(env: &ParkingEnv<D>) -> Frame {
    let (w, h) = (72.0, 44.0);
    let mut f = Frame::new((w * PX_PER_M) as u16, (h * PX_PER_M) as u16, 10);
    let to_px = |p: [f64; 2]| [(p[0] + w / 2.0) * PX_PER_M, (p[1] + h / 2.0) * PX_PER_M];
    let draw = |f: &mut Frame, r: &Rect, c: u8| {
        let poly: Vec<[f64; 2]> = r.polygon()[..4].iter().map(|p| to_px(*p)).collect();
        f.polygon(&poly, c);
    };
    for spot in env.spots() {
        // Spot outline: two side lines 4 m apart, 8 m long.
        for side in [-2.0, 2.0] {
            let line = Rect {
                position: [spot.position[0] + side, spot.position[1]],
                heading: spot.heading,
                length: 8.0,
                width: 0.15,
            };
            draw(&mut f, &line, 11);
        }
    }
    let goal = env.goal();
    draw(&mut f, &Rect { position: goal.position, heading: goal.heading, length: 7.0, width: 3.2 }, 12);
    for wall in env.walls() {
        draw(&mut f, wall, 3);
    }
    let vehicle = |s: super::parking::VehicleState| Rect {
        position: s.position,
        heading: s.heading,
        length: VEHICLE_LENGTH,
        width: VEHICLE_WIDTH,
    };
    if let Some(m) = env.mover() {
        draw(&mut f, &vehicle(m), 13);
    }
    let ego = env.ego();
    draw(&mut f, &vehicle(ego), if env.ego_crashed() { 5 } else { 4 });
    // A windscreen mark at the front of the ego, so its heading is visible.
    let front = [ego.position[0] + 1.6 * ego.heading.cos(), ego.position[1] + 1.6 * ego.heading.sin()];
    draw(&mut f, &Rect { position: front, heading: ego.heading, length: 0.6, width: 1.6 }, 0);
    f
}

/// Writes frames into an animated, looping GIF.
pub struct GifWriter<W: Write> {
    encoder: gif::Encoder<W>,
    width: u16,
    height: u16,
    delay_cs: u16,
}

/// A GIF that could not be written.
#[derive(Debug, thiserror::Error)]
#[error("writing the GIF: {0}")]
pub struct GifError(#[from] gif::EncodingError);

impl<W: Write> GifWriter<W> {
    /// A GIF of `width` x `height` frames shown `delay_cs` hundredths of a second each.
    pub fn new(out: W, width: u16, height: u16, delay_cs: u16) -> Result<Self, GifError> {
        let palette: Vec<u8> = PALETTE.iter().flatten().copied().chain(std::iter::repeat_n(0, 3 * 2)).collect();
        let mut encoder = gif::Encoder::new(out, width, height, &palette)?;
        encoder.set_repeat(gif::Repeat::Infinite)?;
        Ok(GifWriter { encoder, width, height, delay_cs })
    }

    /// Appends a frame (it must have the GIF's size).
    pub fn frame(&mut self, frame: &Frame) -> Result<(), GifError> {
        assert_eq!((frame.width, frame.height), (self.width, self.height), "frames of one GIF share a size");
        let mut g = gif::Frame::from_indexed_pixels(frame.width, frame.height, frame.pixels.clone(), None);
        g.delay = self.delay_cs;
        self.encoder.write_frame(&g)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ctf::{CtfConfig, CtfEnv};

    #[test]
    fn ctf_frame_draws_agents_over_territory() {
        let mut env = CtfEnv::new(CtfConfig::one_vs_one(), 1).unwrap();
        let mut obs = vec![0.0; env.obs_dim()];
        env.reset(&mut obs);
        let f = ctf_frame(&env);
        assert_eq!((f.width, f.height), (320, 320));
        let (cx, cy) = center(env.positions()[0]);
        assert_eq!(f.pixels[cy as usize * 320 + cx as usize], 4);
        let mut out = Vec::new();
        let mut w = GifWriter::new(&mut out, f.width, f.height, 20).unwrap();
        w.frame(&f).unwrap();
        drop(w);
        assert_eq!(&out[..6], b"GIF89a");
    }
}
